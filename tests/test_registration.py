"""Registration of a stereo frame to a stored reference frame: accuracy against ground truth,
honest covariance, and rejection of what must not be accepted (no overlap, no texture, a
line-like scene, a result far from the prior)."""

from __future__ import annotations

import numpy as np
import pytest

from vcrn.core.camera import StereoCamera
from vcrn.core.geometry import exp_so3, inv_T, make_T, rotation_angle_deg, transform_points
from vcrn.network.points import FrameFeatures
from vcrn.odometry.frontend import StereoFeatures, StereoFrontend, hamming
from vcrn.referencing.registration import RegistrationConfig, register
from vcrn.sim.warped_texture import WarpedTextureConfig, WarpedTextureSequence

R_DOWN = np.diag([1.0, -1.0, -1.0])  # camera looking straight down, image x along world x


def pose_above_plane(x: float, y: float, yaw_deg: float, altitude: float) -> np.ndarray:
    """``T_world_cam`` looking straight down at the plane z = 0, turned by ``yaw_deg``."""
    return make_T(exp_so3([0.0, 0.0, np.radians(yaw_deg)]) @ R_DOWN, [x, y, altitude])


def errors(T_est: np.ndarray, T_true: np.ndarray) -> tuple[float, float]:
    """Translation error (m) and rotation error (deg) of an estimate."""
    dt = float(np.linalg.norm(T_est[:3, 3] - T_true[:3, 3]))
    return dt, rotation_angle_deg(T_est[:3, :3].T @ T_true[:3, :3])


class PlaneViews:
    """Stereo features of the warped-texture plane seen from chosen poses, with ground truth."""

    def __init__(self) -> None:
        self.seq = WarpedTextureSequence(WarpedTextureConfig(width=640, height=480, frames=2))
        self.camera = self.seq.camera
        self.frontend = StereoFrontend(self.camera)
        self.T_world_ref = pose_above_plane(0.0, 0.0, 0.0, 3.0)
        self.reference = self.features(self.T_world_ref)

    def images(self, T_world_cam: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        right = T_world_cam @ make_T(t=[self.camera.baseline, 0.0, 0.0])
        return self.seq._view(T_world_cam), self.seq._view(right)

    def features(self, T_world_cam: np.ndarray) -> StereoFeatures:
        return self.frontend.process(*self.images(T_world_cam))

    def truth(self, T_world_cur: np.ndarray) -> np.ndarray:
        return inv_T(self.T_world_ref) @ T_world_cur

    def with_exact_depth(self, feats: StereoFeatures, T_world_cam: np.ndarray) -> FrameFeatures:
        """The stereo-matched features with each keypoint's depth taken from the plane itself."""
        rows = feats.has_depth
        uv = feats.keypoints[rows].astype(float)
        rays = np.column_stack(
            [(uv[:, 0] - self.camera.cx) / self.camera.fx, (uv[:, 1] - self.camera.cy) / self.camera.fy]
            + [np.ones(len(uv))]
        )
        scale = -T_world_cam[2, 3] / (rays @ T_world_cam[:3, :3].T)[:, 2]
        points = (rays * scale[:, None]).astype(np.float32)
        return FrameFeatures(feats.keypoints[rows], feats.descriptors[rows], points)


@pytest.fixture(scope="module")
def views() -> PlaneViews:
    return PlaneViews()


# displacements up to 1.5 m, heading changes up to 30 deg, altitude changes up to 0.2 m
ACCURATE_POSES = [
    (0.5, 0.2, 10.0, 3.0),
    (1.0, 0.3, 20.0, 3.2),
    (1.5, 0.0, 30.0, 2.8),
    (1.5, 0.0, -20.0, 3.0),
]
# where the front end's per-frame depth bias shows (see test_error_within_predicted_sigma); at
# (-1.4, -0.3) the mean disparity error is -0.08 px (the accurate poses: within +-0.06 px), and
# the error is 0.8-1.0 cm depending on which 1 % of the keypoints find a stereo match
HARDER_POSES = [
    (-1.0, 0.8, -25.0, 3.0),
    (0.0, 1.2, 30.0, 3.1),
    (1.2, -0.6, -25.0, 3.3),
    (-1.4, -0.3, 20.0, 2.9),
]


@pytest.mark.slow
@pytest.mark.parametrize(("x", "y", "yaw", "altitude"), ACCURATE_POSES)
def test_recovers_transform_without_prior(views: PlaneViews, x, y, yaw, altitude) -> None:
    T_world_cur = pose_above_plane(x, y, yaw, altitude)
    result = register(views.features(T_world_cur), views.reference, views.camera)
    assert result.accepted, result.reason
    dt, dr = errors(result.T_ref_cur, views.truth(T_world_cur))
    assert dt < 0.01 and dr < 0.2, f"error {dt * 100:.2f} cm, {dr:.3f} deg"
    assert result.inliers >= 200
    assert result.condition_number < 100  # a flat but textured patch is well conditioned
    assert result.cost_ms > 0 and result.cpu_ms > 0


@pytest.mark.parametrize(("x", "y", "yaw", "altitude"), ACCURATE_POSES[1:3] + HARDER_POSES[:2])
def test_exact_depths_give_millimetre_registration(views: PlaneViews, x, y, yaw, altitude) -> None:
    """With the plane's true depth at every keypoint, what remains is the error of matching,
    RANSAC and refinement plus the keypoints' own shifts: a few millimetres. (At the third
    harder pose, 25 deg with a 10 % scale change, the ORB keypoints themselves shift: 13 mm and
    0.2 deg even with exact depths; the covariance test covers it. At the 30 deg pose it is 4.3 or
    5.0 mm depending on which keypoints the front end's stereo matching keeps.)"""
    T_world_cur = pose_above_plane(x, y, yaw, altitude)
    current = views.with_exact_depth(views.features(T_world_cur), T_world_cur)
    reference = views.with_exact_depth(views.reference, views.T_world_ref)
    result = register(current, reference, views.camera)
    assert result.accepted, result.reason
    dt, dr = errors(result.T_ref_cur, views.truth(T_world_cur))
    assert dt < 0.006 and dr < 0.1, f"error {dt * 1000:.1f} mm, {dr:.3f} deg"


@pytest.mark.parametrize(("x", "y", "yaw", "altitude"), ACCURATE_POSES[:2] + HARDER_POSES)
def test_error_within_predicted_sigma(views: PlaneViews, x, y, yaw, altitude) -> None:
    """The reported sigmas cover the true error (3 sigma), also where the front end's
    per-frame depth bias makes the error exceed 1 cm."""
    T_world_cur = pose_above_plane(x, y, yaw, altitude)
    result = register(views.features(T_world_cur), views.reference, views.camera)
    assert result.accepted, result.reason
    dt, dr = errors(result.T_ref_cur, views.truth(T_world_cur))
    assert dt <= 3.0 * result.sigma_position_m
    assert dr <= 3.0 * result.sigma_rotation_deg
    assert result.sigma_position_m < 0.03


@pytest.mark.parametrize(
    ("x", "y", "yaw"),
    [(8.0, 0.0, 0.0), (6.0, 5.0, 40.0), (-4.0, 3.0, 0.0)],
)
def test_views_without_overlap_are_rejected(views: PlaneViews, x, y, yaw) -> None:
    """(8, 0) sees a gravel tile that the mosaic repeats, rotated, inside the reference view: a
    consistent but wrong transform that only the overlap check catches."""
    result = register(views.features(pose_above_plane(x, y, yaw, 3.0)), views.reference, views.camera)
    assert not result.accepted
    assert result.reason != "accepted"


def test_untextured_frame_is_rejected(views: PlaneViews) -> None:
    flat = np.full((views.camera.height, views.camera.width), 128, np.uint8)
    current = views.frontend.process(flat, flat)
    result = register(current, views.reference, views.camera)
    assert not result.accepted
    assert "too few 3D features" in result.reason
    assert result.T_ref_cur is None


def test_prior_restricts_matching_and_bounds_the_answer(views: PlaneViews) -> None:
    T_world_cur = pose_above_plane(1.0, 0.3, 20.0, 3.2)
    current = views.features(T_world_cur)
    T_true = views.truth(T_world_cur)
    prior = make_T(exp_so3([0.0, 0.0, np.radians(3.0)]), [0.15, -0.1, 0.05]) @ T_true
    result = register(current, views.reference, views.camera, prior_T_ref_cur=prior)
    assert result.accepted, result.reason
    dt, dr = errors(result.T_ref_cur, T_true)
    assert dt < 0.01 and dr < 0.2
    strict = RegistrationConfig(max_prior_translation_m=0.1)
    result = register(current, views.reference, views.camera, prior, strict)
    assert not result.accepted
    assert "from the prior" in result.reason


def test_frame_features_input_and_inlier_rows(views: PlaneViews) -> None:
    """A stored point's ``FrameFeatures`` (stereo-matched rows only) registers like the front
    end's output; ``inlier_pairs`` index the rows of the arrays handed in."""
    T_world_cur = pose_above_plane(0.5, 0.2, 10.0, 3.0)
    current = views.features(T_world_cur)
    rows = views.reference.has_depth
    stored = FrameFeatures(
        views.reference.keypoints[rows], views.reference.descriptors[rows], views.reference.points_cam[rows]
    )
    from_stored = register(current, stored, views.camera)
    from_frontend = register(current, views.reference, views.camera)
    assert from_stored.accepted and from_frontend.accepted
    np.testing.assert_allclose(from_stored.T_ref_cur, from_frontend.T_ref_cur, atol=1e-9)
    pairs = from_stored.inlier_pairs
    assert len(pairs) == from_stored.inliers
    assert np.all(hamming(current.descriptors[pairs[:, 0]], stored.descriptors[pairs[:, 1]]) <= 64)
    mapped = transform_points(from_stored.T_ref_cur, current.points_cam[pairs[:, 0]])
    assert np.median(np.linalg.norm(mapped - stored.points_cam[pairs[:, 1]], axis=1)) < 0.05


def test_deterministic(views: PlaneViews) -> None:
    current = views.features(pose_above_plane(1.5, 0.0, 30.0, 2.8))
    a = register(current, views.reference, views.camera)
    b = register(current, views.reference, views.camera)
    np.testing.assert_array_equal(a.T_ref_cur, b.T_ref_cur)
    np.testing.assert_array_equal(a.inlier_pairs, b.inlier_pairs)


def test_rejects_malformed_features(views: PlaneViews) -> None:
    bad = StereoFeatures(
        views.reference.keypoints,
        views.reference.octaves,
        views.reference.descriptors[:, :16],
        views.reference.disparity,
        views.reference.right_y,
        views.reference.points_cam,
    )
    with pytest.raises(ValueError, match="current features"):
        register(bad, views.reference, views.camera)


# --- hand-built scenes: planar spread versus a line ---------------------------------------------

HAND_CAMERA = StereoCamera.from_fov(640, 480, 70.0, 0.25)


def hand_built_pair(points_ref: np.ndarray, T_ref_cur: np.ndarray, seed: int):
    """The same 3D points seen from the reference and the current camera, with their stereo
    noise, unique random descriptors and the keypoints they project to."""
    rng = np.random.default_rng(seed)
    descriptors = rng.integers(0, 256, (len(points_ref), 32), dtype=np.uint8)

    def frame(p_cam: np.ndarray) -> FrameFeatures:
        uv = HAND_CAMERA.project(p_cam) + rng.normal(0.0, 0.3, (len(p_cam), 2))
        disparity = HAND_CAMERA.bf / p_cam[:, 2] + rng.normal(0.0, 0.2, len(p_cam))
        return FrameFeatures(uv, descriptors, HAND_CAMERA.triangulate(uv, disparity))

    return frame(points_ref), frame(transform_points(inv_T(T_ref_cur), points_ref))


T_REF_CUR_HAND = make_T(exp_so3([0.02, -0.01, 0.3]), [0.4, -0.2, 0.1])


def test_planar_spread_hand_built_is_accepted() -> None:
    rng = np.random.default_rng(1)
    xy = rng.uniform([-1.2, -0.9], [1.2, 0.9], (400, 2))
    points = np.column_stack([xy, np.full(len(xy), 3.0) + 0.02 * xy[:, 0]])
    reference, current = hand_built_pair(points, T_REF_CUR_HAND, seed=2)
    result = register(current, reference, HAND_CAMERA)
    assert result.accepted, result.reason
    dt, dr = errors(result.T_ref_cur, T_REF_CUR_HAND)
    assert dt < 0.01 and dr < 0.2
    assert result.condition_number < 100


def test_nearly_collinear_points_are_rejected_as_degenerate() -> None:
    """Points along a 2 m line (a pipe's edge) with 5 mm of scatter: the rotation about the line
    is unobservable, whatever the number of matches and however small the residuals."""
    rng = np.random.default_rng(3)
    s = rng.uniform(-1.0, 1.0, 400)
    points = np.column_stack([s, 0.2 * s, np.full(len(s), 3.0)]) + rng.normal(0.0, 0.005, (400, 3))
    reference, current = hand_built_pair(points, T_REF_CUR_HAND, seed=4)
    result = register(current, reference, HAND_CAMERA)
    assert not result.accepted
    assert "ill-conditioned" in result.reason
    assert result.inliers >= 200  # plenty of consistent matches: only the geometry is missing
    assert result.condition_number > RegistrationConfig().max_condition


# --- rendered seabed (simulator) ---------------------------------------------------------------


@pytest.mark.slow
def test_rendered_seabed_views_one_metre_apart_with_20_deg_yaw() -> None:
    """Two rendered stereo pairs over the simulator's seabed (coastal water, away from the
    objects), 1 m apart with a 20 deg heading change."""
    from vcrn.sim.render import make_renderer
    from vcrn.sim.scene import build_scene

    camera = StereoCamera.from_fov(1200, 900, 70.0, 0.25)
    scene = build_scene(0)
    frontend = StereoFrontend(camera)

    def T_sps_cam(x: float, y: float, yaw_deg: float) -> np.ndarray:
        ground = float(scene.seafloor_height(np.array([x]), np.array([y]))[0])
        return make_T(exp_so3([0.0, 0.0, np.radians(yaw_deg)]) @ R_DOWN, [x, y, ground + 3.0])

    T_sps_ref, T_sps_cur = T_sps_cam(20.0, 12.0, 0.0), T_sps_cam(20.8, 12.6, 20.0)
    renderer = make_renderer(scene, camera, water="coastal", seed=0)
    try:
        ref_image, cur_image = renderer.render(T_sps_ref, 0), renderer.render(T_sps_cur, 1)
    finally:
        renderer.close()
    reference = frontend.process(ref_image.left, ref_image.right)
    current = frontend.process(cur_image.left, cur_image.right)
    result = register(current, reference, camera)
    assert result.accepted, result.reason
    dt, dr = errors(result.T_ref_cur, inv_T(T_sps_ref) @ T_sps_cur)
    assert dt < 0.02 and dr < 0.3, f"error {dt * 100:.2f} cm, {dr:.3f} deg"
