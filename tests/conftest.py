"""Shared test fixtures: the path to ``../shared/data`` (tests that need it skip without it)."""

from __future__ import annotations

from pathlib import Path

import pytest

SHARED_DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data"


def shared_path(name: str) -> Path:
    """A folder of ``../shared/data``, or skip the test with the reason."""
    path = SHARED_DATA / name
    if not path.exists():
        pytest.skip(f"{path} not found: ../shared/data is needed for this real-data test")
    return path
