"""The satellite's ADCS at 1 Hz: attitude determination, desired attitude, control, actuators.

- Determination (paper: "singular value decomposition method to solve Wahba's problem"; Markley
  1988, Markley & Crassidis sec. 5.4.2): ``B = sum w_i b_i r_i^T``, ``B = U S V^T``,
  ``A = U diag(1, 1, det U det V) V^T`` with weights ``w_i = 1/sigma_i^2``.
- Desired attitude: LVLH Earth pointing, ``A_d = A_LN`` (body axes on the LVLH axes, so the LCT
  boresight +Z_LCT = +Z_B points to nadir); desired rate ``omega_LN = [0, -n, 0]`` in L.
- Pointing law (paper Eq. 4):
  ``u_c = -k1 omega_e - k2 (A_e^T - A_e)^v + omega x I omega`` with ``A_e = A A_d^T`` and
  ``omega_e = omega - A_e omega_LN^L``. ``gain_form = 1`` (default) multiplies the two feedback
  terms by ``I``: with the literal N.m gains the Z-axis rate loop sampled at 1 Hz has the
  discrete pole ``1 - k1 T / I_z = -1.4`` and is unstable; scaled by ``I`` all three axes have
  the same well-damped loop (pole ``1 - k1 T = 0.92``, attitude ``wn = sqrt(2 k2) = 0.11 rad/s``).
- Detumbling (control_mode 2): B-dot ``m = -k_bdot dB_B/dt`` from two successive ADCS
  magnetometer samples, each axis saturated at the torquer limit; plus wheel rate damping
  ``u = -k I omega``.
- Wheels: the commanded body torque ``u`` is produced by the motor torques solving
  ``-W tau_m - omega x (W h_w) = u`` in the minimum-norm sense (``tau_m = -W^+ (u + omega x W h_w)``;
  detumbling leaves out the gyroscopic term, see ``wheel_torques``);
  the vector is scaled down to respect the per-wheel torque limit and each wheel's torque is
  then cut so that its momentum stays within ``+-h_max`` over the control period.
"""

from __future__ import annotations

import numpy as np

from lct_common.jit import njit


@njit
def wahba_svd(b_body, r_ref, weights, n):
    """Attitude matrix (inertial to body) from ``n`` unit vector pairs by the SVD method.

    Returns (A, ok); ``ok`` is False when fewer than two non-parallel vectors are given.
    """
    bm = np.zeros((3, 3))
    for i in range(n):
        for r in range(3):
            for c in range(3):
                bm[r, c] += weights[i] * b_body[i, r] * r_ref[i, c]
    u, s, vt = np.linalg.svd(bm)
    a = np.eye(3)
    if n < 2 or s[1] <= 1e-9 * s[0]:
        return a, False
    d = np.linalg.det(u) * np.linalg.det(vt)
    dm = np.eye(3)
    dm[2, 2] = d
    a = u @ dm @ vt
    return a, True


@njit
def vee_antisym(m):
    """(M^T - M)^v: the vector of the skew-symmetric matrix M^T - M (Eq. 4, 16)."""
    out = np.empty(3)
    out[0] = m[1, 2] - m[2, 1]
    out[1] = m[2, 0] - m[0, 2]
    out[2] = m[0, 1] - m[1, 0]
    return out


@njit
def pointing_law(a_bn, omega_b, a_ln, n_orbit, inertia, k1, k2, gain_form):
    """Commanded body torque u_c of Eq. 4, N.m, B frame."""
    a_e = a_bn @ a_ln.T
    w_d = np.empty(3)
    for r in range(3):
        w_d[r] = -n_orbit * a_e[r, 1]  # A_e [0, -n, 0]
    w_e = omega_b - w_d
    v = vee_antisym(a_e)
    fb = -k1 * w_e - k2 * v
    if gain_form == 1:
        fb = inertia @ fb
    iw = inertia @ omega_b
    gyro = np.empty(3)
    gyro[0] = omega_b[1] * iw[2] - omega_b[2] * iw[1]
    gyro[1] = omega_b[2] * iw[0] - omega_b[0] * iw[2]
    gyro[2] = omega_b[0] * iw[1] - omega_b[1] * iw[0]
    return fb + gyro


@njit
def wheel_torques(
    u_b, omega_b, h_w, w_axes, w_pinv, tau_max, h_max, period, tau_noise_normals, tau_noise, compensate
):
    """Motor torques (N.m, per wheel) producing the body torque ``u_b`` within the wheel limits.

    ``compensate``: also cancel the wheels' gyroscopic torque ``omega x W h_w`` (pointing mode).
    Detumbling does not: held for a whole control period while the body turns fast, that term
    is stale and feeds wheel torque noise back into the wheel momentum.
    """
    nw = w_axes.shape[1]
    hb = w_axes @ h_w
    rhs = np.empty(3)
    k = 1.0 if compensate else 0.0
    rhs[0] = u_b[0] + k * (omega_b[1] * hb[2] - omega_b[2] * hb[1])
    rhs[1] = u_b[1] + k * (omega_b[2] * hb[0] - omega_b[0] * hb[2])
    rhs[2] = u_b[2] + k * (omega_b[0] * hb[1] - omega_b[1] * hb[0])
    tau = -(w_pinv @ rhs)
    big = 0.0
    for i in range(nw):
        tau[i] += tau_noise * tau_noise_normals[i]
        big = max(big, abs(tau[i]))
    if big > tau_max:
        tau *= tau_max / big
    for i in range(nw):
        hi = (h_max - h_w[i]) / period
        lo = (-h_max - h_w[i]) / period
        if tau[i] > hi:
            tau[i] = hi
        if tau[i] < lo:
            tau[i] = lo
        if tau[i] > tau_max:
            tau[i] = tau_max
        if tau[i] < -tau_max:
            tau[i] = -tau_max
    return tau


@njit
def bdot_dipole(b_now, b_prev, period, k_bdot, m_max):
    """B-dot law: m = -k dB/dt (finite difference over one ADCS period), saturated per axis."""
    m = np.empty(3)
    for c in range(3):
        v = -k_bdot * (b_now[c] - b_prev[c]) / period
        if v > m_max:
            v = m_max
        elif v < -m_max:
            v = -m_max
        m[c] = v
    return m


@njit
def pointing_error(a_bn, a_d):
    """[alpha_x, alpha_y, alpha_z] of paper Eq. 16 from A_BN A_d^T (its antisymmetric part / 2)."""
    at = np.empty((3, 3))
    for r in range(3):
        for c in range(3):
            at[r, c] = a_bn[r, 0] * a_d[c, 0] + a_bn[r, 1] * a_d[c, 1] + a_bn[r, 2] * a_d[c, 2]
    out = np.empty(3)
    out[0] = 0.5 * (at[1, 2] - at[2, 1])
    out[1] = 0.5 * (at[2, 0] - at[0, 2])
    out[2] = 0.5 * (at[0, 1] - at[1, 0])
    return out
