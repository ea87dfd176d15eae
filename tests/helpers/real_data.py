"""Where the real data sets are: ``$VCRN_DATA``, else ``../shared/data`` beside the checkout."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

DATA = Path(os.environ.get("VCRN_DATA") or Path(__file__).resolve().parents[3] / "shared" / "data")


def real_data(name: str) -> Path:
    """The real data set ``name``, or skip the test with the reason."""
    path = DATA / name
    if not path.exists():
        pytest.skip(f"{path} not found: set VCRN_DATA to the real data folder to run this test")
    return path
