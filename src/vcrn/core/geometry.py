"""SE(3) helpers and rigid point-set fits.

Convention (binding across vcrn): column vectors; ``T_a_b`` is a 4x4 matrix, the pose of frame
``b`` in frame ``a``, mapping b-coordinates into a: ``p_a = T_a_b @ p_b``. Chains read right to
left: ``T_a_c = T_a_b @ T_b_c``.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

Array = np.ndarray


def make_T(R: Array | None = None, t: Array | None = None) -> Array:
    """Build a 4x4 transform from a 3x3 rotation and a 3-vector translation."""
    T = np.eye(4)
    if R is not None:
        T[:3, :3] = R
    if t is not None:
        T[:3, 3] = np.asarray(t, dtype=float).reshape(3)
    return T


def inv_T(T_a_b: Array) -> Array:
    """Inverse of a rigid transform: returns ``T_b_a``."""
    R = T_a_b[:3, :3]
    t = T_a_b[:3, 3]
    T_b_a = np.eye(4)
    T_b_a[:3, :3] = R.T
    T_b_a[:3, 3] = -R.T @ t
    return T_b_a


def nearest_rigid(T_a_b: Array) -> Array:
    """``T_a_b`` with its rotation replaced by the nearest rotation matrix (SVD). Products of
    poses leave SO(3) by rounding, and ``inv_T`` (a transpose) amplifies that in a chain that
    never restarts from a freshly built rotation."""
    U, _, Vt = np.linalg.svd(T_a_b[:3, :3])
    R = U @ Vt
    if np.linalg.det(R) < 0:
        R = U @ np.diag([1.0, 1.0, -1.0]) @ Vt
    return make_T(R, T_a_b[:3, 3])


def transform_points(T_a_b: Array, p_b: Array) -> Array:
    """Map (N, 3) points from frame b into frame a."""
    p_b = np.asarray(p_b, dtype=float)
    return p_b @ T_a_b[:3, :3].T + T_a_b[:3, 3]


def quat_xyzw_from_R(R: Array) -> Array:
    """Unit quaternion (x, y, z, w) of a rotation matrix, with w >= 0."""
    q = Rotation.from_matrix(R).as_quat()
    return q if q[3] >= 0 else -q


def R_from_quat_xyzw(q_xyzw: Array) -> Array:
    """Rotation matrix of a quaternion given as (x, y, z, w); normalised first."""
    return Rotation.from_quat(np.asarray(q_xyzw, dtype=float)).as_matrix()


def T_from_tq(t: Array, q_xyzw: Array) -> Array:
    """Transform from translation and quaternion (x, y, z, w)."""
    return make_T(R_from_quat_xyzw(q_xyzw), t)


def tq_from_T(T: Array) -> tuple[Array, Array]:
    """Translation and quaternion (x, y, z, w) of a transform."""
    return T[:3, 3].copy(), quat_xyzw_from_R(T[:3, :3])


def rotation_angle_deg(R: Array) -> float:
    """Angle of a rotation matrix in degrees."""
    c = (np.trace(R) - 1.0) / 2.0
    return float(np.degrees(np.arccos(np.clip(c, -1.0, 1.0))))


def exp_so3(w: Array) -> Array:
    """Rotation matrix of a rotation vector (axis * angle, radians): Rodrigues' formula, with
    its series below 1e-4 rad (a tenth of scipy's cost, and the odometry calls it every step)."""
    w = np.asarray(w, dtype=float)
    theta2 = float(w @ w)
    if theta2 < 1e-8:
        a, b = 1.0 - theta2 / 6.0, 0.5 - theta2 / 24.0
    else:
        theta = np.sqrt(theta2)
        a, b = np.sin(theta) / theta, (1.0 - np.cos(theta)) / theta2
    W = skew(w)
    return np.eye(3) + a * W + b * (W @ W)


def log_so3(R: Array) -> Array:
    """Rotation vector (axis * angle, radians) of a rotation matrix: the inverse of ``exp_so3``."""
    return Rotation.from_matrix(np.asarray(R, dtype=float)).as_rotvec()


def skew(v: Array) -> Array:
    """The cross-product matrix: ``skew(v) @ x == np.cross(v, x)``."""
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


def umeyama(src: Array, dst: Array, with_scale: bool = False) -> tuple[Array, float]:
    """Least-squares similarity/rigid fit ``dst ~ s R src + t`` (Umeyama 1991).

    Returns ``(T_dst_src, s)``; with ``with_scale=False`` the scale is 1 (Kabsch). Needs at least
    three non-collinear point pairs; raises ``ValueError`` otherwise.
    """
    src = np.asarray(src, dtype=float)
    dst = np.asarray(dst, dtype=float)
    if src.shape != dst.shape or src.ndim != 2 or src.shape[1] != 3:
        raise ValueError(f"umeyama needs two (N, 3) arrays of equal shape, got {src.shape} and {dst.shape}")
    if len(src) < 3:
        raise ValueError(f"umeyama needs at least 3 point pairs, got {len(src)}")
    mu_s = src.mean(axis=0)
    mu_d = dst.mean(axis=0)
    xs = src - mu_s
    xd = dst - mu_d
    cov = xd.T @ xs / len(src)
    U, D, Vt = np.linalg.svd(cov)
    if D[1] < 1e-12 * max(D[0], 1e-300):
        raise ValueError("umeyama: points are collinear or coincident, the rotation is undetermined")
    S = np.eye(3)
    if np.linalg.det(U) * np.linalg.det(Vt) < 0:
        S[2, 2] = -1.0
    R = U @ S @ Vt
    s = 1.0
    if with_scale:
        var_s = (xs**2).sum() / len(src)
        s = float(np.trace(np.diag(D) @ S) / var_s)
    t = mu_d - s * R @ mu_s
    return make_T(R, t), s


def average_transforms(Ts: list[Array]) -> Array:
    """Mean of rigid transforms: chordal mean rotation (SVD projection) and mean translation."""
    if not Ts:
        raise ValueError("average_transforms needs at least one transform")
    M = np.sum([T[:3, :3] for T in Ts], axis=0)
    U, _, Vt = np.linalg.svd(M)
    S = np.eye(3)
    if np.linalg.det(U @ Vt) < 0:
        S[2, 2] = -1.0
    return make_T(U @ S @ Vt, np.mean([T[:3, 3] for T in Ts], axis=0))
