"""Sub-pixel stereo disparity by zero-mean SSD block matching along rectified rows (numba kernel).

Zero-mean SSD of a window of ``n`` pixels with differences ``D = L - R`` is
``sum(D^2) - sum(D)^2 / n``; the kernel keeps ``n * sum(D^2) - sum(D)^2``, an exact integer for
8-bit images, so the costs carry no rounding and the comparisons between shifts are exact (every
use of a window's costs, argmin and parabola, is invariant to the common factor ``n``).
"""

from __future__ import annotations

import numpy as np
from numba import njit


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
    """Sub-pixel disparity of left points near a guessed right column; ``(disparity, dy, ok)``.

    The window is centred on the pixel nearest each left point, and the disparity and ``dy``
    are those of that pixel: a keypoint of a coarser pyramid level sits between pixels, and its
    offset from the window's centre is not a disparity (counting it as one added +-0.5 px of
    noise). Each left window is compared with the right image at integer shifts within
    ``radius`` of the guess; a parabola through the minimum gives the sub-pixel disparity. Four
    small windows beside it (``side_offset`` px left, right, above, below) check the surface: on
    a slanted plane opposite sides differ symmetrically (their mean equals the centre's
    disparity), at a depth edge one side jumps and the point is a silhouette that moves with the
    viewpoint. A parabola across the rows at the best shift gives the vertical offset ``dy``
    (zero for a well rectified pair). Points whose windows leave the images, or with a NaN guess,
    are not ok.
    """
    n = len(uv_left)
    h = max(window // 2, side_offset + side_window // 2)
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
    x_match, dy_idx, ok_idx = _match_kernel(
        np.ascontiguousarray(left, dtype=np.uint8),
        np.ascontiguousarray(right, dtype=np.uint8),
        xi[idx],
        yi[idx],
        xr[idx],
        radius,
        window // 2,
        side_window // 2,
        side_offset,
        max_side_disagreement,
        max_side_slope,
    )
    d[idx] = (xi[idx] - x_match).astype(np.float32)
    dy[idx] = dy_idx.astype(np.float32)
    ok[idx] = ok_idx
    return d, dy, ok


@njit(cache=True)
def _window_cost(left, right, y_left, x_left, y_right, x_right, half) -> float:
    """``n * sum(D^2) - sum(D)^2`` of the left and right squares of half-size ``half``."""
    s = np.int32(0)
    s2 = np.int32(0)
    for r in range(-half, half + 1):
        for c in range(-half, half + 1):
            diff = np.int32(left[y_left + r, x_left + c]) - np.int32(right[y_right + r, x_right + c])
            s += diff
            s2 += diff * diff
    n = (2 * half + 1) * (2 * half + 1)
    return float(np.int64(n) * s2 - np.int64(s) * s)


@njit(cache=True)
def _shift_costs(left_patch, right_strip, row, col, half, out, s, s2) -> None:
    """``out[k]``: cost of the left square centred at (``row``, ``col``) of the patch against
    the right square ``k`` columns further in the strip. The accumulators run over all
    ``len(s)`` shifts (a multiple of 8, so the shift loop is one SIMD vector)."""
    s[:] = 0
    s2[:] = 0
    for r in range(row - half, row + half + 1):
        for c in range(col - half, col + half + 1):
            value = left_patch[r, c]
            for k in range(len(s)):
                diff = value - right_strip[r, c + k]
                s[k] += diff
                s2[k] += diff * diff
    n = (2 * half + 1) * (2 * half + 1)
    for k in range(len(out)):
        out[k] = float(np.int64(n) * s2[k] - np.int64(s[k]) * s[k])


@njit(cache=True)
def _parabola(costs, k: int):
    """Integer argmin of ``costs[k]``, its sub-pixel offset and whether the minimum is interior."""
    count = costs.shape[1]
    best = 0
    for i in range(1, count):
        if costs[k, i] < costs[k, best]:
            best = i
    inside = 0 < best < count - 1
    b = min(max(best, 1), count - 2)
    denom = costs[k, b - 1] - 2.0 * costs[k, b] + costs[k, b + 1]
    inside = inside and denom > 0
    sub = 0.5 * (costs[k, b - 1] - costs[k, b + 1]) / denom if inside else 0.0
    return best, sub, inside


@njit(cache=True)
def _match_kernel(
    left,
    right,
    xi,
    yi,
    xr,
    radius,
    half_main,
    half_side,
    side_offset,
    max_side_disagreement,
    max_side_slope,
):
    """Right-image column of the match, vertical offset and acceptance of each point."""
    m = len(xi)
    shifts = 2 * radius + 1
    costs = np.empty((5, shifts))
    x_match = np.empty(m)
    dy = np.empty(m)
    ok = np.empty(m, np.bool_)
    side = np.empty(4)
    padded = (shifts + 7) // 8 * 8
    sum_d = np.empty(padded, np.int32)
    sum_d2 = np.empty(padded, np.int32)
    h = max(half_main, side_offset + half_side)
    left_patch = np.empty((2 * h + 1, 2 * h + 1), np.int32)
    right_strip = np.zeros((2 * h + 1, 2 * h + padded), np.int32)
    width = right.shape[1]
    for p in range(m):
        y, x, x0 = yi[p], xi[p], xr[p] - radius
        # the padding shifts past the image edge read zeros; their costs are never used
        inside = min(2 * h + padded, width - (x0 - h))
        for r in range(2 * h + 1):
            for c in range(2 * h + 1):
                left_patch[r, c] = left[y - h + r, x - h + c]
            for c in range(inside):
                right_strip[r, c] = right[y - h + r, x0 - h + c]
            right_strip[r, inside:] = 0
        _shift_costs(left_patch, right_strip, h, h, half_main, costs[0], sum_d, sum_d2)
        _shift_costs(left_patch, right_strip, h, h - side_offset, half_side, costs[1], sum_d, sum_d2)
        _shift_costs(left_patch, right_strip, h, h + side_offset, half_side, costs[2], sum_d, sum_d2)
        _shift_costs(left_patch, right_strip, h - side_offset, h, half_side, costs[3], sum_d, sum_d2)
        _shift_costs(left_patch, right_strip, h + side_offset, h, half_side, costs[4], sum_d, sum_d2)
        best, sub, agree = _parabola(costs, 0)
        for j in range(1, 5):
            b, s, inside = _parabola(costs, j)
            agree = agree and inside
            side[j - 1] = b + s - best - sub
        # on a slanted surface opposite sides differ symmetrically; at a depth edge one side jumps
        for a, b in ((side[0], side[1]), (side[2], side[3])):
            agree = agree and abs(0.5 * (a + b)) <= max_side_disagreement
            agree = agree and max(abs(a), abs(b)) <= max_side_slope
        # vertical offset: the main window's cost one row up and one row down at the best shift
        up = _window_cost(left, right, y, x, y - 1, x0 + best, half_main)
        down = _window_cost(left, right, y, x, y + 1, x0 + best, half_main)
        denom = up - 2.0 * costs[0, best] + down
        v_ok = denom > 0
        dy[p] = 0.5 * (up - down) / denom if v_ok else 0.0
        x_match[p] = x0 + best + sub
        ok[p] = agree and v_ok
    return x_match, dy, ok
