"""Light and water: illumination of a surface point, underwater image formation, sensor effects.

One parameter set drives both renderers: the GL path evaluates it in ``shaders/scene.vert`` and
``shaders/post.frag``, the ray-cast path with the numpy functions below (kept in step with them).

Per colour channel c, for a mesh vertex at range ``r`` from the camera (Akkaynak-Treibitz form;
evaluated at the vertices and interpolated over each triangle)::

    J_c = albedo_c * (ambient + sun * max(0, n . l_sun) + sum_lamps E_lamp,c)
    E_lamp,c = power * cos(angle from the lamp axis)^2 * max(0, n . l) * exp(-beta_D,c d) / d^2
    I_c = J_c exp(-beta_D,c r) + B_inf,c (1 - exp(-beta_B,c r))

then a small Gaussian blur, vignetting ``(1 + |xy/z|^2)^-2v`` (cos^4 law for v = 1), sensor noise
``sigma^2 = read^2 + shot * I`` (Gaussian: a window of a seeded standard-normal field, at an
offset hashed from camera, seed and frame, so that both paths draw the same noise and GL reads it
with one fetch per pixel), gamma 1/2.2 and 8-bit quantisation.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cache

import numpy as np

from vcrn.errors import InputError
from vcrn.sim.texture import lowbias32

BLUR_RADIUS = 1  # the separable blur has 2R+1 taps per axis (sigma <= 0.5 px: the next tap weighs < 4e-4)
GAMMA = 1.0 / 2.2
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
    """The seed's standard-normal field (NOISE_FIELD, NOISE_FIELD, 3), float16 as GL stores it."""
    rng = np.random.default_rng([seed & 0xFFFFFFFF, 0x5E4503])
    return rng.standard_normal((NOISE_FIELD, NOISE_FIELD, 3), dtype=np.float32).astype(np.float16)


def noise_offset(seed: int, frame_index: int, camera_index: int) -> tuple[int, int]:
    """Where in the field one image's noise window starts (x, y): a hash of seed, frame and camera."""
    salt = int(
        lowbias32(
            np.uint32(seed & 0xFFFFFFFF)
            ^ lowbias32(np.uint32(frame_index & 0xFFFFFFFF) + np.uint32(camera_index))
        )
    )
    return salt % NOISE_FIELD, (salt // NOISE_FIELD) % NOISE_FIELD


def gaussian_noise(shape: tuple[int, int], camera_index: int, seed: int, frame_index: int) -> np.ndarray:
    """Standard normal noise (H, W, 3): the field's window for this camera, seed and frame."""
    h, w = shape
    ox, oy = noise_offset(seed, frame_index, camera_index)
    rows = (np.arange(h) + oy) % NOISE_FIELD
    cols = (np.arange(w) + ox) % NOISE_FIELD
    return noise_field(seed)[rows[:, None], cols[None, :]].astype(np.float64)


def post_process(
    water: WaterModel,
    radiance_img: np.ndarray,
    fx: float,
    fy: float,
    cx: float,
    cy: float,
    camera_index: int,
    seed: int,
    frame_index: int,
) -> np.ndarray:
    """Blur, vignetting, sensor noise, gamma and quantisation: (H, W, 3) float -> uint8 RGB."""
    import cv2

    h, w, _ = radiance_img.shape
    taps = water.blur_weights()
    img = cv2.sepFilter2D(
        radiance_img.astype(np.float32), -1, taps, taps, borderType=cv2.BORDER_REPLICATE
    ).astype(np.float64)
    if water.vignetting > 0:
        xn = (np.arange(w) - cx) / fx
        yn = (np.arange(h) - cy) / fy
        rr = xn[None, :] ** 2 + yn[:, None] ** 2
        img *= ((1.0 + rr) ** (-2.0 * water.vignetting))[..., None]
    if water.read_noise > 0 or water.shot_noise > 0:
        sigma = np.sqrt(water.read_noise**2 + water.shot_noise * np.maximum(img, 0.0))
        img = img + sigma * gaussian_noise((h, w), camera_index, seed, frame_index)
    img = np.clip(img, 0.0, 1.0) ** GAMMA
    return np.floor(img * 255.0 + 0.5).astype(np.uint8)
