import subprocess
import sys

import numpy as np
import pytest

from vcrn.core.camera import StereoCamera
from vcrn.core.geometry import exp_so3, inv_T, make_T, rotation_angle_deg, transform_points
from vcrn.datasets import open_dataset
from vcrn.datasets.base import StereoFrame
from vcrn.datasets.formats import read_tum
from vcrn.evaluation import metrics
from vcrn.odometry.stereo_odometry import (
    Bearings,
    OdometryConfig,
    StereoOdometry,
    run_odometry,
    sampson_distances,
    trajectory_of,
)
from vcrn.sim.warped_texture import WarpedTextureConfig, WarpedTextureSequence

pytestmark = pytest.mark.slow  # the inner loop (-m 'not slow') leaves these out


def test_vo_on_warped_texture_is_accurate_and_deterministic():
    seq = WarpedTextureSequence(WarpedTextureConfig(width=640, height=480, frames=20))
    runs = [list(run_odometry(seq)) for _ in range(2)]
    assert all(s.status != "failed" for s in runs[0])
    for s in runs[0][1:]:  # the pose inliers, as rows of the position's features
        assert len(s.inlier_features) == s.inliers and s.inlier_features.max() < len(s.features)
    a, b = (trajectory_of(r) for r in runs)
    assert np.array_equal(a.poses, b.poses), "two runs must give identical output"
    est, gt = metrics.associate(a, seq.ground_truth_in_first_camera())
    assert metrics.ape(est, gt, align_se3=False).max < 0.01
    # most steps start the refinement from the prediction, a product of earlier poses: the
    # chain stays on SO(3) to rounding (without nearest_rigid it had left it by 8e-13 here, and
    # by 4e-5 after 30 steps of a navigator test, compounding)
    R = a.poses[:, :3, :3]
    assert np.abs(np.einsum("nji,njk->nik", R, R) - np.eye(3)).max() < 1e-14


class CameraFixedLight:
    """A sequence seen under a light pattern fixed to the camera, as the vehicle's lamps and the
    lens vignetting give: a hot spot right of centre and a cos^4-like falloff."""

    def __init__(self, seq: WarpedTextureSequence) -> None:
        self.seq, self.camera = seq, seq.camera
        h, w = seq.camera.height, seq.camera.width
        y, x = np.mgrid[0:h, 0:w]
        r2 = ((x - w / 2) ** 2 + (y - h / 2) ** 2) / (w / 2) ** 2
        spot = np.exp(-((x - 0.6 * w) ** 2 + (y - 0.5 * h) ** 2) / (0.3 * w) ** 2)
        self.gain = (1 + r2) ** -1.6 * (0.6 + 0.4 * spot)

    def __len__(self) -> int:
        return len(self.seq)

    def __getitem__(self, i: int) -> StereoFrame:
        f = self.seq[i]
        gain = self.gain if f.left.ndim == 2 else self.gain[..., None]
        lit = [np.clip(im * gain, 0, 255).astype(np.uint8) for im in (f.left, f.right)]
        return StereoFrame(f.index, f.timestamp, *lit)

    def ground_truth_in_first_camera(self):
        return self.seq.ground_truth_in_first_camera()


def test_vo_divides_out_a_camera_fixed_light_pattern():
    """A seabed point brightens and darkens as it crosses the image; without flattening, that
    biases tracking and stereo along the motion (here 20 cm over 2 m)."""
    lit = CameraFixedLight(WarpedTextureSequence(WarpedTextureConfig(width=640, height=480, frames=40)))
    errors = {}
    for sigma in (OdometryConfig().illumination_sigma_fraction, 0.0):
        steps = list(run_odometry(lit, OdometryConfig(illumination_sigma_fraction=sigma)))
        est, gt = metrics.associate(trajectory_of(steps), lit.ground_truth_in_first_camera())
        errors[sigma] = metrics.position_errors(est, gt).max()
    assert errors[OdometryConfig().illumination_sigma_fraction] < 0.015
    assert errors[0.0] > 0.05


class StereoStrip:
    """A sequence whose right image keeps its texture in one column strip only: stereo depth
    exists there alone, as over a featureless mattress with a sliver of seabed in view."""

    def __init__(self, seq: WarpedTextureSequence, columns: tuple[int, int]) -> None:
        self.seq, self.camera, self.columns = seq, seq.camera, columns

    def __len__(self) -> int:
        return len(self.seq)

    def __getitem__(self, i: int) -> StereoFrame:
        f = self.seq[i]
        right = f.right.copy()
        right[:, : self.columns[0]] = 128
        right[:, self.columns[1] :] = 128
        return StereoFrame(f.index, f.timestamp, f.left, right)

    def ground_truth_in_first_camera(self):
        return self.seq.ground_truth_in_first_camera()


def test_keypoints_without_depth_keep_a_strip_of_stereo_points_on_track():
    """With stereo depth in an 80 px strip only, the epipolar residuals of the keypoints outside it
    hold the pose; without them (weightless) the strip alone lets it swing by decimetres."""
    seq = StereoStrip(
        WarpedTextureSequence(WarpedTextureConfig(width=640, height=480, frames=30)), (280, 360)
    )
    errors = {}
    for sigma in (OdometryConfig().bearing_sigma_px, 1e6):
        steps = list(run_odometry(seq, OdometryConfig(bearing_sigma_px=sigma)))
        assert all(s.status != "failed" for s in steps)
        assert np.mean([s.features.has_depth.mean() for s in steps]) < 0.25
        est, gt = metrics.associate(trajectory_of(steps), seq.ground_truth_in_first_camera())
        errors[sigma] = metrics.position_errors(est, gt).max()
    assert errors[OdometryConfig().bearing_sigma_px] < 0.08
    assert errors[1e6] > 0.5


def test_sampson_distance_and_its_jacobian():
    """Zero for a pair consistent with the motion, the pixel offset across the epipolar line
    for a shifted one, and a numeric Jacobian that predicts the change under a small twist."""
    rng = np.random.default_rng(3)
    K = np.array([[500.0, 0, 320], [0, 500.0, 240], [0, 0, 1]])
    T_w_prev = make_T(exp_so3([0.02, -0.01, 0.3]), [0.1, 0.2, 0.0])
    T_w_cur = T_w_prev @ make_T(exp_so3([0.01, 0.02, -0.05]), [0.4, 0.05, 0.02])
    p_prev = np.column_stack([rng.uniform(-2, 2, (50, 2)), rng.uniform(3, 6, 50)])
    p_cur = transform_points(inv_T(T_w_cur) @ T_w_prev, p_prev)

    def project(p):
        return (p[:, :2] / p[:, 2:]) @ K[:2, :2].T + K[:2, 2]

    uv_prev, uv_cur = project(p_prev), project(p_cur)
    T_cur_prev = inv_T(T_w_cur) @ T_w_prev
    assert np.abs(sampson_distances(T_cur_prev, uv_prev, uv_cur, K)).max() < 1e-9
    shifted = uv_cur.copy()
    shifted[0] += [0.0, 2.0]  # the motion is mostly along x: a y shift crosses the epipolar line
    assert abs(sampson_distances(T_cur_prev, uv_prev, shifted, K)[0]) > 1.0
    bearings = Bearings(uv_prev, shifted, np.ones(50), T_w_prev)
    T_cam_w = inv_T(T_w_cur)
    s, J = bearings.residuals(T_cam_w, K)
    xi = np.array([2e-4, -1e-4, 3e-4, 1e-4, -2e-4, 1e-4])
    s_moved, _ = bearings.residuals(make_T(exp_so3(xi[3:]), xi[:3]) @ T_cam_w, K)
    np.testing.assert_allclose(s_moved - s, J @ xi, atol=2e-4)


def test_step_processes_every_nth_frame():
    seq = WarpedTextureSequence(WarpedTextureConfig(width=640, height=480, frames=12))
    steps = list(run_odometry(seq, step=3))
    assert [s.index for s in steps] == [0, 3, 6, 9]
    est, gt = metrics.associate(trajectory_of(steps), seq.ground_truth_in_first_camera())
    assert metrics.ape(est, gt, align_se3=False).max < 0.01


def test_too_few_inliers_is_reported_not_hidden():
    seq = WarpedTextureSequence(WarpedTextureConfig(width=640, height=480, frames=4))
    vo_steps = []
    from vcrn.odometry.stereo_odometry import StereoOdometry

    vo = StereoOdometry(seq.camera)
    for i, frame in enumerate(seq):
        left = frame.left if i != 2 else np.zeros_like(frame.left)
        vo_steps.append(vo.process(frame.index, frame.timestamp, left, frame.right))
    assert vo_steps[2].status == "failed" and vo_steps[2].reason
    assert vo_steps[3].status != "failed"


def test_kitti_excerpt_accuracy(kitti06):
    """Targets: ATE <= 5 cm and RPE <= 0.60 % (2.90 cm and 0.596 % with the landmarks' KLT
    refinement at pyramid level 0; 3.13 cm and 0.598 % with RANSAC skipped where
    the prediction fits and the coarse stereo search bounded by the previous pair; 2.67 cm and
    0.592 % before; 3.33 cm and 0.728 % before keypoints without stereo depth added epipolar
    residuals)."""
    ds = open_dataset(kitti06)
    est, gt = metrics.associate(trajectory_of(list(run_odometry(ds))), ds.ground_truth_in_first_camera())
    assert metrics.ape(est, gt).rmse <= 0.05
    assert metrics.relative_translation_error_percent(est, gt, 10) <= 0.60


def test_euroc_raw_excerpt_stays_put(euroc):
    ds = open_dataset(euroc)
    steps = list(run_odometry(ds))
    assert all(s.status != "failed" for s in steps)
    T_end = trajectory_of(steps).poses[-1]
    assert np.linalg.norm(T_end[:3, 3]) <= 0.01
    assert rotation_angle_deg(T_end[:3, :3]) <= 0.3


def test_cli_synthetic_then_odometry(tmp_path):
    run = [sys.executable, "-m", "vcrn"]
    made = subprocess.run(
        [*run, "synthetic", str(tmp_path / "seq"), "--frames", "6"], capture_output=True, text=True
    )
    assert made.returncode == 0, made.stderr
    out = tmp_path / "traj.tum"
    result = subprocess.run(
        [*run, "odometry", str(tmp_path / "seq"), "--out", str(out)], capture_output=True, text=True
    )
    assert result.returncode == 0, result.stderr
    assert "positions 6" in result.stdout and "failures 0" in result.stdout
    assert len(read_tum(out)) == 6


PNP_CAMERA = StereoCamera.from_fov(1200, 900, 70.0, 0.25)
PNP_T_CAM_W = make_T(exp_so3([0.01, -0.02, 0.3]), [0.2, -0.1, 0.05])


def points_ahead(rng: np.random.Generator, n: int) -> np.ndarray:
    """``n`` camera-frame points 3.5-4.5 m ahead, spread over the view of ``PNP_CAMERA``."""
    return np.column_stack([rng.uniform(-2, 2, n), rng.uniform(-1.5, 1.5, n), rng.uniform(3.5, 4.5, n)])


def test_pnp_ransac_gives_a_pose_whose_landmarks_are_off_by_more_than_its_threshold_a_second_try():
    """Landmarks triangulated poorly (a repeating pattern, little depth) reproject 2.5-3.5 px off
    the truth: the 2 px RANSAC finds no consensus, its retry at twice that finds the pose."""
    camera, T_cam_w = PNP_CAMERA, PNP_T_CAM_W
    rng = np.random.default_rng(3)
    n = 60
    p_cam = points_ahead(rng, n)
    p_w = transform_points(inv_T(T_cam_w), p_cam)
    angle = rng.uniform(0, 2 * np.pi, n)
    off = rng.uniform(2.5, 3.5, n)[:, None] * np.column_stack([np.cos(angle), np.sin(angle)])
    uv = camera.project(p_cam) + off
    vo = StereoOdometry(camera)
    T, inliers = vo._ransac(p_w, uv)
    assert len(inliers) >= vo.config.min_inliers
    assert np.linalg.norm(T[:3, 3] - T_cam_w[:3, 3]) < 0.05
    strict = StereoOdometry(camera, OdometryConfig(ransac_reprojection_px=1.0))
    assert strict._ransac(p_w, uv) is None  # 1 and 2 px: no consensus at all


def test_ransac_is_skipped_only_where_the_prediction_already_fits_most_matches():
    """The constant-velocity prediction stands in for RANSAC's pose when at least
    ``prediction_inlier_fraction`` of the matches reproject within the RANSAC threshold."""
    camera, T_cam_w = PNP_CAMERA, PNP_T_CAM_W
    rng = np.random.default_rng(5)
    n = 100
    p_cam = points_ahead(rng, n)
    vo = StereoOdometry(camera)
    vo.map.add(
        transform_points(inv_T(T_cam_w), p_cam),
        np.zeros((n, 3, 3)),
        np.zeros((n, 32), np.uint8),
        np.zeros((n, 2)),
        0,
    )
    vo.velocity = np.eye(4)
    uv = camera.project(p_cam) + rng.normal(0, 0.5, (n, 2))
    lm = np.arange(n)
    T = vo._predicted_pose_if_consistent(inv_T(T_cam_w), lm, uv)
    assert T is not None and np.allclose(T, T_cam_w)
    uv[: n // 2] += 10.0  # half the matches 10 px off: 50 % < 60 %
    assert vo._predicted_pose_if_consistent(inv_T(T_cam_w), lm, uv) is None
    vo.velocity = None  # no motion yet: no prediction to trust
    assert vo._predicted_pose_if_consistent(inv_T(T_cam_w), lm, camera.project(p_cam)) is None


def test_a_sudden_turn_is_found_again_from_a_sample_of_the_landmarks():
    """A roll of 3 deg at one frame puts the constant-velocity prediction ~25 px off, beyond the
    search radius: a wide search of a sample of the landmarks gives the pose, the step is right,
    and no wide search of every landmark was needed."""
    config = WarpedTextureConfig(width=640, height=480, frames=10)
    down = np.diag([1.0, -1.0, -1.0])
    poses = [make_T(down, [0.05 * k, 0.0, 3.0]) for k in range(config.frames)]
    for k in range(6, config.frames):
        poses[k] = poses[k] @ make_T(exp_so3([0.0, np.radians(3.0), 0.0]))
    seq = WarpedTextureSequence(config, np.stack(poses))
    vo = StereoOdometry(seq.camera)
    searches = []
    match = vo._match

    def recorded(feats, T_w_pred, radius, landmarks=None):
        searches.append((radius, landmarks is None))
        return match(feats, T_w_pred, radius, landmarks)

    vo._match = recorded
    steps = []
    for frame in seq:
        searches.clear()
        steps.append(vo.process(frame.index, frame.timestamp, frame.left, frame.right))
        if frame.index == 6:
            turn_searches = list(searches)
    assert all(s.status != "failed" for s in steps)
    wide = vo.config.lost_search_fraction * seq.camera.width
    assert (wide, False) in turn_searches, turn_searches  # a sample searched wide
    assert (wide, True) not in turn_searches, turn_searches  # never every landmark
    truth = inv_T(poses[5]) @ poses[6]
    assert np.linalg.norm(steps[6].T_prev_cur[:3, 3] - truth[:3, 3]) < 0.01
    assert rotation_angle_deg(steps[6].T_prev_cur[:3, :3].T @ truth[:3, :3]) < 0.1
