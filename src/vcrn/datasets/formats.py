"""Trajectory files: TUM (``t tx ty tz qx qy qz qw``), KITTI (12 numbers, row-major 3x4) and the
ASL/EuRoC ground-truth csv (``timestamp_ns, px, py, pz, qw, qx, qy, qz, ...``)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from vcrn.core.geometry import T_from_tq, tq_from_T
from vcrn.core.trajectory import Trajectory
from vcrn.errors import InputError

KITTI_RATE_HZ = 10.0


def _load_rows(path: Path, delimiter: str | None = None) -> np.ndarray:
    """Numeric rows of a text file, comments (#) and blank lines skipped."""
    if not path.is_file():
        raise InputError(f"{path}: file not found")
    rows = []
    for n, line in enumerate(path.read_text().splitlines(), start=1):
        line = line.strip()
        if not line or line.startswith("#"):
            continue
        parts = line.split(delimiter) if delimiter else line.replace(",", " ").split()
        try:
            rows.append([float(p) for p in parts])
        except ValueError as exc:
            raise InputError(f"{path}:{n}: not a row of numbers ({line[:60]!r})") from exc
    if not rows:
        raise InputError(f"{path}: no poses in file")
    widths = {len(r) for r in rows}
    if len(widths) != 1:
        raise InputError(f"{path}: rows have different numbers of columns {sorted(widths)}")
    data = np.asarray(rows, dtype=float)
    if not np.all(np.isfinite(data)):
        bad = int(np.argwhere(~np.isfinite(data))[0, 0]) + 1
        raise InputError(f"{path}: NaN or infinite value in pose row {bad}")
    return data


def read_tum(path: str | Path) -> Trajectory:
    """Read a TUM trajectory file."""
    path = Path(path)
    data = _load_rows(path)
    if data.shape[1] != 8:
        raise InputError(f"{path}: TUM rows need 8 columns (t tx ty tz qx qy qz qw), got {data.shape[1]}")
    poses = np.stack([T_from_tq(r[1:4], r[4:8]) for r in data])
    return Trajectory(data[:, 0], poses)


def write_tum(path: str | Path, traj: Trajectory) -> None:
    """Write a TUM trajectory file (timestamps in seconds, quaternion x y z w)."""
    lines = []
    for t, T in zip(traj.timestamps, traj.poses, strict=True):
        p, q = tq_from_T(T)
        lines.append(f"{t:.9f} " + " ".join(f"{v:.9f}" for v in (*p, *q)))
    Path(path).write_text("\n".join(lines) + ("\n" if lines else ""))


def read_kitti_poses(path: str | Path, timestamps: np.ndarray | None = None) -> Trajectory:
    """Read KITTI poses (row-major 3x4 per line); timestamps default to KITTI's 10 Hz."""
    path = Path(path)
    data = _load_rows(path)
    if data.shape[1] != 12:
        raise InputError(f"{path}: KITTI pose rows need 12 numbers, got {data.shape[1]}")
    poses = np.repeat(np.eye(4)[None], len(data), axis=0)
    poses[:, :3, :4] = data.reshape(-1, 3, 4)
    if timestamps is None:
        timestamps = np.arange(len(data)) / KITTI_RATE_HZ
    elif len(timestamps) != len(data):
        raise InputError(f"{path}: {len(data)} poses but {len(timestamps)} timestamps")
    return Trajectory(timestamps, poses)


def write_kitti_poses(path: str | Path, traj: Trajectory) -> None:
    """Write KITTI poses (row-major 3x4 per line, no timestamps)."""
    lines = [" ".join(f"{v:.9e}" for v in T[:3, :4].reshape(-1)) for T in traj.poses]
    Path(path).write_text("\n".join(lines) + ("\n" if lines else ""))


def read_asl_groundtruth(path: str | Path) -> Trajectory:
    """Read an ASL/EuRoC ground-truth csv: body pose, quaternion in w x y z order, ns stamps."""
    path = Path(path)
    data = _load_rows(path, delimiter=",")
    if data.shape[1] < 8:
        raise InputError(f"{path}: ASL ground truth needs at least 8 columns, got {data.shape[1]}")
    t = data[:, 0] * 1e-9
    poses = np.stack([T_from_tq(r[1:4], [r[5], r[6], r[7], r[4]]) for r in data])
    order = np.argsort(t, kind="stable")
    return Trajectory(t[order], poses[order])


def read_trajectory(path: str | Path) -> Trajectory:
    """Read TUM, KITTI or ASL csv, chosen by the file's extension and column count."""
    path = Path(path)
    if path.suffix == ".csv":
        return read_asl_groundtruth(path)
    data = _load_rows(path)
    if data.shape[1] == 12:
        return read_kitti_poses(path)
    if data.shape[1] == 8:
        return read_tum(path)
    raise InputError(f"{path}: not a TUM (8 columns) or KITTI (12 columns) trajectory")


def write_trajectory(path: str | Path, traj: Trajectory, fmt: str = "tum") -> None:
    """Write a trajectory as ``tum`` or ``kitti``."""
    if fmt == "tum":
        write_tum(path, traj)
    elif fmt == "kitti":
        write_kitti_poses(path, traj)
    else:
        raise InputError(f"unknown trajectory format {fmt!r} (use tum or kitti)")
