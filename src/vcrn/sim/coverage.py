"""Where a simulated camera looks: its footprint on the ground and how footprints overlap.

Planning-side geometry from ground-truth poses (the navigator computes its own footprints from
triangulated points): the image corners' rays meet a horizontal plane at the ground's height.
"""

from __future__ import annotations

import numpy as np
from shapely import MultiPoint, Polygon, union_all
from shapely.geometry.base import BaseGeometry

from vcrn.core.camera import StereoCamera
from vcrn.datasets.sps import SpsObject

MIN_RAY_DESCENT = 1e-3


def footprint(camera: StereoCamera, T_sps_cam: np.ndarray, ground_z: float) -> Polygon:
    """The left image's footprint on the plane ``z = ground_z`` (SPS x, y)."""
    corners = np.array([[0, 0], [camera.width, 0], [camera.width, camera.height], [0, camera.height]], float)
    rays_cam = np.column_stack([(corners - [camera.cx, camera.cy]) / [camera.fx, camera.fy], np.ones(4)])
    rays = rays_cam @ T_sps_cam[:3, :3].T
    rays[:, 2] = np.minimum(rays[:, 2], -MIN_RAY_DESCENT)
    origin = T_sps_cam[:3, 3]
    scale = (ground_z - origin[2]) / rays[:, 2]
    return Polygon(origin[:2] + scale[:, None] * rays[:, :2])


def footprints(camera: StereoCamera, T_sps_cam: np.ndarray, ground_z: np.ndarray) -> list[Polygon]:
    """Footprints of many poses, each on its own ground height."""
    return [footprint(camera, T, float(z)) for T, z in zip(T_sps_cam, ground_z, strict=True)]


def covered_area(polygons: list[Polygon]) -> BaseGeometry:
    """Union of footprints."""
    return union_all(polygons)


def overlap_fraction(a: Polygon, b: Polygon) -> float:
    """Shared area as a fraction of ``a``'s area."""
    return float(a.intersection(b).area / a.area) if a.area > 0 else 0.0


def object_outline(obj: SpsObject) -> BaseGeometry:
    """An object's top-view outline in SPS x, y: hull of its bounding box (or feature points)."""
    if obj.bbox_min is not None and obj.bbox_max is not None:
        lo, hi = np.asarray(obj.bbox_min), np.asarray(obj.bbox_max)
        corners = np.array(
            [[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])]
        )
    else:
        corners = obj.points
    xy = (corners @ obj.T[:3, :3].T + obj.T[:3, 3])[:, :2]
    return MultiPoint(xy).convex_hull
