"""The attitude maths against scipy's Rotation and closed forms (the conventions of docs/interface.md).

With scipy's scalar-last quaternions, A(q) = Rotation.from_quat(q).as_matrix().T and
q (x) p corresponds to scipy's R(p) * R(q) (docs/interface.md).
"""

import math

import numpy as np
import pytest
from scipy.linalg import expm
from scipy.spatial.transform import Rotation

from lct_common import attitude as at

N = 1000
TOL = 1e-12


@pytest.fixture(scope="module")
def quats():
    q = Rotation.random(N, random_state=11).as_quat()
    p = Rotation.random(N, random_state=12).as_quat()
    return q, p


def same_rotation(q, p, tol=TOL):
    return min(np.abs(q - p).max(), np.abs(q + p).max()) < tol


def test_attitude_matrix_matches_scipy(quats):
    q, _ = quats
    worst = max(np.abs(at.attitude_matrix(qi) - Rotation.from_quat(qi).as_matrix().T).max() for qi in q)
    assert worst < TOL


def test_product_matches_scipy_in_reversed_order(quats):
    q, p = quats
    for qi, pi in zip(q, p):
        ref = (Rotation.from_quat(pi) * Rotation.from_quat(qi)).as_quat()
        assert same_rotation(at.quat_mult(qi, pi), ref)
        # and the defining property A(q (x) p) = A(q) A(p)
        assert np.abs(at.attitude_matrix(at.quat_mult(qi, pi))
                      - at.attitude_matrix(qi) @ at.attitude_matrix(pi)).max() < TOL


def test_inverse_and_rotate(quats):
    q, _ = quats
    rng = np.random.default_rng(3)
    ident = np.array([0.0, 0.0, 0.0, 1.0])
    for qi in q:
        assert same_rotation(at.quat_mult(qi, at.quat_inv(qi)), ident)
        v = rng.normal(size=3)
        assert np.abs(at.rotate(qi, v) - Rotation.from_quat(qi).inv().apply(v)).max() < TOL


def test_quat_from_matrix_round_trip(quats):
    q, _ = quats
    for qi in q:
        assert same_rotation(at.quat_from_matrix(at.attitude_matrix(qi)), qi)
    # 180 deg rotations about each axis (trace = -1): the delicate branch of Shepperd's method
    for axis in np.eye(3):
        qi = np.array([*axis, 0.0])
        assert same_rotation(at.quat_from_matrix(at.attitude_matrix(qi)), qi)


def test_double_cover_same_matrix_and_zero_error(quats):
    q, _ = quats
    for qi in q[:100]:
        assert np.abs(at.attitude_matrix(qi) - at.attitude_matrix(-qi)).max() < TOL
        assert at.error_angle(qi, -qi) < 1e-7  # exactly the same attitude
        assert np.all(at.align_hemisphere(-qi, qi) @ qi >= 0.0)


def test_error_angle_matches_scipy_magnitude(quats):
    q, p = quats
    ref = (Rotation.from_quat(q) * Rotation.from_quat(p).inv()).magnitude()
    got = np.array([at.error_angle(qi, pi) for qi, pi in zip(q, p)])
    assert np.abs(got - ref).max() < 1e-9
    assert np.abs(at.error_angles(q, p) - ref).max() < 1e-9


@pytest.mark.parametrize("angle", [1e-12, 1e-9, 1e-6, 1e-3, 0.5, math.pi - 1e-3, math.pi - 1e-7, math.pi])
def test_error_angle_small_and_near_180(angle):
    axis = np.array([0.3, -0.5, 0.8]) / np.linalg.norm([0.3, -0.5, 0.8])
    q_hat = Rotation.random(random_state=5).as_quat()
    dq = at.quat_from_rotvec(angle * axis)
    q_true = at.quat_mult(dq, q_hat)
    got = at.error_angle(q_true, q_hat)
    assert abs(got - angle) <= 1e-12 * max(1.0, angle) + 4e-16 * 10


def test_propagation_is_exact_for_constant_rate(quats):
    q, _ = quats
    rng = np.random.default_rng(7)
    for qi in q[:200]:
        w = rng.normal(size=3) * 0.5
        dt = 0.005 * rng.integers(1, 200)
        # q_dot = 1/2 Omega(w) q with Omega = [[-[w x], w], [-w^T, 0]] (paper Eq. 2)
        big = 0.5 * np.block([[-at.skew(w), w[:, None]], [-w[None, :], np.zeros((1, 1))]])
        assert np.abs(at.quat_propagate(qi, w, dt) - expm(big * dt) @ qi).max() < TOL
        assert np.abs(0.5 * at.xi_matrix(qi) @ w - big @ qi).max() < TOL  # Eq. 6-7
    # zero and tiny rates
    assert np.abs(at.quat_propagate(q[0], np.zeros(3), 1.0) - q[0]).max() < TOL
    w = np.array([1e-10, -2e-10, 3e-10])
    big = 0.5 * np.block([[-at.skew(w), w[:, None]], [-w[None, :], np.zeros((1, 1))]])
    assert np.abs(at.quat_propagate(q[0], w, 1.0) - expm(big) @ q[0]).max() < TOL


def test_body_rate_kinematics_sign():
    # Rotating about +z_B at rate w for t: A(q(t)) = R_z(w t) A(q0), i.e. the body turns
    # positively about its own z axis (A_dot = -[w x] A, paper Eq. 3).
    q0 = np.array([0.0, 0.0, 0.0, 1.0])
    w, t = 0.3, 2.0
    a = at.attitude_matrix(at.quat_propagate(q0, np.array([0.0, 0.0, w]), t))
    c, s = math.cos(w * t), math.sin(w * t)
    assert np.abs(a - np.array([[c, s, 0], [-s, c, 0], [0, 0, 1]])).max() < TOL


@pytest.mark.parametrize("a,f", [(1.0, 4.0), (0.0, 1.0), (0.5, 3.0)])
def test_generalized_rodrigues_round_trip(a, f):
    rng = np.random.default_rng(9)
    for _ in range(300):
        dp = rng.normal(size=3) * rng.choice([1e-9, 1e-3, 0.3, 1.5])
        dq = at.dp_to_dq(dp, a, f)
        assert abs(np.linalg.norm(dq) - 1.0) < TOL
        back = at.dq_to_dp(dq, a, f)
        if dq[3] >= 0.0:  # a rotation below 180 deg: the parameters come back unchanged
            assert np.abs(back - dp).max() < 1e-12 * max(1.0, np.abs(dp).max())
        else:  # beyond 180 deg the shorter, equivalent rotation comes back
            assert same_rotation(at.dp_to_dq(back, a, f), dq, 1e-12)


def test_rodrigues_closed_forms():
    # a = 1, f = 4: |dp| = 4 tan(theta/4), ~theta for small angles (paper, after Eq. 8)
    for theta in (1e-6, 0.01, 0.5, 2.0, 3.0):
        dq = at.quat_from_rotvec(np.array([0.0, theta, 0.0]))
        dp = at.dq_to_dp(dq, 1.0, 4.0)
        assert abs(np.linalg.norm(dp) - 4.0 * math.tan(theta / 4.0)) < 1e-12
    # the shorter rotation is used for either sign of dq
    dq = at.quat_from_rotvec(np.array([0.0, 0.0, 0.2]))
    assert np.abs(at.dq_to_dp(-dq, 1.0, 4.0) - at.dq_to_dp(dq, 1.0, 4.0)).max() < TOL


def test_lct_frame_rotation():
    assert np.array_equal(at.R_LCT_B, np.diag([-1.0, -1.0, 1.0]))
    assert np.array_equal(at.R_LCT_B @ at.R_LCT_B, np.eye(3))  # Eq. 1: its own inverse


def test_normalize_rejects_zero():
    with pytest.raises(ValueError):
        at.quat_normalize(np.zeros(4))


# -- the allocation-free variants equal the functions above (same arithmetic: exactly equal) -------------
def test_tuple_and_into_variants_equal_the_allocating_functions(quats):
    q, p = quats
    rng = np.random.default_rng(21)
    a, f = 1.0, 4.0
    out = np.empty(4)
    for qi, pi in zip(q[:200], p[:200]):
        ref = at.quat_mult(qi, pi)
        assert at.quat_mult_t(*qi, *pi) == tuple(ref)
        at.quat_mult_into(qi, pi, out)
        assert np.array_equal(out, ref)
        alias = qi.copy()
        at.quat_mult_into(alias, pi, alias)  # out may be an input
        assert np.array_equal(alias, ref)
        dp = rng.normal(size=3) * 0.3
        dq = at.dp_to_dq(dp, a, f)
        assert at.dp_to_dq_t(*dp, a, f) == tuple(dq)
        at.dp_to_dq_into(dp, a, f, out)
        assert np.array_equal(out, dq)
        at.dp_mult_into(dp, a, f, pi, out)
        assert np.array_equal(out, at.quat_mult(dq, pi))
        for e in (qi, -qi):  # both hemispheres of dq4
            assert at.dq_to_dp_t(*e, a, f) == tuple(at.dq_to_dp(e, a, f))
            o3 = np.empty(3)
            at.dq_to_dp_into(e, a, f, o3)
            assert np.array_equal(o3, at.dq_to_dp(e, a, f))
        o3 = np.empty(3)
        at.error_dp_into(qi, pi, a, f, o3)
        assert np.array_equal(o3, at.dq_to_dp(at.error_quat(qi, pi), a, f))
        phi = rng.normal(size=3)
        assert at.rotvec_quat_t(*phi) == tuple(at.quat_from_rotvec(phi))
        v = rng.normal(size=3)
        at.rotate_into(qi, v, o3)
        assert np.array_equal(o3, at.attitude_matrix(qi) @ v) or np.abs(o3 - at.rotate(qi, v)).max() < TOL
        assert at.rotate_t(*qi, *v) == tuple(o3)
        u = qi * 1.001
        at.normalize_into(u)
        assert np.array_equal(u, qi * 1.001 / math.sqrt((qi * 1.001) @ (qi * 1.001))) or \
            np.abs(u - qi).max() < 1e-15


def test_rotvec_step_is_the_exact_constant_rate_step(quats):
    """rotvec_step_t/_into: the step of q_dot = 1/2 Xi(q) w for constant w, as quat_propagate
    (the 4x4 Omega_bar matrix) and as scipy composes it; unit norm; zero rate is the identity."""
    q, _ = quats
    rng = np.random.default_rng(22)
    out = np.empty(4)
    for qi in q[:200]:
        w = rng.normal(size=3) * 0.5
        dt = 0.005 * rng.uniform(0.5, 200.0)
        at.rotvec_step_into(w, dt, qi, out)
        assert np.array_equal(np.array(at.rotvec_step_t(*w, dt, *qi)), out)
        assert same_rotation(out, at.quat_propagate(qi, w, dt), 1e-13)
        # scipy: body rate w rotates the frame, A(t + dt) = exp(-[w dt x]) A(t)
        ref = (Rotation.from_quat(qi) * Rotation.from_rotvec(w * dt)).as_quat()
        assert same_rotation(out, ref, 1e-12)
        assert abs(np.linalg.norm(out) - 1.0) < 1e-15
    at.rotvec_step_into(np.zeros(3), 0.1, q[0], out)
    assert np.array_equal(out, q[0] / np.linalg.norm(q[0]))


def test_quat_propagate_t_equals_the_matrix_step(quats):
    """quat_propagate_t: Omega_bar(w) q summed by hand, against quat_propagate (the 4x4 matrix times
    q through numpy) and scipy's composition; including the small-angle branch."""
    q, _ = quats
    rng = np.random.default_rng(23)
    for qi in q[:200]:
        for scale in (0.5, 1e-9):
            w = rng.normal(size=3) * scale
            out = np.array(at.quat_propagate_t(*qi, *w, 0.005))
            assert np.abs(out - at.quat_propagate(qi, w, 0.005)).max() < 1e-15
            ref = (Rotation.from_quat(qi) * Rotation.from_rotvec(w * 0.005)).as_quat()
            assert same_rotation(out, ref, 1e-13)
