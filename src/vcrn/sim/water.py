"""Light and water: illumination of a surface point, underwater image formation, sensor effects.

One parameter set drives both renderers. The light and water reach the radiance of a surface
point: the GL path evaluates them in ``shaders/scene.vert``, the ray-cast path with
``vertex_light`` (kept in step with it). Both then hand their linear radiance image to
``post_process``, one numba kernel for the sensor effects (on llvmpipe the same steps in a
fragment shader cost about three times the CPU).

Per colour channel c, for a mesh vertex at range ``r`` from the camera (Akkaynak-Treibitz form;
evaluated at the vertices and interpolated over each triangle)::

    J_c = albedo_c * (ambient + sun * max(0, n . l_sun) + sum_lamps E_lamp,c)
    E_lamp,c = power * cos(angle from the lamp axis)^2 * max(0, n . l) * exp(-beta_D,c d) / d^2
    I_c = J_c exp(-beta_D,c r) + B_inf,c (1 - exp(-beta_B,c r))

then a small Gaussian blur, vignetting ``(1 + |xy/z|^2)^-2v`` (cos^4 law for v = 1), sensor noise
``sigma^2 = read^2 + shot * I`` (Gaussian: a window of a seeded standard-normal field, at an
offset hashed from camera, seed and frame), gamma 1/2.2 and 8-bit quantisation.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from functools import cache

import numpy as np
from numba import njit, prange

from vcrn.core.camera import StereoCamera
from vcrn.errors import InputError
from vcrn.sim.texture import lowbias32

BLUR_RADIUS = 1  # 2R+1 = 3 taps per axis, as _sensor_kernel's blur (sigma <= 0.5 px: a 4th weighs < 4e-4)
GAMMA = 1.0 / 2.2
GAMMA_BINS = 65536  # bins of [0, 1] that give the quantisation its start level (gamma_thresholds)
LAMP_CONE = 2  # lamp beam falloff cos^2 of the angle from its axis (fixed in scene.frag)
NOISE_FIELD = 2048  # side of the sensor-noise field (a power of two, larger than an image)


@dataclass(frozen=True)
class WaterModel:
    """Illumination, water and sensor parameters (linear radiance, metres, per channel R, G, B)."""

    name: str
    attenuation: tuple[float, float, float]  # beta_D [1/m]
    backscatter: tuple[float, float, float]  # beta_B [1/m]
    veiling_light: tuple[float, float, float]  # B_inf
    ambient: float = 0.12
    sun: float = 0.55
    sun_direction: tuple[float, float, float] = (0.15, 0.25, 1.0)  # SPS frame, towards the light
    lamp_power: float = 9.0
    lamp_offsets: tuple[tuple[float, float, float], ...] = ((-0.45, 0.25, 0.0), (0.7, 0.25, 0.0))
    vignetting: float = 0.0
    blur_sigma_px: float = 0.0
    read_noise: float = 0.0
    shot_noise: float = 0.0
    exposure: float = 1.0

    @property
    def sun_unit(self) -> np.ndarray:
        d = np.asarray(self.sun_direction, dtype=float)
        return d / np.linalg.norm(d)

    def blur_weights(self) -> np.ndarray:
        """Normalised 1D Gaussian taps (2R+1,); a unit impulse when the sigma is 0."""
        x = np.arange(-BLUR_RADIUS, BLUR_RADIUS + 1, dtype=float)
        if self.blur_sigma_px <= 0:
            return (x == 0).astype(float)
        g = np.exp(-0.5 * (x / self.blur_sigma_px) ** 2)
        return g / g.sum()


WATER_PRESETS: dict[str, WaterModel] = {
    "none": WaterModel("none", (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0)),
    "clear": WaterModel(
        "clear",
        attenuation=(0.35, 0.07, 0.05),
        backscatter=(0.25, 0.06, 0.05),
        veiling_light=(0.02, 0.10, 0.14),
        lamp_power=11.0,
        vignetting=0.6,
        read_noise=0.004,
        shot_noise=0.0008,
        exposure=1.15,
    ),
    "coastal": WaterModel(
        "coastal",
        attenuation=(0.45, 0.12, 0.14),
        backscatter=(0.35, 0.16, 0.16),
        veiling_light=(0.04, 0.16, 0.14),
        ambient=0.12,
        sun=0.35,
        lamp_power=14.0,
        vignetting=0.8,
        blur_sigma_px=0.5,
        read_noise=0.004,
        shot_noise=0.001,
        exposure=1.35,
    ),
    "turbid": WaterModel(
        "turbid",
        attenuation=(0.6, 0.3, 0.35),
        backscatter=(0.25, 0.18, 0.18),
        veiling_light=(0.05, 0.13, 0.11),
        ambient=0.08,
        sun=0.2,
        lamp_power=24.0,
        vignetting=1.0,
        blur_sigma_px=0.5,
        read_noise=0.003,
        shot_noise=0.001,
        exposure=1.8,
    ),
}


def water_model(name: str) -> WaterModel:
    """The preset of that name; ``InputError`` naming the presets otherwise."""
    try:
        return WATER_PRESETS[name]
    except KeyError:
        raise InputError(f"unknown water preset {name!r}; choose one of {', '.join(WATER_PRESETS)}") from None


def lamp_positions(water: WaterModel, T_sps_cam: np.ndarray) -> np.ndarray:
    """Lamp positions (L, 3) in the SPS frame; the lamps ride with the left camera."""
    offsets = np.asarray(water.lamp_offsets, dtype=float)
    return offsets @ T_sps_cam[:3, :3].T + T_sps_cam[:3, 3]


def vertex_light(
    water: WaterModel,
    p_sps: np.ndarray,
    n_sps: np.ndarray,
    T_sps_lamps: np.ndarray,
    view_centre: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """Light gain and backscatter (N, 3) at mesh vertices ``p_sps`` with unit normals ``n_sps``.

    Radiance = albedo * gain + backscatter; both renderers evaluate this at the vertices and
    interpolate it over each triangle (barycentric), which keeps the GL fragment work small.
    ``T_sps_lamps`` is the left camera pose (it carries the lamps); ``view_centre`` the centre of
    the camera that sees the points (left or right).
    """
    beta_d = np.asarray(water.attenuation)
    beta_b = np.asarray(water.backscatter)
    axis = T_sps_lamps[:3, 2]
    light = water.ambient + water.sun * np.maximum(n_sps @ water.sun_unit, 0.0)
    irradiance = np.repeat(light[:, None], 3, axis=1)
    for lamp in lamp_positions(water, T_sps_lamps):
        to_lamp = lamp - p_sps
        d2 = np.einsum("ij,ij->i", to_lamp, to_lamp)
        d = np.sqrt(d2)
        unit = to_lamp / d[:, None]
        cone = np.maximum(-(unit @ axis), 0.0) ** LAMP_CONE
        lambert = np.maximum(np.einsum("ij,ij->i", n_sps, unit), 0.0)
        irradiance += (water.lamp_power * cone * lambert / d2)[:, None] * np.exp(-beta_d * d[:, None])
    r = np.linalg.norm(p_sps - view_centre, axis=1)[:, None]
    gain = irradiance * water.exposure * np.exp(-beta_d * r)
    return gain, np.asarray(water.veiling_light) * (1.0 - np.exp(-beta_b * r))


@cache
def noise_field(seed: int) -> np.ndarray:
    """The seed's standard-normal field (NOISE_FIELD, NOISE_FIELD, 3), float32."""
    rng = np.random.default_rng([seed & 0xFFFFFFFF, 0x5E4503])
    return rng.standard_normal((NOISE_FIELD, NOISE_FIELD, 3), dtype=np.float32)


def noise_offset(seed: int, frame_index: int, camera_index: int) -> tuple[int, int]:
    """Where in the field one image's noise window starts (x, y): a hash of seed, frame and camera."""
    salt = int(
        lowbias32(
            np.uint32(seed & 0xFFFFFFFF)
            ^ lowbias32(np.uint32(frame_index & 0xFFFFFFFF) + np.uint32(camera_index))
        )
    )
    return salt % NOISE_FIELD, (salt // NOISE_FIELD) % NOISE_FIELD


@cache
def vignetting_map(camera: StereoCamera, strength: float) -> np.ndarray:
    """The gain ``(1 + |xy/z|^2)^-2v`` at every pixel centre (H, W), float32; ones for v = 0."""
    xn = (np.arange(camera.width) - camera.cx) / camera.fx
    yn = (np.arange(camera.height) - camera.cy) / camera.fy
    return ((1.0 + xn[None, :] ** 2 + yn[:, None] ** 2) ** (-2.0 * strength)).astype(np.float32)


@cache
def gamma_thresholds() -> tuple[np.ndarray, np.ndarray]:
    """8-bit quantisation of ``x^GAMMA`` by thresholds: level k covers [t_k, t_k+1) with
    t_k = ((k - 1/2) / 255)^(1/GAMMA), which is ``round(255 x^GAMMA)`` without a power per pixel.
    Returns the thresholds (257,) float32, the ends finite sentinels, and a start level for each
    of GAMMA_BINS + 1 equal bins of [0, 1] (the level of the bin's lower end)."""
    k = np.arange(1, 256, dtype=np.float64)
    t = np.concatenate([[-1.0], ((k - 0.5) / 255.0) ** (1.0 / GAMMA), [2.0]]).astype(np.float32)
    ends = (np.arange(GAMMA_BINS + 1) / GAMMA_BINS).astype(np.float32)
    return t, (np.searchsorted(t, ends, side="right") - 1).astype(np.int32)


# numba runs prange on OpenMP, whose idle workers by default spin for 300 000 rounds after every
# launch: between two images that took a core from llvmpipe's threads and cost more time than
# the kernel saves. Waiting passively must be asked for before the pool starts (its first launch).
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")
# fast-math without the no-NaN / no-infinity assumptions
_FASTMATH = {"nsz", "arcp", "contract", "afn", "reassoc"}


@njit(parallel=True, fastmath=_FASTMATH, cache=True)
def _sensor_kernel(radiance, w0, w1, gain, read2, shot, field, ox, oy, thresholds, start, out) -> None:
    """out (H, W, 3) uint8 from radiance (H, W, >=3): the separable blur (w1, w0, w1) with the edge
    replicated, the vignetting gain, noise from the field window at (ox, oy), the quantisation."""
    h, w = radiance.shape[0], radiance.shape[1]
    mask = field.shape[0] - 1
    bins = np.float32(len(start) - 1)
    for y in prange(h):
        above, below = radiance[max(y - 1, 0)], radiance[min(y + 1, h - 1)]
        here = radiance[y]
        column = np.empty((w + 2, 3), np.float32)  # the vertical pass, one column of margin each side
        for x in range(w):
            for c in range(3):
                column[x + 1, c] = w1 * (above[x, c] + below[x, c]) + w0 * here[x, c]
        column[0] = column[1]
        column[w + 1] = column[w]
        noise = field[(y + oy) & mask]
        for x in range(w):
            g = gain[y, x]
            n = noise[(x + ox) & mask]
            for c in range(3):
                v = (w1 * (column[x, c] + column[x + 2, c]) + w0 * column[x + 1, c]) * g
                v += np.sqrt(read2 + shot * max(v, np.float32(0.0))) * n[c]
                v = min(max(v, np.float32(0.0)), np.float32(1.0))
                q = start[int(v * bins)]
                while v < thresholds[q]:  # float rounding of v * bins
                    q -= 1
                while v >= thresholds[q + 1]:
                    q += 1
                out[y, x, c] = q


def post_process(
    water: WaterModel,
    radiance: np.ndarray,
    camera: StereoCamera,
    camera_index: int,
    seed: int,
    frame_index: int,
) -> np.ndarray:
    """Blur, vignetting, sensor noise, gamma and quantisation of a linear radiance image (H, W, 3
    or more channels; those after the third are ignored) -> (H, W, 3) uint8 RGB."""
    if radiance.ndim != 3 or radiance.shape[1::-1] != (camera.width, camera.height) or radiance.shape[2] < 3:
        raise ValueError(f"radiance {radiance.shape} does not fit a {camera.width}x{camera.height} camera")
    h, w = radiance.shape[:2]
    w1, w0, _ = water.blur_weights().astype(np.float32)
    ox, oy = noise_offset(seed, frame_index, camera_index)
    thresholds, start = gamma_thresholds()
    out = np.empty((h, w, 3), np.uint8)
    _sensor_kernel(
        np.ascontiguousarray(radiance, dtype=np.float32),
        w0,
        w1,
        vignetting_map(camera, water.vignetting),
        np.float32(water.read_noise**2),
        np.float32(water.shot_noise),
        noise_field(seed),
        ox,
        oy,
        thresholds,
        start,
        out,
    )
    return out
