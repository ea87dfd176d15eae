"""Numba kernels of registration's descriptor matching (single thread, exact integer costs).

ORB descriptors are read as four uint64 words each, so a Hamming distance is four XORs and four
popcounts; both kernels reproduce the numpy code they replace decision for decision (first
minimum wins a tie, as ``argmin`` does).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from vcrn.frontend import popcount64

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
