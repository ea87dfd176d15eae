"""SPS object meshes: convex painted parts, asymmetric details and their 3D feature points.

Every object is a union of convex parts (boxes and octagonal prisms), built in its own frame
(x along the structure, z up, z = 0 at the seabed; the lowest parts reach 0.4 m below it so that
no gap shows on uneven ground). Convex parts give flat faces with sharp corners, an exact
vertical ray test (``top_height``) and a triangle mesh for both renderers.

Feature points are chosen where a down-looking camera sees a real corner with contrast: the top
corners of beams, boxes and blocks (a corner of a bright painted top face against darker sides or
seafloor), including the details that break each object's symmetry (valve boxes, handles,
markings, braces on one side only).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from vcrn.core.geometry import make_T

YELLOW = (0.85, 0.62, 0.06)
GREY = (0.42, 0.43, 0.45)
CONCRETE = (0.58, 0.57, 0.53)
DARK = (0.12, 0.12, 0.13)
ORANGE = (0.9, 0.32, 0.04)
RED = (0.65, 0.06, 0.04)
WHITE = (0.85, 0.85, 0.83)
MATTRESS_TINT = (0.6, 0.6, 0.63)  # concrete grey, times the silted seabed texture
BURY = -0.4  # z of the buried bottoms, object frame
PAD_TOP = 0.06  # top of the concrete mattress each structure stands on (above the ripples)


def mattress(lo: tuple[float, float], hi: tuple[float, float], T: np.ndarray | None = None) -> ConvexPart:
    """A concrete mattress (scour protection) on the seabed, grey and silted over: its top carries
    the seafloor texture (tinted, faded) on blocks with dark joints (``SeabedTexture.silted``), so
    stereo and odometry find features on it as on real ones."""
    return box((lo[0], lo[1], BURY), (hi[0], hi[1], PAD_TOP), textured(MATTRESS_TINT), T)


def textured(tint: tuple[float, float, float]) -> tuple[float, float, float]:
    """The colour code of a part whose albedo is the silted seabed texture (``SeabedTexture.silted``)
    at the fragment times ``tint``:
    the tint negated (painted colours are never negative). Both renderers decode it."""
    return (-tint[0], -tint[1], -tint[2])


@dataclass
class ConvexPart:
    """A convex polyhedron: vertices, outward polygon faces, one paint colour."""

    vertices: np.ndarray  # (V, 3) object frame
    faces: list[list[int]]  # vertex indices, counter-clockwise seen from outside
    colour: tuple[float, float, float]
    top_colour: tuple[float, float, float] | None = None  # paint on the upward faces only

    def planes(self) -> tuple[np.ndarray, np.ndarray]:
        """Outward unit normals (F, 3) and offsets (F,): inside is ``n . p <= h``."""
        normals = []
        offsets = []
        for f in self.faces:
            a, b, c = self.vertices[f[0]], self.vertices[f[1]], self.vertices[f[2]]
            n = np.cross(b - a, c - a)
            n /= np.linalg.norm(n)
            normals.append(n)
            offsets.append(n @ a)
        return np.array(normals), np.array(offsets)

    def triangles(self) -> np.ndarray:
        """Fan triangulation of the faces: (T, 3, 3)."""
        tris = [self.vertices[[f[0], f[k], f[k + 1]]] for f in self.faces for k in range(1, len(f) - 1)]
        return np.array(tris)


def box(
    lo: tuple[float, float, float],
    hi: tuple[float, float, float],
    colour,
    T: np.ndarray | None = None,
    top_colour=None,
) -> ConvexPart:
    """Axis-aligned box ``lo..hi`` (object frame), optionally moved by the rigid ``T``; a
    ``top_colour`` paints only its top face (a marking that leaves no edge on the sides)."""
    x0, y0, z0 = lo
    x1, y1, z1 = hi
    v = np.array(
        [
            [x0, y0, z0],
            [x1, y0, z0],
            [x1, y1, z0],
            [x0, y1, z0],
            [x0, y0, z1],
            [x1, y0, z1],
            [x1, y1, z1],
            [x0, y1, z1],
        ],
        dtype=float,
    )
    if T is not None:
        v = v @ T[:3, :3].T + T[:3, 3]
    faces = [[0, 3, 2, 1], [4, 5, 6, 7], [0, 1, 5, 4], [1, 2, 6, 5], [2, 3, 7, 6], [3, 0, 4, 7]]
    return ConvexPart(v, faces, colour, top_colour)


def prism(p0, p1, radius: float, colour, sides: int = 8) -> ConvexPart:
    """Regular ``sides``-gon prism (a faceted pipe) from ``p0`` to ``p1``, one facet on top."""
    p0 = np.asarray(p0, dtype=float)
    p1 = np.asarray(p1, dtype=float)
    axis = (p1 - p0) / np.linalg.norm(p1 - p0)
    side = np.cross([0.0, 0.0, 1.0], axis)
    side = side / np.linalg.norm(side) if np.linalg.norm(side) > 1e-9 else np.array([0.0, 1.0, 0.0])
    up = np.cross(axis, side)
    r = radius / np.cos(np.pi / sides)  # circumradius so the flat facets touch `radius`
    ang = np.pi / 2 + np.pi / sides + 2 * np.pi * np.arange(sides) / sides
    ring = np.outer(np.cos(ang), side) * r + np.outer(np.sin(ang), up) * r
    v = np.vstack([p0 + ring, p1 + ring])
    faces = [list(range(sides - 1, -1, -1)), list(range(sides, 2 * sides))]
    faces += [[k, (k + 1) % sides, sides + (k + 1) % sides, sides + k] for k in range(sides)]
    part = ConvexPart(v, faces, colour)
    n, _ = part.planes()
    if n[0] @ axis > 0:  # the ring turned the other way: flip every face
        part.faces = [f[::-1] for f in faces]
    return part


def top_corners(part: ConvexPart) -> list[list[float]]:
    """The vertices at the part's highest z (a box's top face corners)."""
    z = part.vertices[:, 2]
    return part.vertices[np.isclose(z, z.max(), atol=1e-9)].tolist()


@dataclass
class ObjectMesh:
    """One SPS object in its own frame: convex parts and feature points."""

    object_id: str
    kind: str
    parts: list[ConvexPart]
    feature_points: np.ndarray
    _planes: list[tuple[np.ndarray, np.ndarray]] = field(default_factory=list, repr=False)

    def __post_init__(self) -> None:
        self._planes = [p.planes() for p in self.parts]

    @property
    def bbox(self) -> tuple[np.ndarray, np.ndarray]:
        v = np.vstack([p.vertices for p in self.parts])
        return v.min(axis=0), v.max(axis=0)

    def triangles(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Triangles (T, 3, 3), outward face normals (T, 3), colours (T, 3), object frame."""
        tris, normals, colours = [], [], []
        for part in self.parts:
            t = part.triangles()
            n = np.cross(t[:, 1] - t[:, 0], t[:, 2] - t[:, 0])
            n /= np.linalg.norm(n, axis=1, keepdims=True)
            c = np.tile(part.colour, (len(t), 1))
            if part.top_colour is not None:
                c[n[:, 2] > 0.99] = part.top_colour
            tris.append(t)
            normals.append(n)
            colours.append(c)
        return np.vstack(tris), np.vstack(normals), np.vstack(colours)

    def first_hit(self, origins: np.ndarray, direction: np.ndarray) -> np.ndarray:
        """Ray parameter of the first hit on any part (N,), ``inf`` where the ray misses."""
        t_best = np.full(len(origins), np.inf)
        for normals, offsets in self._planes:
            nd = normals @ direction  # (F,)
            no = origins @ normals.T  # (N, F)
            slack = offsets[None, :] - no
            with np.errstate(divide="ignore", invalid="ignore"):
                t = slack / nd[None, :]
            entering = nd < -1e-12
            leaving = nd > 1e-12
            parallel = ~(entering | leaving)
            t_in = np.max(np.where(entering[None, :], t, -np.inf), axis=1, initial=-np.inf)
            t_out = np.min(np.where(leaving[None, :], t, np.inf), axis=1, initial=np.inf)
            outside = np.any(parallel[None, :] & (slack < 0), axis=1)
            hit = (t_in <= t_out) & ~outside & (t_in >= 0)
            t_best = np.where(hit, np.minimum(t_best, t_in), t_best)
        return t_best


def _yaw_T(yaw_deg: float, t=(0.0, 0.0, 0.0)) -> np.ndarray:
    c, s = np.cos(np.radians(yaw_deg)), np.sin(np.radians(yaw_deg))
    return make_T(np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]]), t)


def manifold(object_id: str = "manifold") -> ObjectMesh:
    """A 3 x 2 x 1.5 m manifold frame: mudmat, posts, top frame with a painted band, header pipe,
    an ROV panel and a valve actuator cantilevered outside the frame on different sides."""
    parts = [mattress((-3.4, -2.9), (3.4, 2.9)), box((-1.6, -1.1, BURY), (1.6, 1.1, 0.15), GREY)]
    for x in (-1.4, 1.4):
        for y in (-0.9, 0.9):
            parts.append(box((x - 0.1, y - 0.1, 0.15), (x + 0.1, y + 0.1, 1.3), YELLOW))
    top = [
        box((-1.5, 0.8, 1.3), (-1.1, 1.0, 1.5), YELLOW),
        box((-1.1, 0.8, 1.3), (-0.8, 1.0, 1.5), YELLOW, top_colour=WHITE),  # band: too faint a corner
        box((-0.8, 0.8, 1.3), (1.5, 1.0, 1.5), YELLOW),
        box((-1.5, -1.0, 1.3), (1.5, -0.8, 1.5), YELLOW),
        box((1.3, -0.8, 1.3), (1.5, 0.8, 1.5), YELLOW),
        box((-1.5, -0.8, 1.3), (-1.3, 0.8, 1.5), YELLOW),
        box((0.35, 0.0, 1.3), (0.55, 0.8, 1.5), YELLOW),  # a stub beam: breaks the frame's mirror
    ]
    header = prism((-1.75, 0.0, 0.7), (1.75, 0.0, 0.7), 0.15, GREY)
    rov_panel = box((-0.35, -1.45, 1.3), (0.3, -1.0, 1.75), ORANGE)
    valve = box((0.65, 1.0, 1.2), (1.0, 1.35, 1.6), RED)
    handle = box((0.75, 1.12, 1.6), (0.95, 1.2, 1.66), DARK)
    parts += [*top, header, rov_panel, valve, handle]
    fp = [[sx * 1.5, sy * 1.0, 1.5] for sx in (-1, 1) for sy in (-1, 1)]
    fp += [[sx * 1.3, sy * 0.8, 1.5] for sx in (-1, 1) for sy in (-1, 1)]
    fp += [[x, y, 1.5] for x in (0.35, 0.55) for y in (0.0, 0.8)]
    fp += [c for c in top_corners(rov_panel) if c[1] < -1.2]  # outer corners: the mattress behind
    fp += [c for c in top_corners(valve) if c[1] > 1.2]
    return ObjectMesh(object_id, "manifold", parts, np.array(fp))


def christmas_tree(object_id: str = "wellhead") -> ObjectMesh:
    """A 1.2 x 1.2 x 2.1 m wellhead / christmas tree with a valve block and arm on one side."""
    base = box((-0.6, -0.6, BURY), (0.6, 0.6, 0.25), GREY)
    column = box((-0.25, -0.25, 0.25), (0.25, 0.25, 1.6), YELLOW)
    cap = box((-0.38, -0.38, 1.6), (0.38, 0.38, 1.95), YELLOW)
    hub = box((-0.15, -0.15, 1.95), (0.15, 0.15, 2.1), DARK)
    valve = box((0.25, -0.22, 0.9), (0.62, 0.16, 1.28), ORANGE)
    handle = box((0.4, -0.05, 1.28), (0.56, 0.03, 1.36), DARK)
    arm = prism((0.62, -0.03, 1.05), (1.05, -0.03, 1.05), 0.08, GREY)
    marker = box((-0.52, -0.52, 0.25), (-0.32, -0.36, 0.33), WHITE)
    parts = [mattress((-2.2, -2.2), (2.5, 2.2)), base, column, cap, hub, valve, handle, arm, marker]
    fp = top_corners(base) + top_corners(cap)  # the small dark hub's corners are too faint
    fp += [c for c in top_corners(valve) if c[0] > 0.6]
    fp += top_corners(handle) + top_corners(marker)
    return ObjectMesh(object_id, "christmas_tree", parts, np.array(fp))


def protection_structure(object_id: str = "protection") -> ObjectMesh:
    """A 3 x 3 x 1.5 m protection frame: legs, top frame with a painted band, half roof hatch,
    braces on two sides, a grab bar and an ROV bucket on one side."""
    parts = [mattress((-3.2, -3.2), (3.2, 3.2))]
    for x in (-1.375, 1.375):
        for y in (-1.375, 1.375):
            parts.append(box((x - 0.125, y - 0.125, BURY), (x + 0.125, y + 0.125, 1.3), YELLOW))
    top = [
        box((-1.5, 1.25, 1.3), (-0.7, 1.5, 1.5), YELLOW),
        box((-0.7, 1.25, 1.3), (-0.2, 1.5, 1.5), YELLOW, top_colour=RED),  # a painted band
        box((-0.2, 1.25, 1.3), (1.5, 1.5, 1.5), YELLOW),
        box((-1.5, -1.5, 1.3), (1.5, -1.25, 1.5), YELLOW),
        box((1.25, -1.25, 1.3), (1.5, 1.25, 1.5), YELLOW),
        box((-1.5, -1.25, 1.3), (-1.25, 1.25, 1.5), YELLOW),
    ]
    hatch = box((-1.25, -1.25, 1.35), (0.2, 1.25, 1.45), GREY)
    length = np.hypot(2.5, 1.1)
    pitch = np.arctan2(1.1, 2.5)
    c, s = np.cos(pitch), np.sin(pitch)
    R_tilt = np.array([[c, 0, -s], [0, 1, 0], [s, 0, c]])
    brace_south = box(
        (-length / 2, -0.06, -0.06), (length / 2, 0.06, 0.06), GREY, make_T(R_tilt, (0.0, -1.44, 0.8))
    )
    brace_east = box(
        (-length / 2, -0.06, -0.06),
        (length / 2, 0.06, 0.06),
        GREY,
        _yaw_T(90.0, (1.44, 0.0, 0.8)) @ make_T(R_tilt),
    )
    grab_bar = box((1.3, -0.6, 1.5), (1.45, 0.1, 1.58), DARK)
    rov_bucket = box((-1.9, -0.5, 1.1), (-1.5, 0.1, 1.5), ORANGE)  # flush with the top frame
    parts += [*top, hatch, brace_south, brace_east, grab_bar, rov_bucket]
    fp = [[sx * 1.5, sy * 1.5, 1.5] for sx in (-1, 1) for sy in (-1, 1)]
    fp += [[1.25, sy * 1.25, 1.5] for sy in (-1, 1)]
    fp += [[0.2, sy * 1.25, 1.45] for sy in (-1, 1)]
    fp += [[x, 1.5, 1.5] for x in (-0.7, -0.2)]  # the painted band's outer corners
    fp += top_corners(rov_bucket)
    return ObjectMesh(object_id, "protection_structure", parts, np.array(fp))


SPOOL_BEND = (7.0, 0.0)
SPOOL_END = (13.5, 1.5)


def pipeline_spool(object_id: str = "spool") -> ObjectMesh:
    """A 0.4 m faceted pipeline spool, 14 m with one bend, on sleepers, with end hubs and a clamp."""
    z_axis = 0.45
    bend = np.array(SPOOL_BEND)
    end = np.array(SPOOL_END)
    d2 = (end - bend) / np.linalg.norm(end - bend)
    yaw2 = np.degrees(np.arctan2(d2[1], d2[0]))
    pipe1 = prism((0.0, 0.0, z_axis), (bend[0] + 0.12, 0.0, z_axis), 0.2, GREY)
    pipe2 = prism((*(bend - 0.12 * d2), z_axis), (*end, z_axis), 0.2, GREY)
    hub_start = box((-0.7, -0.35, BURY), (0.0, 0.35, 0.75), ORANGE)
    hub_end = box((0.0, -0.35, BURY), (0.7, 0.35, 0.75), ORANGE, _yaw_T(yaw2, (*end, 0.0)))
    sleepers = [box((x - 0.25, -0.6, BURY), (x + 0.25, 0.6, 0.25), CONCRETE) for x in (2.0, 5.0)]
    sleepers.append(
        box((-0.25, -0.6, BURY), (0.25, 0.6, 0.25), CONCRETE, _yaw_T(yaw2, (*(bend + 3.0 * d2), 0.0)))
    )
    clamp = box((3.35, -0.4, BURY), (3.65, 0.4, 0.85), YELLOW)
    marker = box((-0.6, -0.3, 0.75), (-0.35, 0.05, 0.8), WHITE)
    pads = [
        mattress((-1.5, -1.0), (bend[0] + 0.5, 1.0)),
        mattress((-0.5, -1.0), (np.linalg.norm(end - bend) + 1.5, 1.0), _yaw_T(yaw2, (*bend, 0.0))),
    ]
    parts = [*pads, pipe1, pipe2, hub_start, hub_end, *sleepers, clamp, marker]
    fp = top_corners(hub_start) + top_corners(hub_end) + top_corners(clamp)
    for s in sleepers:
        fp += top_corners(s)
    return ObjectMesh(object_id, "pipeline_spool", parts, np.array(fp))
