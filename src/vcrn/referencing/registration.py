"""Registration of the current stereo frame to a stored reference point (paper section 3.2).

Referencing means finding ``T_ref_cur``, the transform that maps the current camera frame into
the reference point's camera frame, from the features both frames hold (keypoints, ORB
descriptors, triangulated 3D points), and deciding whether it can be trusted: a wrong reference
is worse than none. The steps, each one function below:

1. descriptor matching current <-> reference among the features with a 3D point: all pairs
   (mutual best with a ratio test; ORB's rotation invariance copes with a changed heading) or,
   with a prior transform, only near the prior's projection of each current point;
2. RANSAC over 3-point rigid fits (Umeyama), seeded, with a per-match threshold from the stereo
   noise of both points (depth sigma ``z^2 sigma_d / (f B)``);
3. guided matching: every current point against the reference keypoints near its projection by
   the first estimate (recovers the matches the global ratio test dropped), then refinement:
   Gauss-Newton on the inlier correspondences, each residual weighted by its full
   stereo covariance (lateral pixel noise and depth noise of both points), inliers re-selected by
   a chi-square gate. On a flat seabed the correspondences fix all six degrees of freedom while
   cloud-to-cloud ICP fixes only three (it keeps the in-plane part of its start), so the
   descriptor correspondences are the measurement; ``benchmarks/bench_registration.py`` runs
   small_gicp from this answer: GICP makes it worse, point-to-plane ICP changes it by noise;
4. the 6x6 information matrix (Hessian) of that fit gives the covariance of ``T_ref_cur`` and,
   with the rotation taken about the inliers' centroid and scaled by their spread, eigenvalues in
   one unit whose ratio says whether the solution can slide (line-like or too small a patch);
5. acceptance by explicit thresholds, with the reason of every rejection: inliers, RANSAC inlier
   ratio, the share of the current points that the estimate puts inside the reference view that
   agree with it (a repeated texture can give a consistent transform for one patch only), RMS
   residual in sigmas, conditioning, predicted sigmas, and the distance from the prior.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from vcrn.core.camera import StereoCamera
from vcrn.core.geometry import exp_so3, inv_T, make_T, rotation_angle_deg, transform_points, umeyama
from vcrn.core.pose_fusion import world_covariance
from vcrn.params import AboveOne, Count, Fraction, NonNegative, NonNegativeInt, Positive, Seed
from vcrn.referencing.kernels import all_pairs_nearest, descriptor_words, nearest_in_radius, windowed_costs

_RANSAC_BATCH = 50


class FeaturesLike(Protocol):
    """What registration reads from a frame: ``FrameFeatures`` or the front end's
    ``StereoFeatures`` (rows whose 3D point is NaN are ignored)."""

    keypoints: np.ndarray  # (N, 2) left-image pixels
    descriptors: np.ndarray  # (N, 32) uint8 ORB
    points_cam: np.ndarray  # (N, 3) camera frame, metres


@dataclass(frozen=True)
class RegistrationConfig:
    """Matching, RANSAC, refinement and acceptance parameters; the defaults serve the simulator's
    down-looking camera at 2-5 m and KITTI's forward-looking one alike."""

    max_hamming: NonNegativeInt = 64  # largest descriptor distance of a match, bits
    match_ratio: Fraction = 0.85  # best must cost less than ratio * second best
    prior_search_px: Positive = 40.0  # window half-size around the prior's projection, px
    guided_search_px: Positive = 12.0  # window half-size around the first estimate's projection, px
    prior_candidates: Count = 32  # nearest reference keypoints compared in a prior window
    guided_candidates: Count = 8  # nearest reference keypoints compared in a guided window
    distinct_px: NonNegative = 3.0  # a ratio-test rival lies farther than this from the best, px
    sigma_pixel_px: Positive = 1.0  # keypoint repeatability between two views, px
    sigma_disparity_px: Positive = 0.3  # disparity noise of a stereo point, px
    ransac_iterations: Count = 400  # RANSAC samples drawn at most
    ransac_gate_sigma: Positive = 3.0  # RANSAC inlier: residual <= gate * combined point sigma
    min_sample_height: Fraction = 0.005  # sample triangle height / longest side (0.87 equilateral)
    inlier_chi2: Positive = 11.34  # refinement gate: chi-square, 3 dof, 99 %
    refine_iterations: NonNegativeInt = 10  # Gauss-Newton iterations of the refinement
    seed: Seed = 0  # seed of the RANSAC samples
    min_inliers: Count = 25  # 3D features, matches and inliers a registration needs
    min_inlier_ratio: Fraction = 0.2  # RANSAC inliers / descriptor matches
    min_overlap_ratio: Fraction = 0.1  # inliers / current points the estimate puts in view
    # RMS inlier residual per coordinate in units of its predicted sigma; a threshold in metres
    # would reject every forward-looking scene, whose far points' depth is uncertain by metres
    max_rms_sigma: Positive = 1.5  # largest RMS inlier residual, in predicted sigmas
    max_condition: AboveOne = 500.0  # largest condition number of the centred, spread-scaled Hessian
    max_sigma_position_m: Positive = 0.05  # largest predicted position sigma, m
    max_sigma_rotation_deg: Positive = 0.5  # largest predicted rotation sigma, deg
    max_prior_translation_m: Positive = 1.0  # largest distance of the estimate from the prior, m
    max_prior_rotation_deg: Positive = 10.0  # largest rotation of the estimate from the prior, deg


@dataclass(frozen=True)
class RegistrationResult:
    """The outcome of one referencing attempt.

    ``T_ref_cur`` is the estimate (also for a rejected attempt once one exists, for the log;
    ``None`` when no transform could be estimated). ``covariance`` is 6x6 over ``(rho, phi)``,
    the left perturbation ``T = exp(delta) T_ref_cur`` (translation in metres, rotation in
    radians, both in the reference frame). ``sigma_position_m`` and ``sigma_rotation_deg`` are the
    largest standard deviations of the current camera's position and orientation in the
    reference frame. ``inlier_pairs`` holds (current row, reference row) of every inlier, as
    rows of the arrays handed in.
    """

    accepted: bool
    reason: str
    T_ref_cur: np.ndarray | None = None
    matches: int = 0
    ransac_inliers: int = 0
    inlier_ratio: float = 0.0
    inliers: int = 0
    overlap: int = 0
    overlap_ratio: float = 0.0
    rms_m: float = float("nan")
    rms_sigma: float = float("nan")
    condition_number: float = float("inf")
    min_eigenvalue: float = 0.0
    covariance: np.ndarray | None = None
    sigma_position_m: float = float("inf")
    sigma_rotation_deg: float = float("inf")
    cost_ms: float = 0.0  # wall clock
    cpu_ms: float = 0.0  # this thread's CPU time: what other processes cannot inflate
    inlier_pairs: np.ndarray = field(default_factory=lambda: np.empty((0, 2), np.intp))

    def as_dict(self) -> dict:
        """JSON-ready figures of the attempt (for ``events.jsonl``)."""

        def num(x: float) -> float | None:
            return float(x) if np.isfinite(x) else None

        return {
            "accepted": self.accepted,
            "reason": self.reason,
            "T_ref_cur": None if self.T_ref_cur is None else self.T_ref_cur.tolist(),
            "matches": self.matches,
            "ransac_inliers": self.ransac_inliers,
            "inlier_ratio": num(self.inlier_ratio),
            "inliers": self.inliers,
            "overlap": self.overlap,
            "overlap_ratio": num(self.overlap_ratio),
            "rms_m": num(self.rms_m),
            "rms_sigma": num(self.rms_sigma),
            "condition_number": num(self.condition_number),
            "min_eigenvalue": num(self.min_eigenvalue),
            "sigma_position_m": num(self.sigma_position_m),
            "sigma_rotation_deg": num(self.sigma_rotation_deg),
            "cost_ms": self.cost_ms,
            "cpu_ms": self.cpu_ms,
        }


@dataclass(frozen=True)
class _Cloud:
    """The rows of a frame that have a 3D point, with their stereo covariances."""

    rows: np.ndarray  # (n,) indices into the frame's arrays
    keypoints: np.ndarray  # (n, 2) float64
    descriptors: np.ndarray  # (n, 32) uint8
    points: np.ndarray  # (n, 3) float64
    cov: np.ndarray  # (n, 3, 3)


def register(
    current: FeaturesLike,
    reference: FeaturesLike,
    camera: StereoCamera,
    prior_T_ref_cur: np.ndarray | None = None,
    config: RegistrationConfig | None = None,
) -> RegistrationResult:
    """Estimate ``T_ref_cur`` (current camera -> reference camera) and accept or reject it.

    ``prior_T_ref_cur``, when given, restricts matching to windows around the prior's
    projections and bounds how far the answer may be from it. Both frames must come from
    ``camera`` (the covariances use its focal length and baseline).
    """
    c = config or RegistrationConfig()
    start, start_cpu = time.perf_counter(), time.thread_time()

    def done(accepted: bool, reason: str, **figures) -> RegistrationResult:
        ms = (time.perf_counter() - start) * 1000.0
        cpu = (time.thread_time() - start_cpu) * 1000.0
        return RegistrationResult(accepted, reason, cost_ms=ms, cpu_ms=cpu, **figures)

    cur = _cloud(current, camera, c, "current")
    ref = _cloud(reference, camera, c, "reference")
    if min(len(cur.rows), len(ref.rows)) < c.min_inliers:
        return done(
            False,
            f"too few 3D features: {len(cur.rows)} current, {len(ref.rows)} reference (min {c.min_inliers})",
        )
    if prior_T_ref_cur is None:
        qi, ti = match_all_pairs(cur.descriptors, ref.descriptors, c.max_hamming, c.match_ratio)
    else:
        qi, ti = match_near_prior(cur, ref, camera, prior_T_ref_cur, c.prior_search_px, c.prior_candidates, c)
    matches = len(qi)
    if matches < c.min_inliers:
        return done(False, f"only {matches} descriptor matches (min {c.min_inliers})", matches=matches)
    T0, n0 = ransac_rigid(cur.points[qi], ref.points[ti], cur.cov[qi], ref.cov[ti], c)
    if T0 is None or n0 < c.min_inliers:
        return done(
            False, f"RANSAC found only {n0} consistent matches (min {c.min_inliers})", matches=matches
        )
    T, _, _, _ = refine_rigid(T0, cur.points[qi], ref.points[ti], cur.cov[qi], ref.cov[ti], c)
    # guided matching: every current point against the reference keypoints near its projection
    # by the estimate recovers the matches the global ratio test dropped
    qi, ti = match_near_prior(cur, ref, camera, T, c.guided_search_px, c.guided_candidates, c)
    if len(qi) < c.min_inliers:
        return done(False, f"only {len(qi)} guided matches (min {c.min_inliers})", matches=matches)
    p_cur, p_ref = cur.points[qi], ref.points[ti]
    T, inl, chi2, W = refine_rigid(T, p_cur, p_ref, cur.cov[qi], ref.cov[ti], c)
    n = int(inl.sum())
    if n < c.min_inliers:
        return done(
            False, f"only {n} inliers after refinement (min {c.min_inliers})", T_ref_cur=T, matches=matches
        )
    q = transform_points(T, p_cur[inl])
    residual = p_ref[inl] - q
    eig = np.linalg.eigvalsh(information_centred(q, W[inl]))
    rms_sigma = float(np.sqrt(chi2[inl].mean() / 3.0))
    covariance = covariance_of(q, W[inl], max(1.0, rms_sigma**2))
    sigma_pos, sigma_rot = _pose_sigmas(T, covariance)
    overlap = _points_in_view(camera, transform_points(T, cur.points))
    figures = dict(
        T_ref_cur=T,
        matches=matches,
        ransac_inliers=n0,
        inlier_ratio=n0 / matches,
        inliers=n,
        overlap=overlap,
        overlap_ratio=n / max(overlap, 1),
        rms_m=float(np.sqrt((residual**2).sum(axis=1).mean())),
        rms_sigma=rms_sigma,
        condition_number=float(eig[-1] / eig[0]) if eig[0] > 0 else float("inf"),
        min_eigenvalue=float(eig[0]),
        covariance=covariance,
        sigma_position_m=sigma_pos,
        sigma_rotation_deg=sigma_rot,
        inlier_pairs=np.column_stack([cur.rows[qi[inl]], ref.rows[ti[inl]]]),
    )
    reason = _rejection(figures, prior_T_ref_cur, c)
    return done(reason is None, reason or "accepted", **figures)


def _rejection(f: dict, prior_T_ref_cur: np.ndarray | None, c: RegistrationConfig) -> str | None:
    """The first acceptance threshold the attempt fails, as a reason; ``None`` if it passes."""
    if f["inlier_ratio"] < c.min_inlier_ratio:
        return f"RANSAC inlier ratio {f['inlier_ratio']:.2f} below {c.min_inlier_ratio}"
    if f["overlap_ratio"] < c.min_overlap_ratio:
        return (
            f"only {f['inliers']} of the {f['overlap']} points the estimate puts in the reference "
            f"view agree ({f['overlap_ratio']:.2f} < {c.min_overlap_ratio}): repeated texture?"
        )
    if not f["rms_sigma"] <= c.max_rms_sigma:
        return f"RMS residual {f['rms_sigma']:.2f} sigma above {c.max_rms_sigma}"
    if not f["condition_number"] <= c.max_condition:
        return (
            f"ill-conditioned (degenerate scene): condition number {f['condition_number']:.3g} "
            f"above {c.max_condition:g}"
        )
    if not f["sigma_position_m"] <= c.max_sigma_position_m:
        return f"position sigma {f['sigma_position_m']:.3f} m above {c.max_sigma_position_m} m"
    if not f["sigma_rotation_deg"] <= c.max_sigma_rotation_deg:
        return f"rotation sigma {f['sigma_rotation_deg']:.2f} deg above {c.max_sigma_rotation_deg} deg"
    if prior_T_ref_cur is not None:
        T_prior_est = inv_T(prior_T_ref_cur) @ f["T_ref_cur"]
        moved = float(np.linalg.norm(f["T_ref_cur"][:3, 3] - prior_T_ref_cur[:3, 3]))
        if moved > c.max_prior_translation_m:
            return f"{moved:.2f} m from the prior (max {c.max_prior_translation_m} m)"
        turned = rotation_angle_deg(T_prior_est[:3, :3])
        if turned > c.max_prior_rotation_deg:
            return f"{turned:.1f} deg from the prior (max {c.max_prior_rotation_deg} deg)"
    return None


def _cloud(frame: FeaturesLike, camera: StereoCamera, c: RegistrationConfig, what: str) -> _Cloud:
    keypoints = np.asarray(frame.keypoints, dtype=np.float64)
    descriptors = np.asarray(frame.descriptors)
    points = np.asarray(frame.points_cam, dtype=np.float64)
    n = len(keypoints)
    if (
        keypoints.shape != (n, 2)
        or points.shape != (n, 3)
        or descriptors.shape != (n, 32)
        or descriptors.dtype != np.uint8
    ):
        raise ValueError(
            f"{what} features: need keypoints (N, 2), uint8 descriptors (N, 32) and points_cam "
            f"(N, 3), got {keypoints.shape}, {descriptors.dtype} {descriptors.shape}, {points.shape}"
        )
    rows = np.flatnonzero(np.isfinite(points).all(axis=1) & (points[:, 2] > 0))
    p = points[rows]
    return _Cloud(
        rows,
        keypoints[rows],
        descriptors[rows],
        p,
        stereo_point_covariance(camera, p, c.sigma_pixel_px, c.sigma_disparity_px),
    )


def stereo_point_covariance(
    camera: StereoCamera, p_cam: np.ndarray, sigma_px: float, sigma_disparity_px: float
) -> np.ndarray:
    """(N, 3, 3) covariance of triangulated points from pixel and disparity noise.

    ``p = z K^-1 (u, v, 1)`` with ``z = f B / d``: the Jacobian over ``(u, v, d)`` is
    ``[[z/fx, 0, -x/d], [0, z/fy, -y/d], [0, 0, -z/d]]``; depth noise grows as ``z^2``.
    """
    p = np.asarray(p_cam, dtype=np.float64)
    d = camera.bf / p[:, 2]
    J = np.zeros((len(p), 3, 3))
    J[:, 0, 0] = p[:, 2] / camera.fx
    J[:, 1, 1] = p[:, 2] / camera.fy
    J[:, :, 2] = -p / d[:, None]
    variances = np.array([sigma_px**2, sigma_px**2, sigma_disparity_px**2])
    return (J * variances) @ J.transpose(0, 2, 1)


def match_all_pairs(
    desc_query: np.ndarray, desc_train: np.ndarray, max_hamming: int, ratio: float
) -> tuple[np.ndarray, np.ndarray]:
    """Mutual nearest neighbours over all descriptor pairs, with Lowe's ratio test.

    Hamming distances come from a numba kernel over the descriptors' uint64 words (XOR and
    popcount), one pass over the pairs for the row and column minima. Returns (query, train)
    index arrays.
    """
    if len(desc_query) == 0 or len(desc_train) == 0:
        return np.empty(0, np.intp), np.empty(0, np.intp)
    best_t, best, second, col_arg = all_pairs_nearest(
        descriptor_words(desc_query), descriptor_words(desc_train)
    )
    d1 = best.astype(np.float32)
    d2 = np.where(second < 0, np.inf, second).astype(np.float32)
    n = len(best_t)
    q = np.flatnonzero((col_arg[best_t] == np.arange(n)) & (d1 <= max_hamming) & (d1 < ratio * d2))
    return q, best_t[q]


def match_near_prior(
    cur: _Cloud,
    ref: _Cloud,
    camera: StereoCamera,
    T_ref_cur: np.ndarray,
    radius_px: float,
    candidates: int,
    c: RegistrationConfig,
) -> tuple[np.ndarray, np.ndarray]:
    """Best descriptor match of each current point among the (at most ``candidates``) nearest
    reference keypoints within ``radius_px`` of its projection by ``T_ref_cur``, with the ratio
    test against rivals more than ``distinct_px`` from it, one per reference feature.
    Returns (current, reference) index arrays."""
    p = transform_points(T_ref_cur, cur.points)
    front = np.flatnonzero(p[:, 2] > 0.05)
    if len(front) == 0 or len(ref.keypoints) == 0:
        return np.empty(0, np.intp), np.empty(0, np.intp)
    uv = camera.project(p[front])
    k = min(candidates, len(ref.keypoints))
    t, found = nearest_in_radius(uv, ref.keypoints, float(radius_px), k)
    best, d1, rival = windowed_costs(
        descriptor_words(cur.descriptors[front]),
        descriptor_words(ref.descriptors),
        t,
        found,
        ref.keypoints,
        c.distinct_px,
    )
    t_best = t[np.arange(len(front)), best]
    keep = np.flatnonzero((d1 <= c.max_hamming) & (d1 < c.match_ratio * rival))
    # one current point per reference feature: the cheapest
    order = keep[np.lexsort((d1[keep], t_best[keep]))]
    first = np.ones(len(order), bool)  # also right for no match at all
    first[1:] = t_best[order][1:] != t_best[order][:-1]
    order = order[first]
    return front[order], t_best[order]


def _points_in_view(camera: StereoCamera, p_cam: np.ndarray) -> int:
    """How many camera-frame points lie in front of the camera and project inside its image."""
    front = p_cam[:, 2] > 0.05
    uv = camera.project(p_cam[front])
    inside = (uv[:, 0] >= 0) & (uv[:, 0] <= camera.width - 1)
    inside &= (uv[:, 1] >= 0) & (uv[:, 1] <= camera.height - 1)
    return int(inside.sum())


def ransac_rigid(
    p_cur: np.ndarray,
    p_ref: np.ndarray,
    cov_cur: np.ndarray,
    cov_ref: np.ndarray,
    c: RegistrationConfig,
) -> tuple[np.ndarray | None, int]:
    """Best rigid ``T_ref_cur`` over seeded 3-point samples (MSAC score), refitted by Umeyama on
    its inliers. A match is an inlier when its residual is within ``ransac_gate_sigma`` times the
    combined standard deviation of its two stereo points. Samples are scored in batches and the
    search stops when the best inlier ratio says enough were drawn (at most
    ``ransac_iterations``). Returns (transform, inlier count)."""
    m = len(p_cur)
    rng = np.random.default_rng(c.seed)
    samples = rng.integers(0, m, size=(c.ransac_iterations, 3))
    a, b, s = p_cur[samples[:, 0]], p_cur[samples[:, 1]], p_cur[samples[:, 2]]
    area2 = np.linalg.norm(np.cross(b - a, s - a), axis=1)
    longest2 = np.max([((b - a) ** 2).sum(1), ((s - a) ** 2).sum(1), ((s - b) ** 2).sum(1)], axis=0)
    ok = area2 > c.min_sample_height * np.maximum(longest2, 1e-300)  # area2 = side * height
    samples = samples[ok]
    if len(samples) == 0:
        return None, 0
    threshold2 = c.ransac_gate_sigma**2 * (
        np.trace(cov_cur, axis1=1, axis2=2) + np.trace(cov_ref, axis1=1, axis2=2)
    )
    best_score, inl = np.inf, np.zeros(m, bool)
    for first in range(0, len(samples), _RANSAC_BATCH):
        batch = samples[first : first + _RANSAC_BATCH]
        R, t = _kabsch_batch(p_cur[batch], p_ref[batch])
        predicted = p_cur[None] @ R.transpose(0, 2, 1) + t[:, None, :]
        d2 = ((p_ref[None] - predicted) ** 2).sum(axis=2) / threshold2
        score = np.minimum(d2, 1.0).sum(axis=1)
        k = int(np.argmin(score))
        if score[k] < best_score:
            best_score, inl = score[k], d2[k] < 1.0
        # stop once a sample of three inliers has been drawn with 99.9 % probability
        all_inlier = (inl.sum() / m) ** 3
        if all_inlier >= 1.0 or (
            all_inlier > 0.0 and first + len(batch) >= np.log(1e-3) / np.log1p(-all_inlier)
        ):
            break
    for _ in range(2):  # refit on the inliers, then re-select them with the refitted transform
        if inl.sum() < 3:
            return None, int(inl.sum())
        try:
            T, _ = umeyama(p_cur[inl], p_ref[inl])
        except ValueError:
            return None, int(inl.sum())
        d2 = ((p_ref - transform_points(T, p_cur)) ** 2).sum(axis=1) / threshold2
        inl = d2 < 1.0
    return T, int(inl.sum())


def _kabsch_batch(src: np.ndarray, dst: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Rigid fits ``dst ~ R src + t`` for a batch of (K, 3, 3) point triples."""
    mu_s = src.mean(axis=1)
    mu_d = dst.mean(axis=1)
    cov = (dst - mu_d[:, None]).transpose(0, 2, 1) @ (src - mu_s[:, None])
    U, _, Vt = np.linalg.svd(cov)
    S = np.ones((len(src), 3))
    S[:, 2] = np.sign(np.linalg.det(U) * np.linalg.det(Vt))
    R = (U * S[:, None, :]) @ Vt
    t = mu_d - (R @ mu_s[:, :, None])[:, :, 0]
    return R, t


def refine_rigid(
    T_ref_cur: np.ndarray,
    p_cur: np.ndarray,
    p_ref: np.ndarray,
    cov_cur: np.ndarray,
    cov_ref: np.ndarray,
    c: RegistrationConfig,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Gauss-Newton on ``sum r^T W r``, ``r = p_ref - T p_cur``, over the matches inside the
    chi-square gate (re-selected every iteration).

    ``W = (C_ref + R C_cur R^T)^-1`` is taken once at the starting rotation: the start is within
    a degree, which changes no weight noticeably. Returns the transform, the inlier mask, every
    match's chi-square at the transform, and ``W``.
    """
    T = T_ref_cur.copy()
    W = match_information(T, cov_cur, cov_ref)
    inl = np.zeros(len(p_cur), bool)
    for _ in range(c.refine_iterations):
        q = transform_points(T, p_cur)
        r = p_ref - q
        new_inl = _chi2(r, W) < c.inlier_chi2
        if new_inl.sum() < 6:
            break
        H, g = _normal_equations(_jacobian(q[new_inl]), W[new_inl], r[new_inl])
        try:
            delta = -np.linalg.solve(H, g)
        except np.linalg.LinAlgError:
            break
        T = make_T(exp_so3(delta[3:]), delta[:3]) @ T
        converged = np.linalg.norm(delta) < 1e-7 and np.array_equal(new_inl, inl)
        inl = new_inl
        if converged:
            break
    chi2 = _chi2(p_ref - transform_points(T, p_cur), W)
    return T, chi2 < c.inlier_chi2, chi2, W


def match_information(T: np.ndarray, cov_cur: np.ndarray, cov_ref: np.ndarray) -> np.ndarray:
    """(N, 3, 3) inverse covariance of each residual ``p_ref - T p_cur``: ``(C_ref + R C_cur
    R^T)^-1``."""
    R = T[:3, :3]
    return np.linalg.inv(cov_ref + R @ cov_cur @ R.T)


def _chi2(r: np.ndarray, W: np.ndarray) -> np.ndarray:
    return ((W @ r[:, :, None])[:, :, 0] * r).sum(axis=1)


def _normal_equations(J: np.ndarray, W: np.ndarray, r: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``H = sum J^T W J`` and ``g = sum J^T W r`` as single matrix products."""
    JtW = J.transpose(0, 2, 1) @ W  # (n, 6, 3)
    flat = JtW.transpose(1, 0, 2).reshape(6, -1)
    return flat @ J.reshape(-1, 6), flat @ r.reshape(-1)


def _jacobian(q: np.ndarray) -> np.ndarray:
    """d(p_ref - exp(delta) q) / d(rho, phi) at delta = 0: ``[-I, [q]x]`` per point (N, 3, 6)."""
    J = np.zeros((len(q), 3, 6))
    J[:, 0, 0] = J[:, 1, 1] = J[:, 2, 2] = -1.0
    J[:, 0, 4], J[:, 0, 5] = -q[:, 2], q[:, 1]
    J[:, 1, 3], J[:, 1, 5] = q[:, 2], -q[:, 0]
    J[:, 2, 3], J[:, 2, 4] = -q[:, 1], q[:, 0]
    return J


def _information(J: np.ndarray, W: np.ndarray) -> np.ndarray:
    return _normal_equations(J, W, np.zeros(J.shape[:2]))[0]


def covariance_of(q: np.ndarray, W: np.ndarray, variance_factor: float) -> np.ndarray:
    """6x6 covariance of the fit over the left perturbation ``(rho, phi)``, from the inliers
    ``q = T p_cur`` and their information ``W``: the inverse of the information matrix, scaled
    by the a-posteriori variance factor."""
    try:
        return np.linalg.inv(_information(_jacobian(q), W)) * variance_factor
    except np.linalg.LinAlgError:
        return np.full((6, 6), np.inf)


def information_centred(q: np.ndarray, W: np.ndarray) -> np.ndarray:
    """The fit's information matrix with the rotation about the inliers' centroid and scaled by
    their RMS spread, so all six eigenvalues are in 1/m^2: their ratio is the conditioning of the
    registration, independent of where the camera is and how large the patch is."""
    centred = q - q.mean(axis=0)
    spread = float(np.sqrt((centred**2).sum(axis=1).mean()))
    H = _information(_jacobian(centred), W)
    scale = np.r_[np.ones(3), np.full(3, 1.0 / max(spread, 1e-12))]
    return H * np.outer(scale, scale)


def _pose_sigmas(T: np.ndarray, covariance: np.ndarray) -> tuple[float, float]:
    """Largest standard deviations of the current camera's position (metres) and orientation
    (degrees) in the reference frame (``world_covariance`` with the reference as the world)."""
    if not np.all(np.isfinite(covariance)):
        return float("inf"), float("inf")
    cov = world_covariance(np.eye(4), T, covariance)
    sigma_position = float(np.sqrt(max(np.linalg.eigvalsh(cov[:3, :3])[-1], 0.0)))
    sigma_rotation = float(np.degrees(np.sqrt(max(np.linalg.eigvalsh(cov[3:, 3:])[-1], 0.0))))
    return sigma_position, sigma_rotation
