"""The seabed albedo baked into world tiles on the GL side, so a frame samples it once per pixel.

Evaluating ``shaders/seabed.glsl`` costs eight texture fetches and two cell tables per pixel, for
every pixel of both images of every frame, though consecutive frames see mostly the same ground.
Here the albedo is evaluated once per world tile (``SLOT_TEXELS - 2`` texels square at
``PITCH``, finer than the ~3.5-6 mm a pixel covers at 3-5 m) into a slot of one RGBA8 atlas
texture, each slot with a one-texel border of its neighbours' albedo so that bilinear sampling is
seamless. The atlas wraps around the world: tile ``(i, j)`` lives in slot ``(i mod n, j mod n)``,
so the shader finds it without a lookup table, and a slot is baked again when a view needs a
different tile there. A view whose ground spans more than ``n - 1`` tiles a side (towards the
horizon, or from high above) is drawn with the direct shader instead (``GLRenderer`` keeps both).
"""

from __future__ import annotations

from collections.abc import Callable, Iterable

import moderngl
import numpy as np

from vcrn.core.camera import StereoCamera

PITCH = 0.0025  # metres per baked texel
SLOT_TEXELS = 256  # a slot: the tile's SLOT_TEXELS - 2 content texels plus the border
SLOTS_PER_SIDE = 32  # an 8192 x 8192 RGBA8 atlas (256 MB) holding 20.3 x 20.3 m of ground
ATLAS_TEXELS = SLOT_TEXELS * SLOTS_PER_SIDE
TILE = (SLOT_TEXELS - 2) * PITCH


def ground_box(
    T_sps_view: np.ndarray, camera: StereoCamera, z_lo: float, z_hi: float
) -> tuple[float, float, float, float] | None:
    """The xy box (x0, x1, y0, y1) of every point of the slab ``z_lo <= z <= z_hi`` in the view,
    or None when the camera is inside the slab or a corner ray never comes down to it."""
    o = T_sps_view[:3, 3]
    if o[2] <= z_hi:
        return None
    u = np.array([-0.5, camera.width - 0.5, -0.5, camera.width - 0.5])
    v = np.array([-0.5, -0.5, camera.height - 0.5, camera.height - 0.5])
    rays = np.stack([(u - camera.cx) / camera.fx, (v - camera.cy) / camera.fy, np.ones(4)], axis=1)
    d = rays @ T_sps_view[:3, :3].T
    if np.any(d[:, 2] >= -1e-6):
        return None
    p = np.vstack([o[:2] + ((z - o[2]) / d[:, 2])[:, None] * d[:, :2] for z in (z_lo, z_hi)])
    return float(p[:, 0].min()), float(p[:, 0].max()), float(p[:, 1].min()), float(p[:, 1].max())


class AlbedoAtlas:
    """The atlas texture and its bake pass; see the module docstring."""

    def __init__(self, ctx: moderngl.Context, compile_bake: Callable[[str], moderngl.Program]) -> None:
        """``compile_bake`` builds ``bake.vert`` + ``bake.frag`` with the given ``#define`` lines."""
        self.ctx = ctx
        self.program = compile_bake(self.glsl_defines())
        self.texture = ctx.texture((ATLAS_TEXELS, ATLAS_TEXELS), 4)
        self.texture.filter = (moderngl.LINEAR, moderngl.LINEAR)
        self.fbo = ctx.framebuffer([self.texture])
        n = SLOTS_PER_SIDE
        self.resident = np.full((n, n, 2), np.iinfo(np.int64).min)  # the tile (i, j) each slot holds
        self.instances = ctx.buffer(reserve=n * n * 16)
        self.vao = ctx.vertex_array(
            self.program, [(self.instances, "2f 2f/i", "a_tile_origin", "a_slot_origin")]
        )

    @staticmethod
    def glsl_defines() -> str:
        """``#define`` lines for the baking and the sampling shaders."""
        return (
            f"#define ALBEDO_PITCH {PITCH!r}\n#define ALBEDO_TILE {TILE!r}\n"
            f"#define SLOT_TEXELS {SLOT_TEXELS}\n#define SLOTS_PER_SIDE {SLOTS_PER_SIDE}\n"
        )

    def make_resident(self, boxes: Iterable[tuple[float, float, float, float]]) -> bool:
        """Bake the tiles under the boxes that their slots do not hold yet; False, with nothing
        baked, when the boxes together span more tiles than the atlas wraps without a collision."""
        boxes = np.array(list(boxes))
        i0, j0 = np.floor(boxes[:, [0, 2]].min(axis=0) / TILE).astype(np.int64)
        i1, j1 = np.floor(boxes[:, [1, 3]].max(axis=0) / TILE).astype(np.int64)
        n = SLOTS_PER_SIDE
        if i1 - i0 >= n or j1 - j0 >= n:
            return False
        ii, jj = np.meshgrid(np.arange(i0, i1 + 1), np.arange(j0, j1 + 1))
        tiles = np.stack([ii.ravel(), jj.ravel()], axis=1)
        slots = tiles % n
        stale = np.any(self.resident[slots[:, 0], slots[:, 1]] != tiles, axis=1)
        if stale.any():
            self._bake(tiles[stale], slots[stale])
            self.resident[slots[stale, 0], slots[stale, 1]] = tiles[stale]
        return True

    def _bake(self, tiles: np.ndarray, slots: np.ndarray) -> None:
        rows = np.hstack([tiles * TILE, slots * SLOT_TEXELS]).astype("f4")
        self.instances.write(rows.tobytes())
        self.fbo.use()
        self.ctx.disable(moderngl.DEPTH_TEST)
        self.vao.render(moderngl.TRIANGLE_STRIP, vertices=4, instances=len(tiles))
