"""A small stereo sequence the package makes by itself: a real texture (``skimage.data.gravel``)
on a flat seabed, seen by a down-looking stereo camera moving over it. Every view of a plane is
an exact homography of the texture, so images and ground truth are consistent to the pixel.

Used by the README's first command (before the simulator exists), the VO benchmark and tests.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
from skimage import data as skdata

from vcrn.core.camera import StereoCamera
from vcrn.core.geometry import exp_so3, inv_T, make_T
from vcrn.core.trajectory import Trajectory
from vcrn.datasets.base import StereoDataset
from vcrn.datasets.formats import write_kitti_poses

TEXTURE_M_PER_PX = 0.003


@dataclass(frozen=True)
class WarpedTextureConfig:
    """Camera, altitude and motion of the synthetic run."""

    width: int = 1200
    height: int = 900
    hfov_deg: float = 70.0
    baseline: float = 0.25
    altitude: float = 3.0
    speed: float = 0.5
    rate_hz: float = 10.0
    frames: int = 40
    seed: int = 0


def _default_path(c: WarpedTextureConfig) -> np.ndarray:
    """A gently weaving, heaving and yawing path along x at the configured speed and altitude."""
    rng = np.random.default_rng(c.seed)
    t = np.arange(c.frames) / c.rate_hz
    y = 0.3 * np.sin(0.4 * t) + 0.01 * rng.standard_normal(c.frames).cumsum()
    z = c.altitude + 0.1 * np.sin(0.7 * t)
    poses = []
    for k in range(c.frames):
        wobble = exp_so3([0.02 * np.sin(1.3 * t[k]), 0.02 * np.cos(1.1 * t[k]), 0.15 * np.sin(0.3 * t[k])])
        poses.append(make_T(wobble @ np.diag([1.0, -1.0, -1.0]), [c.speed * t[k], y[k], z[k]]))
    return np.stack(poses)


def _mosaic(seed: int, size_px: int) -> np.ndarray:
    """An aperiodic grayscale texture: gravel tiles at random rotation, flip and contrast."""
    rng = np.random.default_rng(seed)
    gravel = skdata.gravel().astype(np.float32)
    tile = gravel.shape[0]
    n = size_px // tile + 1
    out = np.zeros((n * tile, n * tile), np.float32)
    for i in range(n):
        for j in range(n):
            t = np.rot90(gravel, rng.integers(4))
            if rng.random() < 0.5:
                t = t[:, ::-1]
            out[i * tile : (i + 1) * tile, j * tile : (j + 1) * tile] = t * rng.uniform(
                0.7, 1.2
            ) + rng.uniform(-20, 20)
    low = cv2.resize(
        rng.normal(0, 25, (n * 4, n * 4)).astype(np.float32),
        out.shape[::-1],
        interpolation=cv2.INTER_CUBIC,
    )
    return np.clip(out + low, 0, 255).astype(np.uint8)[:size_px, :size_px]


class WarpedTextureSequence(StereoDataset):
    """Stereo frames rendered on demand over a textured plane at z = 0 (world z up)."""

    def __init__(self, config: WarpedTextureConfig | None = None, poses: np.ndarray | None = None) -> None:
        """``poses`` (N, 4, 4) ``T_world_cam`` replaces the built-in path (then ``frames`` = N)."""
        self.config = c = config or WarpedTextureConfig()
        self.path = Path("<warped-texture>")
        self.camera = StereoCamera.from_fov(c.width, c.height, c.hfov_deg, c.baseline)
        if poses is None:
            poses = _default_path(c)
        t = np.arange(len(poses)) / c.rate_hz
        self.timestamps = t
        self.ground_truth = Trajectory(t, np.asarray(poses, dtype=float))
        # the texture covers every camera position plus the widest footprint
        xy = self.ground_truth.positions[:, :2]
        margin = 2 * self.ground_truth.positions[:, 2].max() * np.tan(np.radians(c.hfov_deg)) + 1.0
        self._origin = xy.min(axis=0) - margin
        span = float((xy.max(axis=0) - xy.min(axis=0)).max() + 2 * margin)
        self._texture = _mosaic(c.seed, int(span / TEXTURE_M_PER_PX))

    def _view(self, T_world_cam: np.ndarray) -> np.ndarray:
        """Image of the plane z = 0 seen from ``T_world_cam`` (homography texture -> image)."""
        T_cam_world = inv_T(T_world_cam)
        # texture pixel (i, j) -> world (x, y, 0) -> camera -> image
        s = TEXTURE_M_PER_PX
        tex_to_world = np.array([[s, 0, self._origin[0]], [0, s, self._origin[1]], [0, 0, 0], [0, 0, 1.0]])
        H = self.camera.K @ T_cam_world[:3, :] @ tex_to_world
        return cv2.warpPerspective(
            self._texture, H, (self.camera.width, self.camera.height), flags=cv2.INTER_LINEAR
        )

    def _load_pair(self, index: int) -> tuple[np.ndarray, np.ndarray, Path]:
        T_world_left = self.ground_truth.poses[index]
        T_world_right = T_world_left @ make_T(t=[self.camera.baseline, 0, 0])
        return self._view(T_world_left), self._view(T_world_right), self.path


def write_kitti_folder(sequence: StereoDataset, out: str | Path) -> Path:
    """Write a sequence as a KITTI odometry folder (image_0, image_1, calib.txt, times, poses)."""
    out = Path(out)
    (out / "image_0").mkdir(parents=True, exist_ok=True)
    (out / "image_1").mkdir(parents=True, exist_ok=True)
    for frame in sequence:
        cv2.imwrite(str(out / "image_0" / f"{frame.index:06d}.png"), frame.left)
        cv2.imwrite(str(out / "image_1" / f"{frame.index:06d}.png"), frame.right)
    cam = sequence.camera
    P0 = np.array([[cam.fx, 0, cam.cx, 0], [0, cam.fy, cam.cy, 0], [0, 0, 1, 0]])
    P1 = P0.copy()
    P1[0, 3] = -cam.fx * cam.baseline
    (out / "calib.txt").write_text(
        "".join(
            f"P{i}: " + " ".join(f"{v:.12e}" for v in P.reshape(-1)) + "\n" for i, P in enumerate((P0, P1))
        )
    )
    (out / "times.txt").write_text("".join(f"{t:.6f}\n" for t in sequence.timestamps))
    if sequence.ground_truth is not None:
        write_kitti_poses(out / "poses.txt", sequence.ground_truth.relative_to_first())
    return out
