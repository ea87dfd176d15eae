"""Stereo front end: ORB features on the left image, their right-image match on the rectified row
with sub-pixel disparity, triangulation into the left camera frame.

Only the left image is searched for features. A coarse disparity map (OpenCV's block matcher on
both images at 1/4 resolution, so it costs a few ms) gives each left keypoint a guess of its
right column; a zero-mean SSD block match at full resolution within a few pixels of the guess
gives the sub-pixel disparity and checks the surface around it (``block_match``).

Its output, ``StereoFeatures``, is what odometry tracks and what a reference point stores: binary
descriptors with their keypoints and 3D points.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from numba import njit
from scipy.spatial import cKDTree

from vcrn.core.bits import popcount64
from vcrn.core.camera import StereoCamera
from vcrn.core.image import to_gray
from vcrn.odometry.block_match import block_match_rows
from vcrn.params import AboveOne, Count, Fraction, NonNegative, NonNegativeInt, Positive


@dataclass(frozen=True)
class FrontendConfig:
    """Front-end parameters; the same defaults serve every dataset."""

    n_features: Count = 2000  # ORB keypoints per image, at most
    scale_factor: AboveOne = 1.2  # ORB pyramid scale step between levels
    n_levels: Count = 8  # ORB pyramid levels
    fast_threshold: NonNegativeInt = 12  # FAST corner threshold, grey levels
    max_disparity_fraction: Fraction = 0.4  # largest disparity accepted, share of the image width
    min_disparity_px: NonNegative = 1.0  # smallest disparity accepted, px
    coarse_levels: NonNegativeInt = 2  # the coarse disparity map is at 1 / 2**coarse_levels resolution
    coarse_block_px: Count = 9  # StereoBM block size of the coarse disparity map, px (odd, >= 5)
    coarse_uniqueness: NonNegativeInt = 15  # StereoBM uniqueness ratio, percent (its default)
    coarse_texture: NonNegativeInt = 10  # StereoBM texture threshold (its default)
    disparity_growth: AboveOne = 2.0  # coarse search range: this times the last pair's largest disparity
    refine_window_px: Count = 9  # block-matching window side of the subpixel disparity, px
    search_radius_px: Count = 3  # block-matching search around the coarse disparity, px
    max_row_error_px: NonNegative = 1.0  # largest vertical offset of a right match, px
    guess_neighbours: Count = 5  # keypoints without a coarse disparity take their neighbours' median
    max_window_disagreement_px: Positive = 0.3  # largest mean offset of opposite side windows' disparity, px
    check_window_px: Count = 5  # side of the four check windows beside the match, px
    check_offset_px: Count = 4  # distance of the check windows from the match, px
    max_side_slope_px: Positive = 1.5  # largest disparity offset of a side window from the centre, px


@dataclass
class StereoFeatures:
    """Features of one stereo pair. Rows without a stereo match have NaN disparity and 3D point."""

    keypoints: np.ndarray  # (N, 2) float32 left-image pixels
    octaves: np.ndarray  # (N,) int pyramid level of each keypoint
    descriptors: np.ndarray  # (N, 32) uint8 ORB
    disparity: np.ndarray  # (N,) float32, x_left - x_right
    right_y: np.ndarray  # (N,) float32, row of the refined right match
    points_cam: np.ndarray  # (N, 3) float32, left camera frame

    def __len__(self) -> int:
        return len(self.keypoints)

    @property
    def has_depth(self) -> np.ndarray:
        """Mask of features with a stereo match and a 3D point."""
        return np.isfinite(self.disparity)


def pairs_in_windows(
    query_xy: np.ndarray, train_xy: np.ndarray, rx: np.ndarray | float, ry: np.ndarray | float
) -> tuple[np.ndarray, np.ndarray]:
    """All index pairs (q, t) with ``|dx| <= rx`` and ``|dy| <= ry`` (per-query radii allowed).

    Train points are binned on a grid of the largest radius, so each query only looks at its 3x3
    neighbouring cells: cost grows with the number of true neighbours, not with N*M.
    """
    nq = len(query_xy)
    if nq == 0 or len(train_xy) == 0:
        return np.empty(0, np.intp), np.empty(0, np.intp)
    rx = np.ascontiguousarray(np.broadcast_to(np.asarray(rx, dtype=float), (nq,)))
    ry = np.ascontiguousarray(np.broadcast_to(np.asarray(ry, dtype=float), (nq,)))
    cell_x, cell_y = max(rx.max(), 1e-6), max(ry.max(), 1e-6)
    # one dtype for both point sets: what numpy promotes their differences to anyway
    dtype = np.result_type(query_xy, train_xy)
    query_xy = np.ascontiguousarray(query_xy, dtype)
    train_xy = np.ascontiguousarray(train_xy, dtype)
    origin = np.minimum(query_xy.min(axis=0), train_xy.min(axis=0)) - 1.0
    tcx = ((train_xy[:, 0] - origin[0]) // cell_x).astype(np.int64)
    tcy = ((train_xy[:, 1] - origin[1]) // cell_y).astype(np.int64)
    qcx = ((query_xy[:, 0] - origin[0]) // cell_x).astype(np.int64)
    qcy = ((query_xy[:, 1] - origin[1]) // cell_y).astype(np.int64)
    ncols = int(max(tcx.max(), qcx.max())) + 3
    train_keys = tcy * ncols + tcx
    query_keys = qcy * ncols + qcx
    order = np.argsort(train_keys, kind="stable")
    return _pairs_in_cells(
        query_xy,
        train_xy,
        rx,
        ry,
        query_keys,
        np.argsort(query_keys, kind="stable"),
        train_keys[order],
        order,
        ncols,
    )


@njit(cache=True)
def _pairs_in_cells(query_xy, train_xy, rx, ry, query_keys, query_order, sorted_keys, order, ncols):
    """``pairs_in_windows`` from the grid cells' keys: pairs grouped by neighbour cell (row-major
    from the upper left), then by query, then by train index."""
    nq, nt = len(query_xy), len(train_xy)
    # each query's range of train points in each neighbour cell, by a merge of the sorted keys
    lo = np.empty((9, nq), np.int64)
    hi = np.empty((9, nq), np.int64)
    total = 0
    for cell in range(9):
        offset = (cell // 3 - 1) * ncols + cell % 3 - 1
        j = 0
        for q in query_order:
            key = query_keys[q] + offset
            while j < nt and sorted_keys[j] < key:
                j += 1
            end = j
            while end < nt and sorted_keys[end] == key:
                end += 1
            lo[cell, q], hi[cell, q] = j, end
            total += end - j
    q_out = np.empty(total, np.intp)
    t_out = np.empty(total, np.intp)
    n = 0
    for cell in range(9):
        for q in range(nq):
            for s in range(lo[cell, q], hi[cell, q]):
                t = order[s]
                near_x = abs(train_xy[t, 0] - query_xy[q, 0]) <= rx[q]
                if near_x and abs(train_xy[t, 1] - query_xy[q, 1]) <= ry[q]:
                    q_out[n] = q
                    t_out[n] = t
                    n += 1
    return q_out[:n], t_out[:n]


def hamming(
    a: np.ndarray, b: np.ndarray, rows_a: np.ndarray | None = None, rows_b: np.ndarray | None = None
) -> np.ndarray:
    """Hamming distances of (N, 32) uint8 descriptors: ``a[rows_a[i]]`` to ``b[rows_b[i]]``, or
    row by row of two equally long arrays when no rows are given (int32)."""
    words_a = np.ascontiguousarray(a).view(np.uint64)
    words_b = np.ascontiguousarray(b).view(np.uint64)
    if rows_a is None or rows_b is None:
        if len(words_a) != len(words_b):
            raise ValueError(f"hamming: {len(words_a)} and {len(words_b)} descriptors, no rows given")
        rows_a = rows_b = np.arange(len(words_a))
    return _hamming_rows(words_a, words_b, np.asarray(rows_a, np.intp), np.asarray(rows_b, np.intp))


@njit(cache=True)
def _hamming_rows(words_a, words_b, rows_a, rows_b):
    """Set bits of ``words_a[rows_a[i]] ^ words_b[rows_b[i]]`` for each i."""
    out = np.empty(len(rows_a), np.int32)
    for i in range(len(rows_a)):
        total = 0
        for w in range(words_a.shape[1]):
            total += popcount64(words_a[rows_a[i], w] ^ words_b[rows_b[i], w])
        out[i] = total
    return out


def best_per_query(
    q: np.ndarray,
    t: np.ndarray,
    cost: np.ndarray,
    train_xy: np.ndarray | None = None,
    ratio: float = 1.0,
    distinct_px: np.ndarray | float = 0.0,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """For each query index its lowest-cost candidate, then one query per train index (mutual).

    With ``ratio < 1`` a best candidate is kept only if every candidate farther than
    ``distinct_px`` (per query, or one value) from it in ``train_xy`` costs more than
    ``best / ratio``: repeated texture gives near-equal matches at different places, and neither
    can be trusted.
    """
    if len(q) == 0:
        empty = np.empty(0, np.intp)
        return empty, empty, np.empty(0, cost.dtype)
    cost = cost.astype(np.int64)
    use_ratio = ratio < 1.0 and train_xy is not None
    limit = np.asarray(distinct_px, dtype=float)
    if limit.ndim == 0:
        limit = np.full(int(q.max()) + 1, limit)
    xy = train_xy if use_ratio else np.zeros((int(t.max()) + 1, 2))
    return _best_per_query(q, t, cost, xy, ratio if use_ratio else 1.0, limit, use_ratio)


@njit(cache=True)
def _best_per_query(q, t, cost, train_xy, ratio, limit, use_ratio):
    """``best_per_query`` in one pass per stage: among equal costs the earlier pair wins, and among
    queries of equal cost for one train index the lower query index; output sorted by train."""
    nq, nt = q.max() + 1, t.max() + 1
    best_t = np.full(nq, -1, np.intp)
    best_cost = np.zeros(nq, np.int64)
    for i in range(len(q)):
        if best_t[q[i]] < 0 or cost[i] < best_cost[q[i]]:
            best_t[q[i]] = t[i]
            best_cost[q[i]] = cost[i]
    if use_ratio:
        rival = np.full(nq, np.iinfo(np.int64).max // 4, np.int64)
        for i in range(len(q)):
            b = best_t[q[i]]
            dx = train_xy[t[i], 0] - train_xy[b, 0]
            dy = train_xy[t[i], 1] - train_xy[b, 1]
            if np.sqrt(dx * dx + dy * dy) > limit[q[i]]:
                rival[q[i]] = min(rival[q[i]], cost[i])
        for j in range(nq):
            if best_t[j] >= 0 and best_cost[j] >= ratio * rival[j]:
                best_t[j] = -1
    owner = np.full(nt, -1, np.intp)
    for j in range(nq):
        b = best_t[j]
        if b >= 0 and (owner[b] < 0 or best_cost[j] < best_cost[owner[b]]):
            owner[b] = j
    keep = np.flatnonzero(owner >= 0)
    q_out = owner[keep]
    return q_out, keep.astype(np.intp), best_cost[q_out]


class StereoFrontend:
    """Extracts ``StereoFeatures`` from rectified grayscale stereo pairs."""

    def __init__(self, camera: StereoCamera, config: FrontendConfig | None = None) -> None:
        self.camera = camera
        self.config = config or FrontendConfig()
        c = self.config
        self.orb = cv2.ORB_create(
            nfeatures=c.n_features,
            scaleFactor=c.scale_factor,
            nlevels=c.n_levels,
            fastThreshold=c.fast_threshold,
        )
        self.level_scale = c.scale_factor ** np.arange(c.n_levels + 1)
        self.max_disparity = c.max_disparity_fraction * camera.width
        # as many halvings as leave the coarse images a few blocks across
        levels, side = 0, min(camera.width, camera.height)
        while levels < c.coarse_levels and side >> (levels + 1) >= 4 * c.coarse_block_px:
            levels += 1
        self.coarse_halvings = levels
        self._coarse_matchers: dict[int, cv2.StereoBM] = {}

    def coarse_range(self, largest_disparity: float) -> int:
        """StereoBM's number of disparities (a multiple of 16) at the coarse level that covers
        full-resolution disparities up to ``largest_disparity`` (at most ``max_disparity``)."""
        d = min(largest_disparity, self.max_disparity) / 2**self.coarse_halvings
        return 16 * max(int(np.ceil(d / 16)), 1)

    def _coarse_matcher(self, disparities: int) -> cv2.StereoBM:
        if disparities not in self._coarse_matchers:
            c = self.config
            m = cv2.StereoBM_create(disparities, c.coarse_block_px)
            m.setUniquenessRatio(c.coarse_uniqueness)
            m.setTextureThreshold(c.coarse_texture)
            m.setSpeckleWindowSize(0)
            self._coarse_matchers[disparities] = m
        return self._coarse_matchers[disparities]

    def detect(self, image: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """ORB keypoints (N, 2), octaves (N,) and descriptors (N, 32) of one image."""
        keypoints, descriptors = self.orb.detectAndCompute(image, None)
        if descriptors is None or not keypoints:
            return np.empty((0, 2), np.float32), np.empty(0, int), np.empty((0, 32), np.uint8)
        octaves = np.array([k.octave for k in keypoints], dtype=int)
        # OpenCV scales level coordinates by s; the pixel-centre convention puts the level pixel
        # centre at (x + 0.5) s - 0.5, so without this every level > 0 is off by (s - 1) / 2 px
        xy = cv2.KeyPoint_convert(keypoints).reshape(-1, 2)
        xy += (0.5 * (self.level_scale[octaves] - 1.0)).astype(np.float32)[:, None]
        return xy, octaves, descriptors

    def process(self, left: np.ndarray, right: np.ndarray) -> StereoFeatures:
        """Features of a stereo pair (RGB or grayscale)."""
        return self.features(to_gray(left), to_gray(right))

    def features(
        self, left: np.ndarray, right: np.ndarray, previous: StereoFeatures | None = None
    ) -> StereoFeatures:
        """Features of the left image of a grayscale pair, matched on the right image's rows and
        triangulated. ``previous``, the features of the pair before in a sequence, bounds the
        coarse search: the scene's depth changes little from one pair to the next, and the
        coarse matcher's cost grows with its disparity range."""
        kl, ol, dl = self.detect(left)
        n = len(kl)
        disparity = np.full(n, np.nan, np.float32)
        right_y = np.full(n, np.nan, np.float32)
        largest = self.max_disparity
        if previous is not None and previous.has_depth.any():
            largest = self.config.disparity_growth * float(np.nanmax(previous.disparity))
        if n:
            self._match_rows(left, right, kl, disparity, right_y, self.coarse_range(largest))
        points = np.full((n, 3), np.nan, np.float32)
        ok = np.isfinite(disparity)
        points[ok] = self.camera.triangulate(kl[ok], disparity[ok])
        return StereoFeatures(kl, ol, dl, disparity, right_y, points)

    def coarse_disparity(
        self, left: np.ndarray, right: np.ndarray, keypoints: np.ndarray, disparities: int
    ) -> np.ndarray:
        """Each keypoint's disparity (full-resolution px) from the coarse block matcher searching
        ``disparities`` coarse pixels (``coarse_range``); NaN where it found none. Both images are
        padded on the left by that range, so that the matcher also covers the left strip it would
        otherwise leave out."""
        for _ in range(self.coarse_halvings):
            left, right = cv2.pyrDown(left), cv2.pyrDown(right)
        pad = disparities
        left = cv2.copyMakeBorder(left, 0, 0, pad, 0, cv2.BORDER_REPLICATE)
        right = cv2.copyMakeBorder(right, 0, 0, pad, 0, cv2.BORDER_REPLICATE)
        coarse = self._coarse_matcher(disparities).compute(left, right)  # fixed point, 1/16 px; < 0: none
        s = 2**self.coarse_halvings
        h, w = coarse.shape
        x = np.clip(np.rint((keypoints[:, 0] + 0.5) / s - 0.5).astype(int) + pad, pad, w - 1)
        y = np.clip(np.rint((keypoints[:, 1] + 0.5) / s - 0.5).astype(int), 0, h - 1)
        d = coarse[y, x].astype(np.float32) * (s / 16.0)
        return np.where(d > 0, d, np.nan).astype(np.float32)

    def _match_rows(self, left, right, kl, disparity, right_y, coarse_disparities: int) -> None:
        c = self.config
        guess = self.coarse_disparity(left, right, kl, coarse_disparities)
        q = np.flatnonzero(np.isfinite(guess))
        x_right = kl[q, 0] - guess[q]
        if len(q) >= c.guess_neighbours:
            q, x_right = self._guess_unmatched(kl, q, x_right)
        if len(q) == 0:
            return
        d, dy, ok = block_match_rows(
            left,
            right,
            kl[q],
            x_right,
            c.search_radius_px,
            c.refine_window_px,
            c.check_window_px,
            c.check_offset_px,
            c.max_window_disagreement_px,
            c.max_side_slope_px,
        )
        ok &= (np.abs(dy) <= c.max_row_error_px) & (d >= c.min_disparity_px) & (d <= self.max_disparity)
        disparity[q[ok]] = d[ok]
        right_y[q[ok]] = np.rint(kl[q[ok], 1]) + dy[ok]  # dy is the window centre's

    def _guess_unmatched(
        self, kl: np.ndarray, q: np.ndarray, x_right: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """Add the left keypoints without a coarse disparity, their disparity guessed from the
        median of their nearest neighbours' (the coarse matcher leaves out weak texture)."""
        k = self.config.guess_neighbours
        is_unmatched = np.ones(len(kl), bool)
        is_unmatched[q] = False
        unmatched = np.flatnonzero(is_unmatched)
        if len(unmatched) == 0:
            return q, x_right
        _, nn = cKDTree(kl[q]).query(kl[unmatched], k=k)
        d_guess = np.median((kl[q, 0] - x_right)[nn], axis=1)
        q_all = np.concatenate([q, unmatched])
        x_all = np.concatenate([x_right, kl[unmatched, 0] - d_guess]).astype(np.float32)
        return q_all, x_all


MAX_GAIN = 4.0  # the most flatten_illumination brightens (or darkens) a region


def flatten_illumination(gray: np.ndarray, sigma_fraction: float) -> np.ndarray:
    """Divide out the image's low-frequency brightness (vignetting, the vehicle's own lamps),
    within ``MAX_GAIN`` either way: a Gaussian blur (``sigma_fraction`` of the width) of the image
    at 1/8 resolution, the result at the image's mean level. ``sigma_fraction`` 0 returns the
    image unchanged. ``odometry`` says why."""
    if sigma_fraction <= 0:
        return gray
    h, w = gray.shape
    small = gray
    for _ in range(3):  # three 2x area halvings: OpenCV's fast path, 8x faster than one 8x
        small = cv2.resize(
            small, (max(small.shape[1] // 2, 1), max(small.shape[0] // 2, 1)), interpolation=cv2.INTER_AREA
        )
    sigma = max(sigma_fraction * small.shape[1], 0.5)
    blurred = cv2.GaussianBlur(small.astype(np.float32), (0, 0), sigma, borderType=cv2.BORDER_REFLECT)
    # float: no steps in the gain; bounded, so that a dark region's noise is not blown up
    gain = np.clip(float(blurred.mean()) / np.maximum(blurred, 1.0), 1.0 / MAX_GAIN, MAX_GAIN)
    gain = cv2.resize(gain, (w, h), interpolation=cv2.INTER_LINEAR)
    return cv2.multiply(gray, gain, dtype=cv2.CV_8U)  # rounded and saturated in one pass
