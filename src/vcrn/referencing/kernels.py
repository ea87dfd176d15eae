"""Numba kernels of registration's descriptor matching (single thread, exact integer costs).

ORB descriptors are read as four uint64 words each, so a Hamming distance is four XORs and four
popcounts; both kernels reproduce the numpy code they replace decision for decision (first
minimum wins a tie, as ``argmin`` does).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from vcrn.core.bits import popcount64

NO_CANDIDATE_COST = 257  # above any Hamming distance of 256-bit descriptors


def descriptor_words(descriptors: np.ndarray) -> np.ndarray:
    """(N, 32) uint8 descriptors as (N, 4) uint64 words (a view when already contiguous)."""
    return np.ascontiguousarray(descriptors).view(np.uint64)


@njit(cache=True)
def all_pairs_nearest(words_query, words_train):
    """Every query's nearest train descriptor over all pairs.

    Returns per query the first train index of least distance, that distance and the second
    least (the least over the other train indices; ``-1`` when there is one train descriptor),
    and per train index the first query of least distance to it.
    """
    n, m = words_query.shape[0], words_train.shape[0]
    best_t = np.zeros(n, np.intp)
    best = np.zeros(n, np.int32)
    second = np.full(n, -1, np.int32)
    col_best = np.full(m, NO_CANDIDATE_COST, np.int32)
    col_arg = np.zeros(m, np.intp)
    for i in range(n):
        d1 = NO_CANDIDATE_COST
        d2 = NO_CANDIDATE_COST
        arg = 0
        for j in range(m):
            d = 0
            for w in range(words_query.shape[1]):
                d += popcount64(words_query[i, w] ^ words_train[j, w])
            if d < d1:
                d2 = d1
                d1 = d
                arg = j
            elif d < d2:
                d2 = d
            if d < col_best[j]:
                col_best[j] = d
                col_arg[j] = i
        best_t[i] = arg
        best[i] = d1
        if m > 1:
            second[i] = d2
    return best_t, best, second, col_arg


@njit(cache=True)
def windowed_costs(words_cur, words_ref, candidates, found, keypoints_ref, distinct_px):
    """Best candidate of each current descriptor among its reference candidates, and its rival.

    ``candidates`` (n, k) are reference rows (``found`` false where a window held fewer than k).
    Returns per row the position in ``candidates`` of the first least distance, that distance
    and the rival's: the least distance of the candidates farther than ``distinct_px`` pixels
    from the best one (``NO_CANDIDATE_COST`` for a missing candidate or none).
    """
    n, k = candidates.shape
    best = np.zeros(n, np.intp)
    d1 = np.zeros(n, np.int32)
    rival = np.zeros(n, np.int32)
    cost = np.empty(k, np.int32)
    for i in range(n):
        lowest = NO_CANDIDATE_COST + 1
        for j in range(k):
            if found[i, j]:
                d = 0
                for w in range(words_cur.shape[1]):
                    d += popcount64(words_cur[i, w] ^ words_ref[candidates[i, j], w])
                cost[j] = d
            else:
                cost[j] = NO_CANDIDATE_COST
            if cost[j] < lowest:
                lowest = cost[j]
                best[i] = j
        d1[i] = lowest
        t_best = candidates[i, best[i]]
        r = NO_CANDIDATE_COST
        for j in range(k):
            dx = keypoints_ref[candidates[i, j], 0] - keypoints_ref[t_best, 0]
            dy = keypoints_ref[candidates[i, j], 1] - keypoints_ref[t_best, 1]
            if np.sqrt(dx * dx + dy * dy) > distinct_px and cost[j] < r:
                r = cost[j]
        rival[i] = r
    return best, d1, rival


@njit(cache=True)
def nearest_in_radius(query_uv, ref_uv, radius, k):
    """The (at most) ``k`` nearest reference keypoints strictly within ``radius`` of each query,
    nearest first, as a KD-tree query with a distance bound gives them, from a uniform grid.

    Returns ``(candidates, found)``, both (n, k): reference rows (0 where ``found`` is false).
    Keypoints are image pixels, so the grid (cells ``radius`` wide) spans the reference's
    bounding box and each query scans the 3 x 3 cells around it.
    """
    n, m = query_uv.shape[0], ref_uv.shape[0]
    candidates = np.zeros((n, k), np.intp)
    found = np.zeros((n, k), np.bool_)
    if m == 0 or n == 0:
        return candidates, found
    x0, y0 = ref_uv[:, 0].min(), ref_uv[:, 1].min()
    cols = int((ref_uv[:, 0].max() - x0) / radius) + 1
    rows = int((ref_uv[:, 1].max() - y0) / radius) + 1
    cell = np.empty(m, np.intp)
    start = np.zeros(rows * cols + 1, np.intp)
    for j in range(m):
        cell[j] = int((ref_uv[j, 1] - y0) / radius) * cols + int((ref_uv[j, 0] - x0) / radius)
        start[cell[j] + 1] += 1
    for c in range(rows * cols):
        start[c + 1] += start[c]
    filled = start[:-1].copy()
    members = np.empty(m, np.intp)
    for j in range(m):
        members[filled[cell[j]]] = j
        filled[cell[j]] += 1
    r2 = radius * radius
    best_d2 = np.empty(k)
    for i in range(n):
        u, v = query_uv[i, 0], query_uv[i, 1]
        cu, cv = int(np.floor((u - x0) / radius)), int(np.floor((v - y0) / radius))
        count = 0
        for gy in range(max(cv - 1, 0), min(cv + 2, rows)):
            for gx in range(max(cu - 1, 0), min(cu + 2, cols)):
                c = gy * cols + gx
                for s in range(start[c], start[c + 1]):
                    j = members[s]
                    dx, dy = ref_uv[j, 0] - u, ref_uv[j, 1] - v
                    d2 = dx * dx + dy * dy
                    if d2 >= r2 or (count == k and d2 >= best_d2[k - 1]):
                        continue
                    # insertion into the sorted list of the k nearest so far (ties: lower row first)
                    p = min(count, k - 1)
                    while p > 0 and (
                        best_d2[p - 1] > d2 or (best_d2[p - 1] == d2 and candidates[i, p - 1] > j)
                    ):
                        best_d2[p] = best_d2[p - 1]
                        candidates[i, p] = candidates[i, p - 1]
                        p -= 1
                    best_d2[p] = d2
                    candidates[i, p] = j
                    count = min(count + 1, k)
        for p in range(count):
            found[i, p] = True
    return candidates, found
