"""The seafloor's albedo as a function of the world position (numpy twin of ``shaders/seabed.glsl``).

One stored image cannot cover a 100 x 60 m seafloor at the ~3.5 mm per pixel a camera resolves,
and tiling one image repeats its ORB descriptors, so distant places would false-match. Instead:

* three small real textures (``skimage.data`` gravel, grass, moon regolith), high-passed, made
  tileable and normalised; uploaded to GL as a float texture array and sampled here with the same
  bilinear filter (wrap = repeat, no mipmaps in either path);
* two layers of cells (0.8 m square cells and 0.53 m cells on a rotated, shifted grid); each cell
  samples a random texture at a random rotation, scale and offset (a per-cell table), and
  neighbouring cells are blended with a variance-preserving weight so that seams keep contrast;
* value noise on two lattices: 2 m nodes for brightness patches and hue, 3.5 cm for grain.

All random values come from a seeded generator and live in small float32 tables that GL reads
as textures, so the albedo is aperiodic, deterministic and evaluated identically in both paths.
The integer hash below (also used for the relief and the sensor noise) is GLSL ``uint`` exact.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cache

import numpy as np
from scipy.ndimage import gaussian_filter

TEXTURE_SIZE = 512
TEXTURE_NAMES = ("gravel", "grass", "moon")
TEXELS_PER_METRE = 250.0  # 4 mm texels: about the pixel size at 3-5 m range
CELL_1 = 0.8  # metres
CELL_2 = 0.53
GRID_2_ANGLE = 0.5236  # rad: the second cell grid is rotated so cell borders never align
GRID_2_SHIFT = (13.7, 5.3)
BLEND_EDGE = (0.3, 0.7)  # smoothstep band of the cell blend, in cell units
SCALE_RANGE = (0.75, 1.35)
NOISE_STEP = 2.0  # metres between the brightness / hue lattice nodes
NOISE_GRAIN = 0.035  # metres between the grain lattice nodes
SAND_A = (0.86, 0.80, 0.62)
SAND_B = (0.60, 0.66, 0.56)
SILT_GREY = 0.35  # mean albedo the silt layer on a structure's textured part fades towards
SILT_CONTRAST = 0.5  # how much of the seabed texture's contrast shows through that layer
# a concrete mattress is a grid of blocks joined by ropes: dark joints, and a shade per block
BLOCK_SIZE = 0.35  # metres, joint to joint (world-aligned grid)
JOINT_WIDTH = 0.03  # metres
JOINT_SOFTNESS = 0.004  # metres of smoothstep at each side of a joint
JOINT_DARKENING = 0.6  # share of the albedo a joint takes away
BLOCK_SHADE = 0.5  # blocks vary in brightness by this much (peak to peak)


def lowbias32(x: np.ndarray) -> np.ndarray:
    """Integer hash (Wellons' lowbias32) on uint32 arrays; wraps mod 2^32 like GLSL ``uint``."""
    x = np.asarray(x, dtype=np.uint32)
    with np.errstate(over="ignore"):
        x = x ^ (x >> np.uint32(16))
        x = x * np.uint32(0x7FEB352D)
        x = x ^ (x >> np.uint32(15))
        x = x * np.uint32(0x846CA68B)
        return x ^ (x >> np.uint32(16))


def _as_uint(i: np.ndarray) -> np.ndarray:
    """Two's-complement reinterpretation of integers as uint32 (GLSL ``uint(int)``)."""
    return (np.asarray(i, dtype=np.int64) & 0xFFFFFFFF).astype(np.uint32)


def cell_hash(ix: np.ndarray, iy: np.ndarray, salt: int) -> np.ndarray:
    """Hash of integer cell coordinates under a salt."""
    return lowbias32(_as_uint(ix) ^ lowbias32(_as_uint(iy) ^ np.uint32(salt)))


def unit_float(h: np.ndarray) -> np.ndarray:
    """Uniform float in [0, 1) from the top 24 bits of a hash (exact in float32)."""
    return (h >> np.uint32(8)).astype(np.float64) / 16777216.0


def _smoothstep(e0: float, e1: float, x: np.ndarray) -> np.ndarray:
    t = np.clip((x - e0) / (e1 - e0), 0.0, 1.0)
    return t * t * (3.0 - 2.0 * t)


def value_noise(x: np.ndarray, y: np.ndarray, salt: int) -> np.ndarray:
    """Value noise in [0, 1) on the integer lattice, smoothstep-interpolated."""
    ix = np.floor(x)
    iy = np.floor(y)
    fx = x - ix
    fy = y - iy
    ix = ix.astype(np.int64)
    iy = iy.astype(np.int64)
    sx = fx * fx * (3.0 - 2.0 * fx)
    sy = fy * fy * (3.0 - 2.0 * fy)
    v00 = unit_float(cell_hash(ix, iy, salt))
    v10 = unit_float(cell_hash(ix + 1, iy, salt))
    v01 = unit_float(cell_hash(ix, iy + 1, salt))
    v11 = unit_float(cell_hash(ix + 1, iy + 1, salt))
    return (v00 * (1 - sx) + v10 * sx) * (1 - sy) + (v01 * (1 - sx) + v11 * sx) * sy


def _make_tileable(t: np.ndarray) -> np.ndarray:
    """Cross-fade an image with its half-size rolls so that it wraps without a seam."""
    n = t.shape[0]
    w = np.sin(np.pi * (np.arange(n) + 0.5) / n) ** 2
    wx = w[None, :]
    wy = w[:, None]
    h = n // 2
    parts = [
        (wx * wy, t),
        ((1 - wx) * wy, np.roll(t, h, axis=1)),
        (wx * (1 - wy), np.roll(t, h, axis=0)),
        ((1 - wx) * (1 - wy), np.roll(t, (h, h), axis=(0, 1))),
    ]
    num = sum(wk * tk for wk, tk in parts)
    return num / np.sqrt(sum(wk**2 for wk, _ in parts))


@cache
def texture_stack() -> np.ndarray:
    """The real textures, high-passed, tileable, mean 0.5: uint8 array (layers, 512, 512)."""
    import skimage.data

    layers = []
    for name in TEXTURE_NAMES:
        img = getattr(skimage.data, name)().astype(np.float64)[:TEXTURE_SIZE, :TEXTURE_SIZE]
        img = img - gaussian_filter(img, 24.0, mode="wrap")
        img = _make_tileable(img)
        img = (img - img.mean()) / img.std()
        layers.append(np.clip(np.round(127.5 + 46.0 * img), 0, 255).astype(np.uint8))
    return np.stack(layers)


def sample_bilinear(stack: np.ndarray, layer: np.ndarray, u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """GL ``textureLod(sampler2DArray, (u, v, layer), 0)`` on ``stack / 255``, LINEAR + REPEAT."""
    n = stack.shape[1]
    s = u * n - 0.5
    t = v * n - 0.5
    i0 = np.floor(s)
    j0 = np.floor(t)
    a = s - i0
    b = t - j0
    i0 = i0.astype(np.int64) % n
    j0 = j0.astype(np.int64) % n
    i1 = (i0 + 1) % n
    j1 = (j0 + 1) % n
    flat = stack.reshape(-1)
    base = layer.astype(np.int64) * (n * n)
    t00 = flat[base + j0 * n + i0]
    t10 = flat[base + j0 * n + i1]
    t01 = flat[base + j1 * n + i0]
    t11 = flat[base + j1 * n + i1]
    top = t00 * (1 - a) + t10 * a
    bottom = t01 * (1 - a) + t11 * a
    return (top * (1 - b) + bottom * b) / 255.0


@dataclass(frozen=True)
class CellTable:
    """Random per-cell sampling parameters of one cell layer, stored as a float32 table.

    ``a[j, i] = (scale cos, scale sin, u offset + 2 layer, v offset)`` for cell ``(i + i0, j + j0)``;
    the texture layer rides in the integer part of the u offset, which REPEAT wrapping ignores.
    GL reads the table with one ``texelFetch`` (indices clamped to the table).
    """

    cell: float
    i0: int
    j0: int
    a: np.ndarray  # (ny, nx, 4) float32

    @classmethod
    def random(
        cls, cell: float, box: tuple[float, float, float, float], rng: np.random.Generator
    ) -> CellTable:
        x0, x1, y0, y1 = box
        i0, j0 = int(np.floor(x0 / cell - 0.5)) - 1, int(np.floor(y0 / cell - 0.5)) - 1
        nx, ny = int(np.floor(x1 / cell - 0.5)) + 3 - i0, int(np.floor(y1 / cell - 0.5)) + 3 - j0
        angle = rng.uniform(0.0, 2 * np.pi, (ny, nx))
        scale = TEXELS_PER_METRE / TEXTURE_SIZE * rng.uniform(*SCALE_RANGE, (ny, nx))
        layer = rng.integers(0, len(TEXTURE_NAMES), (ny, nx))
        a = np.stack(
            [
                scale * np.cos(angle),
                scale * np.sin(angle),
                rng.uniform(0, 1, (ny, nx)) + 2 * layer,
                rng.uniform(0, 1, (ny, nx)),
            ],
            axis=-1,
        )
        return cls(cell, i0, j0, a.astype(np.float32))

    def layer(self, px: np.ndarray, py: np.ndarray) -> np.ndarray:
        """Variance-preserving blend of the four nearest cells' texture samples, centred on 0."""
        stack = texture_stack()
        gx = px / self.cell - 0.5
        gy = py / self.cell - 0.5
        fx0 = np.floor(gx)
        fy0 = np.floor(gy)
        sx = _smoothstep(*BLEND_EDGE, gx - fx0)
        sy = _smoothstep(*BLEND_EDGE, gy - fy0)
        acc = np.zeros_like(px)
        wsum2 = np.zeros_like(px)
        ny, nx = self.a.shape[:2]
        for ox, oy in ((0, 0), (1, 0), (0, 1), (1, 1)):
            cx = fx0 + ox
            cy = fy0 + oy
            w = (sx if ox else 1 - sx) * (sy if oy else 1 - sy)
            ti = np.clip(cx.astype(np.int64) - self.i0, 0, nx - 1)
            tj = np.clip(cy.astype(np.int64) - self.j0, 0, ny - 1)
            a = self.a[tj, ti].astype(np.float64)
            dx = px - (cx + 0.5) * self.cell
            dy = py - (cy + 0.5) * self.cell
            u = a[..., 0] * dx - a[..., 1] * dy + a[..., 2]
            v = a[..., 1] * dx + a[..., 0] * dy + a[..., 3]
            layer = np.floor(a[..., 2] * 0.5).astype(np.int64)
            acc += w * (sample_bilinear(stack, layer, u, v) - 0.5)
            wsum2 += w * w
        return acc / np.sqrt(wsum2)


@dataclass(frozen=True)
class Lattice:
    """Smoothstep-interpolated random values at lattice nodes ``(i + i0, j + j0) * step``.

    GL samples it with one bilinear fetch at smoothstep-warped coordinates, which equals the
    smoothstep interpolation done here. ``values`` is (ny, nx, channels) float32.
    """

    step: float
    i0: int
    j0: int
    values: np.ndarray

    @classmethod
    def over(cls, step: float, box: tuple[float, float, float, float], channels: list) -> Lattice:
        """A lattice covering ``box``; each channel is a function ``(ny, nx) -> values``."""
        x0, x1, y0, y1 = box
        i0, j0 = int(np.floor(x0 / step)) - 1, int(np.floor(y0 / step)) - 1
        nx, ny = int(np.floor(x1 / step)) + 3 - i0, int(np.floor(y1 / step)) + 3 - j0
        values = np.stack([make((ny, nx)) for make in channels], axis=-1)
        return cls(step, i0, j0, values.astype(np.float32))

    def __call__(self, px: np.ndarray, py: np.ndarray) -> np.ndarray:
        """Interpolated values, shape ``px.shape + (channels,)``."""
        ny, nx = self.values.shape[:2]
        gx = np.clip(px / self.step - self.i0, 0.0, nx - 1.0 - 1e-6)
        gy = np.clip(py / self.step - self.j0, 0.0, ny - 1.0 - 1e-6)
        i = np.floor(gx)
        j = np.floor(gy)
        fx = gx - i
        fy = gy - j
        sx = (fx * fx * (3.0 - 2.0 * fx))[..., None]
        sy = (fy * fy * (3.0 - 2.0 * fy))[..., None]
        i = i.astype(np.int64)
        j = j.astype(np.int64)
        t = self.values
        top = t[j, i] * (1 - sx) + t[j, i + 1] * sx
        bottom = t[j + 1, i] * (1 - sx) + t[j + 1, i + 1] * sx
        return top * (1 - sy) + bottom * sy


def _rotated_box(box: tuple[float, float, float, float]) -> tuple[float, float, float, float]:
    """Bounding box of the second cell grid's coordinates over a world box."""
    x0, x1, y0, y1 = box
    c = np.array([[x0, y0], [x1, y0], [x0, y1], [x1, y1]])
    q = c @ _grid_2_R().T + GRID_2_SHIFT
    return q[:, 0].min(), q[:, 0].max(), q[:, 1].min(), q[:, 1].max()


def _grid_2_R() -> np.ndarray:
    ca, sa = np.cos(GRID_2_ANGLE), np.sin(GRID_2_ANGLE)
    return np.array([[ca, -sa], [sa, ca]])


def _smooth_field(rng: np.random.Generator, sigma_nodes: float):
    """A channel maker: Gaussian-smoothed uniform noise rescaled to [0, 1]."""

    def make(shape: tuple[int, int]) -> np.ndarray:
        f = gaussian_filter(rng.uniform(0.0, 1.0, shape), sigma_nodes, mode="reflect")
        return (f - f.min()) / (f.max() - f.min())

    return make


class SeabedTexture:
    """The seafloor albedo under one seed over a world box: ``albedo`` here, the same in GLSL."""

    def __init__(self, seed: int = 0, box: tuple[float, float, float, float] = (-50, 50, -30, 30)) -> None:
        x0, x1, y0, y1 = box
        margin = (x0 - 5.0, x1 + 5.0, y0 - 5.0, y1 + 5.0)
        rng = np.random.default_rng([seed, 0x5EAB3D])
        self.seed = seed
        self.cells_1 = CellTable.random(CELL_1, margin, rng)
        self.cells_2 = CellTable.random(CELL_2, _rotated_box(margin), rng)
        # brightness patches (one node per NOISE_STEP plus a ~7 m swell) and hue (~11 m)
        big = _smooth_field(rng, 7.0 / NOISE_STEP / 2)
        patches = _smooth_field(rng, 0.4)
        hue = _smooth_field(rng, 11.0 / NOISE_STEP / 2)
        self.noise = Lattice.over(NOISE_STEP, margin, [big, patches, hue, lambda s: np.zeros(s)])
        self.grain = Lattice.over(NOISE_GRAIN, box, [lambda s: rng.uniform(0.0, 1.0, s)])

    def albedo(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Linear RGB albedo in [0, 1], shape ``x.shape + (3,)``, at world positions (SPS metres)."""
        px = np.asarray(x, dtype=np.float64)
        py = np.asarray(y, dtype=np.float64)
        d1 = self.cells_1.layer(px, py)
        R = _grid_2_R()
        qx = R[0, 0] * px + R[0, 1] * py + GRID_2_SHIFT[0]
        qy = R[1, 0] * px + R[1, 1] * py + GRID_2_SHIFT[1]
        d2 = self.cells_2.layer(qx, qy)
        detail = 0.6 * d1 + 0.45 * d2
        noise = self.noise(px, py)
        big = 0.6 * noise[..., 0] + 0.4 * noise[..., 1]
        grain = self.grain(px, py)[..., 0] - 0.5
        hue = noise[..., 2]
        grey = (0.42 + 0.3 * (big - 0.5)) * (1.0 + 2.2 * detail + 0.35 * grain)
        tint = np.asarray(SAND_A) + (np.asarray(SAND_B) - np.asarray(SAND_A)) * hue[..., None]
        return np.clip(grey[..., None] * tint, 0.0, 1.0)

    def silted(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """The texture as seen on a silted concrete mattress: contrast ``SILT_CONTRAST`` around
        ``SILT_GREY``, on blocks of ``BLOCK_SIZE`` that differ in shade, with dark joints between
        them (the corners a tracker holds on to where the silt alone shows too little)."""
        px = np.asarray(x, dtype=np.float64)
        py = np.asarray(y, dtype=np.float64)
        gx, gy = px / BLOCK_SIZE, py / BLOCK_SIZE
        fx, fy = np.abs(gx - np.floor(gx) - 0.5), np.abs(gy - np.floor(gy) - 0.5)
        to_joint = BLOCK_SIZE * (0.5 - np.maximum(fx, fy))
        half = JOINT_WIDTH / 2
        joint = 1.0 - _smoothstep(half - JOINT_SOFTNESS, half + JOINT_SOFTNESS, to_joint)
        centre_x, centre_y = (np.floor(gx) + 0.5) * BLOCK_SIZE, (np.floor(gy) + 0.5) * BLOCK_SIZE
        shade = 1.0 + BLOCK_SHADE * (self.grain(centre_x, centre_y)[..., 0] - 0.5)
        silt = SILT_GREY + SILT_CONTRAST * (self.albedo(px, py) - SILT_GREY)
        return silt * (shade * (1.0 - JOINT_DARKENING * joint))[..., None]

    def glsl_defines(self) -> str:
        """``#define`` lines that give ``shaders/seabed.glsl`` exactly these constants."""
        R = _grid_2_R()
        consts = {
            "CELL_1": f"{CELL_1!r}",
            "CELL_2": f"{CELL_2!r}",
            "CELLS_1_ORIGIN": f"ivec2({self.cells_1.i0}, {self.cells_1.j0})",
            "CELLS_2_ORIGIN": f"ivec2({self.cells_2.i0}, {self.cells_2.j0})",
            "GRID_2_COS": f"{float(R[0, 0])!r}",
            "GRID_2_SIN": f"{float(R[1, 0])!r}",
            "GRID_2_SHIFT": f"vec2({GRID_2_SHIFT[0]!r}, {GRID_2_SHIFT[1]!r})",
            "BLEND_EDGE_0": f"{BLEND_EDGE[0]!r}",
            "BLEND_EDGE_1": f"{BLEND_EDGE[1]!r}",
            "SAND_A": "vec3({}, {}, {})".format(*SAND_A),
            "SAND_B": "vec3({}, {}, {})".format(*SAND_B),
            "SILT_GREY": f"{SILT_GREY!r}",
            "SILT_CONTRAST": f"{SILT_CONTRAST!r}",
            "BLOCK_SIZE": f"{BLOCK_SIZE!r}",
            "JOINT_WIDTH": f"{JOINT_WIDTH!r}",
            "JOINT_SOFTNESS": f"{JOINT_SOFTNESS!r}",
            "JOINT_DARKENING": f"{JOINT_DARKENING!r}",
            "BLOCK_SHADE": f"{BLOCK_SHADE!r}",
            "NOISE_STEP": f"{self.noise.step!r}",
            "NOISE_ORIGIN": f"vec2({float(self.noise.i0)!r}, {float(self.noise.j0)!r})",
            "GRAIN_STEP": f"{self.grain.step!r}",
            "GRAIN_ORIGIN": f"vec2({float(self.grain.i0)!r}, {float(self.grain.j0)!r})",
        }
        return "".join(f"#define {k} {v}\n" for k, v in consts.items())
