"""Fusing two estimates of one camera pose by their covariances (one Kalman update on SE(3)).

A reference to a stored point measures the whole pose, but its orientation is often less certain
than the chain it would replace: a footprint a few metres wide fixes the heading to a few tenths
of a degree, while the odometry turns by hundredths per metre. Replacing the chain (the paper's
section 3.2) throws that away, and every metre flown afterwards turns the reference's rotation
error into position error. Fusing keeps what each estimate knows best.

Covariances here are over ``(dt, dtheta)``: a position offset and a rotation ``exp(dtheta) R``,
both in the world frame, so position and orientation uncertainties do not mix through the
distance from the world origin.
"""

from __future__ import annotations

import numpy as np

from vcrn.core.geometry import exp_so3, log_so3, make_T, skew


def world_covariance(T_w_ref: np.ndarray, T_ref_cur: np.ndarray, cov_ref: np.ndarray) -> np.ndarray:
    """The covariance of ``T_w_ref @ T_ref_cur`` over ``(dt, dtheta)`` in ``w``, from that of
    ``T_ref_cur`` over the left perturbation ``(rho, phi)`` in the reference frame
    (``registration.RegistrationResult.covariance``): ``dt = rho - [t]x phi``, ``dtheta = phi``."""
    J = np.eye(6)
    J[:3, 3:] = -skew(T_ref_cur[:3, 3])
    R = np.zeros((6, 6))
    R[:3, :3] = R[3:, 3:] = T_w_ref[:3, :3]
    A = R @ J
    return A @ cov_ref @ A.T


def isotropic_covariance(sigma_position_m: float, sigma_rotation_rad: float) -> np.ndarray:
    """A 6x6 covariance over ``(dt, dtheta)`` with equal sigmas per axis."""
    return np.diag([sigma_position_m**2] * 3 + [sigma_rotation_rad**2] * 3)


def fuse_poses(
    T_prior: np.ndarray, cov_prior: np.ndarray, T_measured: np.ndarray, cov_measured: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """The covariance-weighted combination of two estimates of one pose and its covariance."""
    innovation = np.concatenate(
        [T_measured[:3, 3] - T_prior[:3, 3], log_so3(T_measured[:3, :3] @ T_prior[:3, :3].T)]
    )
    gain = cov_prior @ np.linalg.inv(cov_prior + cov_measured)
    delta = gain @ innovation
    T = make_T(exp_so3(delta[3:]) @ T_prior[:3, :3], T_prior[:3, 3] + delta[:3])
    cov = (np.eye(6) - gain) @ cov_prior
    return T, (cov + cov.T) / 2.0
