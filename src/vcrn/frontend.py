"""Stereo front end: ORB features on the left image, left/right matching on rectified rows with
sub-pixel disparity, triangulation into the left camera frame.

Its output, ``StereoFeatures``, is what odometry tracks and what a reference point stores: binary
descriptors with their keypoints and 3D points.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from scipy.spatial import cKDTree

from vcrn.camera import StereoCamera


@dataclass(frozen=True)
class FrontendConfig:
    """Front-end parameters; the same defaults serve every dataset."""

    n_features: int = 2000
    scale_factor: float = 1.2
    n_levels: int = 8
    fast_threshold: int = 12
    max_hamming: int = 80
    stereo_ratio: float = 0.9
    row_tolerance_px: float = 2.0
    max_disparity_fraction: float = 0.4
    min_disparity_px: float = 1.0
    refine_window_px: int = 9
    search_radius_px: int = 3
    max_row_error_px: float = 1.0
    densify: bool = True
    densify_neighbours: int = 5
    max_window_disagreement_px: float = 0.3
    check_window_px: int = 5
    check_offset_px: int = 4
    max_side_slope_px: float = 1.5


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


def hamming(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise Hamming distance of two (N, 32) uint8 descriptor arrays (compared as 4 uint64)."""
    x = np.ascontiguousarray(a).view(np.uint64) ^ np.ascontiguousarray(b).view(np.uint64)
    return np.bitwise_count(x).sum(axis=1, dtype=np.int32)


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

    def detect(self, image: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """ORB keypoints (N, 2), octaves (N,) and descriptors (N, 32) of one image."""
        keypoints, descriptors = self.orb.detectAndCompute(image, None)
        if descriptors is None or not keypoints:
            return np.empty((0, 2), np.float32), np.empty(0, int), np.empty((0, 32), np.uint8)
        octaves = np.array([k.octave for k in keypoints], dtype=int)
        # OpenCV scales level coordinates by s; the pixel-centre convention puts the level pixel
        # centre at (x + 0.5) s - 0.5, so without this every level > 0 is off by (s - 1) / 2 px
        xy = np.array([k.pt for k in keypoints], dtype=np.float32)
        xy += (0.5 * (self.level_scale[octaves] - 1.0)).astype(np.float32)[:, None]
        return xy, octaves, descriptors

    def process(self, left: np.ndarray, right: np.ndarray) -> StereoFeatures:
        """Features of the left image, matched on the right image's rows and triangulated."""
        left = to_gray(left)
        right = to_gray(right)
        kl, ol, dl = self.detect(left)
        kr, orr, dr = self.detect(right)
        n = len(kl)
        disparity = np.full(n, np.nan, np.float32)
        right_y = np.full(n, np.nan, np.float32)
        if n and len(kr):
            self._match_rows(left, right, kl, ol, dl, kr, orr, dr, disparity, right_y)
        points = np.full((n, 3), np.nan, np.float32)
        ok = np.isfinite(disparity)
        points[ok] = self.camera.triangulate(kl[ok], disparity[ok])
        return StereoFeatures(kl, ol, dl, disparity, right_y, points)

    def _match_rows(self, left, right, kl, ol, dl, kr, orr, dr, disparity, right_y) -> None:
        c = self.config
        max_disp = c.max_disparity_fraction * self.camera.width
        scale = self.level_scale[ol]
        # per octave: rows within the level's tolerance, right corners up to max_disp to the left
        # and at most one level apart
        q_parts, t_parts = [], []
        for level in np.unique(ol):
            qi = np.flatnonzero(ol == level)
            ti = np.flatnonzero(np.abs(orr - level) <= 1)
            q, t = pairs_in_windows(
                kl[qi] - np.array([max_disp / 2, 0], np.float32),
                kr[ti],
                max_disp / 2,
                c.row_tolerance_px * self.level_scale[level],
            )
            q_parts.append(qi[q])
            t_parts.append(ti[t])
        q, t = np.concatenate(q_parts), np.concatenate(t_parts)
        q, t = q[kl[q, 0] >= kr[t, 0]], t[kl[q, 0] >= kr[t, 0]]
        cost = hamming(dl[q], dr[t])
        q, t, cost = best_per_query(q, t, cost, kr, c.stereo_ratio, 2.0 * scale)
        good = cost <= c.max_hamming
        q, t = q[good], t[good]
        if len(q) == 0:
            return
        x_right = kr[t, 0]
        if c.densify and len(q) >= c.densify_neighbours:
            q, x_right = self._guess_unmatched(kl, q, x_right)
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
        ok &= (np.abs(dy) <= c.max_row_error_px) & (d >= c.min_disparity_px) & (d <= max_disp)
        disparity[q[ok]] = d[ok]
        right_y[q[ok]] = kl[q[ok], 1] + dy[ok]

    def _guess_unmatched(
        self, kl: np.ndarray, q: np.ndarray, x_right: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """Add left keypoints without a right ORB match, their disparity guessed from the median
        of their nearest matched neighbours (the right detector misses many corners)."""
        k = self.config.densify_neighbours
        unmatched = np.setdiff1d(np.arange(len(kl)), q)
        if len(unmatched) == 0:
            return q, x_right
        _, nn = cKDTree(kl[q]).query(kl[unmatched], k=k)
        d_guess = np.median((kl[q, 0] - x_right)[nn], axis=1)
        q_all = np.concatenate([q, unmatched])
        x_all = np.concatenate([x_right, kl[unmatched, 0] - d_guess]).astype(np.float32)
        return q_all, x_all


def block_match_rows(
    left: np.ndarray,
    right: np.ndarray,
    uv_left: np.ndarray,
    x_right_guess: np.ndarray,
    radius: int,
    window: int,
    side_window: int,
    side_offset: int,
    max_side_disagreement: float,
    max_side_slope: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Sub-pixel disparity by zero-mean SSD block matching along the rectified row.

    Each left window is compared with the right image at integer shifts within ``radius`` of
    the guess; a parabola through the minimum gives the sub-pixel disparity. Four small windows
    beside it (``side_offset`` px left, right, above, below) check the surface: on a slanted
    plane opposite sides differ symmetrically (their mean equals the centre's disparity), at a
    depth edge one side jumps and the point is a silhouette that moves with the viewpoint. A
    parabola across the rows at the best shift gives the vertical offset ``dy``
    (zero for a well rectified pair). All windows are masks over one region, so the costs of
    every shift come from three batched matrix products.

    Returns ``(disparity, dy, ok)`` per point.
    """
    n = len(uv_left)
    h = max(window // 2, side_offset + side_window // 2)
    size = 2 * h + 1
    H, W = left.shape
    finite = np.isfinite(x_right_guess)
    xi = np.rint(uv_left[:, 0]).astype(np.int64)
    yi = np.rint(uv_left[:, 1]).astype(np.int64)
    xr = np.rint(np.where(finite, x_right_guess, 0.0)).astype(np.int64)
    ok = finite & (yi - h - 1 >= 0) & (yi + h + 1 < H) & (xi - h >= 0) & (xi + h < W)
    ok &= (xr - radius - h >= 0) & (xr + radius + h < W)
    d = np.full(n, np.nan, np.float32)
    dy = np.full(n, np.nan, np.float32)
    idx = np.flatnonzero(ok)
    if len(idx) == 0:
        return d, dy, ok
    boxes = _window_boxes(size, window, side_window, side_offset)
    off = np.arange(-h, h + 1)
    L = left[yi[idx, None, None] + off[None, :, None], xi[idx, None, None] + off[None, None, :]]
    L = L.astype(np.float32)
    rows = np.arange(-h - 1, h + 2)
    cols = np.arange(-radius - h, radius + h + 1)
    strip = right[yi[idx, None, None] + rows[None, :, None], xr[idx, None, None] + cols[None, None, :]]
    strip = strip.astype(np.float32)
    cand = np.lib.stride_tricks.sliding_window_view(strip[:, 1:-1, :], size, axis=2).transpose(0, 2, 1, 3)
    area = np.array([(y1 - y0) * (x1 - x0) for y0, y1, x0, x1 in boxes], np.float32)
    sum_L = _box_sums(L, boxes)  # (m, 5)
    sum_L2 = _box_sums(L * L, boxes)
    sum_R = _box_sums(cand, boxes)  # (m, K, 5)
    sum_R2 = _box_sums(cand * cand, boxes)
    sum_LR = _box_sums(cand * L[:, None], boxes)
    # zero-mean SSD over each window: both variances minus twice the covariance
    ssd = (sum_L2 - sum_L**2 / area)[:, None, :] + sum_R2 - sum_R**2 / area
    ssd -= 2.0 * (sum_LR - sum_L[:, None, :] * sum_R / area)
    best, sub, agree = _parabola_min(ssd[:, :, 0])
    side = []
    for j in range(1, len(boxes)):
        b, s_, inside = _parabola_min(ssd[:, :, j])
        agree &= inside
        side.append(b + s_ - best - sub)
    # on a slanted surface opposite sides differ symmetrically; at a depth edge one side jumps
    for a, b in ((side[0], side[1]), (side[2], side[3])):
        agree &= np.abs(0.5 * (a + b)) <= max_side_disagreement
        agree &= np.maximum(np.abs(a), np.abs(b)) <= max_side_slope
    # vertical offset: the main window's cost one row up and one row down at the best shift
    rr = np.arange(len(idx))
    y0, y1, x0, x1 = boxes[0]
    at_best = np.lib.stride_tricks.sliding_window_view(strip, size, axis=2)[rr, :, best, :]
    main_L = L[:, y0:y1, x0:x1]
    main_L = main_L - main_L.mean(axis=(1, 2), keepdims=True)
    centre = ssd[rr, best, 0]
    vert = []
    for r0 in (0, 2):
        patch = at_best[:, r0 + y0 : r0 + y1, x0:x1]
        vert.append(((main_L - (patch - patch.mean(axis=(1, 2), keepdims=True))) ** 2).sum(axis=(1, 2)))
    denom = vert[0] - 2 * centre + vert[1]
    v_ok = denom > 0
    dy_sub = np.where(v_ok, 0.5 * (vert[0] - vert[1]) / np.where(v_ok, denom, 1.0), 0.0)
    x_match = xr[idx] - radius + best + sub
    d[idx] = (uv_left[idx, 0] - x_match).astype(np.float32)
    dy[idx] = dy_sub.astype(np.float32)
    ok[idx] = agree & v_ok
    return d, dy, ok


def _box_sums(images: np.ndarray, boxes: list[tuple[int, int, int, int]]) -> np.ndarray:
    """Sums of ``images[..., y0:y1, x0:x1]`` for each box (y0, y1, x0, x1): shape (..., B)."""
    return np.stack([images[..., y0:y1, x0:x1].sum(axis=(-2, -1)) for y0, y1, x0, x1 in boxes], axis=-1)


def _window_boxes(
    size: int, window: int, side_window: int, side_offset: int
) -> list[tuple[int, int, int, int]]:
    """The main window and the four side windows as (y0, y1, x0, x1) inside a ``size`` square."""
    c = size // 2
    out = []
    for dx, dy, w in (
        (0, 0, window),
        (-side_offset, 0, side_window),
        (side_offset, 0, side_window),
        (0, -side_offset, side_window),
        (0, side_offset, side_window),
    ):
        r = w // 2
        out.append((c + dy - r, c + dy + r + 1, c + dx - r, c + dx + r + 1))
    return out


def _parabola_min(costs: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Integer argmin per row, sub-pixel offset by a parabola, and whether it is interior."""
    best = np.argmin(costs, axis=1)
    inside = (best > 0) & (best < costs.shape[1] - 1)
    b = np.clip(best, 1, costs.shape[1] - 2)
    r = np.arange(len(costs))
    c0, c1, c2 = costs[r, b - 1], costs[r, b], costs[r, b + 1]
    denom = c0 - 2 * c1 + c2
    inside &= denom > 0
    sub = np.where(inside, 0.5 * (c0 - c2) / np.where(denom > 0, denom, 1.0), 0.0)
    return best, sub, inside


def to_gray(image: np.ndarray) -> np.ndarray:
    """Grayscale uint8 (H, W) of an RGB, single-channel or grayscale image."""
    image = np.asarray(image)
    if image.ndim == 3 and image.shape[2] == 3:
        image = cv2.cvtColor(np.ascontiguousarray(image), cv2.COLOR_RGB2GRAY)
    elif image.ndim == 3 and image.shape[2] == 1:
        image = image[:, :, 0]
    if image.ndim != 2:
        raise ValueError(f"expected an (H, W) or (H, W, 3) image, got shape {image.shape}")
    if image.dtype != np.uint8:
        image = np.clip(image, 0, 255).astype(np.uint8)
    return np.ascontiguousarray(image)
