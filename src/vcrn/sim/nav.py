"""Coarse navigation fixes, as an AUV's INS/DVL/USBL would give them, from the true trajectory.

Position: white noise plus a slowly wandering horizontal bias (first-order Gauss-Markov, time
constant ``bias_tau_s``); depth from a pressure sensor (small white noise); attitude with white
noise; altitude above whatever lies beneath (DVL-like) with white noise. The navigator may use
these only for its coarse neighbourhood test and the near/far start decision.

Computed at the full frame rate so that ``--every N`` picks the same fixes at the frames it keeps.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from vcrn.datasets.nav import NavFixes
from vcrn.sim.scenario import NavNoise
from vcrn.sim.trajectory import RunTrajectory, SceneGeometry, run_seed

NAV_NOISE_PURPOSE = 2


def _gauss_markov(rng: np.random.Generator, t: np.ndarray, sigma: float, tau: float, dims: int) -> np.ndarray:
    """Stationary first-order Gauss-Markov process sampled at times ``t``."""
    out = np.empty((len(t), dims))
    out[0] = rng.normal(0.0, sigma, dims)
    decay = np.exp(-np.diff(t) / tau)
    steps = rng.normal(0.0, 1.0, (len(t) - 1, dims))
    for k in range(1, len(t)):
        out[k] = decay[k - 1] * out[k - 1] + sigma * np.sqrt(1.0 - decay[k - 1] ** 2) * steps[k - 1]
    return out


def simulate_nav(traj: RunTrajectory, scene: SceneGeometry, noise: NavNoise, seed: int) -> NavFixes:
    """Noisy coarse fixes for every frame of ``traj``."""
    rng = run_seed(seed, traj.name, NAV_NOISE_PURPOSE)
    n = len(traj)
    t = traj.timestamps - traj.timestamps[0]
    true_xyz = traj.T_sps_vehicle[:, :3, 3]
    bias = _gauss_markov(rng, t, noise.bias_sigma_m, noise.bias_tau_s, 2)
    position = true_xyz.copy()
    position[:, :2] += bias + rng.normal(0.0, noise.position_sigma_m, (n, 2))
    position[:, 2] += rng.normal(0.0, noise.depth_sigma_m, n)

    yaw_pitch_roll = Rotation.from_matrix(traj.T_sps_vehicle[:, :3, :3]).as_euler("ZYX")
    roll_pitch_yaw = yaw_pitch_roll[:, ::-1] + rng.normal(0.0, np.radians(noise.attitude_sigma_deg), (n, 3))
    roll_pitch_yaw[:, 2] = np.angle(np.exp(1j * roll_pitch_yaw[:, 2]))

    beneath = np.asarray(scene.surface_height(true_xyz[:, 0], true_xyz[:, 1]), dtype=float)
    altitude = true_xyz[:, 2] - beneath + rng.normal(0.0, noise.altitude_sigma_m, n)
    sigma_xy = np.full(n, float(np.hypot(noise.position_sigma_m, noise.bias_sigma_m)))
    return NavFixes(traj.timestamps_ns.copy(), position, roll_pitch_yaw, altitude, sigma_xy)
