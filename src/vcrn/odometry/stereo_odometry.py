"""Stereo visual odometry (the paper's VNM): the trajectory position by position.

Each position: both images with the camera-fixed lighting divided out (lamps, vignetting) ->
stereo features -> match the local landmark map by projection with a
constant-velocity prediction -> refine the matched positions by KLT from their last observation
-> PnP RANSAC -> joint Gauss-Newton over the pose and the matched landmarks (stereo reprojection
error plus each landmark's Gaussian prior, landmarks eliminated by Schur complement) -> the
landmarks take their posterior, unmatched stereo points become new landmarks. Landmarks seen over
several positions average their depth noise down; points too far for a trusted stereo depth give
bearing only. Keypoints with no stereo match at all (a low-contrast or half-occluded surface, often
most of the view over a structure) are followed by KLT into the next image and add one epipolar
(Sampson) residual each: they constrain the rotation and the direction of travel without any
depth, so a view whose stereo points crowd into one strip still gets its orientation right.
Poses are ``T_w_cam`` with ``w`` = the first processed camera frame.
"""

from __future__ import annotations

import time
from collections.abc import Iterator
from dataclasses import dataclass, field

import cv2
import numpy as np

from vcrn.core.camera import StereoCamera
from vcrn.core.geometry import exp_so3, inv_T, make_T, nearest_rigid, skew, transform_points
from vcrn.core.image import to_gray
from vcrn.core.trajectory import Trajectory
from vcrn.datasets.base import StereoDataset
from vcrn.odometry.frontend import (
    FrontendConfig,
    StereoFeatures,
    StereoFrontend,
    best_per_query,
    flatten_illumination,
    hamming,
    pairs_in_windows,
)
from vcrn.odometry.gauss_newton import (
    inverse_3x3,
    landmark_steps,
    normal_equations,
    reduced_system,
    sampson_rows,
    stereo_residuals,
)
from vcrn.params import Count, Fraction, NonNegativeInt, Positive, Seed

CONVERGED_STEP = 1e-6  # pose step (m, rad) below which the refinement has converged
FAR_SIGMA_FACTOR = 30.0  # disparity sigma multiplier for points too far for a trusted depth


@dataclass(frozen=True)
class OdometryConfig:
    """VO parameters; the same defaults serve every dataset."""

    frontend: FrontendConfig = field(default_factory=FrontendConfig)  # stereo front end: ORB and disparities
    # the vehicle's lamps and vignetting light the scene in a pattern fixed to the camera: a
    # seabed point changes brightness as it crosses the image, which biases tracking and stereo
    # along the motion; each image is divided by its own blur (this share of the width) first
    illumination_sigma_fraction: Fraction = 0.05  # illumination blur sigma, share of width (0: off)
    min_inliers: Count = 20  # matches and inliers a pose needs
    search_radius_px: Positive = 15.0  # match window half-size around a landmark's prediction, px
    lost_search_fraction: Fraction = 0.2  # match window half-size without a prediction, share of width
    rematch_fraction: Fraction = 0.5  # fewer matches than this share of the last inliers: rematch
    rematch_sample: Count = 200  # about this many (one per cell) searched wide where the prediction missed
    max_hamming: NonNegativeInt = 64  # largest descriptor distance of a match, bits
    match_ratio: Fraction = 0.9  # best must cost less than ratio * a distinct rival (1: no test)
    ransac_reprojection_px: Positive = 2.0  # PnP RANSAC inlier threshold, px
    ransac_iterations: Count = 100  # PnP RANSAC iterations
    prediction_inlier_fraction: Fraction = 0.6  # RANSAC is skipped where the prediction fits this share
    refine_iterations: NonNegativeInt = 6  # Gauss-Newton iterations of the pose refinement
    huber_sigma: Positive = 2.0  # Huber threshold of the first iterations, in sigmas
    huber_iterations: NonNegativeInt = 2  # iterations with Huber weights before Tukey's
    tukey_sigma: Positive = 6.0  # Tukey scale of the later iterations, in sigmas
    sigma_disparity_px: Positive = 0.3  # stereo disparity noise of a new landmark, px
    max_relative_depth_sigma: Positive = 0.01  # largest sigma / disparity of a trusted depth
    landmark_max_age: NonNegativeInt = 3  # positions a landmark is kept unseen
    temporal_window_px: Count = 11  # KLT window side, px
    klt_levels: NonNegativeInt = 2  # KLT pyramid levels for the keypoints without depth
    klt_refine_levels: NonNegativeInt = 0  # KLT levels of the landmarks' subpixel refinement (0: no pyramid)
    max_bearings: Count = 600  # about this many bearing tracks (no depth), one per grid cell
    bearing_round_trip_px: Positive = 0.5  # how far a bearing track followed back may land from its start, px
    bearing_sigma_px: Positive = 0.15  # bearings' epipolar residual sigma at pyramid level 0, px
    seed: Seed = 0  # seed of the PnP RANSAC


@dataclass
class OdometryStep:
    """The result of one processed position."""

    index: int
    timestamp: float
    T_w_cam: np.ndarray
    T_prev_cur: np.ndarray
    status: str  # "init", "ok" or "failed" (pose predicted at constant velocity)
    matches: int
    inliers: int
    time_ms: float
    features: StereoFeatures
    reason: str = ""
    inlier_features: np.ndarray = field(default_factory=lambda: np.empty(0, np.intp))  # rows of features


SO3_GENERATORS = np.stack([skew(e) for e in np.eye(3)])  # [e_i]x: d/dphi_i of (I + [phi]x)


@dataclass
class Bearings:
    """Keypoints without stereo depth in the previous image and where KLT found them in this one."""

    uv_prev: np.ndarray  # (M, 2) pixels
    uv_cur: np.ndarray  # (M, 2) pixels
    sigma: np.ndarray  # (M,) pixel sigma, by pyramid level
    T_w_prev: np.ndarray  # the previous camera's pose
    x_prev: np.ndarray = field(init=False)  # (M, 3) homogeneous pixels, built once
    x_cur: np.ndarray = field(init=False)

    def __post_init__(self) -> None:
        self.x_prev = np.column_stack([self.uv_prev, np.ones(len(self.uv_prev))])
        self.x_cur = np.column_stack([self.uv_cur, np.ones(len(self.uv_cur))])

    def residuals(self, T_cam_w: np.ndarray, K: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Signed Sampson distances (px) under the current pose ``T_cam_w``, and their Jacobian
        (M, 6) for the left perturbation ``T <- exp(xi) T``, ``xi = (rho, phi)``."""
        T = T_cam_w @ self.T_w_prev
        R, t = T[:3, :3], T[:3, 3]
        K_inv = np.linalg.inv(K)
        t_x = skew(t)
        F = K_inv.T @ t_x @ R @ K_inv
        # E = [t]x R with t <- t + phi x t + rho and R <- (I + [phi]x) R, to first order: the six
        # derivatives of E, then (in the kernel) of the numerator and normaliser of every distance;
        # [e_i x t]x = t e_i^T - e_i t^T
        G_R = SO3_GENERATORS @ R
        cross_x = t[None, :, None] * np.eye(3)[:, None, :] - np.eye(3)[:, :, None] * t[None, None, :]
        dE = np.concatenate([G_R, cross_x @ R + t_x @ G_R])
        dF = K_inv.T @ dE @ K_inv
        s, J = sampson_rows(self.x_prev, self.x_cur, F, np.ascontiguousarray(dF))
        return s, J


def sampson_distances(
    T_cur_prev: np.ndarray, uv_prev: np.ndarray, uv_cur: np.ndarray, K: np.ndarray
) -> np.ndarray:
    """Signed first-order distance (px) of each pixel pair from the epipolar geometry of the
    relative pose ``T_cur_prev``."""
    return Bearings(uv_prev, uv_cur, np.ones(len(uv_prev)), np.eye(4)).residuals(T_cur_prev, K)[0]


class LandmarkMap:
    """Recently seen 3D points in the odometry frame: covariance, descriptor, last image position."""

    def __init__(self) -> None:
        self.position = np.empty((0, 3))
        self.cov = np.empty((0, 3, 3))
        self.descriptors = np.empty((0, 32), np.uint8)
        self.last_uv = np.empty((0, 2), np.float32)
        self.last_seen = np.empty(0, int)

    def __len__(self) -> int:
        return len(self.position)

    def add(
        self,
        position: np.ndarray,
        cov: np.ndarray,
        descriptors: np.ndarray,
        uv: np.ndarray,
        frame: int,
    ) -> None:
        self.position = np.concatenate([self.position, position])
        self.cov = np.concatenate([self.cov, cov])
        self.descriptors = np.concatenate([self.descriptors, descriptors])
        self.last_uv = np.concatenate([self.last_uv, uv.astype(np.float32)])
        self.last_seen = np.concatenate([self.last_seen, np.full(len(position), frame)])

    def update(
        self,
        idx: np.ndarray,
        position: np.ndarray,
        cov: np.ndarray,
        descriptors: np.ndarray,
        uv: np.ndarray,
        frame: int,
    ) -> None:
        """Replace landmarks ``idx`` by their posterior after a new observation."""
        self.position[idx] = position
        self.cov[idx] = cov
        self.descriptors[idx] = descriptors
        self.last_uv[idx] = uv
        self.last_seen[idx] = frame

    def prune(self, frame: int, max_age: int) -> None:
        keep = frame - self.last_seen <= max_age
        self.position, self.cov, self.descriptors = (
            self.position[keep],
            self.cov[keep],
            self.descriptors[keep],
        )
        self.last_uv, self.last_seen = self.last_uv[keep], self.last_seen[keep]


class StereoOdometry:
    """Frame-to-map stereo VO; feed frames in order with ``process``."""

    def __init__(self, camera: StereoCamera, config: OdometryConfig | None = None) -> None:
        self.camera = camera
        self.config = config or OdometryConfig()
        self.frontend = StereoFrontend(camera, self.config.frontend)
        self.map = LandmarkMap()
        self.T_w_cam = np.eye(4)
        self.velocity: np.ndarray | None = None
        self.count = 0
        self.prev_left: np.ndarray | None = None
        self.prev_feats: StereoFeatures | None = None
        self.last_inliers = 0

    def process(self, index: int, timestamp: float, left: np.ndarray, right: np.ndarray) -> OdometryStep:
        """Estimate the pose of one stereo pair."""
        start = time.perf_counter()
        left, right = (
            flatten_illumination(to_gray(im), self.config.illumination_sigma_fraction) for im in (left, right)
        )
        feats = self.frontend.features(left, right, self.prev_feats)  # KLT tracks the flattened left too
        T_w_prev = self.T_w_cam
        if len(self.map) == 0:
            status, matches, inliers, reason = "init", 0, 0, ""
            T_w_cur = T_w_prev
            inlier_lm = inlier_ft = np.empty(0, np.intp)
        else:
            T_w_cur, status, matches, inlier_lm, inlier_ft, reason = self._track(feats, left, T_w_prev)
            inliers = len(inlier_lm)
        self._update_map(feats, T_w_cur, inlier_ft, reset=status != "ok")
        T_prev_cur = inv_T(T_w_prev) @ T_w_cur
        if status == "ok":
            self.velocity = T_prev_cur
        self.T_w_cam = T_w_cur
        self.count += 1
        self.prev_left = left
        self.prev_feats = feats
        ms = (time.perf_counter() - start) * 1000.0
        return OdometryStep(
            index,
            timestamp,
            T_w_cur.copy(),
            T_prev_cur,
            status,
            matches,
            inliers,
            ms,
            feats,
            reason,
            inlier_ft,
        )

    def _track(self, feats: StereoFeatures, left: np.ndarray, T_w_prev: np.ndarray):
        c = self.config
        T_w_pred = T_w_prev @ self.velocity if self.velocity is not None else T_w_prev
        radius = (
            c.search_radius_px if self.velocity is not None else c.lost_search_fraction * self.camera.width
        )
        lm, ft = self._match(feats, T_w_pred, radius)
        # a turn that speeds up or slows down defeats the constant-velocity prediction: far fewer
        # matches than last time means searching again
        expected = max(2 * c.min_inliers, c.rematch_fraction * self.last_inliers)
        if len(lm) < expected and radius < c.lost_search_fraction * self.camera.width:
            T_w_again, again = self._rematch(feats, T_w_pred)
            if len(again[0]) > len(lm):
                T_w_pred, (lm, ft) = T_w_again, again
        matches = len(lm)
        fallback = T_w_pred
        if matches < c.min_inliers:
            return fallback, "failed", matches, lm[:0], ft[:0], f"only {matches} map matches"
        T_cam_w = self._predicted_pose_if_consistent(T_w_pred, lm, feats.keypoints[ft])
        if T_cam_w is None:
            found = self._ransac(self.map.position[lm], feats.keypoints[ft])
            if found is None:
                return fallback, "failed", matches, lm[:0], ft[:0], "PnP RANSAC found no pose"
            T_cam_w, _ = found
        uv, bearings = self._follow_forward(left, lm, feats, ft, T_cam_w)
        T_cam_w, inl, p_post, cov_post = self._refine(T_cam_w, lm, feats, ft, uv, bearings)
        T_cam_w = nearest_rigid(T_cam_w)  # it may start from the prediction, a product of poses
        if inl.sum() < c.min_inliers:
            return fallback, "failed", matches, lm[:0], ft[:0], f"only {int(inl.sum())} inliers"
        self.map.update(lm[inl], p_post[inl], cov_post[inl], feats.descriptors[ft[inl]], uv[inl], self.count)
        self.last_inliers = int(inl.sum())
        return inv_T(T_cam_w), "ok", matches, lm[inl], ft[inl], ""

    def _rematch(self, feats: StereoFeatures, T_w_pred: np.ndarray):
        """The pose to match around and the matches, where the prediction missed: a sample of the
        landmarks (one per grid cell) searched wide gives a PnP pose, around which all of them
        are searched again at the usual radius; all of them searched wide where that finds none.
        A wide search of every landmark cost four times a whole position."""
        c, cam = self.config, self.camera
        wide = c.lost_search_fraction * cam.width
        visible = self._visible(T_w_pred)[0]
        uv_last = self.map.last_uv[visible].astype(float)
        cell = np.sqrt(cam.width * cam.height / c.rematch_sample)
        sample = visible[_one_per_cell(uv_last, np.ones(len(visible), bool), cell)]
        lm, ft = self._match(feats, T_w_pred, wide, sample)
        if len(lm) >= c.min_inliers:
            found = self._ransac(self.map.position[lm], feats.keypoints[ft])
            if found is not None:
                T_w_found = inv_T(found[0])
                return T_w_found, self._match(feats, T_w_found, c.search_radius_px)
        return T_w_pred, self._match(feats, T_w_pred, wide)

    def _visible(self, T_w_pred: np.ndarray, landmarks: np.ndarray | None = None):
        """The landmarks (of ``landmarks``, default all) in front of the predicted camera and
        inside its image, and their predicted pixels."""
        rows = np.arange(len(self.map)) if landmarks is None else landmarks
        p_cam = transform_points(inv_T(T_w_pred), self.map.position[rows])
        front = np.flatnonzero(p_cam[:, 2] > 0.05)
        uv = self.camera.project(p_cam[front])
        inside = self.camera.in_image(uv)
        return rows[front[inside]], uv[inside]

    def _match(
        self, feats: StereoFeatures, T_w_pred: np.ndarray, radius: float, landmarks: np.ndarray | None = None
    ):
        """Landmark and feature rows of the matches: each visible landmark (of ``landmarks``,
        default all) against the keypoints within ``radius`` of its predicted pixel."""
        c = self.config
        front, uv = self._visible(T_w_pred, landmarks)
        q, t = pairs_in_windows(uv, feats.keypoints.astype(float), radius, radius)
        cost = hamming(self.map.descriptors, feats.descriptors, front[q], t)
        q, t, cost = best_per_query(q, t, cost, feats.keypoints, c.match_ratio, 3.0)
        good = cost <= c.max_hamming
        return front[q[good]], t[good]

    def _predicted_pose_if_consistent(
        self, T_w_pred: np.ndarray, lm: np.ndarray, uv: np.ndarray
    ) -> np.ndarray | None:
        """The predicted pose ``T_cam_w`` (constant velocity, or the rematch's) when it already puts
        most matches on their keypoints (``prediction_inlier_fraction`` within the RANSAC
        threshold): RANSAC could only find that basin again, and the refinement starts from
        either. None otherwise."""
        c = self.config
        if self.velocity is None:
            return None
        T_cam_w = inv_T(T_w_pred)
        p_cam = transform_points(T_cam_w, self.map.position[lm])
        error = np.full(len(lm), np.inf)
        front = p_cam[:, 2] > 0.05
        error[front] = np.linalg.norm(self.camera.project(p_cam[front]) - uv[front], axis=1)
        consistent = int((error <= c.ransac_reprojection_px).sum())
        if consistent < max(c.min_inliers, c.prediction_inlier_fraction * len(lm)):
            return None
        return T_cam_w

    def _ransac(self, p_w: np.ndarray, uv: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
        """PnP RANSAC: ``T_cam_w`` and the indices of its inliers, or None. Hypotheses come from
        AP3P (under half of SQPNP's cost); where it finds none (few matches, many outliers), SQPNP;
        where that finds none either, SQPNP at twice the threshold: landmarks whose depth is
        poorly known (a mattress's repeating blocks, a flat roof filling the view) reproject a few
        pixels off, and the refinement's robust weights and inlier gate still judge the pose."""
        c = self.config
        p_w, uv = p_w.astype(np.float64), uv.astype(np.float64)
        attempts = (
            (cv2.SOLVEPNP_AP3P, c.ransac_reprojection_px),
            (cv2.SOLVEPNP_SQPNP, c.ransac_reprojection_px),
            (cv2.SOLVEPNP_SQPNP, 2 * c.ransac_reprojection_px),
        )
        for solver, threshold in attempts:
            cv2.setRNGSeed(c.seed)
            ok, rvec, tvec, inliers = cv2.solvePnPRansac(
                p_w,
                uv,
                self.camera.K,
                None,
                iterationsCount=c.ransac_iterations,
                reprojectionError=threshold,
                confidence=0.999,
                flags=solver,
            )
            if ok and inliers is not None and len(inliers) >= c.min_inliers:
                return make_T(cv2.Rodrigues(rvec)[0], tvec.reshape(3)), inliers.reshape(-1)
        return None

    def _follow_forward(
        self, left: np.ndarray, lm: np.ndarray, feats: StereoFeatures, ft: np.ndarray, T_cam_w: np.ndarray
    ) -> tuple[np.ndarray, Bearings | None]:
        """The matched landmarks' refined positions (``_subpixel_tracks``) and the bearings
        (``_bearing_tracks``), followed forward by KLT. The refinement starts at the ORB corner,
        a few pixels at most from its answer, so it needs no pyramid: at level 0 alone it costs
        under half as much (sim survey 3.6 -> 1.4 ms), and its poses are no worse."""
        uv = feats.keypoints[ft].copy()
        if self.prev_left is None:
            return uv, None
        recent, from_sub, guess_sub = self._subpixel_tracks(lm, uv)
        rows, from_b, guess_b = self._bearing_tracks(T_cam_w)
        c = self.config
        to_sub, found_sub = self._klt(self.prev_left, left, from_sub, guess_sub, c.klt_refine_levels)
        to_b, found_b = self._klt(self.prev_left, left, from_b, guess_b, c.klt_levels)
        limit = 1.0 + self.frontend.level_scale[feats.octaves[ft[recent]]]
        ok = found_sub & (np.linalg.norm(to_sub - uv[recent], axis=1) <= limit)
        uv[recent[ok]] = to_sub[ok]
        if rows is None:
            return uv, None
        return uv, self._checked_bearings(left, rows, from_b, guess_b, to_b, found_b)

    def _subpixel_tracks(self, lm: np.ndarray, uv: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Which matched landmarks (rows of ``uv``) KLT refines, from their last observation to
        their ORB corner ``uv``.

        ORB corners found at a coarser pyramid level as the scene grows sit slightly outward of
        where they were: under forward motion that reads as too much expansion, i.e. too long a
        translation. Aligning the previous patch removes that bias; a refined position far from
        the ORB corner keeps the corner.
        """
        recent = np.flatnonzero(self.map.last_seen[lm] == self.count - 1)
        return recent, self.map.last_uv[lm[recent]].astype(np.float32), uv[recent].astype(np.float32)

    def _bearing_tracks(self, T_cam_w: np.ndarray) -> tuple[np.ndarray | None, np.ndarray, np.ndarray]:
        """The previous image's keypoints without stereo depth (at most one per grid cell, so
        that they cover the view at a bounded cost): their rows, positions, and where the PnP
        pose puts them at that image's median depth (KLT's start)."""
        prev, c, cam = self.prev_feats, self.config, self.camera
        none = np.empty((0, 2), np.float32)
        if prev is None or not prev.has_depth.any():
            return None, none, none
        rows = _one_per_cell(
            prev.keypoints, ~prev.has_depth, np.sqrt(cam.width * cam.height / c.max_bearings)
        )
        depth = float(np.median(prev.points_cam[prev.has_depth, 2]))
        p_prev = cam.triangulate(prev.keypoints[rows], np.full(len(rows), cam.bf / depth))
        p_cur = transform_points(T_cam_w @ self.T_w_cam, p_prev)
        in_front = p_cur[:, 2] > 0.05
        rows = rows[in_front]
        return rows, prev.keypoints[rows].astype(np.float32), cam.project(p_cur[in_front]).astype(np.float32)

    def _checked_bearings(
        self,
        left: np.ndarray,
        rows: np.ndarray,
        uv_prev: np.ndarray,
        guess: np.ndarray,
        uv_cur: np.ndarray,
        found: np.ndarray,
    ) -> Bearings:
        """The bearing tracks that KLT, followed back, brings to where they started."""
        c, cam = self.config, self.camera
        # on an edge or a silhouette (where stereo failed for a reason) KLT slides, and a sliding
        # track biases the motion: followed back, from a guess as far off as the forward one
        # (not from the answer), it does not land where it started
        back, found_back = self._klt(left, self.prev_left, uv_cur, uv_cur - (guess - uv_prev), c.klt_levels)
        ok = found & found_back & (np.linalg.norm(back - uv_prev, axis=1) <= c.bearing_round_trip_px)
        ok &= cam.in_image(uv_cur)
        sigma = c.bearing_sigma_px * self.frontend.level_scale[self.prev_feats.octaves[rows[ok]]]
        return Bearings(uv_prev[ok].astype(float), uv_cur[ok].astype(float), sigma, self.T_w_cam)

    def _klt(
        self,
        image_from: np.ndarray,
        image_to: np.ndarray,
        uv_from: np.ndarray,
        guess: np.ndarray,
        levels: int,
    ):
        """Pyramidal KLT of the points ``uv_from`` starting at ``guess``: positions and found mask."""
        if len(uv_from) == 0:
            return np.empty((0, 2), np.float32), np.empty(0, bool)
        c = self.config
        criteria = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 20, 0.01)
        uv, status, _ = cv2.calcOpticalFlowPyrLK(
            image_from,
            image_to,
            np.asarray(uv_from, np.float32).reshape(-1, 1, 2),
            np.asarray(guess, np.float32).reshape(-1, 1, 2).copy(),
            winSize=(c.temporal_window_px, c.temporal_window_px),
            maxLevel=levels,
            criteria=criteria,
            flags=cv2.OPTFLOW_USE_INITIAL_FLOW,
        )
        return uv.reshape(-1, 2), status.reshape(-1) == 1

    def _refine(
        self,
        T_cam_w: np.ndarray,
        lm: np.ndarray,
        feats: StereoFeatures,
        ft: np.ndarray,
        uv: np.ndarray,
        bearings: Bearings | None = None,
    ):
        """Joint Gauss-Newton over the pose and the matched landmarks.

        Residuals: left (u, v) and right u reprojection (per-level sigma, Huber), plus each
        landmark's Gaussian prior from its past observations. Landmarks are eliminated by a
        per-point Schur complement, so a far point whose depth is poorly known may slide along
        its ray instead of pulling the translation: holding landmarks fixed biases the scale.
        ``bearings`` add one epipolar residual each, with the same robust weights.
        Returns the pose, the inlier mask and the landmarks' posterior means and covariances.
        """
        c, cam = self.config, self.camera
        n = len(ft)
        mu = self.map.position[lm]
        info_prior = inverse_3x3(self.map.cov[lm])
        sigma = self.frontend.level_scale[feats.octaves[ft]]
        uv = uv.astype(float)
        disp = feats.disparity[ft].astype(float)
        stereo = np.isfinite(disp)
        meas = np.column_stack([uv, np.where(stereo, uv[:, 0] - np.nan_to_num(disp), 0.0)])
        scale = np.column_stack([np.ones(n), np.ones(n), stereo.astype(float)]) / sigma[:, None]
        chi2_limit = np.where(stereo, 7.815, 5.991)
        dof = np.where(stereo, 3, 2)
        T, p_w = T_cam_w, mu.copy()
        H_pp = info_prior
        converged = False
        for it in range(c.refine_iterations + 1):
            p, r, err2 = stereo_residuals(p_w, T, meas, scale, cam.fx, cam.fy, cam.cx, cam.cy, cam.baseline)
            front = p[:, 2] > 0.05
            inl = (err2 < chi2_limit) & front
            if it == c.refine_iterations or converged:
                break
            w = self._robust_weights(np.sqrt(err2 / dof), it) * front
            H_cc, b_c, H_cp, H_pp, b_p = normal_equations(
                p, T[:3, :3].copy(), r, w, scale, info_prior, p_w - mu, cam.fx, cam.fy, cam.baseline
            )
            H_pp_inv = inverse_3x3(H_pp)
            S, b = reduced_system(H_cc, b_c, H_cp, H_pp_inv, b_p)
            if bearings is not None and len(bearings.sigma):
                s, J = bearings.residuals(T, cam.K)
                J /= bearings.sigma[:, None]
                w_b = self._robust_weights(np.abs(s) / bearings.sigma, it)
                S = S + J.T @ (w_b[:, None] * J)
                b = b - J.T @ (w_b * s / bearings.sigma)
            try:
                xi = np.linalg.solve(S, b)
            except np.linalg.LinAlgError:
                break
            dp = landmark_steps(H_cp, H_pp_inv, b_p, xi)
            T = make_T(exp_so3(xi[3:]), xi[:3]) @ T
            p_w = p_w + dp
            # once the weights are Tukey's, a step of a micrometre / microradian ends it
            converged = it >= c.huber_iterations and np.linalg.norm(xi) < CONVERGED_STEP
        return T, inl, p_w, inverse_3x3(H_pp)

    def _robust_weights(self, e: np.ndarray, iteration: int) -> np.ndarray:
        """Huber weights for the first iterations, then Tukey: matches far off the converging pose
        stop pulling at all."""
        c = self.config
        if iteration < c.huber_iterations:
            return np.where(e <= c.huber_sigma, 1.0, c.huber_sigma / np.maximum(e, 1e-12))
        return np.clip(1.0 - (e / c.tukey_sigma) ** 2, 0.0, None) ** 2

    def _update_map(self, feats: StereoFeatures, T_w_cam: np.ndarray, ft: np.ndarray, reset: bool) -> None:
        """Start landmarks at the current frame's stereo points that matched no landmark."""
        c = self.config
        if reset:
            self.map = LandmarkMap()
        new = feats.has_depth.copy()
        new[ft] = False
        if new.any():
            cov_cam = stereo_covariance(
                self.camera,
                feats,
                new,
                self.frontend.level_scale,
                c.sigma_disparity_px,
                c.max_relative_depth_sigma,
            )
            R = T_w_cam[:3, :3]
            p_w = transform_points(T_w_cam, feats.points_cam[new].astype(float))
            cov_w = np.einsum("ij,njk,lk->nil", R, cov_cam, R)
            self.map.add(p_w, cov_w, feats.descriptors[new], feats.keypoints[new], self.count)
        self.map.prune(self.count, c.landmark_max_age)


def _one_per_cell(uv: np.ndarray, mask: np.ndarray, cell_px: float) -> np.ndarray:
    """Indices of the points in ``mask``, the first one in each ``cell_px`` grid cell."""
    rows = np.flatnonzero(mask)
    cells = np.floor(uv[rows] / cell_px).astype(np.int64)
    _, first = np.unique(cells[:, 0] * 1_000_003 + cells[:, 1], return_index=True)
    return rows[np.sort(first)]


def stereo_covariance(
    camera: StereoCamera,
    feats: StereoFeatures,
    rows: np.ndarray,
    level_scale: np.ndarray,
    sigma_d: float,
    max_relative_sigma: float,
) -> np.ndarray:
    """(K, 3, 3) camera-frame covariance of the triangulated points ``rows`` (a mask with depth),
    from pixel noise (per pyramid level) and disparity noise."""
    p = feats.points_cam[rows].astype(float)
    d = feats.disparity[rows].astype(float)
    s_px = level_scale[feats.octaves[rows]]
    J = np.zeros((len(p), 3, 3))
    J[:, 0, 0] = p[:, 2] / camera.fx
    J[:, 1, 1] = p[:, 2] / camera.fy
    J[:, :, 2] = -p / d[:, None]
    S = np.zeros((len(p), 3, 3))
    S[:, 0, 0] = S[:, 1, 1] = s_px**2
    # stereo depth is trusted only where its relative error sigma_d / d is small: a far point's
    # disparity is as exposed to a residual calibration offset as a near one's, but that offset is
    # a large share of a small disparity; beyond the limit the point gives bearing, not depth
    far = sigma_d / d > max_relative_sigma
    S[:, 2, 2] = (sigma_d * s_px * np.where(far, FAR_SIGMA_FACTOR, 1.0)) ** 2
    return np.einsum("nij,njk,nlk->nil", J, S, J) + np.eye(3) * 1e-9


def run_odometry(
    dataset: StereoDataset,
    config: OdometryConfig | None = None,
    step: int = 1,
    max_frames: int | None = None,
) -> Iterator[OdometryStep]:
    """Process every ``step``-th frame of a dataset in order, yielding one result per position."""
    if step < 1:
        raise ValueError(f"step must be >= 1, got {step}")
    vo = StereoOdometry(dataset.camera, config)
    indices = range(0, len(dataset), step)
    if max_frames is not None:
        indices = indices[:max_frames]
    for i in indices:
        frame = dataset[i]
        yield vo.process(frame.index, frame.timestamp, frame.left, frame.right)


def trajectory_of(steps: list[OdometryStep]) -> Trajectory:
    """The estimated poses ``T_w_cam`` of processed positions as a trajectory."""
    return Trajectory([s.timestamp for s in steps], [s.T_w_cam for s in steps])
