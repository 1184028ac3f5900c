"""What every result follows: a `schema` key, every key documented in docs/results.md, CSV beside JSON, progress lines."""

import contextlib
import csv
import io
import json
import re
import subprocess
import sys
import time
from pathlib import Path

import pytest

from catomnav.cli import main
from catomnav.runners.progress import ProgressLines
from catomnav.sim.output_files import write_csv

DOCS = Path(__file__).resolve().parents[2] / "docs" / "results.md"
# Objects whose keys are data (kind names, reasons, agent names, file names, cells), not names of quantities.
DATA_KEYED = {"by_kind", "dropped", "retries", "denied", "outcomes", "baselines", "configs", "config"}


def sections() -> dict[str, set[str]]:
    """Every `## ` section of docs/results.md with the names it puts in backticks."""
    out: dict[str, set[str]] = {}
    title = ""
    for line in DOCS.read_text().splitlines():
        if line.startswith("## "):
            title = line
            out[title] = set()
        out.setdefault(title, set()).update(re.findall(r"`([A-Za-z_][\w.-]*)`", line))
    return out


def documented(*commands: str) -> set[str]:
    """The names of the sections of ``commands``, with those of the shared sections (`messages`, `schema`)."""
    found = sections()
    own = [names for title, names in found.items() if any(f"`catomnav {c}" in title for c in commands)]
    assert len(own) >= len(commands), f"docs/results.md has no section for catomnav {commands}"
    shared = [names for title, names in found.items() if "`messages`" in title or "`schema`" in title]
    return set().union(*own, *shared)


def keys(data, parent: str = "") -> set[str]:
    """Every key of a JSON document, but inside the objects whose keys are data."""
    out: set[str] = set()
    if isinstance(data, dict):
        for key, value in data.items():
            out.add(key)
            if key not in DATA_KEYED:
                out |= keys(value, key)
    elif isinstance(data, list):
        for item in data:
            out |= keys(item, parent)
    return out


@pytest.fixture(scope="module")
def outputs(tmp_path_factory) -> dict[str, list[dict]]:
    """One small run of every command that prints or writes JSON, by command name."""
    tmp = tmp_path_factory.mktemp("results")
    got: dict[str, list[dict]] = {}

    def printed(*argv: str) -> dict:
        with contextlib.redirect_stdout(io.StringIO()) as out:
            code = main(list(argv))
        assert code in (0, 1), out.getvalue()
        return json.loads(out.getvalue())

    got["launch"] = [printed("launch", "--transport", "memory", "--faults", "1", "--json")]
    got["compare"] = [printed("compare", "--transport", "memory", "--faults", "0,1", "--episodes", "2", "--json")]
    got["reconfigure"] = [printed("reconfigure", "--scenario", "move-one-step", "--transport", "memory", "--json")]
    got["evaluate"] = [
        printed("evaluate", "--json"),
        printed("evaluate", "--faults", "1", "--baselines", "--episodes", "4", "--json"),
        printed("evaluate", "--scenario", "scaffold-3x3x3", "--route", "mm", "--start", "goals", "--episodes", "4", "--json"),
    ]
    got["evaluate-multi-agent"] = [printed("evaluate", "--multi-agent", "--agents", "2", "--episodes", "2", "--json")]
    got["astar"] = [printed("astar", "--json")]
    xml = tmp / "paper.xml"
    assert main(["scenario", "export", "paper-3mm", str(xml)]) == 0
    got["motions"] = [printed("motions", str(xml), "--json")]
    curves = tmp / "curves"
    assert main(["fault-curves", "--faults", "0,1", "--kinds", "connector", "--episodes", "3", "--out", str(curves)]) == 0
    got["fault-curves"] = [json.loads((curves / "fault_curves.json").read_text())]
    run = tmp / "train"
    argv = ["train", "--steps", "512", "--n-envs", "2", "--eval-every", "512", "--checkpoint-every", "512", "--no-progress"]
    assert main([*argv, "--out", str(run)]) == 0
    got["train"] = [json.loads((run / "training.json").read_text())]
    got["train-checkpoint"] = [json.loads(next((run / "checkpoints").glob("*.json")).read_text())]
    return got


# The sections that document a JSON: training.json's `final` is an evaluate report.
SECTIONS = {"evaluate-multi-agent": ("evaluate",), "train": ("train", "evaluate"), "train-checkpoint": ("train",)}


def test_every_json_starts_with_its_schema_at_the_version_docs_results_names(outputs):
    schema_section = next(line for line in DOCS.read_text().split("\n\n") if "`catomnav.launch/" in line)
    for command, documents in outputs.items():
        version = re.search(rf"`catomnav\.{command}/(\d+)`", schema_section)
        assert version is not None, f"docs/results.md names no schema version of {command}"
        for data in documents:
            assert next(iter(data)) == "schema", command
            assert data["schema"] == f"catomnav.{command}/{version.group(1)}"


# One quantity, one name: the names retired for another (docs/results.md), printed by no command any more.
RETIRED = {"denials": "denied", "mean_motions": "mean_length"}


def test_no_command_prints_a_retired_name_of_a_quantity(outputs):
    printed = {command: set().union(*(keys(d) for d in documents)) for command, documents in outputs.items()}
    assert {c: sorted(names & set(RETIRED)) for c, names in printed.items() if names & set(RETIRED)} == {}
    assert "denied" in printed["launch"] and "denied" in printed["reconfigure"]
    assert "mean_length" in printed["compare"] and "mean_length" in printed["evaluate"]


def test_every_key_a_command_prints_is_documented_in_docs_results(outputs):
    missing = {}
    for command, documents in outputs.items():
        names = documented(*SECTIONS.get(command, (command,)))
        undocumented = sorted(set().union(*(keys(d) for d in documents)) - names)
        if undocumented:
            missing[command] = undocumented
    assert not missing, f"keys missing from docs/results.md: {missing}"


def test_one_name_for_rounds_in_launch_and_reconfigure(outputs):
    reconfigure = outputs["reconfigure"][0]
    assert reconfigure["rounds"] == reconfigure["time_steps"] > 0, "time_steps stays as an alias of rounds"
    assert "rounds" in outputs["launch"][0]


def test_csv_holds_the_rows_of_the_json(tmp_path):
    out = tmp_path / "compare.csv"
    code = main(["compare", "--transport", "memory", "--faults", "0", "--episodes", "2", "--methods", "rl,oracle",
                 "--csv", str(out)])  # fmt: skip
    assert code == 0
    rows = list(csv.DictReader(out.open()))
    assert [r["method"] for r in rows] == ["rl", "oracle"] and all(r["success_rate"] for r in rows)
    assert "outcomes.goal" in rows[0], "nested counts get one column per key"


def test_reconfigure_and_evaluate_csv(tmp_path, capsys):
    run = tmp_path / "run.csv"
    assert main(["reconfigure", "--scenario", "move-one-step", "--transport", "memory", "--csv", str(run)]) == 0
    [row] = list(csv.DictReader(run.open()))
    assert row["rounds"] == "87" and row["success"] == "true" and int(row["messages.total"]) > 0
    goals = tmp_path / "goals.csv"
    assert main(["evaluate", "--baselines", "--csv", str(goals)]) == 0
    rows = list(csv.DictReader(goals.open()))
    assert {r["agent"] for r in rows} == {"policy", "astar-blind", "astar-oracle"} and len(rows) == 3 * 11
    assert json.loads(rows[0]["goal"]) and rows[0]["astar_length"]


def test_write_csv_unions_the_columns_and_leaves_no_temporary_file(tmp_path):
    out = tmp_path / "t.csv"
    write_csv(out, [{"a": 1, "b": {"x": None}}, {"a": 2, "c": [1, 2]}])
    assert out.read_text() == 'a,b.x,c\n1,,\n2,,"[1,2]"\n'
    assert [p.name for p in tmp_path.iterdir()] == ["t.csv"]


def test_a_bad_csv_path_is_refused_before_any_work(tmp_path, capsys):
    code = main(["reconfigure", "--scenario", "move-one-step", "--csv", str(tmp_path)])
    err = capsys.readouterr().err
    assert code == 2 and "--csv" in err and "directory" in err and len(err.strip().splitlines()) == 1


def test_progress_lines_come_at_a_steady_interval_when_stderr_is_not_a_terminal(capsys):
    with ProgressLines(interval_s=0.05) as lines:
        task = lines.add_task("units moved", total=4, rounds=0)
        for k in range(4):
            lines.update(task, completed=k, rounds=10 * k)
            time.sleep(0.06)
    err = capsys.readouterr().err.splitlines()
    assert len(err) >= 4 and all(line.startswith("catomnav: progress: units moved ") for line in err)
    assert any("(50%), rounds 20, elapsed 0:00:00, about" in line for line in err)
    assert err[-1].startswith("catomnav: progress: units moved 3/4 (75%), rounds 30")


def test_a_long_command_prints_progress_lines_into_a_pipe():
    argv = ["--progress-every", "0.1", "reconfigure", "--scenario", "move-one-step", "--transport", "memory", "--json"]
    out = subprocess.run([sys.executable, "-m", "catomnav", *argv], capture_output=True, text=True, check=True)
    lines = [line for line in out.stderr.splitlines() if line.startswith("catomnav: progress: units moved")]
    assert len(lines) >= 2, out.stderr
    assert re.search(r"units moved 0/1 \(0%\), rounds \d+, elapsed \d:\d\d:\d\d", "\n".join(lines))
    assert json.loads(out.stdout)["success"], "stdout keeps the JSON only"


def test_training_prints_step_progress_lines_when_stderr_is_captured(tmp_path, capsys):
    argv = ["train", "--steps", "512", "--n-envs", "2", "--eval-every", "512", "--out", str(tmp_path)]
    assert main(["--progress-every", "0.2", *argv]) == 0
    err = capsys.readouterr().err
    lines = [line for line in err.splitlines() if line.startswith("catomnav: progress: environment steps")]
    assert lines and "512/512 (100%)" in lines[-1], err


def test_a_bad_progress_interval_is_refused(capsys):
    assert main(["--progress-every", "0", "astar"]) == 2
    assert "--progress-every" in capsys.readouterr().err


def test_launch_prints_start_up_then_run_progress_lines_into_a_pipe():
    argv = ["--progress-every", "0.05", "launch", "--scenario", "paper-3mm", "--processes", "4", "--json"]
    out = subprocess.run([sys.executable, "-m", "catomnav", *argv], capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    lines = [line for line in out.stderr.splitlines() if line.startswith("catomnav: progress: ")]
    ready = r"catomnav: progress: Catoms ready \d+/30 \(\d+%\), up \d+, processes [1-4], elapsed \d:\d\d:\d\d"
    assert any(re.match(ready, line) for line in lines), out.stderr
    result = json.loads(out.stdout)  # stdout keeps the JSON alone
    attempts, motions = result["steps"], result["motions"]
    assert lines[-1].startswith(f"catomnav: progress: motion attempts {attempts}/{attempts} (100%), motions {motions}")
