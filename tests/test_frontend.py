from dataclasses import replace

import cv2
import numpy as np
from skimage import data as skdata

from vcrn.core.camera import StereoCamera
from vcrn.core.image import to_gray
from vcrn.odometry.frontend import (
    StereoFrontend,
    best_per_query,
    flatten_illumination,
    hamming,
    pairs_in_windows,
)


def test_stereo_matching_accuracy_on_middlebury_motorcycle():
    left, right, disp = skdata.stereo_motorcycle()
    camera = StereoCamera(994.978, 994.978, 311.193, 254.877, 0.193001, left.shape[1], left.shape[0])
    feats = StereoFrontend(camera).process(left, right)
    ok = feats.has_depth
    xy = np.rint(feats.keypoints[ok]).astype(int)
    truth = disp[xy[:, 1], xy[:, 0]]  # indexed by the left image, x_right = x_left - d
    finite = np.isfinite(truth)
    err = np.abs(feats.disparity[ok][finite] - truth[finite])
    assert finite.sum() >= 500
    assert np.median(err) <= 0.3
    assert np.mean(err > 2.0) <= 0.02
    # triangulation is consistent with the disparity
    z = feats.points_cam[ok][:, 2]
    assert np.allclose(z, camera.bf / feats.disparity[ok], rtol=1e-5)


def test_coarse_disparity_seeds_the_block_match_on_middlebury():
    """The 1/4-resolution block matcher gives most left keypoints a disparity within the fine
    matcher's search radius (3 px); the fine matcher's checks reject the rest."""
    left, right, disp = skdata.stereo_motorcycle()
    camera = StereoCamera(994.978, 994.978, 311.193, 254.877, 0.193001, left.shape[1], left.shape[0])
    frontend = StereoFrontend(camera)
    left, right = to_gray(left), to_gray(right)
    keypoints = frontend.detect(left)[0]
    guess = frontend.coarse_disparity(left, right, keypoints, frontend.coarse_range(frontend.max_disparity))
    truth = disp[np.rint(keypoints[:, 1]).astype(int), np.rint(keypoints[:, 0]).astype(int)]
    known = np.isfinite(truth)
    seeded = known & np.isfinite(guess)
    assert seeded.sum() >= 0.75 * known.sum()
    err = np.abs(guess[seeded] - truth[seeded])
    assert np.median(err) <= 1.5
    assert np.mean(err <= frontend.config.search_radius_px) >= 0.75


def test_previous_pair_bounds_the_coarse_search_and_keeps_the_matches():
    """In a sequence the coarse matcher searches only up to twice the previous pair's largest
    disparity: here a previous pair whose disparities were half of this one's, so that bound is
    this pair's own largest."""
    left, right, disp = skdata.stereo_motorcycle()
    camera = StereoCamera(994.978, 994.978, 311.193, 254.877, 0.193001, left.shape[1], left.shape[0])
    frontend = StereoFrontend(camera)
    left, right = to_gray(left), to_gray(right)
    alone = frontend.features(left, right)
    previous = replace(alone, disparity=alone.disparity / 2)
    bounded = frontend.features(left, right, previous)
    assert frontend.coarse_range(np.nanmax(alone.disparity)) < frontend.coarse_range(frontend.max_disparity)
    assert bounded.has_depth.sum() >= 0.95 * alone.has_depth.sum()
    xy = np.rint(bounded.keypoints[bounded.has_depth]).astype(int)
    truth = disp[xy[:, 1], xy[:, 0]]
    err = np.abs(bounded.disparity[bounded.has_depth] - truth)[np.isfinite(truth)]
    assert np.median(err) <= 0.3 and np.mean(err > 2.0) <= 0.02


def test_flatten_illumination_divides_out_a_smooth_light_pattern():
    texture = skdata.gravel().astype(float)
    h, w = texture.shape
    y, x = np.mgrid[0:h, 0:w]
    light = (1 + ((x - w / 2) ** 2 + (y - h / 2) ** 2) / (w / 2) ** 2) ** -1.6
    lit = np.clip(texture * light, 0, 255).astype(np.uint8)

    def spread(image):  # brightest over darkest local mean
        local = cv2.GaussianBlur(image.astype(float), (0, 0), w / 20)[h // 10 : -h // 10, w // 10 : -w // 10]
        return local.max() / local.min()

    assert spread(lit) > 2.0
    assert spread(flatten_illumination(lit, 0.05)) < 1.2
    assert flatten_illumination(lit, 0.0) is lit


def test_pairs_in_windows_matches_brute_force():
    rng = np.random.default_rng(3)
    q = rng.uniform(0, 100, (200, 2))
    t = rng.uniform(0, 100, (300, 2))
    rx = rng.uniform(1, 8, 200)
    qi, ti = pairs_in_windows(q, t, rx, 3.0)
    got = set(zip(qi.tolist(), ti.tolist(), strict=True))
    dx = np.abs(q[:, None, 0] - t[None, :, 0]) <= rx[:, None]
    dy = np.abs(q[:, None, 1] - t[None, :, 1]) <= 3.0
    want = {(int(i), int(j)) for i, j in np.argwhere(dx & dy)}
    assert got == want and len(want) > 100


def test_best_per_query_when_the_ratio_test_rejects_everything():
    q = np.array([0, 0])
    t = np.array([0, 1])
    cost = np.array([10, 10])
    xy = np.array([[0.0, 0.0], [50.0, 0.0]])
    bq, bt, bc = best_per_query(q, t, cost, xy, ratio=0.8, distinct_px=3.0)
    assert len(bq) == len(bt) == len(bc) == 0
    bq, bt, _ = best_per_query(q, t, cost)
    assert bq.tolist() == [0] and bt.tolist() == [0]


def test_pairs_and_best_match_the_numpy_references_in_order_and_ties():
    """The pair order decides which of equal-cost candidates wins, and with it the trajectory:
    the kernels must give the former numpy implementations' output exactly, dtypes included."""
    rng = np.random.default_rng(1)
    for trial in range(120):
        q_dtype, t_dtype = (np.float32, np.float64)[trial % 2], (np.float32, np.float64)[trial // 2 % 2]
        nq, nt = rng.integers(1, 300), rng.integers(1, 400)
        query = rng.uniform(-50, 200, (nq, 2)).astype(q_dtype)
        train = rng.uniform(0, 200, (nt, 2)).astype(t_dtype)
        query[: nq // 4] = np.round(query[: nq // 4])  # points exactly on window edges
        train[: nt // 4] = np.round(train[: nt // 4])
        rx = rng.uniform(1, 30, nq) if trial % 3 else 5.0
        ry = rng.uniform(0.5, 3, nq) if trial % 5 == 0 else float(rng.integers(1, 4))
        got = pairs_in_windows(query, train, rx, ry)
        want = reference_pairs_in_windows(query, train, rx, ry)
        assert all(np.array_equal(a, b) and a.dtype == b.dtype for a, b in zip(got, want, strict=True))
        if len(got[0]) == 0:
            continue
        cost = rng.integers(0, 40, len(got[0])).astype(np.int32)  # many equal costs
        for ratio, distinct in ((1.0, 0.0), (0.9, 3.0), (0.8, rng.uniform(0, 10, nq))):
            got_best = best_per_query(*got, cost, train, ratio, distinct)
            want_best = reference_best_per_query(*want, cost, train, ratio, distinct)
            assert all(
                np.array_equal(a, b) and a.dtype == b.dtype for a, b in zip(got_best, want_best, strict=True)
            )


def test_hamming_counts_differing_bits_of_indexed_rows():
    rng = np.random.default_rng(2)
    a = rng.integers(0, 256, (50, 32), dtype=np.uint8)
    b = rng.integers(0, 256, (30, 32), dtype=np.uint8)
    rows_a, rows_b = rng.integers(0, 50, 200), rng.integers(0, 30, 200)
    bits = np.unpackbits(a[rows_a] ^ b[rows_b], axis=1).sum(axis=1)
    assert np.array_equal(hamming(a, b, rows_a, rows_b), bits)
    assert np.array_equal(hamming(a[:30], b), np.unpackbits(a[:30] ^ b, axis=1).sum(axis=1))
    assert hamming(a[:30], b).dtype == np.int32


def reference_pairs_in_windows(
    query_xy: np.ndarray, train_xy: np.ndarray, rx: np.ndarray | float, ry: np.ndarray | float
) -> tuple[np.ndarray, np.ndarray]:
    """The former numpy ``pairs_in_windows``, kept as the reference for the pair order."""
    nq = len(query_xy)
    if nq == 0 or len(train_xy) == 0:
        return np.empty(0, np.intp), np.empty(0, np.intp)
    rx = np.broadcast_to(np.asarray(rx, dtype=float), (nq,))
    ry = np.broadcast_to(np.asarray(ry, dtype=float), (nq,))
    cell_x, cell_y = max(rx.max(), 1e-6), max(ry.max(), 1e-6)
    origin = np.minimum(query_xy.min(axis=0), train_xy.min(axis=0)) - 1.0
    tcx = ((train_xy[:, 0] - origin[0]) // cell_x).astype(np.int64)
    tcy = ((train_xy[:, 1] - origin[1]) // cell_y).astype(np.int64)
    ncols = int(max(tcx.max(), ((query_xy[:, 0] - origin[0]) // cell_x).max())) + 3
    keys = tcy * ncols + tcx
    order = np.argsort(keys, kind="stable")
    sorted_keys = keys[order]
    qcx = ((query_xy[:, 0] - origin[0]) // cell_x).astype(np.int64)
    qcy = ((query_xy[:, 1] - origin[1]) // cell_y).astype(np.int64)
    q_parts, t_parts = [], []
    for dy in (-1, 0, 1):
        for dx in (-1, 0, 1):
            k = (qcy + dy) * ncols + (qcx + dx)
            lo = np.searchsorted(sorted_keys, k, side="left")
            hi = np.searchsorted(sorted_keys, k, side="right")
            counts = hi - lo
            total = int(counts.sum())
            if total == 0:
                continue
            q = np.repeat(np.arange(nq), counts)
            starts = np.repeat(lo - np.cumsum(counts) + counts, counts)
            t = order[starts + np.arange(total)]
            q_parts.append(q)
            t_parts.append(t)
    if not q_parts:
        return np.empty(0, np.intp), np.empty(0, np.intp)
    q = np.concatenate(q_parts)
    t = np.concatenate(t_parts)
    keep = (np.abs(train_xy[t, 0] - query_xy[q, 0]) <= rx[q]) & (
        np.abs(train_xy[t, 1] - query_xy[q, 1]) <= ry[q]
    )
    return q[keep], t[keep]


def reference_best_per_query(
    q: np.ndarray,
    t: np.ndarray,
    cost: np.ndarray,
    train_xy: np.ndarray | None = None,
    ratio: float = 1.0,
    distinct_px: np.ndarray | float = 0.0,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The former numpy ``best_per_query``, kept as the reference for its tie-breaking."""
    if len(q) == 0:
        empty = np.empty(0, np.intp)
        return empty, empty, np.empty(0, cost.dtype)
    cost = cost.astype(np.int64)
    span = int(cost.max()) + 1
    order = np.argsort(q.astype(np.int64) * span + cost, kind="stable")
    q, t, cost = q[order], t[order], cost[order]
    first = np.r_[True, q[1:] != q[:-1]]
    starts = np.flatnonzero(first)
    if ratio < 1.0 and train_xy is not None:
        group = np.cumsum(first) - 1
        limit = distinct_px[q] if np.ndim(distinct_px) else distinct_px
        far = np.linalg.norm(train_xy[t] - train_xy[t[starts]][group], axis=1) > limit
        rival = np.minimum.reduceat(np.where(far, cost, np.iinfo(np.int64).max // 4), starts)
        first[starts[cost[starts] >= ratio * rival]] = False
    q, t, cost = q[first], t[first], cost[first]
    if len(q) == 0:
        return q, t, cost
    order = np.argsort(t.astype(np.int64) * span + cost, kind="stable")
    q, t, cost = q[order], t[order], cost[order]
    first = np.r_[True, t[1:] != t[:-1]]
    return q[first], t[first], cost[first]
