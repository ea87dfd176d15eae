"""The numba matching kernels of registration equal the numpy code they replaced (kept here as
the reference): same indices, same distances, ties included."""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from vcrn.referencing.kernels import (
    NO_CANDIDATE_COST,
    all_pairs_nearest,
    descriptor_words,
    nearest_in_radius,
    windowed_costs,
)


def descriptors_with_ties(rng: np.random.Generator, n: int, base: np.ndarray) -> np.ndarray:
    """Descriptors near a few bases so that equal distances (ties) are common."""
    d = base[rng.integers(0, len(base), n)].copy()
    flips = rng.integers(0, 256, size=(n, 3))
    for bits in flips.T:
        d[np.arange(n), bits // 8] ^= (1 << (bits % 8)).astype(np.uint8)
    return d


def reference_all_pairs(a: np.ndarray, b: np.ndarray):
    """The float matrix-product matcher: agreement = 256 - 2 hamming over bits as +-1."""
    A = np.unpackbits(a, axis=1).astype(np.float32) * 2.0 - 1.0
    B = np.unpackbits(b, axis=1).astype(np.float32) * 2.0 - 1.0
    G = A @ B.T
    r = np.arange(len(G))
    bt = G.argmax(axis=1)
    best = G[r, bt].copy()
    second = np.full(len(G), -np.inf, np.float32)
    if G.shape[1] > 1:
        G[r, bt] = -np.inf
        second = G.max(axis=1)
        G[r, bt] = best
    col_arg = G.argmax(axis=0)
    return bt, (256 - best) / 2, (256 - second) / 2, col_arg


def test_all_pairs_kernel_equals_matrix_product() -> None:
    rng = np.random.default_rng(3)
    base = rng.integers(0, 256, size=(6, 32), dtype=np.uint8)
    for n, m in ((300, 200), (40, 1), (1, 50)):
        a = descriptors_with_ties(rng, n, base)
        b = descriptors_with_ties(rng, m, base)
        best_t, d1, d2, col_arg = all_pairs_nearest(descriptor_words(a), descriptor_words(b))
        ref_t, ref_d1, ref_d2, ref_col = reference_all_pairs(a, b)
        np.testing.assert_array_equal(best_t, ref_t)
        np.testing.assert_array_equal(d1, ref_d1)
        np.testing.assert_array_equal(np.where(d2 < 0, np.inf, d2), ref_d2)
        np.testing.assert_array_equal(col_arg, ref_col)


def reference_windowed(cur, ref, t, found, keypoints, distinct_px):
    """The (n, k, 32) XOR/popcount and the rival search over the candidates far from the best."""
    cost = np.bitwise_count(cur[:, None, :] ^ ref[t]).sum(axis=2, dtype=np.int32)
    cost[~found] = NO_CANDIDATE_COST
    rows = np.arange(len(cur))
    best = cost.argmin(axis=1)
    t_best = t[rows, best]
    far = np.linalg.norm(keypoints[t] - keypoints[t_best][:, None, :], axis=2) > distinct_px
    rival = np.where(far, cost, NO_CANDIDATE_COST).min(axis=1)
    return best, cost[rows, best], rival


def test_windowed_kernel_equals_numpy() -> None:
    rng = np.random.default_rng(4)
    base = rng.integers(0, 256, size=(5, 32), dtype=np.uint8)
    ref = descriptors_with_ties(rng, 120, base)
    cur = descriptors_with_ties(rng, 400, base)
    keypoints = rng.integers(0, 40, size=(120, 2)).astype(np.float64)  # distances of exactly 3 px
    t = rng.integers(0, 120, size=(400, 8))
    found = rng.random((400, 8)) < 0.7
    found[:20] = False  # windows with no candidate at all
    t = np.where(found, t, 0)
    got = windowed_costs(descriptor_words(cur), descriptor_words(ref), t, found, keypoints, 3.0)
    for g, r in zip(got, reference_windowed(cur, ref, t, found, keypoints, 3.0), strict=True):
        np.testing.assert_array_equal(g, r)
    assert (got[1][:20] == NO_CANDIDATE_COST).all()
    assert (got[2] < NO_CANDIDATE_COST).any()  # some rivals were found, so the test says something


def test_grid_neighbours_equal_a_kd_tree_query() -> None:
    rng = np.random.default_rng(3)
    ref = rng.uniform([0, 0], [640, 480], (900, 2))
    ref[:40] = ref[0] + rng.normal(0, 3, (40, 2))  # a dense clump: k binds there
    query = np.vstack([rng.uniform([-60, -60], [700, 540], (700, 2)), ref[:5] + 0.5])
    for radius, k in ((40.0, 32), (12.0, 8), (5.0, 1)):
        distance, expected = cKDTree(ref).query(query, k=k, distance_upper_bound=radius)
        expected_found = expected.reshape(len(query), k) < len(ref)
        candidates, found = nearest_in_radius(query, ref, radius, k)
        np.testing.assert_array_equal(found, expected_found)
        np.testing.assert_array_equal(candidates[found], expected.reshape(len(query), k)[found])
        assert np.all(candidates[~found] == 0)
    empty, none_found = nearest_in_radius(query, ref[:0], 10.0, 4)
    assert empty.shape == (len(query), 4) and not none_found.any()
