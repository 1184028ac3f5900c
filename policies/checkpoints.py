"""Periodic checkpoints of a training run, and finding the newest one to resume from.

A checkpoint is two files in ``RUN_DIR/checkpoints``: ``model_<N>_steps.zip`` (SB3's own save,
optimiser state included) and ``model_<N>_steps.json`` (the run's settings, the learning curve so far
and the time spent), each written atomically, the JSON last: a checkpoint whose JSON exists is whole.
"""

from __future__ import annotations

import json
import re
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from stable_baselines3.common.callbacks import CheckpointCallback

from ..sim.output_files import atomic_output, write_json

CHECKPOINT_DIR = "checkpoints"
CHECKPOINT_SCHEMA = "catomnav.train-checkpoint/1"
_NAME = re.compile(r"^model_(\d+)_steps\.json$")
MAX_CHECKPOINT_JSON_BYTES = 64 * 1024 * 1024


class CheckpointError(ValueError):
    """A run directory with no usable checkpoint."""


@dataclass(frozen=True)
class Checkpoint:
    """A checkpoint found on disk: the model's zip and what the JSON beside it says."""

    model: Path
    steps: int
    state: dict[str, Any]


class AtomicCheckpoint(CheckpointCallback):
    """SB3's ``CheckpointCallback``, every ``every`` environment steps, each file written atomically.

    ``state()`` gives what goes into the JSON beside the model (settings, curve, times).
    """

    def __init__(self, every: int, n_envs: int, run_dir: Path, state: Callable[[int], dict[str, Any]]) -> None:
        super().__init__(max(1, every // max(1, n_envs)), str(run_dir / CHECKPOINT_DIR), name_prefix="model")
        self.state = state
        self.saved: list[Path] = []

    def _on_step(self) -> bool:
        if self.n_calls % self.save_freq == 0:
            self.save_now()
        return True

    def save_now(self) -> Path:
        steps = int(self.num_timesteps)
        model_path = Path(self._checkpoint_path(extension="zip"))
        with atomic_output(model_path, "wb") as handle:
            self.model.save(handle)
        write_json(model_path.with_suffix(".json"), {"schema": CHECKPOINT_SCHEMA, "steps": steps, **self.state(steps)})
        self.saved.append(model_path)
        return model_path


def latest_checkpoint(run_dir: str | Path) -> Checkpoint:
    """The checkpoint of ``run_dir`` with the most steps whose two files are there (``CheckpointError`` if none)."""
    folder = Path(run_dir) / CHECKPOINT_DIR
    if not folder.is_dir():
        raise CheckpointError(f"{run_dir}: no {CHECKPOINT_DIR}/ folder (train with --checkpoint-every STEPS to write one)")
    found = sorted(
        ((int(m.group(1)), p) for p in folder.iterdir() if (m := _NAME.match(p.name)) and p.with_suffix(".zip").is_file()),
        reverse=True,
    )
    if not found:
        raise CheckpointError(f"{folder}: no complete checkpoint (model_<N>_steps.zip with its .json)")
    steps, path = found[0]
    if path.stat().st_size > MAX_CHECKPOINT_JSON_BYTES:
        raise CheckpointError(f"{path}: larger than {MAX_CHECKPOINT_JSON_BYTES:,} bytes")
    try:
        state = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as error:
        raise CheckpointError(f"{path}: not a checkpoint JSON ({error})") from None
    if not isinstance(state, dict) or state.get("schema") != CHECKPOINT_SCHEMA or state.get("steps") != steps:
        raise CheckpointError(f"{path}: not a {CHECKPOINT_SCHEMA} file of {steps} steps")
    return Checkpoint(path.with_suffix(".zip"), steps, state)
