"""Fixtures of the firmware tests: a throwaway random policy (the trained one is not needed to test plumbing)."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

from catomnav.policies.numpy_policy import NumpyPolicy
from catomnav.sim.observation import LAYOUTS


def random_policy(seed: int, layout: str = "local-v1") -> NumpyPolicy:
    """A 64x64 tanh actor with random weights: deterministic, and it wanders (so denials and loops happen)."""
    rng = np.random.default_rng(seed)
    spec = LAYOUTS[layout]
    sizes = [spec.input_size, 64, 64, spec.n_actions]
    weights = [rng.normal(0.0, 1.0 / np.sqrt(a), (b, a)).astype(np.float32) for a, b in zip(sizes, sizes[1:], strict=False)]
    biases = [rng.normal(0.0, 0.1, b).astype(np.float32) for b in sizes[1:]]
    return NumpyPolicy(weights, biases, spec, {"trained": False})


class Recorder:
    """A policy that remembers every question it was asked and its answer."""

    def __init__(self, policy: NumpyPolicy) -> None:
        self.policy = policy
        self.layout = policy.layout
        self.log: list[tuple[dict[str, np.ndarray], np.ndarray, int]] = []

    def act(self, obs: dict[str, np.ndarray], mask: np.ndarray) -> int:
        action = self.policy.act(obs, mask)
        self.log.append(({k: v.copy() for k, v in obs.items()}, mask.copy(), action))
        return action


@pytest.fixture(scope="session")
def make_policy() -> Callable[..., NumpyPolicy]:
    return random_policy


@pytest.fixture(scope="session")
def recorder() -> type[Recorder]:
    return Recorder


@pytest.fixture(scope="session")
def policy_file(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("policy") / "random.npz"
    random_policy(0).save(path)
    return path
