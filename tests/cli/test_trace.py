"""``--trace FILE`` on reconfigure, launch and compare: what a trace holds, that it adds up to the result, and its reader."""

from __future__ import annotations

import json

import pytest

from catomnav.cli import main
from catomnav.runners.trace import FORMAT, VERSION, TraceWriter
from catomnav.runners.trace_reader import TraceError, TraceLimits, read_trace


def run(capsys, *argv: str) -> tuple[int, str, str]:
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


def test_reconfigure_trace_has_a_header_a_step_per_round_and_adds_up_to_the_result(capsys, tmp_path):
    trace = tmp_path / "t.jsonl"
    code, out, _ = run(capsys, "reconfigure", "--scenario", "tower-to-row", "--trace", str(trace), "--json")
    result = json.loads(out)
    assert code == 0 and result["time_steps"] == 140 and result["motions"] == 292  # the README's counts, unchanged
    assert not (tmp_path / "t.jsonl.partial").exists()
    [episode] = read_trace(trace)
    header = episode.header
    assert header["format"] == FORMAT and header["version"] == VERSION and header["command"] == "reconfigure"
    assert header["scenario"] == "tower-to-row" and header["seed"] == 0 and header["time_unit"] == "round"
    assert len(header["catoms"]) == 30 and len(header["units"]) == 2 and all(len(u["members"]) == 10 for u in header["units"])
    assert len(header["mms"]["initial"]) == 3 and all(len(mm["frame"]) == 10 for mm in header["mms"]["initial"])
    assert [s["t"] for s in episode.steps] == list(range(1, 141))
    assert sum(len(s["motions"]) for s in episode.steps) == 292
    assert sum(sum(s["messages"].values()) for s in episode.steps) == result["messages"]["total"]
    assert episode.steps[-1]["counters"] == {"motions": 292, "messages": 2875, "module_to_module": 913, "units_moved": 2}
    assert episode.result == {k: v for k, v in result.items() if k != "schema"}  # the trace header names its own format
    first = episode.steps[0]["motions"][0]
    assert set(first) == {"module", "from", "to", "pivot"}


def test_reconfigure_trace_replays_to_the_final_shape(capsys, tmp_path):
    trace = tmp_path / "t.jsonl"
    run(capsys, "reconfigure", "--scenario", "move-one-step", "--trace", str(trace))
    [episode] = read_trace(trace)
    cells = {row[0]: tuple(row[1:]) for row in episode.header["catoms"]}
    for step in episode.steps:
        for motion in step["motions"]:
            assert cells[motion["module"]] == tuple(motion["from"])
            cells[motion["module"]] = tuple(motion["to"])
    target = {tuple(c) for mm in episode.header["mms"]["target"] for c in mm["frame"] + mm["filling"]}
    assert set(cells.values()) == target


def test_launch_trace_has_a_step_per_motion_attempt_in_memory(capsys, tmp_path):
    trace = tmp_path / "l.jsonl"
    code, out, _ = run(capsys, "launch", "--transport", "memory", "--trace", str(trace), "--json")
    result = json.loads(out)
    [episode] = read_trace(trace)
    assert code == 0 and episode.header["time_unit"] == "attempt" and episode.header["step_messages"] == "all"
    assert episode.header["goal"] == result["goal"] and episode.header["start"] == result["path"][0]
    assert len(episode.steps) == result["steps"]
    assert [m["to"] for s in episode.steps for m in s["motions"]] == result["path"][1:]
    assert episode.result == {k: v for k, v in result.items() if k != "schema"}


def test_compare_trace_holds_one_episode_per_run(capsys, tmp_path):
    trace = tmp_path / "c.jsonl"
    argv = ["compare", "--faults", "1", "--episodes", "2", "--methods", "rl,gather-astar", "--trace", str(trace), "--json"]
    code, out, _ = run(capsys, *argv)
    episodes = read_trace(trace)
    assert code == 0 and [e.header["episode"] for e in episodes] == [0, 1, 2, 3]
    assert [e.header["method"] for e in episodes] == ["rl", "rl", "gather-astar", "gather-astar"]
    assert all(e.result is not None and len(e.header["faults"]) == 1 for e in episodes)
    for row in json.loads(out)["rows"]:
        successes = sum(e.result["success"] for e in episodes if e.header["method"] == row["method"])
        assert successes == pytest.approx(row["success_rate"] * row["episodes"])


def test_a_trace_streams_to_partial_and_is_renamed_when_closed(tmp_path):
    path = tmp_path / "s.jsonl"
    writer = TraceWriter(path)
    writer.header("reconfigure", "round", catoms=[[1, 0, 0, 0]])
    writer.step(1, [], {"Hello": 1}, {"motions": 0})
    partial = tmp_path / "s.jsonl.partial"
    assert not path.exists() and len(partial.read_text().splitlines()) == 2  # flushed as it goes
    [episode] = read_trace(partial)
    assert episode.result is None and len(episode.steps) == 1  # an interrupted run still reads
    writer.result({"success": True})
    writer.close()
    assert path.exists() and not partial.exists() and read_trace(path)[0].result == {"success": True}


def _header(**change) -> str:
    record = {"type": "header", "format": FORMAT, "version": VERSION, "time_unit": "round", "catoms": [[1, 0, 0, 0]]}
    return json.dumps(record | change)


@pytest.mark.parametrize(
    ("lines", "message"),
    [
        ([], "empty trace"),
        (['{"type": "step", "t": 1, "motions": []}'], "first line is not a header"),
        ([_header(format="other")], "not a catomnav-trace file"),
        ([_header(version=VERSION + 1)], "trace version"),
        ([_header(catoms=[[1, 0, 0]])], "a Catom is not"),
        ([_header(), '{"type": "step", "t": 1, "motions": [{"module": 1}]}'], "a motion is not"),
        ([_header(), "[1, 2"], "invalid JSON"),
        ([_header(), '{"type": "result", "result": {}}', '{"type": "step", "t": 1, "motions": []}'], "after the episode"),
        ([_header(), "[" * 40 + "]" * 40], "nested deeper"),
    ],
)
def test_reader_refuses_what_is_not_a_trace_with_one_line(tmp_path, lines, message):
    path = tmp_path / "bad.jsonl"
    path.write_text("\n".join(lines) + "\n" if lines else "")
    with pytest.raises(TraceError, match=message) as error:
        read_trace(path)
    assert "\n" not in str(error.value) and str(path) in str(error.value)


def test_reader_bounds_lines_steps_and_bytes(tmp_path):
    path = tmp_path / "t.jsonl"
    path.write_text(_header() + "\n" + '{"type": "step", "t": 1, "motions": []}\n' * 3)
    with pytest.raises(TraceError, match="more than 2 steps"):
        read_trace(path, TraceLimits(steps=2))
    with pytest.raises(TraceError, match="longer than the limit"):
        read_trace(path, TraceLimits(line_bytes=50))
    with pytest.raises(TraceError, match="larger than the limit"):
        read_trace(path, TraceLimits(file_bytes=150))
    with pytest.raises(TraceError, match="1 Catoms, more than the limit of 0"):
        read_trace(path, TraceLimits(catoms=0))


def test_trace_into_a_directory_is_refused_before_the_run(capsys, tmp_path):
    code, _, err = run(capsys, "reconfigure", "--scenario", "move-one-step", "--trace", str(tmp_path))
    assert code == 2 and "--trace" in err and len(err.strip().splitlines()) == 1
