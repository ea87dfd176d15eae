"""Recognition by structural coherence on synthetic clouds with a known transform, and bad input."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
import yaml

from vcrn.core.camera import StereoCamera
from vcrn.core.geometry import exp_so3, inv_T, make_T, rotation_angle_deg, transform_points
from vcrn.datasets.sps import SpsModel, SpsModelError, SpsObject, load_sps_model
from vcrn.errors import InputError
from vcrn.recognition.corners import StereoCloud, detect_corners, refine_cloud, stereo_cloud
from vcrn.recognition.recognizer import (
    RecognitionParams,
    SceneCloud,
    fit_seabed_plane,
    leave_one_out_shifts,
    pose_sigmas,
    recognize,
    recognize_in_cloud,
    refine_pose_stereo,
)

CAMERA = StereoCamera.from_fov(1200, 900, 70.0, 0.25)
PARAMS = RecognitionParams()


def frame_structure(rng: np.random.Generator, size=(3.0, 2.0, 1.5), details: int = 14) -> np.ndarray:
    """Top corners of a frame plus asymmetric details at random places and heights."""
    sx, sy, sz = size
    outer = [[x * sx / 2, y * sy / 2, sz] for x in (-1, 1) for y in (-1, 1)]
    inner = [[x * (sx / 2 - 0.2), y * (sy / 2 - 0.2), sz] for x in (-1, 1) for y in (-1, 1)]
    extra = rng.uniform([-sx / 2, -sy / 2, 0.3], [sx / 2, sy / 2, sz + 0.3], (details, 3))
    return np.vstack([outer, inner, extra])


def sps_object(object_id: str, points: np.ndarray, xy=(0.0, 0.0), yaw=0.0) -> SpsObject:
    T_sps_obj = make_T(exp_so3([0.0, 0.0, yaw]), [xy[0], xy[1], 0.0])
    return SpsObject(id=object_id, T_sps_obj=T_sps_obj.tolist(), feature_points=points.tolist())


def camera_above(x: float, y: float, z: float, yaw: float) -> np.ndarray:
    """``T_sps_cam`` looking straight down (image x along SPS +x before the yaw)."""
    return make_T(exp_so3([0.0, 0.0, yaw]) @ np.diag([1.0, -1.0, -1.0]), [x, y, z])


def observe(points_cam: np.ndarray, rng: np.random.Generator, sigma_px: float = 0.15) -> StereoCloud:
    """A stereo cloud of camera-frame points seen with pixel noise, cropped to the image."""
    uv_left = CAMERA.project(points_cam) + rng.normal(0, sigma_px, (len(points_cam), 2))
    uv_right = CAMERA.project(points_cam - [CAMERA.baseline, 0, 0])
    uv_right[:, 0] += rng.normal(0, sigma_px, len(points_cam))
    uv_right[:, 1] = uv_left[:, 1]
    inside = (
        (uv_left[:, 0] >= 0)
        & (uv_left[:, 0] < CAMERA.width)
        & (uv_left[:, 1] >= 0)
        & (uv_left[:, 1] < CAMERA.height)
        & (uv_right[:, 0] >= 0)
    )
    uv_left, uv_right = uv_left[inside], uv_right[inside]
    p = CAMERA.triangulate(uv_left, uv_left[:, 0] - uv_right[:, 0])
    return StereoCloud(uv_left, uv_right, p, CAMERA.depth_sigma(p[:, 2], 0.25), np.ones(len(p)))


def clutter_sps(
    rng: np.random.Generator, centre=(0.0, 0.0), seabed: int = 1500, rocks: int = 60
) -> np.ndarray:
    """Seabed corners (z ~ 0) and rocks standing up to 0.5 m around ``centre``, SPS frame."""
    cx, cy = centre
    ground = np.column_stack(
        [
            rng.uniform(cx - 4, cx + 4, seabed),
            rng.uniform(cy - 3, cy + 3, seabed),
            rng.normal(0, 0.02, seabed),
        ]
    )
    stones = np.column_stack(
        [
            rng.uniform(cx - 4, cx + 4, rocks),
            rng.uniform(cy - 3, cy + 3, rocks),
            rng.uniform(0.15, 0.5, rocks),
        ]
    )
    return np.vstack([ground, stones])


def scene_from(cloud: StereoCloud) -> SceneCloud:
    normal, offset = fit_seabed_plane(cloud, PARAMS)
    height = cloud.points_cam @ normal + offset
    keep = height > PARAMS.min_height
    return SceneCloud(cloud.subset(keep), height[keep], normal)


@dataclass
class Synthetic:
    scene: SceneCloud
    objects: list[SpsObject]
    T_obj_cam_true: np.ndarray


def synthetic_view(seed: int, hidden_fraction: float = 0.0, with_target: bool = True) -> Synthetic:
    rng = np.random.default_rng(seed)
    target = sps_object("frame", frame_structure(rng), xy=(1.0, 2.0), yaw=rng.uniform(-np.pi, np.pi))
    other = sps_object("other", frame_structure(rng, size=(1.4, 1.2, 2.0), details=10), xy=(3.5, 2.0))
    T_sps_cam = camera_above(1.3, 1.8, rng.uniform(4.5, 6.5), rng.uniform(-np.pi, np.pi))
    T_cam_sps = inv_T(T_sps_cam)
    parts = [clutter_sps(rng, (1.0, 2.0))]
    if with_target:
        points = target.points
        shown = rng.random(len(points)) >= hidden_fraction
        parts.append(transform_points(target.T, points[shown]))
    scene = scene_from(observe(transform_points(T_cam_sps, np.vstack(parts)), rng))
    return Synthetic(scene, [target, other], inv_T(target.T) @ T_sps_cam)


def pose_error(T_est: np.ndarray, T_true: np.ndarray) -> tuple[float, float]:
    return (
        float(np.linalg.norm(T_est[:3, 3] - T_true[:3, 3])),
        rotation_angle_deg(T_est[:3, :3].T @ T_true[:3, :3]),
    )


@pytest.mark.parametrize("seed", range(5))
def test_recovers_known_transform_among_clutter(seed: int) -> None:
    view = synthetic_view(seed)
    result = recognize_in_cloud(view.scene, CAMERA, view.objects)
    assert result.recognized, result.reason
    assert result.object_id == "frame"
    position, rotation = pose_error(result.T_obj_cam, view.T_obj_cam_true)
    assert position < 0.02 and rotation < 0.3
    assert result.matched >= 15
    assert 0.0 < result.confidence <= 1.0
    assert result.residual_rms_px < 0.5


@pytest.mark.parametrize("seed", range(5))
def test_recovers_with_40_percent_of_model_points_hidden(seed: int) -> None:
    view = synthetic_view(100 + seed, hidden_fraction=0.4)
    result = recognize_in_cloud(view.scene, CAMERA, view.objects[:1])
    assert result.recognized, result.reason
    position, rotation = pose_error(result.T_obj_cam, view.T_obj_cam_true)
    assert position < 0.03 and rotation < 0.5


@pytest.mark.parametrize("seed", range(8))
def test_rejects_clutter_without_the_object(seed: int) -> None:
    view = synthetic_view(200 + seed, with_target=False)
    result = recognize_in_cloud(view.scene, CAMERA, view.objects[:1])
    assert not result.recognized
    assert result.object_id is None and result.T_obj_cam is None
    assert result.reason


def test_rejects_a_different_object_than_asked() -> None:
    rng = np.random.default_rng(7)
    asked = sps_object("asked", frame_structure(rng), xy=(0.0, 0.0))
    shown = sps_object("shown", frame_structure(rng), xy=(0.0, 0.0))
    T_sps_cam = camera_above(0.1, 0.2, 5.0, 0.3)
    points = np.vstack([clutter_sps(rng), transform_points(shown.T, shown.points)])
    scene = scene_from(observe(transform_points(inv_T(T_sps_cam), points), rng))
    assert not recognize_in_cloud(scene, CAMERA, [asked]).recognized
    found = recognize_in_cloud(scene, CAMERA, [asked, shown])
    assert found.recognized and found.object_id == "shown"


def test_symmetric_object_is_reported_ambiguous() -> None:
    rng = np.random.default_rng(3)
    # a rectangle frame with a centre post: a 180 degree turn about z maps it onto itself
    half = [[x * 1.5, y * 1.0, 1.5] for x in (-1, 1) for y in (-1, 1)]
    half += [[x * 1.3, y * 0.8, 1.5] for x in (-1, 1) for y in (-1, 1)]
    half += [[x * 0.7, y * 0.5, 0.9] for x in (-1, 1) for y in (-1, 1)]
    symmetric = sps_object("symmetric", np.array(half + [[0.0, 0.0, 2.0]]))
    T_sps_cam = camera_above(0.2, 0.1, 5.0, 0.4)
    points = np.vstack([clutter_sps(rng), transform_points(symmetric.T, symmetric.points)])
    scene = scene_from(observe(transform_points(inv_T(T_sps_cam), points), rng))
    result = recognize_in_cloud(scene, CAMERA, [symmetric])
    assert not result.recognized
    assert "ambiguous" in result.reason
    assert result.ambiguity > 0.9


def test_stereo_refinement_converges_from_a_perturbed_pose() -> None:
    rng = np.random.default_rng(5)
    model = frame_structure(rng)
    T_cam_obj = inv_T(camera_above(0.2, 0.1, 5.0, 0.7))
    observed = CAMERA.project(transform_points(T_cam_obj, model))
    observed_right = CAMERA.project(transform_points(T_cam_obj, model) - [CAMERA.baseline, 0, 0])
    observations = np.column_stack([observed, observed_right[:, 0]])
    start = make_T(exp_so3([0.01, -0.02, 0.03]), [0.05, -0.04, 0.1]) @ T_cam_obj
    refined = refine_pose_stereo(start, model, observations, CAMERA)
    position, rotation = pose_error(refined, T_cam_obj)
    assert position < 1e-6 and rotation < 1e-5


def stereo_observations(T_cam_obj: np.ndarray, model: np.ndarray) -> np.ndarray:
    p = transform_points(T_cam_obj, model)
    return np.column_stack([CAMERA.project(p), CAMERA.project(p - [CAMERA.baseline, 0, 0])[:, 0]])


def test_tukey_refinement_ignores_a_corner_a_few_pixels_off() -> None:
    rng = np.random.default_rng(8)
    model = frame_structure(rng, details=4)
    T_cam_obj = inv_T(camera_above(0.2, 0.1, 5.0, 0.7))
    observations = stereo_observations(T_cam_obj, model)
    observations[0] += [3.0, -2.5, 3.0]  # e.g. a detail's silhouette corner instead of its top
    start = make_T(exp_so3([0.002, -0.001, 0.003]), [0.01, -0.01, 0.02]) @ T_cam_obj
    huber = refine_pose_stereo(start, model, observations, CAMERA)
    tukey = refine_pose_stereo(huber, model, observations, CAMERA, tukey_px=2.0)  # as matching does
    assert pose_error(tukey, T_cam_obj)[0] < 1e-4
    assert pose_error(huber, T_cam_obj)[0] > 10 * pose_error(tukey, T_cam_obj)[0]


def test_predicted_pose_sigma_grows_for_weak_point_geometry() -> None:
    rng = np.random.default_rng(9)
    model = frame_structure(rng)
    T_cam_obj = inv_T(camera_above(0.2, 0.1, 5.0, 0.7))
    spread = pose_sigmas(T_cam_obj, model, CAMERA, 0.5)
    # six points close to one line along the frame's edge, all at one height
    edge = np.array([[x, 1.0 + 0.02 * (k % 2), 1.5] for k, x in enumerate(np.linspace(-1.5, 1.5, 6))])
    weak = pose_sigmas(T_cam_obj, edge, CAMERA, 0.5)
    assert spread[0] < 0.02 and spread[1] < 0.2
    assert weak[0] > 3 * spread[0] and weak[1] > 3 * spread[1]
    assert weak[0] > PARAMS.max_sigma_position or weak[1] > PARAMS.max_sigma_rotation_deg
    # halving the image noise halves the predicted sigma
    half = pose_sigmas(T_cam_obj, model, CAMERA, 0.25)
    assert np.allclose(half, np.asarray(spread) / 2, rtol=1e-6)


def test_leave_one_out_finds_the_point_a_pose_rests_on() -> None:
    rng = np.random.default_rng(10)
    T_cam_obj = inv_T(camera_above(0.2, 0.1, 5.0, 0.7))
    # five points along one edge and one far off it: that one alone fixes the tilt about the edge
    model = np.array([[x, 1.0, 1.5] for x in np.linspace(-1.5, 1.5, 5)] + [[0.3, -1.0, 1.5]])
    observations = stereo_observations(T_cam_obj, model)
    observations[-1] += [0.0, 1.0, 0.0]
    fitted = refine_pose_stereo(T_cam_obj, model, observations, CAMERA, iterations=20)
    shift_position, shift_rotation = leave_one_out_shifts(fitted, model, observations, CAMERA)
    assert int(np.argmax(shift_position)) == len(model) - 1
    assert shift_position[-1] > PARAMS.max_leave_out_shift
    assert shift_position[:-1].max() < 0.01
    good = frame_structure(rng)
    clean = stereo_observations(T_cam_obj, good) + rng.normal(0, 0.2, (len(good), 3))
    fitted = refine_pose_stereo(T_cam_obj, good, clean, CAMERA)
    shifts = leave_one_out_shifts(fitted, good, clean, CAMERA)
    assert shifts[0].max() < 0.01 and shifts[1].max() < 0.1


def test_object_seen_only_along_one_edge_is_rejected_as_too_uncertain() -> None:
    rng = np.random.default_rng(12)
    # a long low object whose feature points lie close to one line: its roll is undetermined
    line = [[x, 0.05 * np.sin(3 * x), 1.2 + 0.01 * k] for k, x in enumerate(np.linspace(-2, 2, 9))]
    beam = sps_object("beam", np.array(line))
    T_sps_cam = camera_above(0.1, 0.2, 5.5, 0.3)
    points = np.vstack([clutter_sps(rng), transform_points(beam.T, beam.points)])
    scene = scene_from(observe(transform_points(inv_T(T_sps_cam), points), rng))
    result = recognize_in_cloud(scene, CAMERA, [beam])
    assert not result.recognized
    assert "uncertain" in result.reason or "single points" in result.reason, result.reason


# --- images: the corner front end and the full pipeline on bad or empty input ---


def textured_pair(shift: int) -> tuple[np.ndarray, np.ndarray]:
    """A random blocky texture and the same shifted ``shift`` px left (constant disparity)."""
    rng = np.random.default_rng(11)
    blocks = rng.integers(0, 256, (90, 125), dtype=np.uint8)
    texture = np.kron(blocks, np.ones((10, 10), np.uint8))
    return texture[:900, 0:1200].copy(), texture[:900, shift : shift + 1200].copy()


def test_stereo_cloud_measures_a_constant_disparity() -> None:
    left, right = textured_pair(40)
    cloud = stereo_cloud(left, right, CAMERA)
    assert len(cloud) > 500
    disparity = cloud.uv_left[:, 0] - cloud.uv_right[:, 0]
    assert np.median(np.abs(disparity - 40)) < 0.1
    assert np.mean(np.abs(disparity - 40) < 1.0) > 0.95
    refined = refine_cloud(cloud.subset(np.arange(100)), left, right, CAMERA)
    assert np.median(np.abs(refined.uv_left[:, 0] - refined.uv_right[:, 0] - 40)) < 0.05
    assert np.allclose(refined.points_cam[:, 2], CAMERA.bf / 40, rtol=0.01)
    assert np.all(refined.depth_sigma > 0)


def test_featureless_and_empty_images_give_no_corners() -> None:
    flat = np.full((900, 1200), 128, np.uint8)
    assert len(detect_corners(flat)) == 0
    assert len(stereo_cloud(flat, flat, CAMERA)) == 0
    assert len(detect_corners(np.zeros((0, 0), np.uint8))) == 0


@dataclass
class Frame:
    left: np.ndarray
    right: np.ndarray


def model_with(*objects: SpsObject) -> SpsModel:
    return SpsModel(objects=list(objects))


def test_recognize_on_empty_and_featureless_frames_is_not_recognised() -> None:
    model = model_with(sps_object("frame", frame_structure(np.random.default_rng(0))))
    flat = np.full((900, 1200, 3), 90, np.uint8)
    for frame in (Frame(flat, flat), Frame(np.zeros((0, 0)), np.zeros((0, 0)))):
        result = recognize(frame, CAMERA, model)
        assert not result.recognized and result.reason
    textured = Frame(*textured_pair(30))
    assert not recognize(textured, CAMERA, model).recognized


def test_recognize_rejects_unknown_object_ids_and_mismatched_images() -> None:
    model = model_with(sps_object("frame", frame_structure(np.random.default_rng(0))))
    flat = np.full((900, 1200), 90, np.uint8)
    with pytest.raises(InputError, match="unknown SPS object id 'nope'"):
        recognize(Frame(flat, flat), CAMERA, model, objects=["nope"])
    with pytest.raises(InputError, match="differ in size"):
        recognize(Frame(flat, flat[:, :600]), CAMERA, model)
    with pytest.raises(InputError, match="camera is 1200x900"):
        recognize(Frame(flat[:450], flat[:450]), CAMERA, model)


def _write_model(path: Path, objects: list[dict]) -> Path:
    path.write_text(yaml.safe_dump({"version": 1, "frame": "sps", "objects": objects}))
    return path


@pytest.mark.parametrize(
    ("points", "message"),
    [
        ([[0, 0, 0], [1, 0, 0]], "at least 3 feature points"),
        ([[0, 0, 0], [1, 0, 0], [2, 0, 0], [3, 0, 0]], "collinear"),
        ([[0, 0, 0], [1, 0, 0], [0, float("nan"), 1]], "NaN"),
    ],
)
def test_bad_sps_models_are_clear_errors(tmp_path: Path, points: list, message: str) -> None:
    obj = {"id": "a", "T_sps_obj": np.eye(4).tolist(), "feature_points": points}
    path = _write_model(tmp_path / "sps.yaml", [obj])
    with pytest.raises(SpsModelError, match=message) as info:
        load_sps_model(path)
    assert str(path) in str(info.value) and "\n" not in str(info.value)


def test_duplicate_object_ids_are_a_clear_error(tmp_path: Path) -> None:
    obj = {
        "id": "a",
        "T_sps_obj": np.eye(4).tolist(),
        "feature_points": [[0, 0, 0], [1, 0, 0], [0, 1, 0]],
    }
    path = _write_model(tmp_path / "sps.yaml", [obj, dict(obj)])
    with pytest.raises(SpsModelError, match="duplicate object ids: a"):
        load_sps_model(path)
