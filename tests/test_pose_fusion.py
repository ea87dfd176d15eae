"""Fusing two estimates of one pose by their covariances."""

from __future__ import annotations

import numpy as np
import pytest

from vcrn.core.geometry import exp_so3, inv_T, log_so3, make_T, rotation_angle_deg
from vcrn.core.pose_fusion import fuse_poses, isotropic_covariance, world_covariance


def test_equal_covariances_meet_halfway():
    a = make_T(exp_so3([0.0, 0.0, 0.01]), [1.0, 2.0, 3.0])
    b = make_T(exp_so3([0.0, 0.0, 0.03]), [1.2, 2.0, 3.0])
    T, cov = fuse_poses(a, isotropic_covariance(0.1, 0.01), b, isotropic_covariance(0.1, 0.01))
    assert np.allclose(T[:3, 3], [1.1, 2.0, 3.0])
    assert rotation_angle_deg(inv_T(T)[:3, :3] @ exp_so3([0.0, 0.0, 0.02])) < 1e-6
    assert np.allclose(np.sqrt(np.diag(cov)), [0.1 / np.sqrt(2)] * 3 + [0.01 / np.sqrt(2)] * 3)


def test_each_estimate_keeps_what_it_knows_best():
    """A chain sure of its heading and unsure of its position, a reference the other way round:
    the position comes from the reference, the heading from the chain."""
    chain = make_T(exp_so3([0.0, 0.0, 0.20]), [5.0, 0.0, 0.0])
    reference = make_T(exp_so3([0.0, 0.0, 0.21]), [5.3, 0.1, 0.0])
    T, cov = fuse_poses(
        chain,
        isotropic_covariance(0.3, np.radians(0.01)),
        reference,
        isotropic_covariance(0.01, np.radians(1.0)),
    )
    assert np.linalg.norm(T[:3, 3] - reference[:3, 3]) < 0.001
    assert rotation_angle_deg(inv_T(T)[:3, :3] @ chain[:3, :3]) < 0.001
    assert np.sqrt(cov[0, 0]) < 0.011 and np.sqrt(cov[5, 5]) < np.radians(0.0101)


@pytest.mark.slow
def test_world_covariance_moves_a_registration_into_the_world_frame():
    """Sampled perturbations of ``T_ref_cur`` give the covariance ``world_covariance`` predicts."""
    rng = np.random.default_rng(0)
    T_w_ref = make_T(exp_so3([0.3, -0.2, 1.0]), [10.0, -4.0, 2.0])
    T_ref_cur = make_T(exp_so3([0.05, 0.02, 0.4]), [0.6, -0.3, 0.1])
    A = rng.normal(size=(6, 6)) * 0.01
    cov = A @ A.T
    samples = []
    for d in rng.multivariate_normal(np.zeros(6), cov, 20000):
        # the left perturbation exp((rho, phi)) T_ref_cur, to first order
        world = T_w_ref @ make_T(exp_so3(d[3:]), d[:3]) @ T_ref_cur
        nominal = T_w_ref @ T_ref_cur
        dtheta = log_so3(world[:3, :3] @ nominal[:3, :3].T)
        samples.append(np.concatenate([world[:3, 3] - nominal[:3, 3], dtheta]))
    measured = np.cov(np.array(samples).T)
    predicted = world_covariance(T_w_ref, T_ref_cur, cov)
    assert measured == pytest.approx(predicted, abs=0.03 * np.abs(predicted).max())
