"""The numba block-matching kernel against the former numpy implementation on real images."""

import cv2
import numpy as np
from skimage import data as skdata

from vcrn.odometry.block_match import block_match_rows

# the front end's defaults: radius, window, side window, side offset, disagreement, slope
PARAMS = (3, 9, 5, 4, 0.3, 1.5)


def middlebury_points(n_features: int = 3000):
    """Left ORB corners of the Middlebury pair, right columns guessed from the ground truth
    disparity within +-1.5 px (the kernel's search radius is 3), NaN where it is unknown."""
    left, right, disp = skdata.stereo_motorcycle()
    left = cv2.cvtColor(left, cv2.COLOR_RGB2GRAY)
    right = cv2.cvtColor(right, cv2.COLOR_RGB2GRAY)
    uv = cv2.KeyPoint_convert(cv2.ORB_create(n_features).detect(left, None)).reshape(-1, 2)
    truth = disp[np.rint(uv[:, 1]).astype(int), np.rint(uv[:, 0]).astype(int)]
    rng = np.random.default_rng(0)
    guess = uv[:, 0] - np.where(np.isfinite(truth), truth, np.nan) + rng.uniform(-1.5, 1.5, len(uv))
    return left, right, uv, guess.astype(np.float32)


def test_kernel_matches_the_numpy_reference_on_middlebury():
    left, right, uv, guess = middlebury_points()
    d, dy, ok = block_match_rows(left, right, uv, guess, *PARAMS)
    d_ref, dy_ref, ok_ref = reference_block_match_rows(left, right, uv, guess, *PARAMS)
    assert ok.sum() >= 500
    assert np.array_equal(ok, ok_ref)
    # the reference sums in float32 (its variances lose ~1e-7 relative), the kernel in exact
    # integers: sub-pixel positions agree to float32 noise, not bit for bit
    assert np.abs(d[ok] - d_ref[ok]).max() <= 0.01
    assert np.median(np.abs(d[ok] - d_ref[ok])) <= 1e-4
    assert np.abs(dy[ok] - dy_ref[ok]).max() <= 1e-3


def test_points_whose_windows_leave_the_images_are_rejected():
    left, right, uv, guess = middlebury_points(500)
    h, w = left.shape
    uv = np.vstack([uv, [[3.0, 100.0], [100.0, h - 2.0], [w - 3.0, 100.0]]]).astype(np.float32)
    guess = np.concatenate([guess, [1.0, 90.0, w - 3.0]]).astype(np.float32)
    guess[0] = np.nan
    d, dy, ok = block_match_rows(left, right, uv, guess, *PARAMS)
    assert not ok[0] and not ok[-3:].any()
    assert np.isnan(d[[0, -3, -2, -1]]).all() and np.isnan(dy[[0, -3, -2, -1]]).all()
    assert ok.sum() > 50


def test_sub_pixel_keypoints_get_the_disparity_of_their_window():
    """Keypoints of coarser pyramid levels sit between pixels: the disparity is the window's,
    not shifted by the keypoint's own sub-pixel offset from the window's centre."""
    left = cv2.cvtColor(skdata.stereo_motorcycle()[0], cv2.COLOR_RGB2GRAY)
    right = np.zeros_like(left)
    right[:, :-7] = left[:, 7:]
    uv = cv2.KeyPoint_convert(cv2.ORB_create(500).detect(left, None)).reshape(-1, 2)
    uv = (np.rint(uv) + np.random.default_rng(1).uniform(-0.5, 0.5, uv.shape)).astype(np.float32)
    d, _, ok = block_match_rows(left, right, uv, uv[:, 0] - 8.0, *PARAMS)
    assert ok.sum() > 100
    assert np.median(np.abs(d[ok] - 7.0)) < 0.05


def test_a_shifted_copy_gives_the_shift():
    """A right image that is the left one shifted by 7 px: every accepted match is at the right
    integer shift (the parabola through a non-quadratic cost leaves a sub-pixel bias)."""
    left = cv2.cvtColor(skdata.stereo_motorcycle()[0], cv2.COLOR_RGB2GRAY)
    right = np.zeros_like(left)
    right[:, :-7] = left[:, 7:]
    uv = cv2.KeyPoint_convert(cv2.ORB_create(500).detect(left, None)).reshape(-1, 2)
    uv = np.rint(uv).astype(np.float32)
    d, dy, ok = block_match_rows(left, right, uv, uv[:, 0] - 8.0, *PARAMS)
    assert ok.sum() > 100
    assert np.abs(d[ok] - 7.0).max() < 0.5 and np.median(np.abs(d[ok] - 7.0)) < 0.05
    assert np.abs(dy[ok]).max() < 0.5


def reference_block_match_rows(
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
    """The former numpy implementation of ``block_match_rows`` (same contract), kept as the
    reference: float32 sums over stacked windows. All windows are masks over one region, so the
    costs of every shift come from three batched matrix products."""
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
    d[idx] = (np.rint(uv_left[idx, 0]) - x_match).astype(np.float32)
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
