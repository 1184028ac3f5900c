"""Periodic checkpoints and --resume, with real short MaskablePPO runs."""

import json
from dataclasses import asdict

import pytest

from catomnav.cli import main
from catomnav.policies.checkpoints import CHECKPOINT_SCHEMA, CheckpointError, latest_checkpoint
from catomnav.policies.training import TrainConfig, learn

GOAL = (15, 5, 8)


def small(**kw) -> TrainConfig:
    base = dict(goals=(GOAL,), steps=512, n_envs=2, n_steps=64, batch_size=64, n_epochs=2, eval_every=256, seed=1)
    return TrainConfig(**{**base, **kw})


@pytest.fixture(scope="module")
def interrupted(tmp_path_factory):
    """A run that wrote checkpoints every 128 steps, then lost its final files (as a killed run would)."""
    out = tmp_path_factory.mktemp("run")
    result = learn(small(checkpoint_every=128), out, progress_bar=False, log=lambda _: None)
    for name in ("model.zip", "training.json", "policy.npz"):
        (out / name).unlink()
    for late in ("model_384_steps", "model_512_steps"):
        for suffix in (".zip", ".json"):
            (out / "checkpoints" / (late + suffix)).unlink()
    return out, result


def test_checkpoints_are_written_every_n_steps_atomically_with_their_state(interrupted):
    out, _ = interrupted
    names = sorted(p.name for p in (out / "checkpoints").iterdir())
    assert names == ["model_128_steps.json", "model_128_steps.zip", "model_256_steps.json", "model_256_steps.zip"]
    state = json.loads((out / "checkpoints" / "model_256_steps.json").read_text())
    assert state["schema"] == CHECKPOINT_SCHEMA and state["steps"] == 256
    assert state["config"]["steps"] == 512 and [p["steps"] for p in state["curve"]] == [256]
    assert TrainConfig.from_json(state["config"]) == small(checkpoint_every=128)


def test_the_newest_complete_checkpoint_is_found(interrupted, tmp_path):
    out, _ = interrupted
    found = latest_checkpoint(out)
    assert found.steps == 256 and found.model.name == "model_256_steps.zip"
    with pytest.raises(CheckpointError, match="no checkpoints"):
        latest_checkpoint(tmp_path)
    (tmp_path / "checkpoints").mkdir()
    (tmp_path / "checkpoints" / "model_64_steps.json").write_text("{}")  # its zip is missing: not complete
    with pytest.raises(CheckpointError, match="no complete checkpoint"):
        latest_checkpoint(tmp_path)


def test_resume_continues_to_the_same_total_step_count(interrupted):
    out, _ = interrupted
    checkpoint = latest_checkpoint(out)
    config = TrainConfig.from_json(checkpoint.state["config"])
    result = learn(config, out, progress_bar=False, log=lambda _: None, resume=checkpoint)
    assert result.model.num_timesteps == 512
    summary = json.loads((out / "training.json").read_text())
    assert [p["steps"] for p in summary["curve"]] == [256, 512], "the curve goes on from the checkpoint's"
    assert summary["schema"] == "catomnav.train/1" and summary["wall_s"] >= checkpoint.state["wall_s"]
    assert (out / "checkpoints" / "model_384_steps.zip").is_file(), "the resumed run writes checkpoints again"


def test_train_resume_on_the_command_line(tmp_path, capsys):
    out = tmp_path / "cli"
    args = ["train", "--steps", "1024", "--n-envs", "2", "--eval-every", "512", "--no-progress"]  # rollouts of 512 steps
    assert main([*args, "--checkpoint-every", "512", "--out", str(out)]) == 0
    (out / "training.json").unlink()
    (out / "checkpoints" / "model_1024_steps.json").unlink()
    capsys.readouterr()
    assert main(["train", "--resume", str(out), "--no-progress"]) == 0
    text = capsys.readouterr().out
    assert "resuming" in text and "512 of 1,024 steps done" in text
    summary = json.loads((out / "training.json").read_text())
    assert summary["config"]["steps"] == 1024 and [p["steps"] for p in summary["curve"]] == [512, 1024]


@pytest.mark.parametrize(
    "argv, message",
    [
        (["--resume", "{d}", "--steps", "99"], "drop --steps"),
        (["--resume", "{d}", "--out", "{d}/other"], "drop --out"),
        (["--resume", "{d}", "--multi-agent"], "cannot be resumed"),
        (["--resume", "{d}"], "no checkpoints/ folder"),
    ],
)
def test_bad_resume_is_one_line_and_exit_2(tmp_path, capsys, argv, message):
    code = main(["train", *(a.format(d=tmp_path) for a in argv)])
    err = capsys.readouterr().err
    assert code == 2 and message in err and len(err.strip().splitlines()) == 1


def test_config_round_trips_through_json_and_rejects_unknown_settings():
    config = small(fault_count=(1, 3), extra_scenarios=("scaffold-2x2x2",), extra_envs=1)
    assert TrainConfig.from_json(json.loads(json.dumps(asdict(config), default=list))) == config
    with pytest.raises(ValueError, match="unknown training settings: nonsense"):
        TrainConfig.from_json({"nonsense": 1})


def test_tensorboard_logs_are_written_when_asked(tmp_path):
    pytest.importorskip("tensorboard", reason="tensorboard comes with the train extra")
    out = tmp_path / "tb"
    assert main(["train", "--steps", "512", "--n-envs", "2", "--eval-every", "512", "--no-progress", "--tensorboard",
                 "--out", str(out)]) == 0  # fmt: skip
    assert any(p.name.startswith("events.out.tfevents") for p in (out / "tensorboard").rglob("*"))
