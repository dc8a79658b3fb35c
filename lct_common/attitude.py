"""Quaternion and frame maths shared by the plant and every estimator.

Conventions (``docs/interface.md``, Shuster 1993, Crassidis & Markley 2003):

- quaternions are scalar-last, ``q = [rho; q4]``, unit norm;
- ``A(q) = (q4^2 - |rho|^2) I + 2 rho rho^T - 2 q4 [rho x]`` maps inertial to body
  coordinates, ``v_B = A(q_BN) v_N``;
- the product follows Shuster's order, ``A(q (x) p) = A(q) A(p)``;
- ``Xi(q) = [q4 I + [rho x]; -rho^T]`` so that ``q_dot = 1/2 Xi(q) omega`` (paper Eq. 6-7);
- the generalised Rodrigues parameters ``dp = f drho / (a + dq4)`` (paper Eq. 8-9).

Every function is a numba kernel (see ``lct_common.jit``) that takes and returns float64
numpy arrays, so the same code serves the compiled filters and plain Python callers.
"""

from __future__ import annotations

import math

import numpy as np

from lct_common.jit import njit

R_LCT_B = np.diag([-1.0, -1.0, 1.0])
"""Rotation from body to LCT frame, paper Eq. 1 (it is its own inverse)."""


@njit
def skew(v):
    """Cross-product matrix ``[v x]`` so that ``skew(v) @ w == cross(v, w)``."""
    m = np.zeros((3, 3))
    m[0, 1] = -v[2]
    m[0, 2] = v[1]
    m[1, 0] = v[2]
    m[1, 2] = -v[0]
    m[2, 0] = -v[1]
    m[2, 1] = v[0]
    return m


@njit
def cross(a, b):
    out = np.empty(3)
    out[0] = a[1] * b[2] - a[2] * b[1]
    out[1] = a[2] * b[0] - a[0] * b[2]
    out[2] = a[0] * b[1] - a[1] * b[0]
    return out


@njit
def quat_normalize(q):
    """Unit quaternion in the direction of ``q``; raises on a zero or non-finite norm."""
    n = math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
    if not (n > 0.0) or not math.isfinite(n):
        raise ValueError("quaternion with zero or non-finite norm")
    return q / n


@njit
def quat_mult(q, p):
    """Shuster's product ``q (x) p`` with ``A(q (x) p) = A(q) A(p)``.

    ``q (x) p = [q4 p_v + p4 q_v - q_v x p_v ; q4 p4 - q_v . p_v]``
    (Crassidis & Markley 2003, Eq. 4-5).
    """
    out = np.empty(4)
    q1, q2, q3, q4 = q[0], q[1], q[2], q[3]
    p1, p2, p3, p4 = p[0], p[1], p[2], p[3]
    out[0] = q4 * p1 + p4 * q1 - (q2 * p3 - q3 * p2)
    out[1] = q4 * p2 + p4 * q2 - (q3 * p1 - q1 * p3)
    out[2] = q4 * p3 + p4 * q3 - (q1 * p2 - q2 * p1)
    out[3] = q4 * p4 - (q1 * p1 + q2 * p2 + q3 * p3)
    return out


@njit
def quat_inv(q):
    """Inverse (conjugate) of a unit quaternion, ``[-rho; q4]``."""
    out = np.empty(4)
    out[0] = -q[0]
    out[1] = -q[1]
    out[2] = -q[2]
    out[3] = q[3]
    return out


@njit
def attitude_matrix(q):
    """Attitude matrix ``A(q)`` (inertial to body) of a unit quaternion."""
    a = np.empty((3, 3))
    attitude_matrix_into(q, a)
    return a


@njit
def attitude_matrix_into(q, a):
    """``A(q)`` written into the preallocated 3x3 array ``a`` (for allocation-free kernels)."""
    q1, q2, q3, q4 = q[0], q[1], q[2], q[3]
    a[0, 0] = q1 * q1 - q2 * q2 - q3 * q3 + q4 * q4
    a[0, 1] = 2.0 * (q1 * q2 + q3 * q4)
    a[0, 2] = 2.0 * (q1 * q3 - q2 * q4)
    a[1, 0] = 2.0 * (q1 * q2 - q3 * q4)
    a[1, 1] = -q1 * q1 + q2 * q2 - q3 * q3 + q4 * q4
    a[1, 2] = 2.0 * (q2 * q3 + q1 * q4)
    a[2, 0] = 2.0 * (q1 * q3 + q2 * q4)
    a[2, 1] = 2.0 * (q2 * q3 - q1 * q4)
    a[2, 2] = -q1 * q1 - q2 * q2 + q3 * q3 + q4 * q4


@njit
def rotate(q, v_n):
    """``A(q) v_n`` without forming the matrix (inertial to body)."""
    rho = q[:3]
    q4 = q[3]
    t = 2.0 * cross(v_n, rho)  # -2 rho x v
    return v_n + q4 * t + cross(rho, t) * -1.0


@njit
def quat_from_matrix(a):
    """Unit quaternion with ``A(q) = a`` (Shepperd's method, robust for every rotation).

    Returns the representative with ``q4 >= 0``.
    """
    tr = a[0, 0] + a[1, 1] + a[2, 2]
    q = np.empty(4)
    # Choose the largest of 4 q4^2, 4 q1^2, ... to avoid cancellation.
    k = 3
    best = tr
    for i in range(3):
        if a[i, i] > best:
            best = a[i, i]
            k = i
    if k == 3:
        s = 2.0 * math.sqrt(1.0 + tr)
        q[3] = 0.25 * s
        q[0] = (a[1, 2] - a[2, 1]) / s
        q[1] = (a[2, 0] - a[0, 2]) / s
        q[2] = (a[0, 1] - a[1, 0]) / s
    elif k == 0:
        s = 2.0 * math.sqrt(1.0 + 2.0 * a[0, 0] - tr)
        q[0] = 0.25 * s
        q[3] = (a[1, 2] - a[2, 1]) / s
        q[1] = (a[0, 1] + a[1, 0]) / s
        q[2] = (a[0, 2] + a[2, 0]) / s
    elif k == 1:
        s = 2.0 * math.sqrt(1.0 + 2.0 * a[1, 1] - tr)
        q[1] = 0.25 * s
        q[3] = (a[2, 0] - a[0, 2]) / s
        q[0] = (a[0, 1] + a[1, 0]) / s
        q[2] = (a[1, 2] + a[2, 1]) / s
    else:
        s = 2.0 * math.sqrt(1.0 + 2.0 * a[2, 2] - tr)
        q[2] = 0.25 * s
        q[3] = (a[0, 1] - a[1, 0]) / s
        q[0] = (a[0, 2] + a[2, 0]) / s
        q[1] = (a[1, 2] + a[2, 1]) / s
    if q[3] < 0.0:
        q = -q
    return q / math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])


@njit
def xi_matrix(q):
    """``Xi(q) = [q4 I3 + [rho x]; -rho^T]`` (4x3), paper Eq. 7."""
    x = np.empty((4, 3))
    q1, q2, q3, q4 = q[0], q[1], q[2], q[3]
    x[0, 0] = q4
    x[0, 1] = -q3
    x[0, 2] = q2
    x[1, 0] = q3
    x[1, 1] = q4
    x[1, 2] = -q1
    x[2, 0] = -q2
    x[2, 1] = q1
    x[2, 2] = q4
    x[3, 0] = -q1
    x[3, 1] = -q2
    x[3, 2] = -q3
    return x


@njit
def omega_matrix(w, dt):
    """Discrete propagation matrix ``Omega_bar(w)`` for a rate held constant over ``dt``.

    ``q(t+dt) = Omega_bar q(t)`` is the exact solution of ``q_dot = 1/2 Xi(q) w`` for constant
    ``w`` (Crassidis & Markley 2003, Eq. 29-30):
    ``Omega_bar = [[cos(|w|dt/2) I - [psi x], psi], [-psi^T, cos(|w|dt/2)]]``,
    ``psi = sin(|w| dt/2) w / |w|``.
    """
    wn = math.sqrt(w[0] * w[0] + w[1] * w[1] + w[2] * w[2])
    half = 0.5 * wn * dt
    c = math.cos(half)
    # sin(x)/|w| written to stay exact as |w| -> 0: sin(half)/wn = dt/2 * sinc(half)
    if half > 1e-8:
        s = math.sin(half) / wn
    else:
        s = 0.5 * dt * (1.0 - half * half / 6.0)
    p0, p1, p2 = s * w[0], s * w[1], s * w[2]
    o = np.empty((4, 4))
    o[0, 0] = c
    o[0, 1] = p2
    o[0, 2] = -p1
    o[0, 3] = p0
    o[1, 0] = -p2
    o[1, 1] = c
    o[1, 2] = p0
    o[1, 3] = p1
    o[2, 0] = p1
    o[2, 1] = -p0
    o[2, 2] = c
    o[2, 3] = p2
    o[3, 0] = -p0
    o[3, 1] = -p1
    o[3, 2] = -p2
    o[3, 3] = c
    return o


@njit
def quat_propagate(q, w, dt):
    """``Omega_bar(w) q``, renormalised: the exact step of ``q_dot = 1/2 Xi(q) w`` for constant w."""
    q_new = omega_matrix(w, dt) @ q
    return q_new / math.sqrt(q_new @ q_new)


@njit
def dp_to_dq(dp, a, f):
    """Generalised Rodrigues parameters to error quaternion, paper Eq. 9.

    ``dq4 = (-a|dp|^2 + f sqrt(f^2 + (1 - a^2)|dp|^2)) / (f^2 + |dp|^2)``,
    ``drho = (a + dq4) dp / f``.
    """
    n2 = dp[0] * dp[0] + dp[1] * dp[1] + dp[2] * dp[2]
    dq = np.empty(4)
    dq4 = (-a * n2 + f * math.sqrt(f * f + (1.0 - a * a) * n2)) / (f * f + n2)
    k = (a + dq4) / f
    dq[0] = k * dp[0]
    dq[1] = k * dp[1]
    dq[2] = k * dp[2]
    dq[3] = dq4
    return dq


@njit
def dq_to_dp(dq, a, f):
    """Error quaternion to generalised Rodrigues parameters, paper Eq. 8: ``dp = f drho / (a + dq4)``.

    The representative with ``dq4 >= 0`` is used, so the parameters describe the shorter of the two
    rotations and stay finite (with a = 1 they are singular only at a 360 deg rotation).
    """
    s = 1.0 if dq[3] >= 0.0 else -1.0
    k = f / (a + s * dq[3])
    out = np.empty(3)
    out[0] = k * s * dq[0]
    out[1] = k * s * dq[1]
    out[2] = k * s * dq[2]
    return out


@njit
def error_quat(q_true, q_hat):
    """Error quaternion ``dq = q_true (x) q_hat^-1`` (docs/interface.md; paper Eq. 8)."""
    return quat_mult(q_true, quat_inv(q_hat))


@njit
def error_angle(q_true, q_hat):
    """Rotation angle of ``dq = q_true (x) q_hat^-1``, in rad, in [0, pi].

    Paper Eq. 26 writes ``theta = 2 asin(|drho|)``; for a unit ``dq`` this equals
    ``2 atan2(|drho|, |dq4|)``, which is used because it keeps full precision near 0 and near
    180 deg and does not depend on the sign (the double cover) of either quaternion.
    """
    dq = error_quat(q_true, q_hat)
    nv = math.sqrt(dq[0] * dq[0] + dq[1] * dq[1] + dq[2] * dq[2])
    return 2.0 * math.atan2(nv, abs(dq[3]))


@njit
def align_hemisphere(q_hat, q_ref):
    """``q_hat`` or ``-q_hat``, whichever lies in the hemisphere of ``q_ref`` (before Eq. 25)."""
    if q_hat @ q_ref < 0.0:
        return -q_hat
    return q_hat.copy()


@njit
def quat_from_rotvec(phi):
    """Quaternion of a rotation vector ``phi`` (axis times angle) such that ``A(q) = exp(-[phi x])``.

    ``q = [sin(|phi|/2) phi/|phi| ; cos(|phi|/2)]``: rotating a frame by ``phi``.
    """
    ang = math.sqrt(phi[0] * phi[0] + phi[1] * phi[1] + phi[2] * phi[2])
    q = np.empty(4)
    if ang > 1e-12:
        s = math.sin(0.5 * ang) / ang
    else:
        s = 0.5 - ang * ang / 48.0
    q[0] = s * phi[0]
    q[1] = s * phi[1]
    q[2] = s * phi[2]
    q[3] = math.cos(0.5 * ang)
    return q


def error_angles(q_true: np.ndarray, q_hat: np.ndarray) -> np.ndarray:
    """Vectorised :func:`error_angle` over rows of (N, 4) arrays, in rad."""
    q_true = np.asarray(q_true, dtype=float)
    q_hat = np.asarray(q_hat, dtype=float)
    rho_t, t4 = q_true[:, :3], q_true[:, 3]
    rho_h, h4 = -q_hat[:, :3], q_hat[:, 3]
    # dq = q_true (x) q_hat^-1, Shuster's product written for rows
    vec = t4[:, None] * rho_h + h4[:, None] * rho_t - np.cross(rho_t, rho_h)
    sc = t4 * h4 - np.einsum("ij,ij->i", rho_t, rho_h)
    return 2.0 * np.arctan2(np.linalg.norm(vec, axis=1), np.abs(sc))


# -- allocation-free variants for the filters' hot loops ---------------------------------------------
# Each computes exactly what its allocating counterpart above computes (same operations in the same
# order, so the same bits). The ``*_t`` kernels take and return scalars (tuples live in registers:
# no array, no view); the ``*_into`` kernels write into a preallocated ``out`` and read every input
# before writing, so ``out`` may be one of the inputs.


@njit
def quat_mult_t(q1, q2, q3, q4, p1, p2, p3, p4):
    """:func:`quat_mult` on components: ``q (x) p`` as a 4-tuple."""
    return (q4 * p1 + p4 * q1 - (q2 * p3 - q3 * p2),
            q4 * p2 + p4 * q2 - (q3 * p1 - q1 * p3),
            q4 * p3 + p4 * q3 - (q1 * p2 - q2 * p1),
            q4 * p4 - (q1 * p1 + q2 * p2 + q3 * p3))


@njit
def dp_to_dq_t(d0, d1, d2, a, f):
    """:func:`dp_to_dq` (paper Eq. 9) on components, as a 4-tuple."""
    n2 = d0 * d0 + d1 * d1 + d2 * d2
    dq4 = (-a * n2 + f * math.sqrt(f * f + (1.0 - a * a) * n2)) / (f * f + n2)
    k = (a + dq4) / f
    return k * d0, k * d1, k * d2, dq4


@njit
def dq_to_dp_t(e0, e1, e2, e3, a, f):
    """:func:`dq_to_dp` (paper Eq. 8, ``dq4 >= 0`` representative) on components, as a 3-tuple."""
    s = 1.0 if e3 >= 0.0 else -1.0
    k = f / (a + s * e3)
    return k * s * e0, k * s * e1, k * s * e2


@njit
def rotvec_quat_t(ph0, ph1, ph2):
    """:func:`quat_from_rotvec` on components, as a 4-tuple."""
    ang = math.sqrt(ph0 * ph0 + ph1 * ph1 + ph2 * ph2)
    if ang > 1e-12:
        s = math.sin(0.5 * ang) / ang
    else:
        s = 0.5 - ang * ang / 48.0
    return s * ph0, s * ph1, s * ph2, math.cos(0.5 * ang)


@njit
def normalize_t(q1, q2, q3, q4):
    """``q / |q|`` on components, no checks (for quaternions known to be near unit), as a 4-tuple."""
    n = math.sqrt(q1 * q1 + q2 * q2 + q3 * q3 + q4 * q4)
    return q1 / n, q2 / n, q3 / n, q4 / n


@njit
def rotvec_step_t(w0, w1, w2, dt, p1, p2, p3, p4):
    """``quat_from_rotvec(w dt) (x) p``, normalised, on components: the exact step of
    ``q_dot = 1/2 Xi(q) w`` for a rate ``w`` held over ``dt`` (Crassidis & Markley 2003, Eq. 29-30;
    the same rotation as :func:`quat_propagate`, composed as a product instead of a 4x4 matrix)."""
    r1, r2, r3, r4 = rotvec_quat_t(w0 * dt, w1 * dt, w2 * dt)
    q1, q2, q3, q4 = quat_mult_t(r1, r2, r3, r4, p1, p2, p3, p4)
    return normalize_t(q1, q2, q3, q4)


@njit
def rotate_t(q1, q2, q3, q4, v0, v1, v2):
    """``A(q) v`` (inertial to body) through the entries of :func:`attitude_matrix`, as a 3-tuple."""
    a00 = q1 * q1 - q2 * q2 - q3 * q3 + q4 * q4
    a01 = 2.0 * (q1 * q2 + q3 * q4)
    a02 = 2.0 * (q1 * q3 - q2 * q4)
    a10 = 2.0 * (q1 * q2 - q3 * q4)
    a11 = -q1 * q1 + q2 * q2 - q3 * q3 + q4 * q4
    a12 = 2.0 * (q2 * q3 + q1 * q4)
    a20 = 2.0 * (q1 * q3 + q2 * q4)
    a21 = 2.0 * (q2 * q3 - q1 * q4)
    a22 = -q1 * q1 - q2 * q2 + q3 * q3 + q4 * q4
    return (a00 * v0 + a01 * v1 + a02 * v2, a10 * v0 + a11 * v1 + a12 * v2, a20 * v0 + a21 * v1 + a22 * v2)


@njit
def quat_mult_into(q, p, out):
    """:func:`quat_mult` written into ``out`` (4); ``out`` may alias ``q`` or ``p``."""
    out[0], out[1], out[2], out[3] = quat_mult_t(q[0], q[1], q[2], q[3], p[0], p[1], p[2], p[3])


@njit
def dp_to_dq_into(dp, a, f, out):
    """:func:`dp_to_dq` (paper Eq. 9) written into ``out`` (4); reads ``dp[0:3]``."""
    out[0], out[1], out[2], out[3] = dp_to_dq_t(dp[0], dp[1], dp[2], a, f)


@njit
def dp_mult_into(dp, a, f, q, out):
    """``dp_to_dq(dp, a, f) (x) q`` (paper Eq. 9, then Shuster's product) into ``out`` (4): the
    attitude of a local error ``dp`` about the reference ``q``. ``out`` may alias ``q``."""
    e1, e2, e3, e4 = dp_to_dq_t(dp[0], dp[1], dp[2], a, f)
    out[0], out[1], out[2], out[3] = quat_mult_t(e1, e2, e3, e4, q[0], q[1], q[2], q[3])


@njit
def dq_to_dp_into(dq, a, f, out):
    """:func:`dq_to_dp` (paper Eq. 8, ``dq4 >= 0`` representative) written into ``out[0:3]``."""
    out[0], out[1], out[2] = dq_to_dp_t(dq[0], dq[1], dq[2], dq[3], a, f)


@njit
def error_dp_into(q, p, a, f, out):
    """Generalised Rodrigues parameters (paper Eq. 8, ``dq4 >= 0`` representative) of the error
    quaternion ``dq = q (x) p^-1`` (unit ``p``), i.e. ``dq_to_dp(quat_mult(q, quat_inv(p)), a, f)``,
    written into ``out[0:3]`` with no temporary array."""
    e0, e1, e2, e3 = quat_mult_t(q[0], q[1], q[2], q[3], -p[0], -p[1], -p[2], p[3])
    out[0], out[1], out[2] = dq_to_dp_t(e0, e1, e2, e3, a, f)


@njit
def normalize_into(q):
    """``q / |q|`` in place (4 components), no checks: for quaternions known to be near unit."""
    q[0], q[1], q[2], q[3] = normalize_t(q[0], q[1], q[2], q[3])


@njit
def rotvec_step_into(w, dt, q, out):
    """:func:`rotvec_step_t` on arrays, into ``out`` (may alias ``q``)."""
    out[0], out[1], out[2], out[3] = rotvec_step_t(w[0], w[1], w[2], dt, q[0], q[1], q[2], q[3])


@njit
def rotate_into(q, v_n, out):
    """``out = A(q) v_n`` (:func:`rotate_t`) with no temporary array."""
    out[0], out[1], out[2] = rotate_t(q[0], q[1], q[2], q[3], v_n[0], v_n[1], v_n[2])


@njit
def quat_propagate_t(q1, q2, q3, q4, w0, w1, w2, dt):
    """:func:`quat_propagate` on components (``Omega_bar(w) q``, renormalised), as a 4-tuple: the same
    matrix entries, the products summed by hand (the matrix version's BLAS sums may round differently
    in the last bit)."""
    wn = math.sqrt(w0 * w0 + w1 * w1 + w2 * w2)
    half = 0.5 * wn * dt
    c = math.cos(half)
    if half > 1e-8:
        s = math.sin(half) / wn
    else:
        s = 0.5 * dt * (1.0 - half * half / 6.0)
    p0, p1, p2 = s * w0, s * w1, s * w2
    n1 = c * q1 + p2 * q2 - p1 * q3 + p0 * q4
    n2 = -p2 * q1 + c * q2 + p0 * q3 + p1 * q4
    n3 = p1 * q1 - p0 * q2 + c * q3 + p2 * q4
    n4 = -p0 * q1 - p1 * q2 - p2 * q3 + c * q4
    return normalize_t(n1, n2, n3, n4)
