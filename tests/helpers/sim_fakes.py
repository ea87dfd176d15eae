"""Small stand-ins for the simulator's scene and renderer, for fast tests of the mission side.

The fake scene is a gently sloping seabed with box-shaped objects at the cluster's layout; the
fake renderer paints flat colours and a depth that follows the camera height, so tests need no
GL context and run in milliseconds per frame.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from vcrn.core.camera import StereoCamera
from vcrn.core.geometry import make_T
from vcrn.datasets.sps import SpsModel, SpsObject


def _box_object(
    object_id: str, centre_xy: tuple[float, float], size: tuple[float, float, float]
) -> SpsObject:
    sx, sy, sz = size
    lo, hi = [-sx / 2, -sy / 2, 0.0], [sx / 2, sy / 2, sz]
    points = [[x, y, sz] for x in (lo[0], hi[0]) for y in (lo[1], hi[1])] + [[lo[0] * 0.5, 0.0, sz]]
    T = make_T(t=[centre_xy[0], centre_xy[1], 0.0]).tolist()
    return SpsObject(
        id=object_id, kind=object_id, T_sps_obj=T, feature_points=points, bbox_min=lo, bbox_max=hi
    )


@dataclass
class FakeScene:
    """Seabed ``z = 0.01 x``, boxes standing on it."""

    extent: tuple[float, float, float, float] = (-50.0, 50.0, -30.0, 30.0)
    sps_model: SpsModel = field(
        default_factory=lambda: SpsModel(
            objects=[
                _box_object("manifold", (0.0, 0.0), (3.0, 2.0, 1.5)),
                _box_object("wellhead", (6.0, 3.0), (1.2, 1.2, 2.0)),
                _box_object("protection", (-7.0, -2.0), (3.0, 3.0, 1.5)),
                _box_object("spool", (9.0, -7.0), (14.0, 0.4, 0.4)),
            ]
        )
    )

    def seafloor_height(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        return 0.01 * np.asarray(x, dtype=float) + 0.0 * np.asarray(y, dtype=float)

    def surface_height(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        x = np.asarray(x, dtype=float)
        y = np.asarray(y, dtype=float)
        z = self.seafloor_height(x, y)
        for obj in self.sps_model.objects:
            hi, t = np.asarray(obj.bbox_max), obj.T[:3, 3]
            inside = (np.abs(x - t[0]) <= hi[0]) & (np.abs(y - t[1]) <= hi[1])
            z = np.where(inside, np.maximum(z, t[2] + hi[2]), z)
        return z


@dataclass
class FakeRender:
    left: np.ndarray
    right: np.ndarray
    depth: np.ndarray


class FakeRenderer:
    """Flat colours from the frame index; depth = camera height above z = 0."""

    def __init__(
        self,
        scene,
        camera: StereoCamera,
        water: str = "coastal",
        seed: int = 0,
        backend: str = "auto",
        T_left_right: np.ndarray | None = None,
    ):
        self.camera = camera
        self.T_left_right = T_left_right
        self.calls: list[int] = []
        self.closed = False

    def render(self, T_sps_cam: np.ndarray, frame_index: int = 0) -> FakeRender:
        self.calls.append(frame_index)
        h, w = self.camera.height, self.camera.width
        shade = frame_index % 251
        left = np.full((h, w, 3), (shade, 100, 200), np.uint8)
        right = np.full((h, w, 3), (200, shade, 100), np.uint8)
        depth = np.full((h, w), float(T_sps_cam[2, 3]), np.float32)
        depth[0, 0] = np.inf
        return FakeRender(left, right, depth)

    def close(self) -> None:
        self.closed = True
