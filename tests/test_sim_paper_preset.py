"""The built-in ``paper`` scenario has the properties of the paper's experiment.

Checked numerically on the planned full-rate trajectories over the real scene (no rendering):
durations, the near and far starts, the long own leg of each working run, its two passes over
the survey's initial segment and its pass over an object, and the 3-5 m altitude.
"""

from __future__ import annotations

import numpy as np
import pytest

from vcrn.core.geometry import inv_T, make_T, transform_points
from vcrn.sim.coverage import footprint, overlap_fraction
from vcrn.sim.scenario import load_preset
from vcrn.sim.scene import build_scene
from vcrn.sim.trajectory import RunTrajectory, plan_run

SURVEY_INITIAL_S = 25.0
PASS_OVERLAP = 0.5  # a frame passes over a survey location when half its footprint overlaps it
LONG_LEG_M = 22.0
HEAVE_MARGIN_M = 0.15


@pytest.fixture(scope="module")
def planned():
    scenario = load_preset("paper")
    scene = build_scene(scenario.seed)
    runs = {r.name: plan_run(r, scenario.camera, scene, scenario.seed) for r in scenario.runs}
    return scenario, scene, runs


def _ground_footprints(scene, camera, traj: RunTrajectory, step: int = 1):
    T = traj.T_sps_cam[::step]
    ground = scene.seafloor_height(T[:, 0, 3], T[:, 1, 3])
    return [footprint(camera, T_k, z) for T_k, z in zip(T, ground, strict=True)]


def _heading_deg(T_sps_cam: np.ndarray) -> float:
    """Direction of the image x axis (= vehicle forward) in the SPS x-y plane."""
    return float(np.degrees(np.arctan2(T_sps_cam[1, 0], T_sps_cam[0, 0])))


def _travelled(traj: RunTrajectory) -> np.ndarray:
    xy = traj.T_sps_cam[:, :2, 3]
    return np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(xy, axis=0), axis=1))])


def _passes(on: np.ndarray) -> list[tuple[int, int]]:
    """(first, last) frame index of each run of consecutive True values."""
    edges = np.flatnonzero(np.diff(np.concatenate([[0], on.astype(int), [0]])))
    return [(int(a), int(b) - 1) for a, b in zip(edges[::2], edges[1::2], strict=True)]


def _initial_overlap(planned, name: str) -> np.ndarray:
    scenario, scene, runs = planned
    camera = scenario.camera.stereo_camera()
    survey = runs["survey"]
    t = survey.timestamps - survey.timestamps[0]
    initial = [
        fp
        for fp, tk in zip(_ground_footprints(scene, camera, survey, 5), t[::5], strict=True)
        if tk <= SURVEY_INITIAL_S
    ]
    frames = _ground_footprints(scene, camera, runs[name])
    return np.array([max(overlap_fraction(f, g) for g in initial) for f in frames])


def _objects_in_stereo_view(planned, name: str) -> dict[str, np.ndarray]:
    """Per object: times (s since start) where all its feature points are in both images."""
    scenario, scene, runs = planned
    camera = scenario.camera.stereo_camera()
    traj = runs[name]
    t = traj.timestamps - traj.timestamps[0]
    T_left_right = make_T(t=[camera.baseline, 0.0, 0.0])
    size = np.array([camera.width - 1, camera.height - 1])
    seen = {}
    for obj in scene.sps_model.objects:
        p_sps = transform_points(obj.T, obj.points)
        inside = []
        for k, T_sps_left in enumerate(traj.T_sps_cam[::5]):
            in_both = True
            for T_sps_cam in (T_sps_left, T_sps_left @ T_left_right):
                p_cam = transform_points(inv_T(T_sps_cam), p_sps)
                uv = camera.project(p_cam)
                in_both &= bool(np.all(p_cam[:, 2] > 0) and np.all((uv >= 0) & (uv <= size)))
            if in_both:
                inside.append(k)
        seen[obj.id] = t[::5][inside]
    return seen


@pytest.mark.slow
def test_durations_and_speed(planned):
    scenario, _, runs = planned
    durations = {name: traj.timestamps[-1] - traj.timestamps[0] for name, traj in runs.items()}
    assert 60.0 <= durations["survey"] <= 80.0
    assert 60.0 <= durations["near"] <= 90.0
    assert 60.0 <= durations["far"] <= 90.0
    assert scenario.camera.fps == 10.0
    for name, traj in runs.items():
        assert scenario.run(name).speed_mps == 0.5
        speed = _travelled(traj)[-1] / durations[name]
        assert speed == pytest.approx(0.5, rel=0.03), name


def test_near_start_is_offset_and_turned_and_can_link_to_the_survey_start(planned):
    scenario, scene, runs = planned
    survey0, near0 = runs["survey"].T_sps_cam[0], runs["near"].T_sps_cam[0]
    offset = np.linalg.norm(near0[:2, 3] - survey0[:2, 3])
    turn = abs((_heading_deg(near0) - _heading_deg(survey0) + 180.0) % 360.0 - 180.0)
    assert 1.0 <= offset <= 2.0
    assert 15.0 <= turn <= 30.0
    camera = scenario.camera.stereo_camera()
    ground = float(scene.seafloor_height(survey0[:1, 3], survey0[1:2, 3])[0])
    assert overlap_fraction(footprint(camera, near0, ground), footprint(camera, survey0, ground)) >= 0.5


def test_far_start_is_out_of_sight_of_the_survey_start(planned):
    assert _initial_overlap(planned, "far")[0] == 0.0
    _, _, runs = planned
    assert np.linalg.norm(runs["far"].T_sps_cam[0, :2, 3] - runs["survey"].T_sps_cam[0, :2, 3]) > 15.0


@pytest.mark.parametrize("name", ["near", "far"])
def test_working_run_flies_a_long_leg_then_passes_the_initial_segment_twice_and_an_object(planned, name):
    _, _, runs = planned
    traj = runs[name]
    travelled = _travelled(traj)
    t = traj.timestamps - traj.timestamps[0]
    passes = _passes(_initial_overlap(planned, name) >= PASS_OVERLAP)
    if name == "near":  # the near start itself lies over the survey start (paper 3.4.1) ...
        start_link = passes.pop(0)
        assert start_link[0] == 0 and travelled[start_link[1]] < 3.0  # ... and it leaves at once
    assert len(passes) >= 2
    assert travelled[passes[0][0]] >= LONG_LEG_M
    objects_seen = _objects_in_stereo_view(planned, name)
    late = [obj for obj, times in objects_seen.items() if np.any(times >= t[passes[0][0]])]
    assert late, f"{name} passes over no object after its long leg: {objects_seen}"
    for obj, times in objects_seen.items():  # no object reference during the long leg
        assert not np.any(times < t[passes[0][0]]), f"{name} sees {obj} during its long leg"


def test_survey_initial_segment_is_straight_and_the_survey_sees_objects(planned):
    _, _, runs = planned
    survey = runs["survey"]
    t = survey.timestamps - survey.timestamps[0]
    initial = survey.T_sps_cam[t <= SURVEY_INITIAL_S]
    headings = np.array([_heading_deg(T) for T in initial])
    assert np.ptp(headings) < 5.0
    seen = {obj for obj, times in _objects_in_stereo_view(planned, "survey").items() if len(times)}
    assert len(seen) >= 2


def test_altitude_stays_3_to_5_m_above_whatever_lies_beneath(planned):
    _, scene, runs = planned
    for name, traj in runs.items():
        xyz = traj.T_sps_cam[:, :3, 3]
        altitude = xyz[:, 2] - scene.surface_height(xyz[:, 0], xyz[:, 1])
        assert altitude.min() >= 3.0 - HEAVE_MARGIN_M, name
        assert altitude.max() <= 5.0 + HEAVE_MARGIN_M, name


def test_waypoints_follow_the_object_poses(planned):
    scenario, scene, runs = planned
    moved = scene.sps_model.model_copy(
        update={
            "objects": [
                o.model_copy(update={"T_sps_obj": (make_T(t=[1.5, -0.5, 0.0]) @ o.T).tolist()})
                for o in scene.sps_model.objects
            ]
        }
    )

    class MovedScene:
        extent = scene.extent
        sps_model = moved
        seafloor_height = staticmethod(scene.seafloor_height)
        surface_height = staticmethod(scene.surface_height)

    survey = plan_run(scenario.run("survey"), scenario.camera, MovedScene(), scenario.seed)
    shift = survey.T_sps_cam[0, :2, 3] - runs["survey"].T_sps_cam[0, :2, 3]
    np.testing.assert_allclose(shift, [1.5, -0.5], atol=1e-9)
