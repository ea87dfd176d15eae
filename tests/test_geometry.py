import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from vcrn.core.geometry import (
    R_from_quat_xyzw,
    T_from_tq,
    average_transforms,
    exp_so3,
    inv_T,
    log_so3,
    make_T,
    nearest_rigid,
    quat_xyzw_from_R,
    rotation_angle_deg,
    skew,
    tq_from_T,
    transform_points,
    umeyama,
)

vec = st.lists(st.floats(-3, 3, allow_nan=False), min_size=3, max_size=3).map(np.array)


def random_T(rotvec: np.ndarray, t: np.ndarray) -> np.ndarray:
    return make_T(exp_so3(rotvec), t * 4)


@given(vec, vec, vec, vec)
def test_inverse_and_composition(w1, t1, w2, t2):
    T_a_b = random_T(w1, t1)
    T_b_c = random_T(w2, t2)
    assert np.allclose(inv_T(T_a_b) @ T_a_b, np.eye(4), atol=1e-9)
    p_c = np.array([[0.3, -1.0, 2.0]])
    p_a = transform_points(T_a_b @ T_b_c, p_c)
    assert np.allclose(p_a, transform_points(T_a_b, transform_points(T_b_c, p_c)), atol=1e-9)
    assert np.allclose(inv_T(T_a_b @ T_b_c), inv_T(T_b_c) @ inv_T(T_a_b), atol=1e-9)


@given(vec, vec)
def test_quaternion_round_trip(w, t):
    T = random_T(w, t)
    p, q = tq_from_T(T)
    assert q[3] >= 0 and np.isclose(np.linalg.norm(q), 1.0)
    assert np.allclose(T_from_tq(p, q), T, atol=1e-9)
    assert np.allclose(R_from_quat_xyzw(quat_xyzw_from_R(T[:3, :3])), T[:3, :3], atol=1e-9)


@settings(max_examples=50)
@given(vec, vec, st.floats(0.2, 5.0), st.integers(0, 10_000))
def test_umeyama_recovers_known_transform(w, t, scale, seed):
    rng = np.random.default_rng(seed)
    src = rng.normal(size=(30, 3)) * 2
    T_true = random_T(w, t)
    dst = scale * src @ T_true[:3, :3].T + T_true[:3, 3]
    T_fit, s = umeyama(src, dst, with_scale=True)
    assert np.isclose(s, scale, rtol=1e-9)
    assert np.allclose(T_fit, T_true, atol=1e-8)
    rigid = src @ T_true[:3, :3].T + T_true[:3, 3]
    T_rigid, s1 = umeyama(src, rigid)
    assert s1 == 1.0 and np.allclose(T_rigid, T_true, atol=1e-8)


def test_umeyama_rejects_degenerate_input():
    line = np.outer(np.arange(5.0), [1.0, 2.0, 0.5])
    with pytest.raises(ValueError, match="collinear"):
        umeyama(line, line + 1.0)
    with pytest.raises(ValueError, match="at least 3"):
        umeyama(np.zeros((2, 3)), np.zeros((2, 3)))


def test_average_transforms_and_angle():
    T1 = make_T(exp_so3([0, 0, 0.1]), [1, 0, 0])
    T2 = make_T(exp_so3([0, 0, 0.3]), [3, 0, 0])
    mean = average_transforms([T1, T2])
    assert np.isclose(rotation_angle_deg(mean[:3, :3]), np.degrees(0.2), atol=1e-6)
    assert np.allclose(mean[:3, 3], [2, 0, 0])


@given(vec, vec)
def test_log_so3_inverts_exp_so3_and_skew_is_the_cross_product(w, v):
    w = w * 0.5  # below pi
    assert np.allclose(log_so3(exp_so3(w)), w, atol=1e-9)
    assert np.allclose(skew(v) @ w, np.cross(v, w))


@given(vec, vec)
def test_nearest_rigid_puts_a_drifted_rotation_back_on_so3(w, t):
    T = random_T(w, t)
    drifted = T.copy()
    drifted[:3, :3] += 1e-5 * np.arange(9).reshape(3, 3)  # what compounded rounding looks like
    fixed = nearest_rigid(drifted)
    R = fixed[:3, :3]
    assert np.abs(R.T @ R - np.eye(3)).max() < 1e-12 and np.linalg.det(R) > 0
    assert np.abs(fixed - T).max() < 1e-4
    assert np.allclose(nearest_rigid(T), T, atol=1e-12)
