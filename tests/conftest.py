"""Shared test fixtures: the golden data of ../shared (skipped cleanly when it is absent)."""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path

import pytest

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
