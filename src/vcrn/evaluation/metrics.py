"""Trajectory metrics (no file I/O): association, Umeyama alignment, APE and RPE.

Definitions follow evo's: APE is the RMSE of the translation part of ``inv(T_gt) @ T_est`` after
an SE(3) (or Sim(3)) Umeyama alignment of the positions; RPE compares relative motions over a
fixed number of poses.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from vcrn.core.geometry import inv_T, umeyama
from vcrn.core.trajectory import Trajectory


def associate(est: Trajectory, gt: Trajectory, max_dt: float = 0.01) -> tuple[Trajectory, Trajectory]:
    """Pairs of poses whose timestamps differ by at most ``max_dt`` seconds (nearest match)."""
    if len(gt) == 0 or len(est) == 0:
        raise ValueError("cannot associate an empty trajectory")
    order = np.argsort(gt.timestamps)
    ts = gt.timestamps[order]
    idx = np.clip(np.searchsorted(ts, est.timestamps), 1, max(len(ts) - 1, 1))
    left = np.maximum(idx - 1, 0)
    right = np.minimum(idx, len(ts) - 1)
    nearest = np.where(np.abs(ts[left] - est.timestamps) <= np.abs(ts[right] - est.timestamps), left, right)
    ok = np.abs(ts[nearest] - est.timestamps) <= max_dt
    if not ok.any():
        raise ValueError(f"no timestamps of the two trajectories are within {max_dt} s of each other")
    g = order[nearest[ok]]
    return (
        Trajectory(est.timestamps[ok], est.poses[ok]),
        Trajectory(gt.timestamps[g], gt.poses[g]),
    )


def align(est: Trajectory, gt: Trajectory, with_scale: bool = False) -> tuple[Trajectory, np.ndarray, float]:
    """Umeyama-align ``est`` onto ``gt`` (already associated); returns it, ``T_gt_est``, scale."""
    T_gt_est, s = umeyama(est.positions, gt.positions, with_scale=with_scale)
    poses = est.poses.copy()
    poses[:, :3, 3] *= s
    return Trajectory(est.timestamps.copy(), T_gt_est @ poses), T_gt_est, s


def position_errors(est: Trajectory, gt: Trajectory) -> np.ndarray:
    """Per-pose translation error (m) of associated trajectories, no alignment."""
    return np.linalg.norm(est.positions - gt.positions, axis=1)


@dataclass(frozen=True)
class ErrorStats:
    """Summary statistics of an error series."""

    rmse: float
    mean: float
    median: float
    max: float
    n: int

    @classmethod
    def of(cls, errors: np.ndarray) -> ErrorStats:
        e = np.asarray(errors, dtype=float)
        return cls(
            float(np.sqrt(np.mean(e**2))),
            float(e.mean()),
            float(np.median(e)),
            float(e.max()),
            len(e),
        )


def ape(est: Trajectory, gt: Trajectory, align_se3: bool = True, with_scale: bool = False) -> ErrorStats:
    """Absolute position error of associated trajectories, optionally after Umeyama alignment."""
    if align_se3:
        est, _, _ = align(est, gt, with_scale=with_scale)
    return ErrorStats.of(position_errors(est, gt))


def rpe_translation(est: Trajectory, gt: Trajectory, delta: int = 1) -> np.ndarray:
    """Translation error (m) of relative motions over ``delta`` poses, for every start pose."""
    n = len(est) - delta
    if n <= 0:
        raise ValueError(f"trajectory of {len(est)} poses is too short for delta={delta}")
    errs = np.empty(n)
    for i in range(n):
        rel_gt = inv_T(gt.poses[i]) @ gt.poses[i + delta]
        rel_est = inv_T(est.poses[i]) @ est.poses[i + delta]
        errs[i] = np.linalg.norm((inv_T(rel_gt) @ rel_est)[:3, 3])
    return errs


def relative_translation_error_percent(est: Trajectory, gt: Trajectory, delta: int = 10) -> float:
    """Mean over segments of ``delta`` poses of the RPE divided by the segment's true path length
    (KITTI-style drift in %)."""
    errs = rpe_translation(est, gt, delta)
    steps = np.linalg.norm(np.diff(gt.positions, axis=0), axis=1)
    cum = np.r_[0.0, np.cumsum(steps)]
    lengths = cum[delta:] - cum[:-delta]
    valid = lengths > 1e-6
    if not valid.any():
        raise ValueError("ground truth does not move over any segment")
    return float(np.mean(errs[valid] / lengths[valid]) * 100.0)
