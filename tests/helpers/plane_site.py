"""A textured seabed plane flown by a down-looking camera: navigator runs without the simulator."""

from __future__ import annotations

import numpy as np

from vcrn.core.geometry import exp_so3, make_T
from vcrn.navigation.config import Config, NavigatorConfig
from vcrn.navigation.navigator import Navigator
from vcrn.sim.warped_texture import WarpedTextureConfig, WarpedTextureSequence

CONFIG = WarpedTextureConfig(width=640, height=480, altitude=2.5, seed=4)
NAV = NavigatorConfig(
    pr1_spacing_m=0.25, survey_pr1_distance_m=1.0, recognition_every=10**9, reference_min_sigma_m=0.0
)  # a site a tenth of the real size: reference whenever it lowers the predicted error


def path(start, end, yaw_start, yaw_end, n):
    """Down-looking camera poses T_world_cam along a straight line with a turning heading."""
    poses = []
    for s in np.linspace(0.0, 1.0, n):
        yaw = np.radians(yaw_start + s * (yaw_end - yaw_start))
        R = exp_so3([0, 0, yaw]) @ np.diag([1.0, -1.0, -1.0])
        poses.append(
            make_T(R, np.asarray(start, float) + s * (np.asarray(end, float) - np.asarray(start, float)))
        )
    return np.stack(poses)


def fly(store, poses, name, kind, texture_poses):
    seq = WarpedTextureSequence(CONFIG, poses)
    seq._texture, seq._origin = texture_poses._texture, texture_poses._origin  # one seabed for all runs
    nav = Navigator(store, seq.camera, None, name, kind, None, Config(navigator=NAV))
    for frame in seq:
        nav.process(frame)
    return nav, seq
