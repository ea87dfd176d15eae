"""Coarse navigation fixes (``mav0/nav0/data.csv``): an AUV's INS/DVL/USBL position, attitude and
altitude per image, metres and radians, in the external (SPS) frame.

The navigator may use them only for its coarse neighbourhood test and the near/far start
decision, never as a position estimate.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from vcrn.datasets.formats import _load_rows
from vcrn.errors import InputError


@dataclass(frozen=True)
class NavFixes:
    """Per-frame fixes: stamps (ns), vehicle position (SPS), roll/pitch/yaw, altitude, sigma_xy."""

    timestamps_ns: np.ndarray
    position: np.ndarray
    roll_pitch_yaw: np.ndarray
    altitude: np.ndarray
    sigma_xy: np.ndarray

    def subsampled(self, every: int) -> NavFixes:
        """Every ``every``-th fix."""
        return NavFixes(
            self.timestamps_ns[::every],
            self.position[::every],
            self.roll_pitch_yaw[::every],
            self.altitude[::every],
            self.sigma_xy[::every],
        )

    def index_at(self, timestamp_s: float, max_dt: float = 0.05) -> int | None:
        """Index of the fix nearest a time (seconds), or None when none is within ``max_dt``."""
        t = self.timestamps_ns * 1e-9
        i = int(np.argmin(np.abs(t - timestamp_s)))
        return i if abs(t[i] - timestamp_s) <= max_dt else None


def read_nav_fixes(path: str | Path) -> NavFixes | None:
    """Fixes of a mission folder (run folder, ``mav0`` or the csv itself); None if it has none."""
    path = Path(path)
    if path.is_dir():
        mav0 = path if path.name == "mav0" else path / "mav0"
        path = mav0 / "nav0" / "data.csv"
        if not path.is_file():
            return None
    data = _load_rows(path, delimiter=",")
    if data.shape[1] != 9:
        raise InputError(f"{path}: coarse navigation rows need 9 columns, got {data.shape[1]}")
    return NavFixes(data[:, 0].astype(np.int64), data[:, 1:4], data[:, 4:7], data[:, 7], data[:, 8])
