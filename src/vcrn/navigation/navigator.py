"""The trajectory calculation of the paper's sections 3.2-3.4 (Figure 5), position by position.

A survey run defines WCS1 (its first camera pose), forms type-1 reference points (PR1) on its
initial, accurate segment and type-2 points (PR2) wherever an SPS object is recognised. An
inspection run has its own frame WCS2; it is linked to WCS1 by matching its start stereo pair to
the survey's (eq. 1) when coarse navigation says it starts near it, else at the first PR1 it can
reference (eq. 2, 8). A PR1 reference replaces the accumulated VO chain (3.2); a PR2 reference or
a direct recognition carries the estimate into the object and SPS frames (eq. 3-5, 14), and
``T_sps_w1`` fitted from positions known in both frames (eq. 15) gives SPS coordinates afterwards
(eq. 16, approach 1) unless the last object reference predicts a smaller error (eq. 17,
approach 2). Every estimate carries a predicted standard deviation: the reference's own plus a
drift rate times the distance flown since; the orientation carries one too, so that a PR1
reference is fused with the chain by covariance (``pose_fusion``) rather than replacing it: the
reference resets the position, the chain keeps the heading where it knows it better.

Nothing here reads ground truth. This is the only module that knows the paper's segment logic.
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass

import cv2
import numpy as np

from vcrn.core.camera import StereoCamera, ground_footprint
from vcrn.core.geometry import average_transforms, inv_T, transform_points
from vcrn.core.pose_fusion import fuse_poses, isotropic_covariance, world_covariance
from vcrn.datasets.base import StereoFrame
from vcrn.datasets.nav import NavFixes
from vcrn.datasets.sps import SpsModel
from vcrn.navigation.config import Config
from vcrn.navigation.kinds import EventKind, PointKind, RunKind
from vcrn.network.points import FilmingParameters, FrameFeatures, PointSummary, ReferencePoint, Run
from vcrn.network.store import NetworkStore
from vcrn.odometry.frontend import StereoFeatures
from vcrn.odometry.stereo_odometry import StereoOdometry
from vcrn.recognition.recognizer import recognize
from vcrn.referencing.registration import register


@dataclass
class PositionEstimate:
    """One position: its pose in WCS2 and, once known, in WCS1 and the SPS frame."""

    index: int
    timestamp: float
    T_w2_cam: np.ndarray
    T_w1_cam: np.ndarray | None
    T_sps_cam: np.ndarray | None
    sigma_w1_m: float | None
    sigma_sps_m: float | None
    vo_status: str
    vo_ms: float


@dataclass
class Anchor:
    """Where the current chain starts: a pose known at position ``index`` with its sigma."""

    index: int
    T: np.ndarray  # the pose at ``index`` in the target frame (WCS1 or SPS)
    T_w2_cam: np.ndarray  # the VO pose at ``index``, to chain the motion since
    sigma_m: float
    distance_m: float  # distance flown at ``index``
    sigma_rotation_rad: float = 0.0

    def pose(self, T_w2_cam: np.ndarray) -> np.ndarray:
        """The current pose in the target frame: anchor pose times the VO motion since."""
        return self.T @ inv_T(self.T_w2_cam) @ T_w2_cam


class Navigator:
    """Runs one survey or inspection run against a network store."""

    def __init__(
        self,
        store: NetworkStore,
        camera: StereoCamera,
        sps_model: SpsModel | None,
        run_name: str,
        kind: str,
        nav: NavFixes | None = None,
        config: Config | None = None,
    ) -> None:
        self.store = store
        self.camera = camera
        self.sps = sps_model
        self.kind = kind
        self.nav = nav
        config = config or Config()
        self.config = config.navigator
        self.registration = config.registration
        self.recognition = config.recognition
        self.vo = StereoOdometry(camera, config.odometry)
        self.run = store.get_run(store.add_run(Run(run_name, kind)))
        self.events: list[dict] = []
        self.estimates: list[PositionEstimate] = []
        self.distance = 0.0
        self.w1: Anchor | None = Anchor(0, np.eye(4), np.eye(4), 0.0, 0.0) if kind == RunKind.SURVEY else None
        self.sps_anchor: Anchor | None = None
        self.sps_pairs: list[tuple[np.ndarray, np.ndarray]] = []
        self.T_sps_w1: np.ndarray | None = None
        self.last_pr1_position: np.ndarray | None = None
        self.fix: int | None = None
        self._points: dict[int, ReferencePoint] = {}
        self._summary_cache: dict[int, PointSummary] = {}
        self.survey_start: ReferencePoint | None = None if kind == RunKind.SURVEY else self._survey_start()

    # ----------------------------------------------------------------- per position
    def process(self, frame: StereoFrame) -> PositionEstimate:
        """Figure 5 for one position: VO, then referencing, recognition and point formation."""
        step = self.vo.process(frame.index, frame.timestamp, frame.left, frame.right)
        if self.estimates:
            self.distance += float(np.linalg.norm(step.T_prev_cur[:3, 3]))
        k = len(self.estimates)
        T_w2 = step.T_w_cam
        features = _frame_features(step.features)
        # the coarse-navigation fix of this position (index into self.nav), and its position
        self.fix = self.nav.index_at(frame.timestamp) if self.nav is not None else None
        rough = None if self.fix is None else self.nav.position[self.fix].copy()
        if self.kind == RunKind.INSPECTION:
            if k == 0:
                self._start_link(k, frame, T_w2, features, rough)
            elif k % self.config.reference_every == 0:
                self._reference(k, frame, T_w2, features, rough)
        if k % self.config.recognition_every == 0 and self.sps is not None:
            self._recognise(k, frame, T_w2, features, rough)
        self._form_pr1(k, frame, T_w2, features, rough)
        estimate = self._estimate(k, frame, T_w2, step.status, step.time_ms)
        self.estimates.append(estimate)
        return estimate

    def _estimate(self, k, frame, T_w2, status, ms) -> PositionEstimate:
        T_w1, sigma_w1 = self._w1_pose(T_w2)
        T_sps, sigma_sps = self._sps_pose(T_w2, T_w1, sigma_w1)
        if T_sps is not None and self.sps_anchor is not None and T_w1 is not None:
            self.sps_pairs.append((T_w1, self.sps_anchor.pose(T_w2)))
            if len(self.sps_pairs) >= self.config.sps_fit_min_positions:
                self.T_sps_w1 = average_transforms([Ts @ inv_T(Tw) for Tw, Ts in self.sps_pairs])
        return PositionEstimate(k, frame.timestamp, T_w2, T_w1, T_sps, sigma_w1, sigma_sps, status, ms)

    def _sigma(self, anchor: Anchor) -> float:
        return anchor.sigma_m + self.config.drift_per_m * (self.distance - anchor.distance_m)

    def _sigma_rotation(self, anchor: Anchor) -> float:
        rate = np.radians(self.config.rotation_drift_deg_per_m)
        return anchor.sigma_rotation_rad + rate * (self.distance - anchor.distance_m)

    def _point_sigma_rotation(self, pr: ReferencePoint) -> float:
        """A stored point's orientation sigma, by the drift model that gave its position sigma."""
        c = self.config
        return np.radians(c.rotation_drift_deg_per_m) * pr.sigma_m / c.drift_per_m

    def _reference_sigma_rotation(self, pr: ReferencePoint, result) -> float:
        return self._point_sigma_rotation(pr) + np.radians(result.sigma_rotation_deg)

    def _w1_pose(self, T_w2: np.ndarray) -> tuple[np.ndarray | None, float | None]:
        if self.w1 is None:
            return None, None
        return self.w1.pose(T_w2), self._sigma(self.w1)

    def _sps_pose(self, T_w2, T_w1, sigma_w1) -> tuple[np.ndarray | None, float | None]:
        """Approach 2 (last object reference + VO) or approach 1 (``T_sps_w1``), whichever has the
        smaller predicted error."""
        options = []
        if self.sps_anchor is not None:
            options.append((self._sigma(self.sps_anchor), self.sps_anchor.pose(T_w2)))
        if self.T_sps_w1 is not None and T_w1 is not None:
            fit_sigma = self.sps_anchor.sigma_m if self.sps_anchor is not None else 0.0
            options.append((sigma_w1 + fit_sigma, self.T_sps_w1 @ T_w1))
        if not options:
            return None, None
        sigma, T = min(options, key=lambda o: o[0])
        return T, sigma

    # ----------------------------------------------------------------- WCS1 link and PR1s
    def _survey_start(self) -> ReferencePoint | None:
        survey = [r for r in self.store.runs() if r.kind == RunKind.SURVEY]
        if not survey:
            return None
        ids = self.store.reference_point_ids(run_id=survey[0].id, kind=PointKind.PR1)
        return self.store.get_reference_point(ids[0]) if ids else None

    def _start_link(self, k, frame, T_w2, features, rough) -> None:
        """Eq. 1: a start near the survey start is linked by matching the two start pairs."""
        pr = self.survey_start
        if pr is None or features is None:
            return
        if rough is not None and pr.rough_position is not None:
            gap = float(np.linalg.norm(rough[:2] - pr.rough_position[:2]))
            if gap > self.config.near_start_m:
                self._event(
                    k, frame, EventKind.START_LINK, pr, False, f"far start ({gap:.1f} m by coarse navigation)"
                )
                return
        result = register(features, pr.features, self.camera, config=self.registration)
        if result.accepted:
            T_w1_w2 = pr.T_w1_pr @ result.T_ref_cur @ inv_T(T_w2)
            sigma_rotation = self._reference_sigma_rotation(pr, result)
            self._link(T_w1_w2, "start-pair", k, pr, T_w2, result.sigma_position_m, sigma_rotation)
        self._event(k, frame, EventKind.START_LINK, pr, result.accepted, result.reason, result)

    def _link(self, T_w1_w2, method: str, k: int, pr: ReferencePoint, T_w2, sigma_m, sigma_rotation) -> None:
        self.w1 = Anchor(k, T_w1_w2 @ T_w2, T_w2, pr.sigma_m + sigma_m, self.distance, sigma_rotation)
        self.store.update_run_link(self.run.id, T_w1_w2, method, position_index=k, point_id=pr.id)

    def _reference(self, k, frame, T_w2, features, rough) -> None:
        """Find the points the vehicle may be near, check footprints, register, apply."""
        if features is None:
            return
        c = self.config
        kinds = (PointKind.PR1, PointKind.PR2)
        if c.only_gainful_references:
            current = {kind: self._current_sigma(kind, T_w2) for kind in kinds}
        else:
            current = dict.fromkeys(kinds, np.inf)
        if all(v < c.reference_min_sigma_m for v in current.values()):
            return
        for candidate in self._candidates(k, T_w2, features, rough):
            kind = candidate.kind
            if (
                current[kind] < c.reference_min_sigma_m
                or candidate.sigma_m + c.reference_sigma_m >= current[kind]
            ):
                continue  # it could not lower the predicted error enough to be worth its cost
            pr = self._loaded(candidate.id)
            prior = None
            if self.w1 is not None:
                prior = inv_T(pr.T_w1_pr) @ self.w1.pose(T_w2)
            result = register(features, pr.features, self.camera, prior, self.registration)
            sigma = max(result.sigma_position_m, c.reference_sigma_m)
            if result.accepted and pr.sigma_m + sigma >= current[kind]:
                no_gain = "would not lower the predicted error"
                result = dataclasses.replace(result, accepted=False, reason=no_gain)
            if result.accepted:
                before = self._w1_pose(T_w2)[0]
                T_w1_cur = pr.T_w1_pr @ result.T_ref_cur
                if self.w1 is None:
                    sigma_rotation = self._reference_sigma_rotation(pr, result)
                    self._link(T_w1_cur @ inv_T(T_w2), "reference-point", k, pr, T_w2, sigma, sigma_rotation)
                elif kind == PointKind.PR1:
                    T_w1_cur, sigma_rotation = self._fused(T_w2, T_w1_cur, pr, result)
                    self.w1 = Anchor(k, T_w1_cur, T_w2, pr.sigma_m + sigma, self.distance, sigma_rotation)
                if kind == PointKind.PR2 and self.sps is not None:
                    # eq. 3-5: into the object frame with the stored T_obj_pr, then the SPS frame
                    T_sps_cur = self.sps.get(pr.object_id).T @ pr.T_obj_pr @ result.T_ref_cur
                    self.sps_anchor = Anchor(k, T_sps_cur, T_w2, 2 * sigma, self.distance)
                self._event(k, frame, kind, pr, True, result.reason, result, before, T_w1_cur)
                return
            self._event(k, frame, kind, pr, False, result.reason, result)

    def _fused(self, T_w2, T_w1_ref: np.ndarray, pr: ReferencePoint, result) -> tuple[np.ndarray, float]:
        """The chain's pose and a PR1 reference's (``T_w1_ref``), fused by covariance; with the fused
        orientation sigma (the position keeps the reference's predicted sigma). The reference
        adds to the registration's covariance its point's own and the floor every registration
        gets (``reference_sigma_m``)."""
        chain = isotropic_covariance(self._sigma(self.w1), self._sigma_rotation(self.w1))
        measured = world_covariance(pr.T_w1_pr, result.T_ref_cur, result.covariance)
        own = np.hypot(pr.sigma_m, self.config.reference_sigma_m)
        measured += isotropic_covariance(own, self._point_sigma_rotation(pr))
        T, cov = fuse_poses(self.w1.pose(T_w2), chain, T_w1_ref, measured)
        return T, float(np.sqrt(np.linalg.eigvalsh(cov[3:, 3:])[-1]))

    def _loaded(self, point_id: int) -> ReferencePoint:
        """A stored point, read once per run (stored points never change; runs revisit them)."""
        if point_id not in self._points:
            self._points[point_id] = self.store.get_reference_point(point_id)
        return self._points[point_id]

    def _current_sigma(self, kind: str, T_w2: np.ndarray) -> float:
        """The predicted error a PR1 (WCS1) or PR2 (SPS frame) reference would replace; infinite
        before the link to WCS1, which any reference makes."""
        if self.w1 is None:
            return np.inf
        T_w1, sigma_w1 = self._w1_pose(T_w2)
        if kind == PointKind.PR1 or self.sps is None:
            return sigma_w1
        sigma_sps = self._sps_pose(T_w2, T_w1, sigma_w1)[1]
        return np.inf if sigma_sps is None else sigma_sps

    def _candidates(self, k, T_w2, features, rough) -> list[PointSummary]:
        """The stored points worth a registration here, best first: box query on the index,
        summaries (no payload), footprint overlap on each point's ground plane, ranking."""
        c = self.config
        if self.w1 is not None:
            p = self.w1.pose(T_w2)[:3, 3]
            half = c.neighbourhood_m + 3 * self._sigma(self.w1)
            ids = self.store.query_w1_box(
                p[0] - half, p[0] + half, p[1] - half, p[1] + half, p[2] - half, p[2] + half
            )
        elif rough is not None:
            half = c.neighbourhood_m + 3 * float(self.nav.sigma_xy[self.fix])
            ids = self.store.query_rough_box(
                rough[0] - half, rough[0] + half, rough[1] - half, rough[1] + half
            )
        else:
            ids = self.store.reference_point_ids()
        points = [
            pr
            for pr in self._summaries(ids)
            if not (pr.run_id == self.run.id and k - pr.position_index < c.own_point_min_age)
        ]
        if not points:
            return []
        if self.w1 is not None:
            points_w1 = transform_points(self.w1.pose(T_w2), features.points_cam)
            # the footprint's outline once (top view); each point's ground plane is near level
            outline_w1 = points_w1[
                cv2.convexHull(points_w1[:, :2].astype(np.float32), returnPoints=False)[:, 0]
            ]
            overlap = footprint_overlaps(outline_w1, points)
            order = sorted(
                (i for i in range(len(points)) if overlap[i] >= c.min_footprint_overlap),
                key=lambda i: (-overlap[i], points[i].position_index),
            )
            points = [points[i] for i in order]
        elif rough is not None:
            points.sort(
                key=lambda pr: (
                    np.inf if pr.rough_position is None else np.linalg.norm(pr.rough_position - rough)
                )
            )
        return points[: c.max_candidates]

    def _summaries(self, ids: list[int]) -> list[PointSummary]:
        """Point summaries, each read once per run (stored points never change)."""
        missing = [i for i in ids if i not in self._summary_cache]
        for summary in self.store.point_summaries(missing):
            self._summary_cache[summary.id] = summary
        return [self._summary_cache[i] for i in ids]

    def _form_pr1(self, k, frame, T_w2, features, rough) -> None:
        """Survey: on the initial segment; later runs: wherever the predicted error is small."""
        c = self.config
        if self.w1 is None or features is None:
            return
        sigma = self._sigma(self.w1)
        if self.kind == RunKind.SURVEY:
            if self.distance > c.survey_pr1_distance_m:
                return
        elif sigma > c.inspection_pr1_max_sigma_m:
            return
        T_w1 = self.w1.pose(T_w2)
        p = T_w1[:3, 3]
        if (
            self.last_pr1_position is not None
            and np.linalg.norm(p - self.last_pr1_position) < c.pr1_spacing_m
        ):
            return
        if self.kind != RunKind.SURVEY:
            s = c.pr1_spacing_m
            if self.store.query_w1_box(
                p[0] - s, p[0] + s, p[1] - s, p[1] + s, p[2] - s, p[2] + s, kind=PointKind.PR1
            ):
                return
        point = self._point(PointKind.PR1, k, frame, T_w1, sigma, features, rough)
        if point is not None:
            self.store.add_reference_point(point)
            self.last_pr1_position = p

    # ----------------------------------------------------------------- objects
    def _recognise(self, k, frame, T_w2, features, rough) -> None:
        """Direct recognition (paper position 51): move into the object and SPS frames; store a
        new PR2 once the run is linked to WCS1."""
        start, start_cpu = time.perf_counter(), time.thread_time()
        result = recognize(frame, self.camera, self.sps, params=self.recognition)
        cost = (time.perf_counter() - start) * 1000.0
        cpu = (time.thread_time() - start_cpu) * 1000.0
        event = {"kind": EventKind.RECOGNITION, "accepted": bool(result.recognized), "reason": result.reason}
        if result.recognized:
            obj = self.sps.get(result.object_id)
            T_sps_cur = obj.T @ result.T_obj_cam
            sigma = max(result.sigma_position_m, self.config.reference_sigma_m)
            self.sps_anchor = Anchor(k, T_sps_cur, T_w2, sigma, self.distance)
            event.update(id=result.object_id, matched=int(result.matched), T_after=T_sps_cur.tolist())
            if self.w1 is not None and features is not None:
                T_w1 = self.w1.pose(T_w2)
                point = self._point(
                    PointKind.PR2, k, frame, T_w1, self._sigma(self.w1), features, rough, result
                )
                if point is not None:
                    self.store.add_reference_point(point)
        self._log(k, frame, event, cost, cpu)

    # ----------------------------------------------------------------- helpers
    def _point(self, kind, k, frame, T_w1, sigma, features, rough, recognition=None) -> ReferencePoint | None:
        footprint = ground_footprint(transform_points(T_w1, features.points_cam))
        features = features.thinned(self.config.point_max_features)
        if footprint is None:
            return None
        T_w1_plane, xy = footprint
        altitude = None if self.fix is None else float(self.nav.altitude[self.fix])
        filming = FilmingParameters(self.camera, altitude, T_w1_plane, xy)
        extra = {}
        if recognition is not None:
            extra = {"object_id": recognition.object_id, "T_obj_pr": recognition.T_obj_cam}
        return ReferencePoint(
            kind, self.run.id, k, frame.timestamp, T_w1, sigma, rough, filming, features, **extra
        )

    def _event(self, k, frame, kind, pr, accepted, reason, result=None, before=None, after=None) -> None:
        event = {"kind": kind, "id": pr.id, "accepted": bool(accepted), "reason": reason}
        if result is not None:
            event.update(
                inliers=int(result.inliers),
                residual=float(result.rms_m),
                sigma=float(result.sigma_position_m),
                sigma_rotation_deg=float(result.sigma_rotation_deg),
            )
        if before is not None:
            event["T_before"] = before.tolist()
        if after is not None:
            event["T_after"] = after.tolist()
        if result is None:
            self._log(k, frame, event, 0.0, 0.0)
        else:
            self._log(k, frame, event, result.cost_ms, result.cpu_ms)

    def _log(self, k, frame, event: dict, cost_ms: float, cpu_ms: float) -> None:
        """One event with its cost: wall clock and this thread's CPU time, ms."""
        self.events.append(
            {
                "position": k,
                "timestamp": frame.timestamp,
                **event,
                "cost_ms": round(cost_ms, 3),
                "cpu_ms": round(cpu_ms, 3),
            }
        )


def _frame_features(feats: StereoFeatures) -> FrameFeatures | None:
    ok = feats.has_depth
    if ok.sum() < 3:
        return None
    return FrameFeatures(feats.keypoints[ok], feats.descriptors[ok], feats.points_cam[ok])


def footprint_overlaps(outline_w1: np.ndarray, points: list[PointSummary]) -> np.ndarray:
    """Overlap of a footprint outline (WCS1 points, (H, 3)) with each point's footprint, both on
    that point's ground plane: intersection area / the smaller area (0 for a degenerate outline).
    Both are convex, so OpenCV's convex-convex intersection does it in microseconds."""
    T_w1_plane = np.stack([pr.T_w1_plane for pr in points])
    offsets = outline_w1[None, :, :] - T_w1_plane[:, None, :3, 3]
    xy = np.einsum("nji,nhj->nhi", T_w1_plane[:, :3, :2], offsets)  # R^T (p - t), first two rows
    overlap = np.zeros(len(points))
    for i, (mine_xy, pr) in enumerate(zip(xy.astype(np.float32), points, strict=True)):
        mine = cv2.convexHull(mine_xy)[:, 0]
        smaller = min(cv2.contourArea(mine), cv2.contourArea(pr.footprint_hull))
        if smaller > 0:
            overlap[i] = cv2.intersectConvexConvex(mine, pr.footprint_hull)[0] / smaller
    return overlap
