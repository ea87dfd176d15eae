"""Trajectory planning and coarse navigation of the simulator, on a small fake scene."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from vcrn.sim.nav import simulate_nav
from vcrn.sim.scenario import CameraConfig, NavNoise, RunConfig, ScenarioError
from vcrn.sim.trajectory import filleted_path, plan_run

from helpers.sim_fakes import FakeScene

CALM = {"sway_m": 0.0, "heave_m": 0.0, "roll_deg": 0.0, "pitch_deg": 0.0, "yaw_deg": 0.0}
SCENE = FakeScene()


def run(**overrides) -> RunConfig:
    config = {
        "name": "r",
        "waypoints": [[-20.0, 10.0], [-10.0, 10.0], [-10.0, 18.0]],
        "altitude_m": 4.0,
    }
    config.update(overrides)
    return RunConfig.model_validate(config)


def headings(traj) -> np.ndarray:
    R = traj.T_sps_vehicle[:, :3, :3]
    return np.unwrap(np.arctan2(R[:, 1, 0], R[:, 0, 0]))


def test_filleted_path_turns_smoothly_through_the_corner():
    xy, heading = filleted_path(np.array([[0.0, 0.0], [10.0, 0.0], [10.0, 10.0]]), turn_radius=2.0)
    assert np.allclose(xy[0], [0, 0]) and np.allclose(xy[-1], [10, 10])
    assert heading[0] == pytest.approx(0.0) and heading[-1] == pytest.approx(np.pi / 2)
    step = np.linalg.norm(np.diff(xy, axis=0), axis=1)
    assert np.abs(np.diff(heading)).max() <= step.max() / 2.0 + 1e-9  # curvature <= 1 / radius
    corner_distance = np.linalg.norm(xy - [10.0, 0.0], axis=1).min()
    assert corner_distance == pytest.approx(2.0 * (np.sqrt(2) - 1), abs=0.01)  # R (1/cos 45 - 1)


def test_calm_run_flies_at_speed_looking_straight_down():
    traj = plan_run(run(disturbance=CALM), CameraConfig(), SCENE, seed=0)
    xy = traj.T_sps_vehicle[:, :2, 3]
    steps = np.linalg.norm(np.diff(xy, axis=0), axis=1)
    assert np.allclose(steps, 0.05, rtol=0.02)  # 0.5 m/s at 10 fps
    assert (len(traj) - 1) * 0.05 == pytest.approx(steps.sum(), abs=0.06)
    T = traj.T_sps_cam
    np.testing.assert_allclose(T[:, :3, 2], np.tile([0.0, 0.0, -1.0], (len(traj), 1)), atol=1e-9)
    forward = np.stack([np.cos(headings(traj)), np.sin(headings(traj))], axis=1)
    np.testing.assert_allclose(T[:, :2, 0], forward, atol=1e-9)  # image x = vehicle forward
    assert np.abs(np.diff(headings(traj))).max() < np.radians(2.0)  # smooth heading changes
    np.testing.assert_array_equal(np.diff(traj.timestamps_ns), 100_000_000)


def test_camera_pitch_tilts_the_view_forward():
    traj = plan_run(run(disturbance=CALM), CameraConfig(pitch_deg=30.0), SCENE, seed=0)
    optical_axis = traj.T_sps_cam[0, :3, 2]
    forward = traj.T_sps_vehicle[0, :3, 0]
    assert optical_axis @ forward == pytest.approx(np.sin(np.radians(30.0)))
    assert optical_axis[2] == pytest.approx(-np.cos(np.radians(30.0)))


def test_height_follows_the_seabed_and_climbs_over_objects():
    over_manifold = run(
        waypoints=[[0.0, -8.0], [0.0, 8.0]],
        altitude_m=3.5,
        object_clearance_m=3.0,
        disturbance=CALM,
    )
    traj = plan_run(over_manifold, CameraConfig(), SCENE, seed=0)
    xyz = traj.T_sps_vehicle[:, :3, 3]
    above_surface = xyz[:, 2] - SCENE.surface_height(xyz[:, 0], xyz[:, 1])
    above_seabed = xyz[:, 2] - SCENE.seafloor_height(xyz[:, 0], xyz[:, 1])
    assert above_surface.min() >= 3.0 - 1e-9
    assert above_seabed.max() == pytest.approx(1.5 + 3.0, abs=0.01)  # over the 1.5 m manifold
    assert above_seabed[0] == pytest.approx(3.5, abs=0.01) and above_seabed[-1] == pytest.approx(
        3.5, abs=0.01
    )


def test_altitude_profile_per_waypoint():
    traj = plan_run(run(altitude_m=[3.0, 4.0, 5.0], disturbance=CALM), CameraConfig(), SCENE, seed=0)
    z = traj.T_sps_vehicle[:, 2, 3] - SCENE.seafloor_height(
        traj.T_sps_vehicle[:, 0, 3], traj.T_sps_vehicle[:, 1, 3]
    )
    assert z[0] == pytest.approx(3.0, abs=0.1) and z[-1] == pytest.approx(5.0, abs=0.1)
    assert np.all(np.diff(z) > -1e-6)


def test_disturbances_are_small_and_seeded():
    calm = plan_run(run(disturbance=CALM), CameraConfig(), SCENE, seed=0)
    a = plan_run(run(), CameraConfig(), SCENE, seed=0)
    b = plan_run(run(), CameraConfig(), SCENE, seed=0)
    np.testing.assert_array_equal(a.T_sps_cam, b.T_sps_cam)
    offset = np.linalg.norm(a.T_sps_vehicle[:, :3, 3] - calm.T_sps_vehicle[:, :3, 3], axis=1)
    assert 0.01 < offset.max() < 0.3
    tilt = np.degrees(np.arccos(np.clip(a.T_sps_vehicle[:, 2, 2], -1, 1)))
    assert 0.2 < tilt.max() < 5.0


def test_too_short_path_and_coincident_waypoints_are_refused():
    with pytest.raises(ScenarioError, match="coincide"):
        plan_run(run(waypoints=[[0.0, 5.0], [0.0, 5.0]]), CameraConfig(), SCENE, seed=0)


def test_nav_fixes_are_noisy_with_a_slowly_wandering_bias():
    long_run = run(waypoints=[[-40.0, 20.0], [40.0, 20.0], [40.0, 12.0], [-40.0, 12.0]], disturbance=CALM)
    traj = plan_run(long_run, CameraConfig(), SCENE, seed=0)
    noise = NavNoise(position_sigma_m=0.2, bias_sigma_m=0.7, bias_tau_s=60.0)
    nav = simulate_nav(traj, SCENE, noise, seed=0)
    error = nav.position[:, :2] - traj.T_sps_vehicle[:, :2, 3]
    assert 0.3 < error.std() < 1.2
    lag = 10  # 1 s: the bias dominates and hardly changes
    correlation = np.corrcoef(error[:-lag, 0], error[lag:, 0])[0, 1]
    assert correlation > 0.7
    assert np.allclose(nav.sigma_xy, np.hypot(0.2, 0.7))
    true_altitude = traj.T_sps_vehicle[:, 2, 3] - SCENE.surface_height(*traj.T_sps_vehicle[:, :2, 3].T)
    assert np.abs(nav.altitude - true_altitude).std() < 0.1


def test_nav_without_noise_is_the_truth():
    traj = plan_run(run(), CameraConfig(), SCENE, seed=0)
    quiet = NavNoise(
        position_sigma_m=0,
        bias_sigma_m=0,
        depth_sigma_m=0,
        attitude_sigma_deg=0,
        altitude_sigma_m=0,
    )
    nav = simulate_nav(traj, SCENE, quiet, seed=0)
    np.testing.assert_allclose(nav.position, traj.T_sps_vehicle[:, :3, 3], atol=1e-12)
    R = Rotation.from_euler("ZYX", nav.roll_pitch_yaw[:, ::-1]).as_matrix()
    np.testing.assert_allclose(R, traj.T_sps_vehicle[:, :3, :3], atol=1e-9)
    np.testing.assert_array_equal(nav.timestamps_ns, traj.timestamps_ns)
