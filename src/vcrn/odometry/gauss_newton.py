"""Numba kernels of the joint pose + landmark Gauss-Newton step of stereo odometry.

Residuals per landmark: left (u, v) and right u reprojection, already scaled by their inverse
sigma, plus the landmark's Gaussian prior. Unknowns: the camera twist ``xi = (rho, phi)`` (left
perturbation ``T <- exp(xi) T``) and one 3D step per landmark. Each landmark's 3x3 block is
eliminated by a Schur complement, so the linear system left to solve is 6x6.
"""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True)
def stereo_residuals(p_w, T_cam_w, meas, scale, fx, fy, cx, cy, baseline):
    """Landmarks ``p_w`` (n, 3) in the camera, their scaled residuals ``scale * (meas - pred)``
    of left (u, v) and right u, and the squared residual norms."""
    n = len(p_w)
    p = np.empty((n, 3))
    r = np.empty((n, 3))
    err2 = np.empty(n)
    for k in range(n):
        for i in range(3):
            p[k, i] = T_cam_w[i, 0] * p_w[k, 0] + T_cam_w[i, 1] * p_w[k, 1] + T_cam_w[i, 2] * p_w[k, 2]
            p[k, i] += T_cam_w[i, 3]
        iz = 1.0 / max(p[k, 2], 1e-6)
        r[k, 0] = (meas[k, 0] - (fx * p[k, 0] * iz + cx)) * scale[k, 0]
        r[k, 1] = (meas[k, 1] - (fy * p[k, 1] * iz + cy)) * scale[k, 1]
        r[k, 2] = (meas[k, 2] - (fx * (p[k, 0] - baseline) * iz + cx)) * scale[k, 2]
        err2[k] = r[k, 0] ** 2 + r[k, 1] ** 2 + r[k, 2] ** 2
    return p, r, err2


@njit(cache=True)
def normal_equations(p_cam, R, r, w, scale, info_prior, prior_offset, fx, fy, baseline):
    """Blocks of the weighted normal equations.

    ``p_cam`` (n, 3): landmarks in the camera; ``R``: camera-from-world rotation; ``r`` (n, 3):
    scaled residuals; ``w`` (n,): robust weights; ``scale`` (n, 3): residual scales;
    ``info_prior`` (n, 3, 3) and ``prior_offset`` (n, 3) = landmark minus prior mean.
    Returns ``H_cc`` (6, 6), ``b_c`` (6,), ``H_cp`` (n, 6, 3), ``H_pp`` (n, 3, 3), ``b_p`` (n, 3).
    """
    n = len(p_cam)
    H_cc = np.zeros((6, 6))
    b_c = np.zeros(6)
    H_cp = np.zeros((n, 6, 3))
    H_pp = np.zeros((n, 3, 3))
    b_p = np.zeros((n, 3))
    J = np.zeros((3, 3))
    Jc = np.zeros((3, 6))
    Jp = np.zeros((3, 3))
    for k in range(n):
        x, y, z = p_cam[k, 0], p_cam[k, 1], p_cam[k, 2]
        iz = 1.0 / max(z, 1e-6)
        J[0, 0] = fx * iz
        J[0, 2] = -fx * x * iz**2
        J[1, 1] = fy * iz
        J[1, 2] = -fy * y * iz**2
        J[2, 0] = fx * iz
        J[2, 2] = -fx * (x - baseline) * iz**2
        for i in range(3):
            a0, a1, a2 = J[i, 0] * scale[k, i], J[i, 1] * scale[k, i], J[i, 2] * scale[k, i]
            # d p_cam / d (rho, phi) = [I, -[p]x];  d p_cam / d p_w = R
            Jc[i, 0], Jc[i, 1], Jc[i, 2] = a0, a1, a2
            Jc[i, 3] = -(a1 * z - a2 * y)
            Jc[i, 4] = -(-a0 * z + a2 * x)
            Jc[i, 5] = -(a0 * y - a1 * x)
            for j in range(3):
                Jp[i, j] = a0 * R[0, j] + a1 * R[1, j] + a2 * R[2, j]
        wk = w[k]
        for i in range(3):
            for a in range(6):
                ja = Jc[i, a] * wk
                b_c[a] += ja * r[k, i]
                for b in range(6):
                    H_cc[a, b] += ja * Jc[i, b]
                for b in range(3):
                    H_cp[k, a, b] += ja * Jp[i, b]
            for a in range(3):
                pa = Jp[i, a] * wk
                b_p[k, a] += pa * r[k, i]
                for b in range(3):
                    H_pp[k, a, b] += pa * Jp[i, b]
        for a in range(3):
            for b in range(3):
                H_pp[k, a, b] += info_prior[k, a, b]
                b_p[k, a] -= info_prior[k, a, b] * prior_offset[k, b]
    return H_cc, b_c, H_cp, H_pp, b_p


@njit(cache=True)
def reduced_system(H_cc, b_c, H_cp, H_pp_inv, b_p):
    """The 6x6 system ``S xi = b`` left after eliminating every landmark."""
    S = H_cc.copy()
    b = b_c.copy()
    K = np.zeros((6, 3))
    for k in range(len(H_cp)):
        for a in range(6):
            for j in range(3):
                K[a, j] = H_cp[k, a, 0] * H_pp_inv[k, 0, j] + H_cp[k, a, 1] * H_pp_inv[k, 1, j]
                K[a, j] += H_cp[k, a, 2] * H_pp_inv[k, 2, j]
        for a in range(6):
            for c in range(6):
                S[a, c] -= K[a, 0] * H_cp[k, c, 0] + K[a, 1] * H_cp[k, c, 1] + K[a, 2] * H_cp[k, c, 2]
            b[a] -= K[a, 0] * b_p[k, 0] + K[a, 1] * b_p[k, 1] + K[a, 2] * b_p[k, 2]
    return S, b


@njit(cache=True)
def landmark_steps(H_cp, H_pp_inv, b_p, xi):
    """Each landmark's step given the camera step ``xi``: ``H_pp^-1 (b_p - H_cp^T xi)``."""
    n = len(H_cp)
    dp = np.zeros((n, 3))
    rhs = np.zeros(3)
    for k in range(n):
        for j in range(3):
            rhs[j] = b_p[k, j]
            for a in range(6):
                rhs[j] -= H_cp[k, a, j] * xi[a]
        for i in range(3):
            dp[k, i] = H_pp_inv[k, i, 0] * rhs[0] + H_pp_inv[k, i, 1] * rhs[1] + H_pp_inv[k, i, 2] * rhs[2]
    return dp


@njit(cache=True)
def inverse_3x3(A):
    """Inverses of a stack (n, 3, 3) of matrices: LU with partial pivoting, as LAPACK's gesv
    does it (backward stable on the ill-conditioned covariances of far points)."""
    out = np.empty_like(A)
    M = np.empty((3, 3))
    X = np.empty((3, 3))
    for k in range(len(A)):
        for i in range(3):
            for j in range(3):
                M[i, j] = A[k, i, j]
                X[i, j] = 1.0 if i == j else 0.0
        for col in range(3):
            pivot = col
            for row in range(col + 1, 3):
                if abs(M[row, col]) > abs(M[pivot, col]):
                    pivot = row
            if pivot != col:
                for j in range(3):
                    M[col, j], M[pivot, j] = M[pivot, j], M[col, j]
                    X[col, j], X[pivot, j] = X[pivot, j], X[col, j]
            for row in range(col + 1, 3):
                f = M[row, col] / M[col, col]
                for j in range(col, 3):
                    M[row, j] -= f * M[col, j]
                for j in range(3):
                    X[row, j] -= f * X[col, j]
        for row in range(2, -1, -1):
            for j in range(3):
                v = X[row, j]
                for c in range(row + 1, 3):
                    v -= M[row, c] * X[c, j]
                X[row, j] = v / M[row, row]
        for i in range(3):
            for j in range(3):
                out[k, i, j] = X[i, j]
    return out


@njit(cache=True)
def sampson_rows(x0, x1, F, dF):
    """Signed Sampson distances of the homogeneous pixel pairs ``x0``, ``x1`` (m, 3) under the
    fundamental matrix ``F``, and their derivatives (m, 6) given the derivatives ``dF`` (6, 3, 3)
    of ``F`` along the six pose parameters."""
    m = len(x0)
    s = np.empty(m)
    J = np.empty((m, 6))
    Fx0 = np.empty(3)
    Ftx1 = np.empty(3)
    for n in range(m):
        for i in range(3):
            Fx0[i] = F[i, 0] * x0[n, 0] + F[i, 1] * x0[n, 1] + F[i, 2] * x0[n, 2]
            Ftx1[i] = F[0, i] * x1[n, 0] + F[1, i] * x1[n, 1] + F[2, i] * x1[n, 2]
        norm = max(np.sqrt(Fx0[0] ** 2 + Fx0[1] ** 2 + Ftx1[0] ** 2 + Ftx1[1] ** 2), 1e-12)
        s[n] = (x1[n, 0] * Fx0[0] + x1[n, 1] * Fx0[1] + x1[n, 2] * Fx0[2]) / norm
        for k in range(6):
            d_num = 0.0
            d_norm = 0.0
            for i in range(3):
                dfx0 = dF[k, i, 0] * x0[n, 0] + dF[k, i, 1] * x0[n, 1] + dF[k, i, 2] * x0[n, 2]
                d_num += x1[n, i] * dfx0
                if i < 2:
                    dftx1 = dF[k, 0, i] * x1[n, 0] + dF[k, 1, i] * x1[n, 1] + dF[k, 2, i] * x1[n, 2]
                    d_norm += dfx0 * Fx0[i] + dftx1 * Ftx1[i]
            J[n, k] = (d_num - s[n] * d_norm / norm) / norm
    return s, J
