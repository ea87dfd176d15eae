"""A timestamped sequence of poses ``T_world_cam`` (no file I/O here; see ``vcrn.datasets.formats``)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation, Slerp

from vcrn.core.geometry import inv_T


@dataclass
class Trajectory:
    """Poses ``poses[i] = T_world_cam`` at ``timestamps[i]`` (seconds)."""

    timestamps: np.ndarray
    poses: np.ndarray

    def __post_init__(self) -> None:
        self.timestamps = np.asarray(self.timestamps, dtype=float).reshape(-1)
        self.poses = np.asarray(self.poses, dtype=float).reshape(-1, 4, 4)
        if len(self.timestamps) != len(self.poses):
            raise ValueError(f"trajectory has {len(self.timestamps)} timestamps but {len(self.poses)} poses")

    def __len__(self) -> int:
        return len(self.poses)

    @property
    def positions(self) -> np.ndarray:
        """(N, 3) camera positions in the world frame."""
        return self.poses[:, :3, 3]

    def path_length(self) -> float:
        """Travelled distance along the positions, metres."""
        if len(self) < 2:
            return 0.0
        return float(np.linalg.norm(np.diff(self.positions, axis=0), axis=1).sum())

    def relative_to_first(self) -> Trajectory:
        """The same motion expressed in the first pose's frame (first pose = identity)."""
        T_first_world = inv_T(self.poses[0])
        return Trajectory(self.timestamps.copy(), T_first_world @ self.poses)

    def transformed(self, T_new_world: np.ndarray) -> Trajectory:
        """Poses re-expressed in another world frame: ``T_new_cam = T_new_world @ T_world_cam``."""
        return Trajectory(self.timestamps.copy(), T_new_world @ self.poses)

    def with_extrinsic(self, T_body_cam: np.ndarray) -> Trajectory:
        """Body poses turned into sensor poses: ``T_world_cam = T_world_body @ T_body_cam``."""
        return Trajectory(self.timestamps.copy(), self.poses @ T_body_cam)

    def interpolate(self, timestamps: np.ndarray, max_gap: float = 0.1) -> Trajectory:
        """Poses at other times: linear in position, slerp in rotation.

        Times outside the trajectory or farther than ``max_gap`` seconds from any sample raise
        ``ValueError``: extrapolated ground truth would be silently wrong.
        """
        t = np.asarray(timestamps, dtype=float).reshape(-1)
        order = np.argsort(self.timestamps)
        ts = self.timestamps[order]
        poses = self.poses[order]
        lo, hi = ts[0] - 1e-9, ts[-1] + 1e-9
        if np.any((t < lo) | (t > hi)):
            raise ValueError("requested times lie outside the trajectory's time span")
        if len(ts) == 1:
            return Trajectory(t, np.repeat(poses[:1], len(t), axis=0))
        idx = np.clip(np.searchsorted(ts, t), 1, len(ts) - 1)
        gap = np.minimum(np.abs(ts[idx] - t), np.abs(t - ts[idx - 1]))
        if np.any(gap > max_gap):
            raise ValueError(f"requested times are more than {max_gap} s from any trajectory sample")
        slerp = Slerp(ts, Rotation.from_matrix(poses[:, :3, :3]))
        out = np.repeat(np.eye(4)[None], len(t), axis=0)
        out[:, :3, :3] = slerp(np.clip(t, ts[0], ts[-1])).as_matrix()
        for k in range(3):
            out[:, k, 3] = np.interp(t, ts, poses[:, k, 3])
        return Trajectory(t, out)
