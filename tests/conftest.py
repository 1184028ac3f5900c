"""Shared test fixtures: the golden data of ../shared (skipped cleanly when it is absent), Hypothesis profiles.

Property tests draw the same examples on every run by default (``repeatable``), so a CI result
does not depend on luck; ``HYPOTHESIS_PROFILE=explore`` draws new ones each run to hunt for bugs.
"""

from __future__ import annotations

import json
import os
from collections.abc import Callable
from pathlib import Path

import pytest
from hypothesis import settings

settings.register_profile("repeatable", derandomize=True)
settings.register_profile("explore", derandomize=False)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "repeatable"))

SHARED = Path(__file__).resolve().parents[1].parent / "shared"


@pytest.fixture(scope="session")
def shared_json() -> Callable[[str], dict]:
    """Load a JSON file of ../shared, or skip the test when the clone has no ../shared."""

    def load(relative: str) -> dict:
        path = SHARED / relative
        if not path.is_file():
            pytest.skip(f"golden data {relative} is not available (no ../shared next to this clone)")
        return json.loads(path.read_text())

    return load
