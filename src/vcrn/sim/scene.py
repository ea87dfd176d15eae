"""The virtual subsea scene: a 100 x 60 m seafloor height field and the SPS cluster on it.

SPS frame: z up, origin at the cluster centre, seabed about z = 0 there. The seafloor is a
triangulated height field on a 0.1 m grid (gentle large-scale relief, sand ripples whose direction
and strength wander, scattered rocks); ``seafloor_height`` interpolates exactly that mesh.
Objects (``vcrn.sim.objects``) stand with their base on the local seabed height, each with its
own yaw; ``surface_height`` is the top of whatever lies beneath a point (seabed or object).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from vcrn.core.geometry import inv_T, make_T, transform_points
from vcrn.datasets.sps import SpsModel, SpsObject
from vcrn.sim import objects as obj
from vcrn.sim.texture import SeabedTexture, value_noise

EXTENT = (-50.0, 50.0, -30.0, 30.0)
GRID_STEP = 0.1  # metres
TILE_CELLS = 25  # seabed cells per GL draw tile side (2.5 m: a view draws little it does not see)
N_ROCKS = 450
ROCK_CLEARANCE = 2.5  # metres kept free of rocks around each object's footprint

# (builder, SPS x, y, yaw in degrees); the spool's yaw brings its far end near (15.5, -8).
CLUSTER = (
    (obj.manifold, 0.0, 0.0, 12.0),
    (obj.christmas_tree, 6.0, 3.0, -25.0),
    (obj.protection_structure, -7.0, -2.0, 37.0),
    (obj.pipeline_spool, 2.0, -6.0, -14.5),
)


def _yaw_R(yaw_deg: float) -> np.ndarray:
    c, s = np.cos(np.radians(yaw_deg)), np.sin(np.radians(yaw_deg))
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _natural_relief(x: np.ndarray, y: np.ndarray, salt: int) -> np.ndarray:
    """Large-scale relief and sand ripples (metres), flattened near the cluster centre."""
    r = np.hypot(x, y)
    t = np.clip((r - 10.0) / 20.0, 0.0, 1.0)
    near_weight = 0.25 + 0.75 * t * t * (3 - 2 * t)
    big = 0.5 * (value_noise(x / 24.0, y / 24.0, salt) - 0.5) + 0.15 * (
        value_noise(x / 9.0, y / 9.0, salt + 1) - 0.5
    )
    slope = 0.006 * x + 0.004 * y
    direction = 0.6 + 1.2 * (value_noise(x / 15.0, y / 15.0, salt + 2) - 0.5)
    phase = (np.cos(direction) * x + np.sin(direction) * y) * (2 * np.pi / 0.7)
    phase += 3.0 * value_noise(x / 3.0, y / 3.0, salt + 3)
    strength = np.clip(1.6 * value_noise(x / 6.0, y / 6.0, salt + 4) - 0.3, 0.0, 1.0)
    ripples = 0.025 * strength * (np.sin(phase) + 0.3 * np.sin(2 * phase + 0.8))
    return near_weight * big + slope + ripples


def _add_rocks(
    gx: np.ndarray, gy: np.ndarray, h: np.ndarray, rng: np.random.Generator, keep_out: list
) -> None:
    """Add smooth dome rocks in place, none within ``ROCK_CLEARANCE`` of a keep-out box."""
    x0, x1, y0, y1 = EXTENT
    placed = 0
    while placed < N_ROCKS:
        cx, cy = rng.uniform(x0 + 1, x1 - 1), rng.uniform(y0 + 1, y1 - 1)
        radius = rng.uniform(0.12, 0.5)
        height = radius * rng.uniform(0.35, 0.8)
        if any(
            lo[0] - ROCK_CLEARANCE < cx < hi[0] + ROCK_CLEARANCE
            and lo[1] - ROCK_CLEARANCE < cy < hi[1] + ROCK_CLEARANCE
            for lo, hi in keep_out
        ):
            continue
        placed += 1
        ix = slice(max(int((cx - radius - x0) / GRID_STEP), 0), int((cx + radius - x0) / GRID_STEP) + 2)
        iy = slice(max(int((cy - radius - y0) / GRID_STEP), 0), int((cy + radius - y0) / GRID_STEP) + 2)
        dx = gx[ix][None, :] - cx
        dy = gy[iy][:, None] - cy
        q = 1.0 - (dx**2 + dy**2) / radius**2
        dome = height * np.sqrt(np.clip(q, 0.0, None))
        h[iy, ix] = np.maximum(h[iy, ix], dome + h[iy, ix].min())


def _mesh_height(
    grid_x: np.ndarray, grid_y: np.ndarray, heights: np.ndarray, x: np.ndarray, y: np.ndarray
) -> np.ndarray:
    """Piecewise-linear height on the grid's triangles (split along the (0,0)-(1,1) diagonal)."""
    x = np.asarray(x, dtype=float)
    y = np.asarray(y, dtype=float)
    nx, ny = len(grid_x), len(grid_y)
    gx = np.clip((x - grid_x[0]) / GRID_STEP, 0.0, nx - 1 - 1e-9)
    gy = np.clip((y - grid_y[0]) / GRID_STEP, 0.0, ny - 1 - 1e-9)
    i = gx.astype(np.int64)
    j = gy.astype(np.int64)
    a = gx - i
    b = gy - j
    h00, h10 = heights[j, i], heights[j, i + 1]
    h01, h11 = heights[j + 1, i], heights[j + 1, i + 1]
    lower = h00 + a * (h10 - h00) + b * (h11 - h10)
    upper = h00 + b * (h01 - h00) + a * (h11 - h01)
    return np.where(a >= b, lower, upper)


@dataclass
class Scene:
    """Seafloor height field, SPS model, object meshes and the seabed texture."""

    extent: tuple[float, float, float, float]
    sps_model: SpsModel
    texture: SeabedTexture
    grid_x: np.ndarray  # (nx,) vertex x coordinates
    grid_y: np.ndarray  # (ny,)
    heights: np.ndarray  # (ny, nx) seabed z at the vertices
    objects: list[obj.ObjectMesh]
    _normals: np.ndarray | None = field(default=None, repr=False)

    def seafloor_height(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """z of the seabed mesh at (x, y) (SPS frame; clamped to the extent)."""
        return _mesh_height(self.grid_x, self.grid_y, self.heights, x, y)

    def surface_height(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """z of whatever lies beneath (x, y): the seabed or the top of an object."""
        x = np.asarray(x, dtype=float)
        y = np.asarray(y, dtype=float)
        z = self.seafloor_height(x, y)
        shape = z.shape
        z = z.reshape(-1)
        start = 100.0
        origins = np.stack([x.reshape(-1), y.reshape(-1), np.full(z.size, start)], axis=1)
        for mesh, o in zip(self.objects, self.sps_model.objects, strict=True):
            T_obj_sps = inv_T(o.T)
            t = mesh.first_hit(transform_points(T_obj_sps, origins), T_obj_sps[:3, :3] @ [0, 0, -1.0])
            z = np.maximum(z, np.where(np.isfinite(t), start - t, -np.inf))
        return z.reshape(shape)

    @property
    def seabed_normals(self) -> np.ndarray:
        """Unit vertex normals (ny, nx, 3) from central differences of the height field."""
        if self._normals is None:
            dzdy, dzdx = np.gradient(self.heights, GRID_STEP)
            n = np.stack([-dzdx, -dzdy, np.ones_like(dzdx)], axis=-1)
            self._normals = (n / np.linalg.norm(n, axis=-1, keepdims=True)).astype(np.float32)
        return self._normals

    def seabed_vertices(self) -> np.ndarray:
        """Vertex positions (ny * nx, 3), row-major in (y, x)."""
        X, Y = np.meshgrid(self.grid_x, self.grid_y)
        return np.stack([X, Y, self.heights], axis=-1).reshape(-1, 3)

    def seabed_tiles(self) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
        """Tiles of the seabed mesh: (triangle vertex indices (T, 3), box min, box max)."""
        nx, ny = len(self.grid_x), len(self.grid_y)
        verts = self.seabed_vertices()
        tiles = []
        for j0 in range(0, ny - 1, TILE_CELLS):
            for i0 in range(0, nx - 1, TILE_CELLS):
                i = np.arange(i0, min(i0 + TILE_CELLS, nx - 1))
                j = np.arange(j0, min(j0 + TILE_CELLS, ny - 1))
                col, row = np.meshgrid(i, j)
                v00 = (row * nx + col).reshape(-1)
                v10, v01, v11 = v00 + 1, v00 + nx, v00 + nx + 1
                tris = np.concatenate([np.stack([v00, v10, v11], 1), np.stack([v00, v11, v01], 1)])
                corners = verts[np.unique(tris)]
                tiles.append((tris.astype(np.int32), corners.min(axis=0), corners.max(axis=0)))
        return tiles

    def object_triangles(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """All object triangles in the SPS frame: (T, 3, 3), face normals (T, 3), colours (T, 3)."""
        tris, normals, colours = [], [], []
        for mesh, o in zip(self.objects, self.sps_model.objects, strict=True):
            t, n, c = mesh.triangles()
            tris.append(transform_points(o.T, t.reshape(-1, 3)).reshape(-1, 3, 3))
            normals.append(n @ o.T[:3, :3].T)
            colours.append(c)
        return np.vstack(tris), np.vstack(normals), np.vstack(colours)


def build_scene(seed: int = 0) -> Scene:
    """The cluster layout on a seeded seafloor; the same seed gives the same scene."""
    x0, x1, y0, y1 = EXTENT
    gx = np.linspace(x0, x1, round((x1 - x0) / GRID_STEP) + 1)
    gy = np.linspace(y0, y1, round((y1 - y0) / GRID_STEP) + 1)
    X, Y = np.meshgrid(gx, gy)
    salt = int(np.random.default_rng(seed).integers(1, 2**31))
    heights = _natural_relief(X, Y, salt)
    heights -= _natural_relief(np.zeros(1), np.zeros(1), salt)[0]
    meshes = [builder() for builder, *_ in CLUSTER]
    footprints = []
    for mesh, (_, x, y, yaw) in zip(meshes, CLUSTER, strict=True):
        lo, hi = mesh.bbox
        corners = np.array([[a, b, 0.0] for a in (lo[0], hi[0]) for b in (lo[1], hi[1])])
        corners = corners @ _yaw_R(yaw).T + [x, y, 0.0]
        footprints.append((corners.min(axis=0), corners.max(axis=0)))
    _add_rocks(gx, gy, heights, np.random.default_rng([seed, 7]), footprints)
    sps_objects = []
    for mesh, (_, x, y, yaw) in zip(meshes, CLUSTER, strict=True):
        lo, hi = mesh.bbox
        u, v = np.meshgrid(np.linspace(lo[0], hi[0], 9), np.linspace(lo[1], hi[1], 9))
        p = np.stack([u.ravel(), v.ravel(), np.zeros(u.size)], 1) @ _yaw_R(yaw).T + [x, y, 0.0]
        z = float(np.median(_mesh_height(gx, gy, heights, p[:, 0], p[:, 1])))
        T_sps_obj = make_T(_yaw_R(yaw), (x, y, z))
        sps_objects.append(
            SpsObject(
                id=mesh.object_id,
                kind=mesh.kind,
                T_sps_obj=T_sps_obj.tolist(),
                feature_points=mesh.feature_points.tolist(),
                bbox_min=lo.tolist(),
                bbox_max=hi.tolist(),
            )
        )
    return Scene(EXTENT, SpsModel(objects=sps_objects), SeabedTexture(seed), gx, gy, heights, meshes)
