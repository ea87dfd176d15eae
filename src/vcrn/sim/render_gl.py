"""GL backend: moderngl on a headless EGL context (Mesa llvmpipe on CPU machines).

Pass 1 draws the objects (flat-shaded, painted) and the visible seabed tiles (textured by
``shaders/seabed.glsl``, read back from the baked ``AlbedoAtlas`` where the view allows), lit and
attenuated in the fragment shader, into a float radiance target plus a linear z-depth target.
With multisampling, the painted objects are multisampled only in the tiles near their edges
(``edge_tiles.py``: elsewhere all samples of a pixel agree) and drawn once per pixel in pass 1
everywhere else; ``shaders/resolve.frag`` combines the two in place. The radiance is read back and
``water.post_process`` applies blur, vignetting, sensor noise and gamma on the CPU. No mipmaps; without
multisampling the ray-cast backend reproduces this sampling (the baked albedo differs from the
direct one by its bilinear resampling, under a grey level).
"""

from __future__ import annotations

import ctypes
import ctypes.util
from collections.abc import Callable
from pathlib import Path

import moderngl
import numpy as np

from vcrn.core.camera import StereoCamera
from vcrn.core.geometry import inv_T
from vcrn.sim.albedo_atlas import AlbedoAtlas, ground_box
from vcrn.sim.edge_tiles import TILE_PX, edge_tiles, feature_edges
from vcrn.sim.render import StereoRender, check_pose
from vcrn.sim.scene import Scene
from vcrn.sim.texture import texture_stack
from vcrn.sim.water import WaterModel, lamp_positions, post_process

SHADERS = Path(__file__).parent / "shaders"
NEAR = 0.05
FAR = 300.0
ATLAS_UNIT, SAMPLE_DEPTH_UNIT = 8, 9  # texture units (the seabed's textures take 3-7)
SURFACES = ("seabed", "silted")  # the textured surfaces, each with a direct and a baked program


def projection_matrix(camera: StereoCamera, near: float = NEAR, far: float = FAR) -> np.ndarray:
    """Camera frame -> clip space; pixel (u, v) of the pinhole model lands on window (u+.5, v+.5).

    Image row 0 maps to GL window row 0, so the read-back rows are already in image order.
    """
    W, H = camera.width, camera.height
    return np.array(
        [
            [2 * camera.fx / W, 0.0, 2 * (camera.cx + 0.5) / W - 1, 0.0],
            [0.0, 2 * camera.fy / H, 2 * (camera.cy + 0.5) / H - 1, 0.0],
            [0.0, 0.0, (far + near) / (far - near), -2 * far * near / (far - near)],
            [0.0, 0.0, 1.0, 0.0],
        ]
    )


def texture_barrier() -> Callable[[], None]:
    """``glTextureBarrier`` of the current context (GL 4.5 core; moderngl does not wrap it): after
    it, a draw may read the texel of a texture it renders into, where each texel is written at
    most once, by the fragment that read it."""
    egl = ctypes.CDLL(ctypes.util.find_library("EGL") or "libEGL.so.1")
    egl.eglGetProcAddress.restype = ctypes.c_void_p
    egl.eglGetProcAddress.argtypes = [ctypes.c_char_p]
    address = egl.eglGetProcAddress(b"glTextureBarrier")
    if not address:
        raise RuntimeError("this GL driver has no glTextureBarrier")
    return ctypes.CFUNCTYPE(None)(address)


def _mat(M: np.ndarray) -> bytes:
    """A 4x4 matrix as GLSL's column-major float32 bytes."""
    return np.ascontiguousarray(M.T, dtype="f4").tobytes()


class GLRenderer:
    """Renders stereo pairs of a scene with moderngl; see the module docstring."""

    def __init__(
        self,
        scene: Scene,
        camera: StereoCamera,
        water: WaterModel,
        T_left_right: np.ndarray,
        seed: int = 0,
        samples: int = 4,
    ) -> None:
        if samples not in (0, 4):
            raise ValueError(f"multisampling must be 0 (off) or 4, got {samples}")
        self.samples = samples
        self.scene = scene
        self.camera = camera
        self.T_left_right = T_left_right  # the right camera's pose in the left camera frame
        self.water = water
        self.seed = seed
        self.ctx = moderngl.create_standalone_context(backend="egl")
        try:
            self._build()
        except Exception:
            self.ctx.release()
            raise

    def _program(self, vertex: str, fragment: str, defines: str = "", library: str = "") -> moderngl.Program:
        """Compile with ``#version`` and the ``#define`` switches prepended (no runtime branches:
        llvmpipe executes both sides of a branch)."""
        head = "#version 330\n" + defines
        return self.ctx.program(
            vertex_shader=head + (SHADERS / vertex).read_text(),
            fragment_shader=head + library + (SHADERS / fragment).read_text(),
        )

    def _float_texture(self, array: np.ndarray, repeat: bool, linear: bool) -> moderngl.Texture:
        a = np.ascontiguousarray(array, dtype="f4")
        comps = a.shape[2]
        tex = self.ctx.texture((a.shape[1], a.shape[0]), comps, a.tobytes(), dtype="f4")
        f = moderngl.LINEAR if linear else moderngl.NEAREST
        tex.filter = (f, f)
        tex.repeat_x = tex.repeat_y = repeat
        return tex

    def _build(self) -> None:
        ctx, cam, scene, w = self.ctx, self.camera, self.scene, self.water
        lamps = f"#define N_LAMPS {len(w.lamp_offsets)}\n"
        library = scene.texture.glsl_defines() + (SHADERS / "seabed.glsl").read_text()
        self.atlas = AlbedoAtlas(
            ctx, lambda defines: self._program("bake.vert", "bake.frag", defines, library)
        )
        baked = "#define BAKED\n" + self.atlas.glsl_defines()
        self.surface_progs = {
            (surface, on): self._program(
                "scene.vert",
                "scene.frag",
                f"{lamps}#define {surface.upper()}\n" + (baked if on else ""),
                library,
            )
            for surface in SURFACES
            for on in (False, True)
        }
        self.object_prog = self._program("scene.vert", "scene.frag", lamps)
        self._upload_textures()

        verts = scene.seabed_vertices().astype("f4")
        normals = scene.seabed_normals.reshape(-1, 3).astype("f4")
        seabed_vbo = ctx.buffer(np.hstack([verts, normals]).tobytes())
        tiles = scene.seabed_tiles()
        self.tile_boxes = np.array([[lo, hi] for _, lo, hi in tiles])
        counts = np.array([len(t) * 3 for t, _, _ in tiles])
        self.tile_first = np.concatenate([[0], np.cumsum(counts)[:-1]])
        self.tile_count = counts
        ibo = ctx.buffer(np.concatenate([t.reshape(-1) for t, _, _ in tiles]).astype("i4").tobytes())
        layout = [(seabed_vbo, "3f 3f", "a_position", "a_normal")]
        self.seabed_vaos = {
            on: ctx.vertex_array(self.surface_progs["seabed", on], layout, ibo, index_element_size=4)
            for on in (False, True)
        }
        tris, tri_normals, colours = scene.object_triangles()
        obj = np.hstack(
            [tris.reshape(-1, 3), np.repeat(tri_normals, 3, axis=0), np.repeat(colours, 3, axis=0)]
        ).astype("f4")
        # painted parts (sharp corners: multisampled) apart from the textured ones (mattresses:
        # flat on the seabed and as costly to shade, so drawn with it, once per pixel)
        textured = np.repeat(colours[:, 0] < 0, 3)
        owner = np.repeat(np.arange(len(scene.objects)), [len(m.triangles()[0]) for m in scene.objects])
        painted = colours[:, 0] >= 0
        # per object, its painted triangles (T, 3, 3) in SPS, and their edges (E, 2, 3): the
        # multisampled boxes, and in them the tiles that multisampling changes
        groups = [painted & (owner == k) for k in range(len(scene.objects))]
        self.painted_groups = [tris[g] for g in groups]
        self.painted_edges = np.concatenate(
            [feature_edges(tris[g], tri_normals[g], colours[g]) for g in groups]
        )
        painted_vbo = ctx.buffer(obj[~textured].tobytes())
        layout = ("3f 3f 3f", "a_position", "a_normal", "a_colour")
        self.object_vao = ctx.vertex_array(self.object_prog, [(painted_vbo, *layout)])
        self.silted_vaos = {on: None for on in (False, True)}
        # a textured part lies on the seabed: its downward faces hide under its top from any camera
        # above the seabed, and drawn first (they come first in each box) they doubled its cost
        shown = textured & np.repeat(tri_normals[:, 2] > -0.5, 3)
        if shown.any():
            textured_vbo = ctx.buffer(obj[shown].tobytes())
            self.silted_vaos = {
                on: ctx.vertex_array(self.surface_progs["silted", on], [(textured_vbo, *layout)])
                for on in (False, True)
            }
        # the z range of every textured surface (seabed, silted parts): the ground a view can
        # show lies in this slab, so its tiles are the ones the atlas must hold (ground_box)
        self.slab = (
            float(scene.heights.min()),
            float(max(scene.heights.max(), tris[..., 2][textured[::3]].max(initial=-np.inf))),
        )
        size = (cam.width, cam.height)
        self.radiance_tex = ctx.texture(size, 4, dtype="f4")  # rgb radiance, a z-depth
        if self.samples:
            # pass 1 into the radiance target, which resolve.frag then reads (what lies behind the
            # painted objects in the edge tiles) and overwrites there, each pixel once
            self.seabed_fbo = ctx.framebuffer([self.radiance_tex], ctx.depth_renderbuffer(size))
            # the multisampled depth is a texture: the resolve tells a sample drawn in this view
            # (nearer than the far plane) from one left from an earlier view
            self.samples_tex = ctx.texture(size, 4, samples=self.samples, dtype="f4")
            self.samples_depth = ctx.depth_texture(size, samples=self.samples)
            self.scene_fbo = ctx.framebuffer([self.samples_tex], self.samples_depth)
            self.scene_fbo.clear(depth=0.0)  # kept there outside a view's edge tiles (_draw)
            self.resolve_prog = self._program(
                "tiles.vert", "resolve.frag", f"#define SAMPLES {self.samples}\n"
            )
            self.resolve_prog["u_samples"] = 1
            self.resolve_prog["u_seabed"] = 2
            self.resolve_prog["u_sample_depth"] = SAMPLE_DEPTH_UNIT
            self.resolve_fbo = ctx.framebuffer([self.radiance_tex])
            # a view's edge tiles as disjoint instanced rectangles: the depth marks that keep the
            # objects in or out of them, and the resolve
            self.tile_prog = self._program("tiles.vert", "depth_only.frag")
            for prog in (self.tile_prog, self.resolve_prog):
                prog["u_window"] = size
            self.resolve_prog["u_depth"] = 0.0
            self.whole_image = np.array([[0, 0, cam.width, cam.height]], np.float32)
            tiles = -(-cam.width // TILE_PX) * -(-cam.height // TILE_PX)
            self.tile_buffer = ctx.buffer(reserve=tiles * 16)  # at most a rectangle per tile
            layout = [(self.tile_buffer, "4f/i", "a_rect")]
            self.tile_vao = ctx.vertex_array(self.tile_prog, layout)
            self.resolve_vao = ctx.vertex_array(self.resolve_prog, layout)
            self._texture_barrier = texture_barrier()
        else:
            self.scene_fbo = ctx.framebuffer([self.radiance_tex], ctx.depth_renderbuffer(size))
        # the read-back buffer, reused: a fresh one of this size comes from the kernel as new pages
        # every frame, and clearing those cost a few ms per pair
        self._rgbz = np.empty((cam.height, cam.width, 4), np.float32)
        self.projection = projection_matrix(cam)
        self._set_constant_uniforms()

    def _upload_textures(self) -> None:
        """Upload the real textures, cell tables and noise lattices (units 3-7); give every program
        its units, the atlas's included."""
        tex = self.scene.texture
        stack = texture_stack()
        layers = self.ctx.texture_array(
            (stack.shape[2], stack.shape[1], stack.shape[0]),
            1,
            (stack.astype("f4") / 255.0).tobytes(),
            dtype="f4",
        )
        layers.filter = (moderngl.LINEAR, moderngl.LINEAR)
        layers.repeat_x = layers.repeat_y = True
        textures = [
            ("u_textures", layers),
            ("u_cells_1", self._float_texture(tex.cells_1.a, False, False)),
            ("u_cells_2", self._float_texture(tex.cells_2.a, False, False)),
            ("u_noise", self._float_texture(tex.noise.values, False, True)),
            ("u_grain", self._float_texture(tex.grain.values, False, True)),
        ]
        bound = [(name, t, unit) for unit, (name, t) in enumerate(textures, start=3)]
        bound.append(("u_atlas", self.atlas.texture, ATLAS_UNIT))
        for name, _, unit in bound:
            for prog in [*self.surface_progs.values(), self.atlas.program]:
                if name in prog:
                    prog[name] = unit
        self._bound_textures = [(t, unit) for _, t, unit in bound]

    def _set_constant_uniforms(self) -> None:
        w = self.water
        for sp in self._scene_programs():
            sp["u_sun"] = tuple(w.sun_unit)
            sp["u_ambient"] = w.ambient
            sp["u_sun_power"] = w.sun
            sp["u_lamp_power"] = w.lamp_power
            sp["u_exposure"] = w.exposure
            sp["u_beta_d"] = w.attenuation
            sp["u_beta_b"] = w.backscatter
            sp["u_b_inf"] = w.veiling_light

    def _visible_tiles(self, T_cam_sps: np.ndarray) -> np.ndarray:
        """Indices of seabed tiles whose bounding box may intersect the view frustum."""
        c = self.camera
        lo, hi = self.tile_boxes[:, 0], self.tile_boxes[:, 1]
        corners = np.stack(
            [
                np.stack(
                    [
                        np.where(k & 1, hi[:, 0], lo[:, 0]),
                        np.where(k & 2, hi[:, 1], lo[:, 1]),
                        np.where(k & 4, hi[:, 2], lo[:, 2]),
                    ],
                    axis=1,
                )
                for k in range(8)
            ],
            axis=1,
        )
        p = corners @ T_cam_sps[:3, :3].T + T_cam_sps[:3, 3]
        x, y, z = p[..., 0], p[..., 1], p[..., 2]
        ax0, ax1 = (-0.5 - c.cx) / c.fx, (c.width - 0.5 - c.cx) / c.fx
        ay0, ay1 = (-0.5 - c.cy) / c.fy, (c.height - 0.5 - c.cy) / c.fy
        outside = (
            np.all(z < NEAR, axis=1)
            | np.all(x < ax0 * z, axis=1)
            | np.all(x > ax1 * z, axis=1)
            | np.all(y < ay0 * z, axis=1)
            | np.all(y > ay1 * z, axis=1)
        )
        return np.flatnonzero(~outside)

    def _scene_programs(self) -> list[moderngl.Program]:
        return [self.object_prog, *self.surface_progs.values()]

    def _bake_views(self, views: list[np.ndarray]) -> bool:
        """Make the albedo of the ground the views see resident in the atlas; False when a view
        sees more ground than the atlas holds (they are then shaded directly)."""
        boxes = [ground_box(T, self.camera, *self.slab) for T in views]
        return all(b is not None for b in boxes) and self.atlas.make_resident(boxes)

    def _draw(self, T_sps_view: np.ndarray, T_sps_cam: np.ndarray, baked: bool) -> None:
        """Draw one view's radiance and z-depth into the radiance target."""
        ctx = self.ctx
        T_view_sps = inv_T(T_sps_view)
        lamps = lamp_positions(self.water, T_sps_cam).astype("f4").tobytes()
        for sp in self._scene_programs():
            sp["u_clip_sps"].write(_mat(self.projection @ T_view_sps))
            sp["u_cam_sps"].write(_mat(T_view_sps))
            sp["u_view_centre"] = tuple(T_sps_view[:3, 3])
            sp["u_lamp_pos"].write(lamps)
            sp["u_lamp_axis"] = tuple(T_sps_cam[:3, 2])
        ctx.enable(moderngl.DEPTH_TEST)
        ctx.disable(moderngl.CULL_FACE)
        tiles = self._visible_tiles(T_view_sps)
        if self.samples:
            # the painted objects once per pixel, except in the tiles near their edges (where
            # multisampling changes a pixel: edge_tiles.py), which show the seabed here
            boxes = self._painted_boxes(T_view_sps)
            n_tiles = self._write_edge_tiles(T_view_sps, boxes) if boxes else 0
            self.seabed_fbo.use()
            self.seabed_fbo.clear(*self.water.veiling_light, 0.0, depth=1.0)
            if boxes:  # first: early z spares the seabed beneath
                self._set_tile_depth(self.seabed_fbo, n_tiles, 0.0)
                self.object_vao.render(moderngl.TRIANGLES)
                self._set_tile_depth(self.seabed_fbo, n_tiles, 1.0)
            self._render(self.silted_vaos[baked])
            self._draw_tiles(self.seabed_vaos[baked], tiles)
            if n_tiles:
                # multisampled in the edge tiles: the depth there opens to the far plane, and
                # stays at the near plane elsewhere, so that the objects draw nothing there
                self._set_tile_depth(self.scene_fbo, n_tiles, 1.0)
                self.object_vao.render(moderngl.TRIANGLES)
            ctx.disable(moderngl.DEPTH_TEST)
            if n_tiles:
                self.resolve_fbo.use()
                self.samples_tex.use(1)
                self.radiance_tex.use(2)
                self.samples_depth.use(SAMPLE_DEPTH_UNIT)
                # the resolve reads the pixel it writes (defined: the rectangles are disjoint),
                # after pass 1's writes are made visible to texture fetches
                self._texture_barrier()
                self.resolve_vao.render(moderngl.TRIANGLE_STRIP, vertices=4, instances=n_tiles)
                ctx.enable(moderngl.DEPTH_TEST)
                self._set_tile_depth(self.scene_fbo, n_tiles, 0.0)  # closed again
                ctx.disable(moderngl.DEPTH_TEST)
        else:
            self.scene_fbo.use()
            self.scene_fbo.clear(*self.water.veiling_light, 0.0, depth=1.0)
            self.object_vao.render(moderngl.TRIANGLES)  # objects first: early z spares the seabed
            self._render(self.silted_vaos[baked])
            self._draw_tiles(self.seabed_vaos[baked], tiles)
            ctx.disable(moderngl.DEPTH_TEST)

    def _write_edge_tiles(self, T_view_sps: np.ndarray, boxes: list[tuple[int, int, int, int]]) -> int:
        """Put the view's edge tiles (``edge_tiles``), disjoint rectangles clipped to the box around
        the ``boxes``, in the tile buffer; their number. That whole box where an edge reaches
        behind the camera or projects unreasonably long (a few pixels from the camera centre)."""
        c = self.camera
        p = self.painted_edges @ T_view_sps[:3, :3].T + T_view_sps[:3, 3]
        front = p[..., 2] > NEAR
        rects = self.whole_image
        if not (front.any(axis=1) & ~front.all(axis=1)).any():
            p = p[front.all(axis=1)]
            x, y = p[..., 0] / p[..., 2], p[..., 1] / p[..., 2]
            uv = np.stack([c.fx * x + c.cx, c.fy * y + c.cy], -1) + 0.5
            if np.linalg.norm(uv[:, 1] - uv[:, 0], axis=1).sum() < 100 * (c.width + c.height):
                rects = edge_tiles(uv, c.width, c.height)  # window coordinates, as the boxes
        b = np.array(boxes, np.float32)
        lo = np.maximum(rects[:, :2], b[:, :2].min(axis=0))
        hi = np.minimum(rects[:, :2] + rects[:, 2:], (b[:, :2] + b[:, 2:]).max(axis=0))
        clipped = np.hstack([lo, hi - lo])[np.all(hi > lo, axis=1)]
        self.tile_buffer.write(np.ascontiguousarray(clipped, np.float32).tobytes())
        return len(clipped)

    def _set_tile_depth(self, fbo: moderngl.Framebuffer, n_tiles: int, depth: float) -> None:
        """Write window depth ``depth`` (0 near, 1 far) over the edge tiles of ``fbo``, colour
        untouched: 0 keeps the depth-tested objects out of them, 1 lets anything in."""
        fbo.color_mask = (False, False, False, False)
        fbo.use()  # moderngl sets a framebuffer's masks when it is bound
        self.tile_prog["u_depth"] = depth
        self.ctx.depth_func = "1"
        self.tile_vao.render(moderngl.TRIANGLE_STRIP, vertices=4, instances=n_tiles)
        self.ctx.depth_func = "<"
        fbo.color_mask = (True, True, True, True)
        fbo.use()

    def _painted_boxes(self, T_view_sps: np.ndarray) -> list[tuple[int, int, int, int]]:
        """Window boxes (x, y, width, height), one per object in view, each holding its painted
        triangles with a 2 px margin (the whole image for one that reaches behind the camera)."""
        boxes = [self._box(g @ T_view_sps[:3, :3].T + T_view_sps[:3, 3]) for g in self.painted_groups]
        return [b for b in boxes if b is not None]

    def _box(self, p: np.ndarray) -> tuple[int, int, int, int] | None:
        """The window box of triangles ``p`` (T, 3, 3) in the view frame; None when none is in view."""
        c = self.camera
        p = p[(p[..., 2] > NEAR).any(axis=1)]
        z = p[..., 2]
        if len(p) == 0:
            return None
        if (z <= NEAR).any():
            return (0, 0, c.width, c.height)
        u = c.fx * p[..., 0] / z + c.cx + 0.5  # window coordinates (see projection_matrix)
        v = c.fy * p[..., 1] / z + c.cy + 0.5
        inside = ~((u < 0).all(1) | (u > c.width).all(1) | (v < 0).all(1) | (v > c.height).all(1))
        if not inside.any():
            return None
        x0, y0 = (max(int(np.floor(a[inside].min())) - 2, 0) for a in (u, v))
        x1 = min(int(np.ceil(u[inside].max())) + 2, c.width)
        y1 = min(int(np.ceil(v[inside].max())) + 2, c.height)
        return (x0, y0, x1 - x0, y1 - y0)

    @staticmethod
    def _render(vao: moderngl.VertexArray | None) -> None:
        if vao is not None:
            vao.render(moderngl.TRIANGLES)

    def _draw_tiles(self, vao: moderngl.VertexArray, tiles: np.ndarray) -> None:
        for k in tiles:
            vao.render(moderngl.TRIANGLES, vertices=int(self.tile_count[k]), first=int(self.tile_first[k]))

    def _view(
        self, T_sps_view: np.ndarray, T_sps_cam: np.ndarray, camera_index: int, frame_index: int, baked: bool
    ) -> np.ndarray:
        """One view's image; its radiance and z-depth stay in ``_rgbz`` until the next view."""
        self._draw(T_sps_view, T_sps_cam, baked)
        self.radiance_tex.read_into(self._rgbz)
        return post_process(self.water, self._rgbz, self.camera, camera_index, self.seed, frame_index)

    def render(self, T_sps_cam: np.ndarray, frame_index: int = 0) -> StereoRender:
        """Render the left and right images and the left z-depth."""
        T_sps_cam = check_pose(T_sps_cam)
        T_sps_right = T_sps_cam @ self.T_left_right
        with self.ctx:  # make this renderer's context current: several may live in one process
            for t, unit in self._bound_textures:  # the bake pass and the scene programs read them
                t.use(unit)
            baked = self._bake_views([T_sps_cam, T_sps_right])
            left = self._view(T_sps_cam, T_sps_cam, 0, frame_index, baked)
            depth = self._rgbz[..., 3].copy()
            depth[depth <= 0] = np.inf  # nothing drawn there
            right = self._view(T_sps_right, T_sps_cam, 1, frame_index, baked)
        return StereoRender(left, right, depth)

    def close(self) -> None:
        """Release the GL context and everything on it."""
        self.ctx.release()
