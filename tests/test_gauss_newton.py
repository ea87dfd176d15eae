"""The Gauss-Newton kernels against the former einsum formulation and against LAPACK."""

import numpy as np

from vcrn.core.geometry import exp_so3, make_T
from vcrn.odometry.gauss_newton import (
    inverse_3x3,
    landmark_steps,
    normal_equations,
    reduced_system,
    stereo_residuals,
)

FX, FY, CX, CY, BASELINE = 700.0, 710.0, 600.0, 180.0, 0.54


def problem(n: int = 200, seed: int = 0):
    rng = np.random.default_rng(seed)
    T_cam_w = make_T(exp_so3(rng.normal(0, 0.1, 3)), rng.normal(0, 0.5, 3))
    p_cam = np.column_stack([rng.uniform(-10, 10, n), rng.uniform(-2, 2, n), rng.uniform(3, 60, n)])
    p_w = (p_cam - T_cam_w[:3, 3]) @ T_cam_w[:3, :3]
    meas = rng.normal(0, 1, (n, 3)) + np.column_stack(
        [FX * p_cam[:, 0] / p_cam[:, 2] + CX, FY * p_cam[:, 1] / p_cam[:, 2] + CY, np.zeros(n)]
    )
    meas[:, 2] = meas[:, 0] - FX * BASELINE / p_cam[:, 2]
    scale = rng.uniform(0.3, 1.0, (n, 3))
    scale[::4, 2] = 0.0  # points without a right observation
    A = rng.normal(0, 1, (n, 3, 3))
    info_prior = A @ A.transpose(0, 2, 1) + 0.1 * np.eye(3)
    return T_cam_w, p_w, meas, scale, info_prior, rng.normal(0, 0.05, (n, 3)), rng.uniform(0, 1, n)


def reference_normal_equations(p, R, r, w, scale, info_prior, prior_offset):
    """The former einsum formulation of the weighted normal equations."""
    n = len(p)
    iz = 1.0 / np.maximum(p[:, 2], 1e-6)
    J = np.zeros((n, 3, 3))
    J[:, 0, 0] = FX * iz
    J[:, 0, 2] = -FX * p[:, 0] * iz**2
    J[:, 1, 1] = FY * iz
    J[:, 1, 2] = -FY * p[:, 1] * iz**2
    J[:, 2, 0] = FX * iz
    J[:, 2, 2] = -FX * (p[:, 0] - BASELINE) * iz**2
    J *= scale[:, :, None]
    skew = np.zeros((n, 3, 3))
    skew[:, 0, 1], skew[:, 0, 2] = -p[:, 2], p[:, 1]
    skew[:, 1, 0], skew[:, 1, 2] = p[:, 2], -p[:, 0]
    skew[:, 2, 0], skew[:, 2, 1] = -p[:, 1], p[:, 0]
    Jc = np.concatenate([J, -np.einsum("nij,njk->nik", J, skew)], axis=2)
    Jp = J @ R
    Jcw, Jpw = Jc * w[:, None, None], Jp * w[:, None, None]
    H_cc = np.einsum("nij,nik->jk", Jcw, Jc)
    H_cp = np.einsum("nij,nik->njk", Jcw, Jp)
    H_pp = np.einsum("nij,nik->njk", Jpw, Jp) + info_prior
    b_c = np.einsum("nij,ni->j", Jcw, r)
    b_p = np.einsum("nij,ni->nj", Jpw, r) - np.einsum("nij,nj->ni", info_prior, prior_offset)
    return H_cc, b_c, H_cp, H_pp, b_p


def test_kernels_match_the_einsum_formulation():
    T_cam_w, p_w, meas, scale, info_prior, offset, w = problem()
    p, r, err2 = stereo_residuals(p_w, T_cam_w, meas, scale, FX, FY, CX, CY, BASELINE)
    assert np.allclose(p, p_w @ T_cam_w[:3, :3].T + T_cam_w[:3, 3], rtol=1e-12, atol=1e-12)
    pred = np.column_stack(
        [FX * p[:, 0] / p[:, 2] + CX, FY * p[:, 1] / p[:, 2] + CY, FX * (p[:, 0] - BASELINE) / p[:, 2] + CX]
    )
    assert np.allclose(r, (meas - pred) * scale, rtol=1e-9, atol=1e-9)
    assert np.allclose(err2, (r**2).sum(axis=1), rtol=1e-12)
    R = T_cam_w[:3, :3].copy()
    got = normal_equations(p, R, r, w, scale, info_prior, offset, FX, FY, BASELINE)
    want = reference_normal_equations(p, R, r, w, scale, info_prior, offset)
    for a, b in zip(got, want, strict=True):
        assert np.allclose(a, b, rtol=1e-10, atol=1e-10 * np.abs(b).max())
    H_cc, b_c, H_cp, H_pp, b_p = want
    H_pp_inv = np.linalg.inv(H_pp)
    K = np.einsum("nij,njk->nik", H_cp, H_pp_inv)
    S_want = H_cc - np.einsum("nij,nkj->ik", K, H_cp)
    b_want = b_c - np.einsum("nij,nj->i", K, b_p)
    S, b = reduced_system(H_cc, b_c, H_cp, H_pp_inv, b_p)
    assert np.allclose(S, S_want, rtol=1e-10, atol=1e-10 * np.abs(S_want).max())
    assert np.allclose(b, b_want, rtol=1e-10, atol=1e-10 * np.abs(b_want).max())
    xi = np.linalg.solve(S, b)
    dp_want = np.einsum("nij,nj->ni", H_pp_inv, b_p - np.einsum("nji,j->ni", H_cp, xi))
    assert np.allclose(landmark_steps(H_cp, H_pp_inv, b_p, xi), dp_want, rtol=1e-9, atol=1e-12)


def test_inverse_3x3_is_as_accurate_as_lapack_on_ill_conditioned_covariances():
    """Covariances of far stereo points: long along the ray, condition numbers up to 1e8."""
    rng = np.random.default_rng(4)
    n = 500
    Q = np.stack([np.linalg.qr(rng.normal(size=(3, 3)))[0] for _ in range(n)])
    sigma2 = np.column_stack([np.full(n, 1e-4), np.full(n, 1e-4), 10.0 ** rng.uniform(-4, 4, n)])
    cov = np.einsum("nij,nj,nkj->nik", Q, sigma2, Q)
    inv = inverse_3x3(cov)
    residual = np.abs(cov @ inv - np.eye(3)).max(axis=(1, 2))
    lapack = np.abs(cov @ np.linalg.inv(cov) - np.eye(3)).max(axis=(1, 2))
    assert residual.max() <= 10 * lapack.max() + 1e-12
    assert np.allclose(inv, np.linalg.inv(cov), rtol=1e-6, atol=0)
