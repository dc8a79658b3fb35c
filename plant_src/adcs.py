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

from lct_common.attitude import align_hemisphere, attitude_matrix, quat_from_matrix, quat_propagate
from lct_common.jit import njit
from plant_src.orbit import lvlh_matrix
from plant_src.sensors import adcs_observations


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
def pointing_error_into(a_bn, a_d, out):
    """[alpha_x, alpha_y, alpha_z] of paper Eq. 16 into ``out``: half the antisymmetric part of
    ``A_BN A_d^T``, ``alpha = 1/2 (A_e^T - A_e)^v`` with ``A_e = A_BN A_d^T`` (small angles, B frame)."""
    at12 = a_bn[1, 0] * a_d[2, 0] + a_bn[1, 1] * a_d[2, 1] + a_bn[1, 2] * a_d[2, 2]
    at21 = a_bn[2, 0] * a_d[1, 0] + a_bn[2, 1] * a_d[1, 1] + a_bn[2, 2] * a_d[1, 2]
    at20 = a_bn[2, 0] * a_d[0, 0] + a_bn[2, 1] * a_d[0, 1] + a_bn[2, 2] * a_d[0, 2]
    at02 = a_bn[0, 0] * a_d[2, 0] + a_bn[0, 1] * a_d[2, 1] + a_bn[0, 2] * a_d[2, 2]
    at01 = a_bn[0, 0] * a_d[1, 0] + a_bn[0, 1] * a_d[1, 1] + a_bn[0, 2] * a_d[1, 2]
    at10 = a_bn[1, 0] * a_d[0, 0] + a_bn[1, 1] * a_d[0, 1] + a_bn[1, 2] * a_d[0, 2]
    out[0] = 0.5 * (at12 - at21)
    out[1] = 0.5 * (at20 - at02)
    out[2] = 0.5 * (at01 - at10)


@njit
def pointing_error(a_bn, a_d):
    """:func:`pointing_error_into` as a new vector."""
    out = np.empty(3)
    pointing_error_into(a_bn, a_d, out)
    return out


@njit
def adcs_cycle(st, pr, rn, period):
    """One ADCS cycle of the plant state ``st`` (constants ``pr``, a ``plant_src.state`` record each) at the
    time of its cached environment: sensors (``plant_src.sensors.adcs_observations``), Wahba determination
    (propagated with the last determined rate when it fails), telemetry to the LCT, control commands
    (module docstring). ``rn``: the cycle's normal draws; ``period``: the ADCS period, s."""
    q = st.x[:4].copy()
    w = st.x[4:7].copy()
    a_true = attitude_matrix(q)
    r_n = st.r_n.copy()
    v_n = st.v_n.copy()
    bb = np.zeros((5, 3))
    rr = np.zeros((5, 3))
    ww = np.zeros(5)
    k, b_meas = adcs_observations(pr, a_true, w, r_n, st.b_n.copy(), st.sun_n.copy(), st.eclipse != 0.0, rn, bb,
                                  rr, ww)
    q_prev = st.q_det.copy()
    a_det, ok = wahba_svd(bb, rr, ww, k)
    st.n_vectors = k if ok else 0
    if ok:
        q_det = align_hemisphere(quat_from_matrix(a_det), q_prev)
    else:
        q_det = quat_propagate(q_prev, st.omega_det.copy(), period)
        a_det = attitude_matrix(q_det)
    w_det = np.empty(3)
    for c in range(4):
        st.q_det[c] = q_det[c]
    for c in range(3):
        w_det[c] = w[c] + pr.gyro_bias_adcs[c] + pr.adcs_gyro_sigma * rn[15 + c]
        st.omega_det[c] = w_det[c]
    # telemetry to the LCT
    q_tm, w_tm = (q, w) if pr.adcs_knowledge == 0 else (q_det, w_det)
    for c in range(4):
        st.q_adcs[c] = q_tm[c]
    for c in range(3):
        st.omega_adcs[c] = w_tm[c]
    st.adcs_count += 1
    # control
    mode = pr.control_mode
    if mode != 1 and mode != 2:
        for c in range(4):
            st.tau_wheels[c] = 0.0
            st.tau_wheels_cmd[c] = 0.0
        for c in range(3):
            st.m_mtq[c] = 0.0
        return
    h_w = st.x[7:].copy()
    w_axes = pr.w_axes.copy()
    w_pinv = pr.w_pinv.copy()
    inertia = pr.inertia.copy()
    if mode == 1:
        u = pointing_law(a_det, w_det, lvlh_matrix(r_n, v_n), pr.mean_motion, inertia, pr.k1, pr.k2, pr.gain_form)
        for c in range(3):
            st.m_mtq[c] = 0.0
    else:
        if st.have_b_prev != 0:
            m = bdot_dipole(b_meas, st.b_prev.copy(), period, pr.k_bdot, pr.mtq_m_max)
        else:
            m = np.zeros(3)
        st.have_b_prev = 1
        for c in range(3):
            st.b_prev[c] = b_meas[c]
            st.m_mtq[c] = m[c]
        u = -pr.k_rate_damp * (inertia @ w_det)
    # pointing also cancels the wheels' gyroscopic torque, detumbling does not (wheel_torques)
    tau = wheel_torques(u, w_det, h_w, w_axes, w_pinv, pr.rw_tau_max, pr.rw_h_max, period, rn[18:22],
                        pr.rw_tau_noise, mode == 1)
    for c in range(4):
        st.tau_wheels[c] = tau[c]
    if pr.torque_knowledge == 1:
        # the same law without the wheels' torque error: what the ADCS commanded
        tau_c = wheel_torques(u, w_det, h_w, w_axes, w_pinv, pr.rw_tau_max, pr.rw_h_max, period, rn[18:22], 0.0,
                              mode == 1)
        for c in range(4):
            st.tau_wheels_cmd[c] = tau_c[c]
