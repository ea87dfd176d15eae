"""Fixtures for the real data sets; a test that takes one is marked ``real_data`` and skips, with
the reason, where the data are absent (``helpers.real_data``)."""

from __future__ import annotations

from pathlib import Path

import pytest

from helpers.real_data import real_data

REAL_DATA = {
    "kitti06": "kitti-odometry-06-0000-0050",  # KITTI odometry 06, frames 0-50, with ground truth
    "euroc": "euroc-v1_01-first95",  # raw EuRoC V1_01, the first 95 stereo pairs
    "evo_reference": "evo-reference",  # real trajectories and evo's own figures on them
}


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    for item in items:
        if REAL_DATA.keys() & set(getattr(item, "fixturenames", ())):
            item.add_marker(pytest.mark.real_data)


@pytest.fixture(scope="session")
def kitti06() -> Path:
    return real_data(REAL_DATA["kitti06"])


@pytest.fixture(scope="session")
def euroc() -> Path:
    return real_data(REAL_DATA["euroc"])


@pytest.fixture(scope="session")
def evo_reference() -> Path:
    return real_data(REAL_DATA["evo_reference"])
