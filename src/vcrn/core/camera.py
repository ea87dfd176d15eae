"""Rectified stereo pinhole camera: projection, triangulation and depth noise.

The camera frame is the rectified left camera's optical frame (x right, y down, z forward); the
right camera sits at ``(baseline, 0, 0)`` in it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import shapely


@dataclass(frozen=True)
class StereoCamera:
    """A rectified stereo pair: shared intrinsics, horizontal baseline in metres, image size."""

    fx: float
    fy: float
    cx: float
    cy: float
    baseline: float
    width: int
    height: int

    def __post_init__(self) -> None:
        for name in ("fx", "fy", "cx", "cy", "baseline"):
            object.__setattr__(self, name, float(getattr(self, name)))
        for name in ("width", "height"):
            object.__setattr__(self, name, int(getattr(self, name)))
        values = (self.fx, self.fy, self.cx, self.cy, self.baseline)
        if not all(np.isfinite(values)):
            raise ValueError(f"camera parameters must be finite, got {values}")
        if self.fx <= 0 or self.fy <= 0:
            raise ValueError(f"focal lengths must be positive, got fx={self.fx}, fy={self.fy}")
        if self.baseline <= 0:
            raise ValueError(f"stereo baseline must be positive, got {self.baseline} m")
        if self.width <= 0 or self.height <= 0:
            raise ValueError(f"image size must be positive, got {self.width}x{self.height}")

    @classmethod
    def from_fov(cls, width: int, height: int, hfov_deg: float, baseline: float) -> StereoCamera:
        """Square-pixel camera with the principal point at the image centre."""
        f = (width / 2.0) / np.tan(np.radians(hfov_deg) / 2.0)
        return cls(f, f, (width - 1) / 2.0, (height - 1) / 2.0, baseline, width, height)

    @property
    def K(self) -> np.ndarray:
        """3x3 intrinsic matrix."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    @property
    def bf(self) -> float:
        """Baseline times focal length (m px): depth = bf / disparity."""
        return self.baseline * self.fx

    def project(self, p_cam: np.ndarray) -> np.ndarray:
        """Pixel coordinates (N, 2) in the left image of (N, 3) camera-frame points."""
        p = np.asarray(p_cam, dtype=float)
        z = p[:, 2]
        return np.stack([self.fx * p[:, 0] / z + self.cx, self.fy * p[:, 1] / z + self.cy], axis=1)

    def in_image(self, uv: np.ndarray) -> np.ndarray:
        """Mask of the pixel positions (N, 2) that lie inside the image."""
        return (uv[:, 0] >= 0) & (uv[:, 0] < self.width) & (uv[:, 1] >= 0) & (uv[:, 1] < self.height)

    def triangulate(self, uv_left: np.ndarray, disparity: np.ndarray) -> np.ndarray:
        """Camera-frame points (N, 3) from left pixels and disparities ``x_left - x_right``."""
        uv = np.asarray(uv_left, dtype=float).reshape(-1, 2)
        d = np.asarray(disparity, dtype=float).reshape(-1)
        z = self.bf / d
        x = (uv[:, 0] - self.cx) * z / self.fx
        y = (uv[:, 1] - self.cy) * z / self.fy
        return np.stack([x, y, z], axis=1)

    def depth_sigma(self, z: np.ndarray, sigma_disparity: float = 0.3) -> np.ndarray:
        """Standard deviation of stereo depth: ``z^2 sigma_d / (f B)``."""
        return np.asarray(z, dtype=float) ** 2 * sigma_disparity / self.bf


FOCAL_RANGE_PX = (10.0, 100_000.0)
"""Focal lengths of real cameras: a fisheye on a tiny sensor to a long lens on a large one."""
BASELINE_RANGE_M = (0.005, 10.0)
"""Stereo baselines of real rigs: a phone-sized pair to two cameras on a ship's boom or a car."""
IMAGE_SIDE_RANGE_PX = (16, 20_000)
"""Image sides a stereo matcher can work with, up to the largest sensors made."""


def check_camera_bounds(camera: StereoCamera) -> None:
    """``ValueError`` with the reason for a camera no real rig has, so that a reader refuses it
    instead of letting odometry quietly return nothing (a 1e-5 m baseline turns every disparity
    into infinite depth)."""
    (f_lo, f_hi), (b_lo, b_hi), (s_lo, s_hi) = FOCAL_RANGE_PX, BASELINE_RANGE_M, IMAGE_SIDE_RANGE_PX
    for name, f in (("fx", camera.fx), ("fy", camera.fy)):
        if not f_lo <= f <= f_hi:
            raise ValueError(f"focal length {name}={f:g} px is outside {f_lo:g}-{f_hi:g} px")
    if not b_lo <= camera.baseline <= b_hi:
        raise ValueError(f"stereo baseline {camera.baseline:g} m is outside {b_lo:g}-{b_hi:g} m")
    if not (s_lo <= camera.width <= s_hi and s_lo <= camera.height <= s_hi):
        raise ValueError(f"image size {camera.width}x{camera.height} px is outside {s_lo}-{s_hi} px a side")


def ground_footprint(points_w: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
    """The patch of ground a frame saw: its 3D points (N, 3) in a world frame, projected on the
    plane fitted to them, and their convex hull there.

    Returns ``(T_w_plane, footprint_xy)``: the plane frame's pose (z = plane normal) and the hull's
    vertices (M, 2) in plane x-y; None with fewer than 3 points or no area. Works for a
    down-looking AUV camera and a forward-looking one alike.
    """
    p = np.asarray(points_w, dtype=float)
    p = p[np.all(np.isfinite(p), axis=1)]
    if len(p) < 3:
        return None
    centre = np.median(p, axis=0)
    _, _, Vt = np.linalg.svd(p - centre, full_matrices=False)
    R = Vt.T.copy()
    if np.linalg.det(R) < 0:
        R[:, 2] = -R[:, 2]
    xy = (p - centre) @ R[:, :2]
    hull = shapely.MultiPoint(xy).convex_hull
    if hull.geom_type != "Polygon" or hull.area <= 0:
        return None
    T_w_plane = np.eye(4)
    T_w_plane[:3, :3] = R
    T_w_plane[:3, 3] = centre
    return T_w_plane, np.asarray(hull.exterior.coords)[:-1]
