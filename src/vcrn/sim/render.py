"""The renderer interface: a stereo pair and the left depth from a left-camera pose.

Two backends draw the same scene with the same shading and water model: ``gl`` (moderngl on a
headless EGL context, the fast path) and ``raycast`` (trimesh + embreex, exact depth, slow, for
machines without GL). ``auto`` tries GL and falls back to ray casting with a one-line notice.
"""

from __future__ import annotations

import sys
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from vcrn.core.camera import StereoCamera
from vcrn.core.geometry import make_T
from vcrn.errors import InputError
from vcrn.sim.scene import Scene
from vcrn.sim.water import water_model

BACKENDS = ("auto", "gl", "raycast")


@dataclass
class StereoRender:
    """One rendered stereo pair; ``depth`` is the left camera's z-depth (``inf`` where empty)."""

    left: np.ndarray  # (H, W, 3) uint8 RGB
    right: np.ndarray  # (H, W, 3) uint8 RGB
    depth: np.ndarray  # (H, W) float32 metres


class Renderer(Protocol):
    """Draws the scene seen from ``T_sps_cam`` (the left camera's optical frame in SPS)."""

    def render(self, T_sps_cam: np.ndarray, frame_index: int = 0) -> StereoRender: ...

    def close(self) -> None: ...


def right_camera_in_left(camera: StereoCamera, T_left_right: np.ndarray | None = None) -> np.ndarray:
    """The right camera's pose in the left camera frame, ``T_left_right``: as given, or the ideal
    rectified rig's ``(baseline, 0, 0)`` offset."""
    if T_left_right is None:
        return make_T(t=(camera.baseline, 0.0, 0.0))
    return np.asarray(T_left_right, dtype=float)


def check_pose(T_sps_cam: np.ndarray) -> np.ndarray:
    """The pose as a float 4x4 rigid transform; ``ValueError`` otherwise."""
    T = np.asarray(T_sps_cam, dtype=float)
    if T.shape != (4, 4) or not np.all(np.isfinite(T)):
        raise ValueError(f"T_sps_cam must be a finite 4x4 matrix, got shape {T.shape}")
    R = T[:3, :3]
    if not np.allclose(R.T @ R, np.eye(3), atol=1e-6) or np.linalg.det(R) < 0:
        raise ValueError("T_sps_cam rotation is not orthonormal with det +1")
    return T


def make_renderer(
    scene: Scene,
    camera: StereoCamera,
    water: str = "coastal",
    seed: int = 0,
    backend: str = "auto",
    antialias: bool = True,
    T_left_right: np.ndarray | None = None,
) -> Renderer:
    """A renderer for this scene and camera; noise is seeded by ``(seed, frame_index)``.

    ``T_left_right`` places the right camera (default: the ideal rig, ``baseline`` along x); a
    calibration error (``CameraConfig.filming_rig``) moves it off the rectified ideal.

    ``antialias`` turns on 4x multisampling in GL (sub-pixel accurate edges and corners); the
    ray caster does not antialias, so the two agree pixel for pixel only with ``antialias=False``.
    """
    model = water_model(water)
    T_left_right = right_camera_in_left(camera, T_left_right)
    if backend not in BACKENDS:
        raise InputError(f"unknown render backend {backend!r}; choose one of {', '.join(BACKENDS)}")
    if backend in ("auto", "gl"):
        try:
            from vcrn.sim.render_gl import GLRenderer

            samples = 4 if antialias else 0
            return GLRenderer(scene, camera, model, T_left_right, seed, samples=samples)
        except Exception as exc:  # no GL context, driver or moderngl: fall back if allowed
            if backend == "gl":
                raise
            reason = (str(exc).strip().splitlines() or [""])[0]
            print(
                f"vcrn: no GL context ({type(exc).__name__}: {reason}); ray casting instead (slow)",
                file=sys.stderr,
            )
    from vcrn.sim.render_raycast import RaycastRenderer

    return RaycastRenderer(scene, camera, model, T_left_right, seed)
