"""Edge tiles: the feature edges of a mesh, the tiles near projected edges, exact rectangles."""

from __future__ import annotations

import numpy as np

from vcrn.sim.edge_tiles import MARGIN_PX, TILE_PX, edge_tiles, feature_edges, rectangles
from vcrn.sim.objects import box


def _triangles(part):
    tris = part.triangles()
    normals = np.cross(tris[:, 1] - tris[:, 0], tris[:, 2] - tris[:, 0])
    return tris, normals / np.linalg.norm(normals, axis=1, keepdims=True)


def test_a_box_keeps_its_twelve_edges_and_drops_the_face_diagonals():
    tris, normals = _triangles(box((0, 0, 0), (1, 2, 0.5), (0.5, 0.5, 0.5)))
    edges = feature_edges(tris, normals, np.tile([0.5, 0.5, 0.5], (len(tris), 1)))
    assert len(tris) == 12 and len(edges) == 12
    # every kept edge runs along one axis: no diagonal of a face is left
    direction = np.abs(edges[:, 1] - edges[:, 0])
    assert np.all(np.count_nonzero(direction > 1e-9, axis=1) == 1)


def test_a_colour_change_across_a_face_keeps_its_seam():
    tris, normals = _triangles(box((0, 0, 0), (1, 1, 1), (0.5, 0.5, 0.5)))
    colours = np.tile([0.5, 0.5, 0.5], (len(tris), 1))
    colours[0] = (0.9, 0.1, 0.1)  # one triangle of a face painted: its diagonal becomes an edge
    assert len(feature_edges(tris, normals, colours)) == 13


def test_rectangles_cover_the_marked_cells_exactly_once():
    rng = np.random.default_rng(0)
    for _ in range(200):
        marked = rng.random((rng.integers(1, 12), rng.integers(1, 12))) < 0.5
        cover = np.zeros(marked.shape, int)
        for x, y, w, h in rectangles(marked).astype(int):
            cover[y : y + h, x : x + w] += 1
        assert np.array_equal(cover, marked)
    full = rectangles(np.ones((5, 7), bool))
    assert full.tolist() == [[0, 0, 7, 5]]  # one rectangle, not one per row or cell


def test_edge_tiles_hold_every_pixel_near_a_segment_and_few_others():
    segment = np.array([[[100.3, 50.7], [420.9, 333.1]]])
    rects = edge_tiles(segment, 640, 480)
    inside = np.zeros((480, 640), bool)
    for x, y, w, h in rects.astype(int):
        assert x % TILE_PX == 0 and y % TILE_PX == 0
        inside[y : y + h, x : x + w] = True
    # pixel (i, j) spans window [i, i + 1) x [j, j + 1): its centre's distance to the segment
    jj, ii = np.mgrid[0:480, 0:640]
    centre = np.stack([ii + 0.5, jj + 0.5], axis=-1)
    a, b = segment[0]
    t = np.clip(((centre - a) @ (b - a)) / ((b - a) @ (b - a)), 0.0, 1.0)
    distance = np.linalg.norm(centre - (a + t[..., None] * (b - a)), axis=-1)
    assert inside[distance <= 1.0].all()  # every pixel whose samples an edge can split
    assert not inside[distance > MARGIN_PX + 2 * TILE_PX].any()
    assert inside.mean() < 0.15
    assert len(edge_tiles(np.empty((0, 2, 2)), 640, 480)) == 0
