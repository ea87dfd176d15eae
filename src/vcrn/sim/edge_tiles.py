"""Where multisampling can change a pixel: the image tiles near the edges of the painted objects.

A pixel whose samples all fall inside one triangle (or outside every one) has the same value
multisampled or not. ``GLRenderer`` therefore draws the painted objects once per pixel away from
their edges and multisamples only the ``TILE_PX`` square tiles that an edge passes within
``MARGIN_PX`` of. The edges are those of the triangles that an image can show: the diagonals
that split a flat, one-coloured face into triangles leave no mark and are left out.
"""

from __future__ import annotations

import numpy as np
from numba import njit

TILE_PX = 16
MARGIN_PX = 2.0  # a sample lies within 1 px of its pixel's centre; the rest is rounding room
STEP_PX = 2.0  # points along an edge this far apart mark every tile its margin reaches


def feature_edges(triangles: np.ndarray, normals: np.ndarray, colours: np.ndarray) -> np.ndarray:
    """The distinct edges (E, 2, 3) of ``triangles`` (T, 3, 3), without those shared by two
    triangles of the same normal and colour (the inside of a flat face)."""
    edges = np.concatenate([triangles[:, [0, 1]], triangles[:, [1, 2]], triangles[:, [2, 0]]])
    owner = np.tile(np.arange(len(triangles)), 3)
    q = np.round(edges * 1e6).astype(np.int64)  # micrometres: shared ends compare equal
    d = q[:, 0] - q[:, 1]
    first = d[np.arange(len(d)), np.argmax(d != 0, axis=1)]
    key = np.where((first > 0)[:, None, None], q[:, ::-1], q).reshape(len(q), 6)
    _, group, count = np.unique(key, axis=0, return_inverse=True, return_counts=True)
    group = group.reshape(-1)
    order = np.argsort(group, kind="stable")
    starts = np.concatenate([[0], np.cumsum(count)[:-1]])
    a = order[starts]  # one edge of every group
    b = order[np.minimum(starts + 1, len(order) - 1)]
    inner = (count == 2) & np.all(
        np.isclose(normals[owner[a]], normals[owner[b]], atol=1e-6)
        & np.isclose(colours[owner[a]], colours[owner[b]]),
        axis=1,
    )
    return edges[a[~inner]]


def edge_tiles(uv: np.ndarray, width: int, height: int) -> np.ndarray:
    """The tiles within ``MARGIN_PX`` of the window-coordinate segments ``uv`` (E, 2, 2) in a
    ``width`` x ``height`` image, as few rectangles (N, 4: x, y, width, height in pixels): each
    small square costs the rasteriser about as much as a large one."""
    marked = np.zeros((-(-height // TILE_PX), -(-width // TILE_PX)), np.bool_)
    _mark_segments(np.ascontiguousarray(uv, np.float64).reshape(-1, 2, 2), marked)
    return rectangles(marked) * TILE_PX


@njit(cache=True)
def _mark_segments(uv, marked):
    """Mark the tiles of the squares of half side ``MARGIN_PX`` around points ``STEP_PX`` apart
    along every segment."""
    ny, nx = marked.shape
    for e in range(len(uv)):
        x0, y0, x1, y1 = uv[e, 0, 0], uv[e, 0, 1], uv[e, 1, 0], uv[e, 1, 1]
        steps = int(np.ceil(np.hypot(x1 - x0, y1 - y0) / STEP_PX)) + 1
        for k in range(steps):
            t = k / max(steps - 1, 1)
            x, y = x0 + (x1 - x0) * t, y0 + (y1 - y0) * t
            for cx in (-MARGIN_PX, MARGIN_PX):
                for cy in (-MARGIN_PX, MARGIN_PX):
                    i, j = int(np.floor((x + cx) / TILE_PX)), int(np.floor((y + cy) / TILE_PX))
                    if 0 <= i < nx and 0 <= j < ny:
                        marked[j, i] = True


@njit(cache=True)
def rectangles(marked: np.ndarray) -> np.ndarray:
    """Rectangles (N, 4: column, row, columns, rows) that tile the True cells of ``marked``
    exactly: the runs of each row, a run extending the rectangle of the same run above."""
    ny, nx = marked.shape
    out = np.zeros((ny * nx, 4), np.float32)
    n = 0
    above = np.empty((0, 3), np.int64)  # the row above's runs: first column, end column, rectangle
    for row in range(ny):
        runs = np.empty((nx, 3), np.int64)
        m = 0
        c = 0
        while c < nx:
            if marked[row, c]:
                first = c
                while c < nx and marked[row, c]:
                    c += 1
                r = -1
                for a in range(len(above)):
                    if above[a, 0] == first and above[a, 1] == c:
                        r = above[a, 2]
                if r < 0:
                    r = n
                    n += 1
                    out[r, 0], out[r, 1], out[r, 2] = first, row, c - first
                out[r, 3] += 1
                runs[m, 0], runs[m, 1], runs[m, 2] = first, c, r
                m += 1
            c += 1
        above = runs[:m].copy()
    return out[:n]
