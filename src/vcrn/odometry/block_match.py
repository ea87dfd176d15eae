"""Sub-pixel stereo disparity by zero-mean SSD block matching along rectified rows (numba kernel).

Zero-mean SSD of a window of ``n`` pixels with differences ``D = L - R`` is
``sum(D^2) - sum(D)^2 / n``; the kernel keeps ``n * sum(D^2) - sum(D)^2``, an exact integer for
8-bit images, so the costs carry no rounding and the comparisons between shifts are exact (every
use of a window's costs, argmin and parabola, is invariant to the common factor ``n``).
"""

from __future__ import annotations

import numpy as np
from numba import njit

BATCH = 128  # points whose costs are computed together: the SIMD lanes, and buffers that fit the cache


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
def _gather(image, y0, x0, out, count) -> None:
    """``out[r, c, j] = image[y0[j] + r, x0[j] + c]`` for the first ``count`` points: each
    point's window, the point index innermost (the SIMD lanes of ``_shift_costs``)."""
    rows, cols = out.shape[0], out.shape[1]
    for r in range(rows):
        for c in range(cols):
            lane = out[r, c]
            for j in range(count):
                lane[j] = image[y0[j] + r, x0[j] + c]


@njit(cache=True)
def _shift_costs(left_windows, right_windows, count, row, col, half, row_offset, out, s, s2) -> None:
    """``out[k, j]``: cost of point j's left square centred at (``row``, ``col``) of its window
    against the right square ``k`` columns and ``row_offset`` rows further, for every shift k.
    The right windows start a row above the left ones. Slices, not ``a[j0 + j]``: numba's
    negative-index wraparound on an offset index turns the lane loop into gathers."""
    n = (2 * half + 1) * (2 * half + 1)
    for k in range(out.shape[0]):
        s[:] = 0
        s2[:] = 0
        for r in range(row - half, row + half + 1):
            for c in range(col - half, col + half + 1):
                a = left_windows[r, c, :count]
                b = right_windows[r + 1 + row_offset, c + k, :count]
                for j in range(count):
                    diff = a[j] - b[j]
                    s[j] += diff
                    s2[j] += diff * diff
        costs = out[k]
        for j in range(count):
            costs[j] = np.int64(n) * s2[j] - np.int64(s[j]) * s[j]


@njit(cache=True)
def _parabola(costs, j: int):
    """Integer argmin of ``costs[:, j]``, its sub-pixel offset and whether the minimum is interior."""
    count = costs.shape[0]
    best = 0
    for i in range(1, count):
        if costs[i, j] < costs[best, j]:
            best = i
    inside = 0 < best < count - 1
    b = min(max(best, 1), count - 2)
    denom = costs[b - 1, j] - 2.0 * costs[b, j] + costs[b + 1, j]
    inside = inside and denom > 0
    sub = 0.5 * (costs[b - 1, j] - costs[b + 1, j]) / denom if inside else 0.0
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
    """Right-image column of the match, vertical offset and acceptance of each point.

    Points go in batches of ``BATCH``: their windows are copied into the batch buffers (small
    enough for the cache) and every window cost is computed for the whole batch at once."""
    m = len(xi)
    shifts = 2 * radius + 1
    h = max(half_main, side_offset + half_side)
    size = 2 * h + 1
    left_windows = np.empty((size, size, BATCH), np.int32)
    right_windows = np.empty((size + 2, size + shifts - 1, BATCH), np.int32)  # a row more each side
    # per shift: the main window, the four side windows, the main window a row up and a row down
    costs = np.empty((7, shifts, BATCH))
    s = np.empty(BATCH, np.int32)
    s2 = np.empty(BATCH, np.int32)
    x_match = np.empty(m)
    dy = np.empty(m)
    ok = np.empty(m, np.bool_)
    side = np.empty(4)
    for j0 in range(0, m, BATCH):
        count = min(BATCH, m - j0)
        y0 = yi[j0 : j0 + count] - h
        x0 = xr[j0 : j0 + count] - radius - h
        _gather(left, y0, xi[j0 : j0 + count] - h, left_windows, count)
        _gather(right, y0 - 1, x0, right_windows, count)
        _shift_costs(left_windows, right_windows, count, h, h, half_main, 0, costs[0], s, s2)
        _shift_costs(left_windows, right_windows, count, h, h - side_offset, half_side, 0, costs[1], s, s2)
        _shift_costs(left_windows, right_windows, count, h, h + side_offset, half_side, 0, costs[2], s, s2)
        _shift_costs(left_windows, right_windows, count, h - side_offset, h, half_side, 0, costs[3], s, s2)
        _shift_costs(left_windows, right_windows, count, h + side_offset, h, half_side, 0, costs[4], s, s2)
        _shift_costs(left_windows, right_windows, count, h, h, half_main, -1, costs[5], s, s2)
        _shift_costs(left_windows, right_windows, count, h, h, half_main, 1, costs[6], s, s2)
        for j in range(count):
            best, sub, agree = _parabola(costs[0], j)
            for i in range(1, 5):
                b, sb, inside = _parabola(costs[i], j)
                agree = agree and inside
                side[i - 1] = b + sb - best - sub
            # on a slanted surface opposite sides differ symmetrically; at a depth edge one side jumps
            for a, b in ((side[0], side[1]), (side[2], side[3])):
                agree = agree and abs(0.5 * (a + b)) <= max_side_disagreement
                agree = agree and max(abs(a), abs(b)) <= max_side_slope
            # vertical offset: a parabola through the main window's cost a row up, at, and a row
            # down, at the best shift
            up, down = costs[5, best, j], costs[6, best, j]
            denom = up - 2.0 * costs[0, best, j] + down
            v_ok = denom > 0
            p = j0 + j
            dy[p] = 0.5 * (up - down) / denom if v_ok else 0.0
            x_match[p] = xr[p] - radius + best + sub
            ok[p] = agree and v_ok
    return x_match, dy, ok
