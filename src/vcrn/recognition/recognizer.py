"""Recognition of SPS objects in one stereo pair by structural coherence (type-2 referencing).

Paper section 3.1.2: Harris corners -> 3D cloud in the camera frame -> the subset whose relative
positions agree with an object's 3D feature-point model -> the rigid transform camera <-> object.
The steps, each a small function below:

1. :func:`vcrn.recognition.corners.stereo_cloud` gives the cloud; :func:`fit_seabed_plane` (RANSAC) finds the
   seabed, which holds almost all corners of a textured floor; only points standing more than
   ``min_height`` above it are kept and refined to ``cornerSubPix`` accuracy.
2. Candidate correspondences scene point <-> model point from local invariants that survive
   clutter and occlusion: height above the seabed vs height above the object's base, and a 2D
   signature of each point's neighbours (horizontal distance, signed height difference) counted
   against the model's (a hashed histogram, so the whole step is two array operations).
3. A consistency graph: two correspondences are compatible when their 3D distances (and height
   differences) agree within a tolerance from the stereo depth noise, taken along the viewing
   rays (a stereo point is uncertain almost only along its ray); the largest mutually consistent
   set is a maximum clique (igraph), searched only on the k-core that a greedy clique's size
   allows and capped in size, so the search stays bounded.
4. Umeyama on the clique, then inliers under that pose and a Gauss-Newton refinement of the stereo
   reprojection error (left u, v and right u), which uses the precise image directions instead of
   the noisy depths; Tukey weights with shrinking gates, so that a corner a few pixels off its
   model point (a detail's silhouette, a neighbouring corner) has no say in the pose.
5. Acceptance, every threshold explicit in :class:`RecognitionParams`: matched count,
   reprojection RMS, fraction of the model points in view that were found; the pose's predicted
   uncertainty from the Hessian of the refinement (few points, points at one height or along one
   line, a small spread: too uncertain for the centimetre targets); a leave-one-out test (no
   single corner may carry the pose); and an ambiguity test: no other clique's pose, and no
   clique among the correspondences the accepted pose does not explain, may land elsewhere with
   about as much support, otherwise two poses fit about equally (a symmetry) and nothing is
   accepted. A wrong recognition is far worse than none.

Assumption behind the pruning (never behind acceptance): objects stand on a roughly flat seabed
and their frame's origin lies at seabed level (as in the simulator's models), so a model point's
height along SPS up matches the scene point's height above the fitted seabed plane within
``base_height_tolerance``. A violated assumption costs recall, not correctness: the clique test
and the pose verification use plain 3D geometry.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from functools import lru_cache
from typing import Protocol

import cv2
import igraph
import numpy as np
from scipy import sparse

from vcrn.core.camera import StereoCamera
from vcrn.core.geometry import inv_T, make_T, rotation_angle_deg, transform_points, umeyama
from vcrn.core.image import to_gray
from vcrn.datasets.sps import SpsModel, SpsObject
from vcrn.errors import InputError
from vcrn.params import Count, Fraction, NonNegative, NonNegativeInt, Positive, Tilt
from vcrn.recognition.corners import CornerParams, StereoCloud, refine_cloud, stereo_cloud


class RecognitionInputError(InputError):
    """A recognition request that cannot be served (unknown object id, unusable images)."""


class StereoFrameLike(Protocol):
    """Anything with a left and a right image (RGB or grayscale arrays)."""

    left: np.ndarray
    right: np.ndarray


@dataclass(frozen=True)
class RecognitionParams:
    """Thresholds of the matcher; every acceptance threshold is explicit here."""

    corners: CornerParams = field(default_factory=CornerParams)  # corner front end: Harris corners in stereo
    plane_inlier: NonNegative = 0.05  # seabed plane inlier distance (m), plus twice the depth sigma
    plane_iterations: Count = 150  # RANSAC samples of the seabed plane
    plane_scored_points: Count = 400  # points each seabed plane hypothesis is scored on
    min_height: NonNegative = 0.15  # m above the seabed plane for a scene point to be a candidate
    max_scene_points: Count = 300  # highest points kept when more stand above the plane
    base_height_tolerance: NonNegative = 0.25  # m: height above seabed vs model height above its base
    max_tilt_deg: Tilt = 6.0  # seabed slope / object tilt (deg) allowed in the height invariants
    distance_sigmas: NonNegative = 3.0  # pair-distance tolerance in depth sigmas
    model_tolerance: NonNegative = 0.03  # m, how well model points and image corners agree
    signature_bin: Positive = 0.04  # m, bin of the (distance, height difference) signature
    signature_tolerance: NonNegative = 0.1  # m, how far a scene pair may sit from a model pair
    candidates_per_point: Count = 8  # model points kept as candidates per scene point
    max_graph_nodes: Count = 600  # candidate correspondences in the consistency graph, at most
    max_clique_nodes: Count = 200  # nodes of the graph searched for maximum cliques, at most
    max_cliques_tried: Count = 3  # largest cliques fitted with a pose, at most
    inlier_px: Positive = 1.2  # final reprojection gate (px) for inliers under a pose
    tukey_px: NonNegative = 2.0  # smallest Tukey scale of the robust pose refinement, px
    pose_sigma_px: Positive = 0.5  # image noise per coordinate assumed for the predicted pose sigma
    max_sigma_position: Positive = 0.05  # m: predicted sigma of the camera position, object frame
    max_sigma_rotation_deg: Positive = 0.7  # deg: predicted sigma of the rotation, at most
    max_leave_out_shift: Positive = 0.04  # m: pose change when any one point is left out
    max_leave_out_shift_deg: Positive = 0.5  # deg: rotation change when any one point is left out
    min_matched: Count = 6  # model points a recognition must match
    max_rms_px: Positive = 1.0  # largest stereo reprojection RMS of the matched points, px
    min_found_fraction: Fraction = 0.3  # share of the model points in view that must be found
    max_ambiguity: Fraction = 0.85  # points explained by the best rival pose / matched
    rival_distance: Positive = 0.05  # m: a pose this far from the best one is a rival
    rival_angle_deg: Positive = 2.0  # deg: a pose turned this far from the best one is a rival
    min_lead_over_rival: NonNegativeInt = 3  # the accepted pose explains at least this many more points


@dataclass(frozen=True)
class RecognitionResult:
    """Outcome of one attempt; ``recognized`` False comes with a ``reason``."""

    recognized: bool
    reason: str
    object_id: str | None = None
    T_obj_cam: np.ndarray | None = None
    matched: int = 0
    residual_rms_px: float = float("nan")  # stereo reprojection RMS of the matched points
    residual_rms_m: float = float("nan")  # 3D distance RMS scene point <-> model point
    confidence: float = 0.0
    ambiguity: float = 0.0  # size of the best alternative consistent set / matched
    found_fraction: float = 0.0
    sigma_position_m: float = float("inf")  # predicted from the matched points' geometry
    sigma_rotation_deg: float = float("inf")
    max_leave_out_shift_m: float = float("inf")  # largest pose change when one point is left out
    max_leave_out_shift_deg: float = float("inf")
    matched_model_indices: np.ndarray = field(default_factory=lambda: np.zeros(0, int))
    scene_points: int = 0

    @property
    def position_obj(self) -> np.ndarray | None:
        """Camera position in the object frame."""
        return None if self.T_obj_cam is None else self.T_obj_cam[:3, 3].copy()


@dataclass(frozen=True)
class SceneCloud:
    """The pruned and refined cloud the matcher works on, with heights above the seabed."""

    cloud: StereoCloud
    height: np.ndarray  # (N,) m above the seabed plane (toward the camera)
    up_cam: np.ndarray  # (3,) seabed normal in the camera frame, pointing away from the floor


@dataclass(frozen=True)
class _ModelGeometry:
    """An object's feature points with what the matcher precomputes from them once."""

    points: np.ndarray  # (M, 3) object frame
    height: np.ndarray  # (M,) above the object frame's origin (the seabed) along SPS up
    up_obj: np.ndarray  # (3,) SPS up in the object frame
    distance: np.ndarray  # (M, M) float32 pairwise distances
    dh: np.ndarray  # (M, M) float32 height differences (b minus a)
    signature: np.ndarray  # (bins, M) float32 0/1: (rho, dh) bins a scene neighbour may fall into
    rho_max: float
    dh_lim: float
    n_dh: int


def recognize(
    stereo_frame: StereoFrameLike,
    camera: StereoCamera,
    sps_model: SpsModel,
    objects: Sequence[str] | None = None,
    params: RecognitionParams | None = None,
) -> RecognitionResult:
    """Find one of ``objects`` (default: all of the model) in a stereo pair; return the best."""
    params = params or RecognitionParams()
    candidates = _select_objects(sps_model, objects)
    left = np.asarray(stereo_frame.left)
    right = np.asarray(stereo_frame.right)
    if left.size == 0 or right.size == 0:
        return RecognitionResult(False, "empty image")
    if left.shape[:2] != right.shape[:2]:
        raise RecognitionInputError(
            f"left and right images differ in size: {left.shape[:2]} vs {right.shape[:2]}"
        )
    if left.shape[:2] != (camera.height, camera.width):
        raise RecognitionInputError(
            f"images are {left.shape[1]}x{left.shape[0]} but the camera is {camera.width}x{camera.height}"
        )
    scene = build_scene_cloud(left, right, camera, params)
    if scene is None:
        return RecognitionResult(False, "no seabed plane or too few corners")
    return recognize_in_cloud(scene, camera, candidates, params)


def _select_objects(sps_model: SpsModel, objects: Sequence[str] | None) -> list[SpsObject]:
    if objects is None:
        return list(sps_model.objects)
    if isinstance(objects, str):
        objects = [objects]
    chosen = []
    for object_id in objects:
        try:
            chosen.append(sps_model.get(object_id))
        except KeyError as exc:
            raise RecognitionInputError(str(exc.args[0])) from exc
    if not chosen:
        raise RecognitionInputError("no SPS object asked for: the list of object ids is empty")
    return chosen


def fit_seabed_plane(
    cloud: StereoCloud, params: RecognitionParams, seed: int = 0
) -> tuple[np.ndarray, float] | None:
    """RANSAC plane ``n . p + c = 0`` through the cloud, ``n`` pointing toward the camera.

    Returns ``(n, c)`` or None when fewer than 20 points support a plane.
    """
    points = cloud.points_cam
    if len(points) < 20:
        return None
    rng = np.random.default_rng(seed)
    gate = params.plane_inlier + 2.0 * cloud.depth_sigma
    samples = rng.integers(0, len(points), size=(params.plane_iterations, 3))
    a, b, c = points[samples[:, 0]], points[samples[:, 1]], points[samples[:, 2]]
    normals = np.cross(b - a, c - a)
    norms = np.linalg.norm(normals, axis=1)
    good = norms > 1e-9
    if not np.any(good):
        return None
    normals = normals[good] / norms[good, None]
    offsets = -np.einsum("ij,ij->i", normals, a[good])
    # hypotheses are scored on a fixed-size sample of the cloud, the winner on all of it
    scored = rng.choice(len(points), size=min(len(points), params.plane_scored_points), replace=False)
    distances = np.abs(points[scored] @ normals.T + offsets)  # (S, iterations)
    support = (distances < gate[scored, None]).sum(axis=0)
    best = int(np.argmax(support))
    inliers = np.abs(points @ normals[best] + offsets[best]) < gate
    if inliers.sum() < 20:
        return None
    centroid = points[inliers].mean(axis=0)
    _, _, vt = np.linalg.svd(points[inliers] - centroid, full_matrices=False)
    normal = vt[2]
    if normal @ (-centroid) < 0:  # the camera (origin) lies on the positive side
        normal = -normal
    return normal, float(-normal @ centroid)


def build_scene_cloud(
    left: np.ndarray, right: np.ndarray, camera: StereoCamera, params: RecognitionParams
) -> SceneCloud | None:
    """Corners -> cloud -> seabed plane -> points standing above it, refined to sub-pixel."""
    gray_left, gray_right = to_gray(left), to_gray(right)
    cloud = stereo_cloud(gray_left, gray_right, camera, params.corners)
    plane = fit_seabed_plane(cloud, params)
    if plane is None:
        return None
    normal, offset = plane
    height = cloud.points_cam @ normal + offset
    above = np.nonzero(height > params.min_height * 0.7)[0]
    if len(above) > params.max_scene_points:
        above = above[np.argsort(-height[above])[: params.max_scene_points]]
    refined = refine_cloud(cloud.subset(above), gray_left, gray_right, camera, params.corners)
    height = refined.points_cam @ normal + offset
    keep = height > params.min_height
    return SceneCloud(refined.subset(keep), height[keep], normal)


def _model_geometry(obj: SpsObject, params: RecognitionParams) -> _ModelGeometry:
    return _cached_model_geometry(
        obj.points.tobytes(),
        obj.T[:3, :3].T[:, 2].tobytes(),
        params.signature_bin,
        params.signature_tolerance,
        params.max_tilt_deg,
    )


@lru_cache(maxsize=128)
def _cached_model_geometry(
    points_bytes: bytes, up_bytes: bytes, w: float, tol: float, tilt_deg: float
) -> _ModelGeometry:
    """Heights, pair invariants and the hashed (rho, dh) signature of a model (cached)."""
    points = np.frombuffer(points_bytes).reshape(-1, 3)
    up_obj = np.frombuffer(up_bytes)
    m = len(points)
    distance, rho, dh = _pair_invariants(points, up_obj)
    tilt = np.tan(np.radians(tilt_deg))
    rho_max = float(rho.max()) + 0.2
    dh_lim = float(np.abs(dh).max()) + 0.2
    n_rho = int(np.ceil(rho_max / w)) + 1
    n_dh = int(np.ceil(2 * dh_lim / w)) + 1
    signature = np.zeros((n_rho * n_dh, m), bool)
    ia, ib = np.nonzero(~np.eye(m, dtype=bool))
    r_bin = np.rint(rho[ia, ib] / w).astype(int)
    h_bin = np.rint((dh[ia, ib] + dh_lim) / w).astype(int)
    reach_rho = int(np.ceil(tol / w))
    reach_h = np.ceil((tol + tilt * rho[ia, ib]) / w).astype(int)
    for dr in range(-reach_rho, reach_rho + 1):
        rr = r_bin + dr
        for dz in range(-int(reach_h.max()), int(reach_h.max()) + 1):
            hh = h_bin + dz
            ok = (abs(dz) <= reach_h) & (rr >= 0) & (rr < n_rho) & (hh >= 0) & (hh < n_dh)
            signature[rr[ok] * n_dh + hh[ok], ia[ok]] = True
    return _ModelGeometry(
        points=points,
        height=points @ up_obj,
        up_obj=up_obj,
        distance=distance.astype(np.float32),
        dh=dh.astype(np.float32),
        signature=signature.astype(np.float32),
        rho_max=rho_max,
        dh_lim=dh_lim,
        n_dh=n_dh,
    )


def recognize_in_cloud(
    scene: SceneCloud,
    camera: StereoCamera,
    objects: Sequence[SpsObject],
    params: RecognitionParams | None = None,
) -> RecognitionResult:
    """Match every object against the scene cloud; the accepted one with most matches wins."""
    params = params or RecognitionParams()
    results = [_match_object(scene, camera, obj, params) for obj in objects]
    accepted = [r for r in results if r.recognized]
    if accepted:
        return max(accepted, key=lambda r: (r.matched, r.confidence))
    best = max(results, key=lambda r: r.matched)
    reasons = "; ".join(f"{o.id}: {r.reason}" for o, r in zip(objects, results, strict=True))
    return RecognitionResult(
        False,
        reasons,
        object_id=None,
        matched=best.matched,
        ambiguity=best.ambiguity,
        scene_points=len(scene.cloud),
    )


def _pair_invariants(points: np.ndarray, up: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Pairwise distance, horizontal distance and signed height difference (j minus i)."""
    diff = points[None, :, :] - points[:, None, :]
    distance = np.linalg.norm(diff, axis=2)
    dh = diff @ up
    rho = np.sqrt(np.maximum(distance**2 - dh**2, 0.0))
    return distance, rho, dh


def _candidates(
    scene: SceneCloud, model: _ModelGeometry, params: RecognitionParams
) -> tuple[np.ndarray, np.ndarray]:
    """Candidate correspondences (scene index, model index) ranked by signature support.

    Support of (i, a): how many scene neighbours j of i sit at a (horizontal distance, height
    difference) that some model neighbour b of a has; a true correspondence is supported by every
    visible model point, clutter only by chance. Heights above the seabed must agree too.
    """
    n = len(scene.cloud)
    _, rho_s, dh_s = _pair_invariants(scene.cloud.points_cam, scene.up_cam)
    w = params.signature_bin
    si, sj = np.nonzero((rho_s < model.rho_max) & (np.abs(dh_s) < model.dh_lim))
    off_diagonal = si != sj
    si, sj = si[off_diagonal], sj[off_diagonal]
    bins = np.rint(rho_s[si, sj] / w).astype(int) * model.n_dh
    bins += np.rint((dh_s[si, sj] + model.dh_lim) / w).astype(int)
    counts = sparse.csr_matrix((np.ones(len(si), np.float32), (si, bins)), shape=(n, len(model.signature)))
    support = np.rint(counts @ model.signature).astype(np.int32)
    height_ok = np.abs(scene.height[:, None] - model.height[None, :]) <= params.base_height_tolerance
    support[~height_ok] = 0
    keep = support >= params.min_matched - 1
    # per scene point only its best few model points
    k = min(params.candidates_per_point, len(model.points))
    rank = np.argsort(-support, axis=1, kind="stable")[:, :k]
    top = np.zeros_like(keep)
    np.put_along_axis(top, rank, True, axis=1)
    ci, ca = np.nonzero(keep & top)
    if len(ci) > params.max_graph_nodes:
        order = np.argsort(-support[ci, ca], kind="stable")[: params.max_graph_nodes]
        ci, ca = ci[order], ca[order]
    return ci, ca


def _consistency_graph(
    scene: SceneCloud,
    model: _ModelGeometry,
    ci: np.ndarray,
    ca: np.ndarray,
    params: RecognitionParams,
) -> np.ndarray:
    """Boolean adjacency of candidate correspondences with mutually consistent geometry.

    A stereo point is uncertain almost only along its viewing ray, so a pair distance is only as
    uncertain as the rays' components along the pair: ``sigma_d^2 = sum_k (e . r_k)^2 sigma_k^2``
    (``e`` the pair direction, ``r_k`` the unit rays). Horizontal pairs seen from above get a
    tight tolerance, which keeps the graph sparse over a cluttered seabed. Height differences,
    measured along the rays, keep the full depth sigma.
    """
    points = scene.cloud.points_cam.astype(np.float32)
    diff = points[None, :, :] - points[:, None, :]
    d_scene = np.linalg.norm(diff, axis=2)
    h_scene = diff @ scene.up_cam.astype(np.float32)
    ray = points / np.linalg.norm(points, axis=1, keepdims=True)
    sigma_ray = (scene.cloud.depth_sigma / ray[:, 2]).astype(np.float32)  # along the ray, m
    along_i = np.einsum("ijc,ic->ij", diff, ray)
    along_j = np.einsum("ijc,jc->ij", diff, ray)
    with np.errstate(invalid="ignore", divide="ignore"):
        var_d = ((along_i * sigma_ray[:, None]) ** 2 + (along_j * sigma_ray[None, :]) ** 2) / (
            np.maximum(d_scene, 1e-6) ** 2
        )
    sigma_z2 = (scene.cloud.depth_sigma**2).astype(np.float32)
    var_h = sigma_z2[:, None] + sigma_z2[None, :]
    sigmas = np.float32(params.distance_sigmas)
    model_tolerance = np.float32(params.model_tolerance)
    d_m = model.distance[ca][:, ca]
    tol_d = sigmas * np.sqrt(var_d[ci][:, ci]) + model_tolerance
    adjacency = np.abs(d_scene[ci][:, ci] - d_m) <= tol_d
    tol_h = sigmas * np.sqrt(var_h[ci][:, ci]) + model_tolerance
    tol_h += np.float32(np.tan(np.radians(params.max_tilt_deg))) * d_m
    adjacency &= np.abs(h_scene[ci][:, ci] - model.dh[ca][:, ca]) <= tol_h
    adjacency &= (ci[:, None] != ci[None]) & (ca[:, None] != ca[None])
    return adjacency


def _greedy_clique_size(adjacency: np.ndarray, seeds: int = 8) -> int:
    """Size of a clique grown greedily from the best-connected nodes: a lower bound, O(n^2)."""
    degree = adjacency.sum(axis=1)
    best = 0
    for seed in np.argsort(-degree, kind="stable")[:seeds]:
        size = 1
        candidates = adjacency[seed].copy()
        while candidates.any():
            inside = adjacency[:, candidates].sum(axis=1)
            inside[~candidates] = -1
            pick = int(np.argmax(inside))
            candidates &= adjacency[pick]
            size += 1
        best = max(best, size)
    return best


def _k_core(adjacency: np.ndarray, k: int) -> np.ndarray:
    """Nodes of the k-core (every node keeps at least ``k`` neighbours in it), by peeling."""
    alive = np.ones(len(adjacency), bool)
    degree = adjacency.sum(axis=1)
    while True:
        drop = alive & (degree < k)
        if not drop.any():
            return alive
        alive &= ~drop
        degree -= adjacency[drop].sum(axis=0)


def _largest_cliques(adjacency: np.ndarray, nodes: np.ndarray, params: RecognitionParams) -> list[np.ndarray]:
    """Maximum cliques of the consistency graph on ``nodes``, searched on a pruned graph.

    Every node of a clique of size K lies in the (K - 1)-core, so only the core for the size of a
    greedy clique (at least ``min_matched``) is searched; a cap on its size (best-connected nodes
    first) keeps the exponential worst case bounded.
    """
    if len(nodes) < params.min_matched:
        return []
    sub = adjacency[np.ix_(nodes, nodes)]
    idx = np.nonzero(_k_core(sub, params.min_matched - 1))[0]
    if len(idx) < params.min_matched:
        return []
    bound = max(params.min_matched, _greedy_clique_size(sub[np.ix_(idx, idx)]))
    idx = idx[_k_core(sub[np.ix_(idx, idx)], bound - 1)]
    if len(idx) > params.max_clique_nodes:
        degree = sub[np.ix_(idx, idx)].sum(axis=1)
        idx = np.sort(idx[np.argsort(-degree, kind="stable")[: params.max_clique_nodes]])
    cliques = _graph(sub[np.ix_(idx, idx)]).largest_cliques()
    cliques = [nodes[idx[np.asarray(c)]] for c in cliques if len(c) >= params.min_matched]
    return cliques[: params.max_cliques_tried]


def _graph(adjacency: np.ndarray) -> igraph.Graph:
    rows, cols = np.nonzero(np.triu(adjacency, 1))
    return igraph.Graph(n=len(adjacency), edges=np.stack([rows, cols], axis=1).tolist())


def _project_stereo(camera: StereoCamera, p_cam: np.ndarray) -> np.ndarray:
    """(N, 3) observations u_left, v_left, u_right of camera-frame points."""
    z = p_cam[:, 2]
    u = camera.fx * p_cam[:, 0] / z + camera.cx
    v = camera.fy * p_cam[:, 1] / z + camera.cy
    ur = camera.fx * (p_cam[:, 0] - camera.baseline) / z + camera.cx
    return np.stack([u, v, ur], axis=1)


def _stereo_jacobian(
    T_cam_obj: np.ndarray, model_points: np.ndarray, camera: StereoCamera
) -> tuple[np.ndarray, np.ndarray] | None:
    """Predicted (N, 3) stereo observations and their (3N, 6) Jacobian w.r.t. ``(v, w)``.

    The perturbation is applied on the left, ``T' = make_T(exp(w), v) @ T``; None when a point
    lies behind the camera.
    """
    p = transform_points(T_cam_obj, model_points)
    if np.any(p[:, 2] <= 1e-6):
        return None
    fx, fy, b = camera.fx, camera.fy, camera.baseline
    x, y, z = p[:, 0], p[:, 1], p[:, 2]
    J_proj = np.zeros((len(p), 3, 3))
    J_proj[:, 0, 0] = fx / z
    J_proj[:, 0, 2] = -fx * x / z**2
    J_proj[:, 1, 1] = fy / z
    J_proj[:, 1, 2] = -fy * y / z**2
    J_proj[:, 2, 0] = fx / z
    J_proj[:, 2, 2] = -fx * (x - b) / z**2
    J_point = np.zeros((len(p), 3, 6))  # d p / d (v, w) for p' = exp(w) p + v
    J_point[:, :, :3] = np.eye(3)
    J_point[:, 0, 4], J_point[:, 0, 5] = z, -y
    J_point[:, 1, 3], J_point[:, 1, 5] = -z, x
    J_point[:, 2, 3], J_point[:, 2, 4] = y, -x
    return _project_stereo(camera, p), (J_proj @ J_point).reshape(-1, 6)


def refine_pose_stereo(
    T_cam_obj: np.ndarray,
    model_points: np.ndarray,
    observations: np.ndarray,
    camera: StereoCamera,
    iterations: int = 8,
    huber_px: float = 1.0,
    tukey_px: float | None = None,
) -> np.ndarray:
    """Gauss-Newton on the stereo reprojection error (u_l, v_l, u_r), robustly weighted.

    Huber weights by default; with ``tukey_px`` a Tukey biweight per point (on its largest
    residual), which gives a corner a few pixels off its model point no say at all.
    """
    T = T_cam_obj.copy()
    for _ in range(iterations):
        linearised = _stereo_jacobian(T, model_points, camera)
        if linearised is None:
            break
        predicted, J = linearised
        residual = predicted - observations
        if tukey_px is None:
            absr = np.abs(residual.reshape(-1))
            weight = np.where(absr <= huber_px, 1.0, huber_px / np.maximum(absr, 1e-12))
        else:
            worst = np.abs(residual).max(axis=1) / tukey_px
            weight = np.repeat(np.clip(1.0 - worst**2, 0.0, None) ** 2, 3)
            if np.count_nonzero(weight) < 9:  # fewer than 3 points keep a say
                break
        residual = residual.reshape(-1)
        H = J.T @ (J * weight[:, None])
        g = J.T @ (weight * residual)
        try:
            delta = -np.linalg.solve(H, g)
        except np.linalg.LinAlgError:
            break
        T = make_T(cv2.Rodrigues(delta[3:])[0], delta[:3]) @ T
        if np.linalg.norm(delta) < 1e-7:
            break
    return T


def pose_sigmas(
    T_cam_obj: np.ndarray, model_points: np.ndarray, camera: StereoCamera, sigma_px: float
) -> tuple[float, float]:
    """Predicted standard deviation of the camera position (m) and rotation (deg) in the object.

    From the Gauss-Newton Hessian of the stereo reprojection error with ``sigma_px`` noise per
    image coordinate: few points, points at one height or along one line, or a small spread give
    a large sigma. Under the left perturbation the camera position in the object frame moves by
    ``-R^T v``, so its covariance is the translation block's trace.
    """
    linearised = _stereo_jacobian(T_cam_obj, model_points, camera)
    if linearised is None or len(model_points) < 3:
        return float("inf"), float("inf")
    _, J = linearised
    try:
        covariance = sigma_px**2 * np.linalg.inv(J.T @ J)
    except np.linalg.LinAlgError:
        return float("inf"), float("inf")
    sigma_position = float(np.sqrt(max(np.trace(covariance[:3, :3]), 0.0)))
    sigma_rotation = float(np.degrees(np.sqrt(max(np.linalg.eigvalsh(covariance[3:, 3:])[-1], 0.0))))
    return sigma_position, sigma_rotation


def leave_one_out_shifts(
    T_cam_obj: np.ndarray, model_points: np.ndarray, observations: np.ndarray, camera: StereoCamera
) -> tuple[np.ndarray, np.ndarray]:
    """How far the camera position (m) and rotation (deg) move when each point is left out.

    One Gauss-Newton step from the converged pose without point ``i``: a pose that rests on one
    or two corners (a corner a few px off its model point, absorbed by weak geometry) moves a lot.
    """
    linearised = _stereo_jacobian(T_cam_obj, model_points, camera)
    n = len(model_points)
    if linearised is None or n < 4:
        return np.full(n, np.inf), np.full(n, np.inf)
    predicted, J = linearised
    residual = predicted - observations  # (N, 3)
    J_point = J.reshape(n, 3, 6)
    H = J.T @ J
    H_without = H[None] - np.einsum("nki,nkj->nij", J_point, J_point)
    g_point = np.einsum("nki,nk->ni", J_point, residual)
    try:
        delta = np.linalg.solve(H_without, g_point[:, :, None])[:, :, 0]
    except np.linalg.LinAlgError:
        return np.full(n, np.inf), np.full(n, np.inf)
    return np.linalg.norm(delta[:, :3], axis=1), np.degrees(np.linalg.norm(delta[:, 3:], axis=1))


def _inliers(
    T_cam_obj: np.ndarray,
    scene: SceneCloud,
    model: _ModelGeometry,
    camera: StereoCamera,
    gate_px: float,
) -> tuple[np.ndarray, np.ndarray]:
    """One-to-one (model index, scene index) pairs whose stereo reprojections agree under a pose."""
    p = transform_points(T_cam_obj, model.points)
    front = p[:, 2] > 0.1
    if not np.any(front):
        return np.zeros(0, int), np.zeros(0, int)
    predicted = _project_stereo(camera, p[front])
    observed = np.column_stack([scene.cloud.uv_left, scene.cloud.uv_right[:, 0]])
    err = np.abs(predicted[:, None, :] - observed[None, :, :]).max(axis=2)  # (M_front, N)
    model_idx = np.nonzero(front)[0]
    pairs_m, pairs_s = [], []
    used = set()
    flat = np.argsort(err, axis=None)
    for k in flat[: err.size]:
        a, i = divmod(int(k), err.shape[1])
        if err[a, i] > gate_px:
            break
        if model_idx[a] in pairs_m or i in used:
            continue
        pairs_m.append(model_idx[a])
        used.add(i)
        pairs_s.append(i)
    return np.asarray(pairs_m, int), np.asarray(pairs_s, int)


def _fit_clique(
    clique: np.ndarray,
    ci: np.ndarray,
    ca: np.ndarray,
    scene: SceneCloud,
    model: _ModelGeometry,
    camera: StereoCamera,
    params: RecognitionParams,
) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    """Pose from a clique, then robust stereo refinement with shrinking inlier gates; None if
    the points are degenerate or too few verify."""
    try:
        T_cam_obj, _ = umeyama(model.points[ca[clique]], scene.cloud.points_cam[ci[clique]])
    except ValueError:
        return None
    observed = np.column_stack([scene.cloud.uv_left, scene.cloud.uv_right[:, 0]])
    pairs_m, pairs_s = ca[clique], ci[clique]
    # the clique's tolerance admits neighbouring corners a few px off: a wide first gate, then
    # Tukey-weighted refinements that let the well-placed corners alone set the pose
    T_cam_obj = refine_pose_stereo(T_cam_obj, model.points[pairs_m], observed[pairs_s], camera)
    for gate in (3.0 * params.inlier_px, 2.0 * params.inlier_px, params.inlier_px):
        pairs_m, pairs_s = _inliers(T_cam_obj, scene, model, camera, gate)
        if len(pairs_m) < 3:
            return None
        T_cam_obj = refine_pose_stereo(
            T_cam_obj,
            model.points[pairs_m],
            observed[pairs_s],
            camera,
            tukey_px=max(gate, params.tukey_px),
        )
    pairs_m, pairs_s = _inliers(T_cam_obj, scene, model, camera, params.inlier_px)
    if len(pairs_m) < 3:
        return None
    return T_cam_obj, pairs_m, pairs_s


def _found_fraction(
    T_cam_obj: np.ndarray,
    model: _ModelGeometry,
    matched: int,
    camera: StereoCamera,
    params: RecognitionParams,
) -> float:
    """Matched model points / model points that project into the image and stand above the floor."""
    p = transform_points(T_cam_obj, model.points)
    front = p[:, 2] > 0.1
    uv = _project_stereo(camera, np.where(front[:, None], p, 1.0))
    inside = front & camera.in_image(uv[:, :2]) & (uv[:, 2] >= 0) & (model.height > params.min_height)
    return matched / max(int(inside.sum()), 1)


def _rms_px(
    fit: tuple[np.ndarray, np.ndarray, np.ndarray],
    model: _ModelGeometry,
    observed: np.ndarray,
    camera: StereoCamera,
) -> float:
    """Stereo reprojection RMS (px) of a fitted pose's matched points."""
    T_cam_obj, pairs_m, pairs_s = fit
    predicted = _project_stereo(camera, transform_points(T_cam_obj, model.points[pairs_m]))
    return float(np.sqrt(np.mean((predicted - observed[pairs_s]) ** 2)))


def _distinct_poses(T_a: np.ndarray, T_b: np.ndarray, params: RecognitionParams) -> bool:
    """Whether two ``T_cam_obj`` put the camera in clearly different places or orientations."""
    moved = np.linalg.norm(inv_T(T_a)[:3, 3] - inv_T(T_b)[:3, 3])
    turned = rotation_angle_deg(T_a[:3, :3].T @ T_b[:3, :3])
    return bool(moved > params.rival_distance or turned > params.rival_angle_deg)


def _match_object(
    scene: SceneCloud, camera: StereoCamera, obj: SpsObject, params: RecognitionParams
) -> RecognitionResult:
    def rejected(reason: str, **kw: object) -> RecognitionResult:
        return RecognitionResult(False, reason, scene_points=len(scene.cloud), **kw)

    if len(scene.cloud) < params.min_matched:
        return rejected(f"only {len(scene.cloud)} points stand above the seabed")
    model = _model_geometry(obj, params)
    ci, ca = _candidates(scene, model, params)
    if len(ci) < params.min_matched:
        return rejected("too few candidate correspondences")
    adjacency = _consistency_graph(scene, model, ci, ca, params)
    all_nodes = np.arange(len(ci))
    cliques = _largest_cliques(adjacency, all_nodes, params)
    if not cliques:
        return rejected(f"no consistent set of {params.min_matched} points")
    observed = np.column_stack([scene.cloud.uv_left, scene.cloud.uv_right[:, 0]])
    fits = [_fit_clique(clique, ci, ca, scene, model, camera, params) for clique in cliques]
    fits = [fit for fit in fits if fit is not None]
    if not fits:
        return rejected("no pose verifies on the consistent sets")
    scores = [(len(fit[1]), -_rms_px(fit, model, observed, camera)) for fit in fits]
    best_index = max(range(len(fits)), key=scores.__getitem__)
    T_cam_obj, pairs_m, pairs_s = fits[best_index]
    matched = len(pairs_m)
    p = transform_points(T_cam_obj, model.points[pairs_m])
    rms_px = -scores[best_index][1]
    rms_m = float(np.sqrt(np.mean(np.sum((p - scene.cloud.points_cam[pairs_s]) ** 2, axis=1))))
    found = _found_fraction(T_cam_obj, model, matched, camera, params)
    sigma_position, sigma_rotation = pose_sigmas(
        T_cam_obj, model.points[pairs_m], camera, params.pose_sigma_px
    )
    shift_position, shift_rotation = leave_one_out_shifts(
        T_cam_obj, model.points[pairs_m], observed[pairs_s], camera
    )
    # ambiguity: another clique's pose, or the best consistent set among correspondences this
    # pose does not explain, that lands elsewhere and explains about as many points
    p_all = transform_points(T_cam_obj, model.points[ca])
    explained = np.linalg.norm(p_all - scene.cloud.points_cam[ci], axis=1) <= (
        params.distance_sigmas * scene.cloud.depth_sigma[ci] + params.model_tolerance
    )
    rivals = _largest_cliques(adjacency, all_nodes[~explained], params)
    fits += [_fit_clique(clique, ci, ca, scene, model, camera, params) for clique in rivals[:3]]
    rival_size = 0
    for fit in fits:
        if fit is not None and _distinct_poses(fit[0], T_cam_obj, params):
            rival_size = max(rival_size, len(fit[1]))
    ambiguity = rival_size / max(matched, 1)
    T_obj_cam = inv_T(T_cam_obj)
    confidence = float(
        np.clip(found * (1.0 - ambiguity) * min(1.0, matched / (2.0 * params.min_matched)), 0.0, 1.0)
    )
    common = dict(
        object_id=obj.id,
        T_obj_cam=T_obj_cam,
        matched=matched,
        residual_rms_px=rms_px,
        residual_rms_m=rms_m,
        confidence=confidence,
        ambiguity=ambiguity,
        found_fraction=found,
        sigma_position_m=sigma_position,
        sigma_rotation_deg=sigma_rotation,
        max_leave_out_shift_m=float(shift_position.max(initial=0.0)),
        max_leave_out_shift_deg=float(shift_rotation.max(initial=0.0)),
        matched_model_indices=np.sort(pairs_m),
        scene_points=len(scene.cloud),
    )
    if matched < params.min_matched:
        return RecognitionResult(False, f"only {matched} model points matched", **common)
    if rms_px > params.max_rms_px:
        return RecognitionResult(False, f"reprojection RMS {rms_px:.2f} px too large", **common)
    if found < params.min_found_fraction:
        return RecognitionResult(False, f"only {found:.0%} of the model points in view were found", **common)
    if sigma_position > params.max_sigma_position or sigma_rotation > params.max_sigma_rotation_deg:
        return RecognitionResult(
            False,
            f"pose too uncertain: predicted sigma {100 * sigma_position:.1f} cm, {sigma_rotation:.2f} deg",
            **common,
        )
    if (
        common["max_leave_out_shift_m"] > params.max_leave_out_shift
        or common["max_leave_out_shift_deg"] > params.max_leave_out_shift_deg
    ):
        return RecognitionResult(
            False,
            f"pose rests on single points: leaving one out moves it "
            f"{100 * common['max_leave_out_shift_m']:.1f} cm, "
            f"{common['max_leave_out_shift_deg']:.2f} deg",
            **common,
        )
    if ambiguity > params.max_ambiguity or matched - rival_size < params.min_lead_over_rival:
        return RecognitionResult(
            False, f"ambiguous: another pose explains {rival_size} of {matched} points", **common
        )
    return RecognitionResult(True, "recognised", **common)
