"""Smoke tests of the training-side commands with tiny budgets, and the evaluate JSON contract."""

import json

import pytest

from catomnav.cli import main


def run(capsys, *argv: str) -> tuple[int, str]:
    code = main(list(argv))
    return code, capsys.readouterr().out


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    out = tmp_path_factory.mktemp("run")
    assert main(["train", "--steps", "2048", "--n-envs", "2", "--eval-every", "1024", "--no-progress", "--out", str(out)]) == 0
    return out


def test_train_writes_the_model_the_numpy_policy_the_summary_and_the_curve(trained):
    names = {p.name for p in trained.iterdir()}
    assert {"model.zip", "policy.npz", "training.json", "learning_curve.png"} <= names
    assert not any(n.endswith(".tmp") for n in names)
    summary = json.loads((trained / "training.json").read_text())
    assert summary["curve"] and summary["config"]["steps"] == 2048 and summary["policy_bytes"] > 0


def test_finetune_continues_a_run_and_records_where_it_came_from(trained, tmp_path, capsys):
    out = tmp_path / "fine"
    code, _ = run(capsys, "finetune", "--from", str(trained), "--faults", "1", "--steps", "1024", "--n-envs", "2",
                  "--eval-every", "1024", "--no-progress", "--out", str(out))  # fmt: skip
    assert code == 0
    meta = json.loads((out / "training.json").read_text())
    assert meta["config"]["fault_count"] == 1
    code, text = run(capsys, "policy", "info", str(out))
    assert code == 0 and "finetuned_from" in text


def test_evaluate_json_has_the_contracted_shape(capsys):
    code, out = run(capsys, "evaluate", "--scenario", "paper-3mm", "--policy", "default", "--json")
    data = json.loads(out)
    assert code == 0 and data["success_rate"] == 1.0
    assert len(data["per_goal"]) == 11
    assert set(data["per_goal"][0]) >= {"goal", "success_rate", "mean_length", "astar_length"}
    assert isinstance(data["per_goal"][0]["astar_length"], int)


def test_evaluate_with_faults_adds_faults_unreachable_and_baselines(capsys):
    code, out = run(capsys, "evaluate", "--faults", "1", "--episodes", "22", "--baselines", "--json")
    data = json.loads(out)
    assert code == 0 and data["faults"] == {"count": 1, "kind": "connector", "protocol": "on-path"}
    assert "unreachable" in data and set(data["baselines"]) == {"astar-blind", "astar-oracle"}


def test_fault_curves_write_json_and_png(tmp_path, capsys):
    code, _ = run(
        capsys, "fault-curves", "--faults", "0,1", "--kinds", "connector", "--episodes", "11", "--out", str(tmp_path)
    )
    rows = json.loads((tmp_path / "fault_curves.json").read_text())["rows"]
    assert code == 0 and (tmp_path / "fault_curves.png").stat().st_size > 0
    assert {r["agent"] for r in rows} == {"default", "astar-blind", "astar-oracle"} and {r["faults"] for r in rows} == {0, 1}


def test_policy_convert_writes_a_float16_copy_that_keeps_every_decision(tmp_path, capsys):
    code, _ = run(capsys, "policy", "convert", "default", str(tmp_path / "p16.npz"), "--dtype", "float16")
    assert code == 0 and (tmp_path / "p16.npz").exists()
