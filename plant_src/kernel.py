"""The plant's step kernel: it schedules the physics of ``plant_src``'s modules on the tick grid.

:func:`advance` takes the samples due at the current tick when none has been taken yet (t = 0: the
first LCT sample, with the gyro filters in steady state, and the first ADCS cycle), then integrates
to ``t1`` on the fixed RK4 grid, takes the LCT sensor samples at every multiple of ``lct_ticks`` and
runs the ADCS at every multiple of ``adcs_ticks``, and finally writes the outputs at ``t1``. Time is
an integer count of microsecond ticks (docs/interface.md). The constants ``pr``, the state ``st`` and
the outputs ``out`` are one-element record arrays of ``plant_src.state``'s dtypes.
"""

from __future__ import annotations

import math

import numpy as np

from lct_common.attitude import R_LCT_B, attitude_matrix_into
from lct_common.jit import njit
from plant_src.adcs import adcs_cycle, pointing_error_into
from plant_src.dynamics import rk4_step, total_torque_t
from plant_src.environment import igrf_interp, in_eclipse, sun_position
from plant_src.orbit import lvlh_matrix_into, mat_vec3_into, orbit_rv
from plant_src.sensors import gyro_output, gyro_sample, gyro_steady_state, magn_sample
from plant_src.torques import gravity_gradient_t, magnetic_torque_t, srp_drag_torque

TICK = 1e-6
"""Seconds per tick."""


@njit
def environment_at(tick, s, pr, igrf):
    """Position, velocity, field, Sun and eclipse at ``tick`` into the state's cache (once per tick)."""
    if s.env_tick == tick:
        return
    t_s = tick * TICK
    orbit_rv(t_s, pr.semi_major_axis, pr.mean_motion, pr.arg_lat0, pr.pq, s.r_n, s.v_n)
    igrf_interp(igrf, pr.igrf_dt, t_s, s.b_n)
    sun = sun_position(pr.epoch_jd + t_s / 86400.0)
    for c in range(3):
        s.sun_n[c] = sun[c]
    s.eclipse = 1.0 if in_eclipse(s.r_n, sun) else 0.0
    s.tau_slow_ok = 0
    s.env_tick = tick


@njit
def slow_torques_at(s, pr, surfaces):
    """SRP + drag torque at the cached environment's tick and the current attitude (cached with it)."""
    if s.tau_slow_ok == 0:
        srp_drag_torque(s.x[:4], pr.p_sun, pr.rho, pr.drag_cd, pr.omega_earth, surfaces, s.r_n, s.v_n, s.sun_n,
                        s.eclipse != 0.0, s.a_bn, s.v1, s.v2, s.tau_slow)
        s.tau_slow_ok = 1


@njit
def lct_sample(s, pr, rnd_lct, first):
    """The LCT gyroscope and magnetometer samples at the cached environment's tick (paper Table 1, Eq. 5).

    The true rate and field go into the LCT frame through ``R_LCT_B``; ``first``: the first sample, of a
    gyro that has seen the initial rate forever (``gyro_steady_state``), else one step of its filters.
    """
    j = s.row_lct
    s.row_lct = j + 1
    w_l = s.v1
    mat_vec3_into(R_LCT_B, s.x[4:7], w_l)
    for c in range(3):
        w_l[c] += pr.gyro_bias_lct[c]
    if first:
        for c in range(3):
            s.noise_prev[c] = pr.gyro_noise_sigma * rnd_lct[j, c]
        gyro_steady_state(s.xg, w_l, s.noise_prev, pr.gyro_counts_per_rads)
        gyro_output(s.xg, pr.gyro_count_max, pr.gyro_counts_per_rads, s.omega_gyro)
    else:
        gyro_sample(s.xg, s.w_lct_prev, w_l, s.noise_prev, pr.gyro_phi, pr.gyro_g0, pr.gyro_g1, pr.gyro_gn,
                    pr.gyro_count_max, pr.gyro_counts_per_rads, s.omega_gyro)
        for c in range(3):
            s.noise_prev[c] = pr.gyro_noise_sigma * rnd_lct[j, c]
    for c in range(3):
        s.w_lct_prev[c] = w_l[c]
    attitude_matrix_into(s.x, s.a_bn)
    mat_vec3_into(s.a_bn, s.b_n, s.v2)
    mat_vec3_into(R_LCT_B, s.v2, s.v3)
    magn_sample(s.v3, rnd_lct[j, 3:6], pr.magn_sigma, pr.magn_resolution, pr.magn_range, s.b_magn)


@njit
def samples_at(tick, s, pr, igrf, rnd_lct, rnd_adcs, first):
    """The samples due at ``tick``: the LCT sensors' at multiples of ``lct_ticks``, the ADCS cycle at
    multiples of ``adcs_ticks``."""
    if tick % pr.lct_ticks == 0:
        environment_at(tick, s, pr, igrf)
        lct_sample(s, pr, rnd_lct, first)
    if tick % pr.adcs_ticks == 0:
        environment_at(tick, s, pr, igrf)
        j = s.row_adcs
        s.row_adcs = j + 1
        adcs_cycle(s, pr, rnd_adcs[j], pr.adcs_ticks * TICK)


@njit
def write_outputs(s, pr, surfaces, igrf, o):
    """All outputs at the state's tick into the output record ``o``."""
    environment_at(s.tick, s, pr, igrf)
    dist = pr.disturbances != 0
    a = s.a_bn
    tx = 0.0
    ty = 0.0
    tz = 0.0
    if dist:
        slow_torques_at(s, pr, surfaces)
        tx, ty, tz = s.tau_slow[0], s.tau_slow[1], s.tau_slow[2]
    attitude_matrix_into(s.x, a)
    if dist:
        rb = s.v1
        mat_vec3_into(a, s.r_n, rb)
        gx, gy, gz = gravity_gradient_t(rb[0], rb[1], rb[2], pr.inertia, pr.mu)
        tx += gx
        ty += gy
        tz += gz
    bb = s.v2
    mat_vec3_into(a, s.b_n, bb)
    if dist or pr.control_mode == 2:
        k = 1.0 if dist else 0.0
        mx = s.m_mtq[0] + k * pr.m_res[0]
        my = s.m_mtq[1] + k * pr.m_res[1]
        mz = s.m_mtq[2] + k * pr.m_res[2]
        ex, ey, ez = magnetic_torque_t(mx, my, mz, bb[0], bb[1], bb[2], 0.0, 0.0, 0.0)
        tx += ex
        ty += ey
        tz += ez
    x = s.x
    w_axes = pr.w_axes
    w0, w1, w2 = x[4], x[5], x[6]
    hx = hy = hz = 0.0
    ux = uy = uz = 0.0
    for c in range(4):
        hx += w_axes[0, c] * x[7 + c]
        hy += w_axes[1, c] * x[7 + c]
        hz += w_axes[2, c] * x[7 + c]
        ux += w_axes[0, c] * s.tau_wheels[c]
        uy += w_axes[1, c] * s.tau_wheels[c]
        uz += w_axes[2, c] * s.tau_wheels[c]
        o.q_true[c] = x[c]
        o.q_adcs[c] = s.q_adcs[c]
        o.q_det[c] = s.q_det[c]
        o.h_wheel[c] = x[7 + c]
        o.tau_wheel[c] = s.tau_wheels[c]
        o.wheel_speed[c] = x[7 + c] / pr.rw_inertia - (w_axes[0, c] * w0 + w_axes[1, c] * w1 + w_axes[2, c] * w2)
    if pr.torque_knowledge == 0:
        o.torque[0], o.torque[1], o.torque[2] = total_torque_t(tx, ty, tz, ux, uy, uz, w0, w1, w2, hx, hy, hz)
    elif pr.torque_knowledge == 1:
        # the actuators as commanded: torquer dipole x b_B, commanded wheel torques, their momentum
        cx = cy = cz = 0.0
        for c in range(4):
            cx += w_axes[0, c] * s.tau_wheels_cmd[c]
            cy += w_axes[1, c] * s.tau_wheels_cmd[c]
            cz += w_axes[2, c] * s.tau_wheels_cmd[c]
        mx, my, mz = magnetic_torque_t(s.m_mtq[0], s.m_mtq[1], s.m_mtq[2], bb[0], bb[1], bb[2], 0.0, 0.0, 0.0)
        o.torque[0], o.torque[1], o.torque[2] = total_torque_t(mx, my, mz, cx, cy, cz, w0, w1, w2, hx, hy, hz)
    else:
        for c in range(3):
            o.torque[c] = 0.0
    o.tau_ext[0] = tx
    o.tau_ext[1] = ty
    o.tau_ext[2] = tz
    # Eq. 16 with the desired attitude A_d = A_LN
    lvlh_matrix_into(s.r_n, s.v_n, s.a_ln)
    pointing_error_into(a, s.a_ln, o.eps_adcs)
    for c in range(3):
        o.omega_true[c] = x[4 + c]
        o.omega_adcs[c] = s.omega_adcs[c]
        o.omega_gyro[c] = s.omega_gyro[c]
        o.b_magn[c] = s.b_magn[c]
        o.b_ref[c] = s.b_n[c]
        o.omega_det[c] = s.omega_det[c]
        o.m_mtq[c] = s.m_mtq[c]
        o.r_N[c] = s.r_n[c]
    o.eclipse = s.eclipse
    o.adcs_vectors = s.n_vectors


@njit
def _nonfinite_sum(v):
    """``sum(v * 0)``: 0.0 if every value of the vector ``v`` is finite, else NaN."""
    chk = 0.0
    for i in range(v.size):
        chk += v[i] * 0.0
    return chk


@njit
def _finite(s, out):
    """0 if the outputs and the carried state are finite, else ``1 + k``: ``k`` the first non-finite output
    value, ``out.size`` for the state (one sum of ``v * 0``: 0 for finite values, NaN otherwise)."""
    chk = _nonfinite_sum(out) + _nonfinite_sum(s.x) + _nonfinite_sum(s.tau_wheels_cmd) + _nonfinite_sum(s.b_prev)
    chk += _nonfinite_sum(s.w_lct_prev) + _nonfinite_sum(s.noise_prev)
    for r in range(3):
        chk += _nonfinite_sum(s.xg[r])
    if chk == 0.0:
        return 0
    for i in range(out.size):
        if not math.isfinite(out[i]):
            return 1 + i
    return 1 + out.size


@njit
def advance(t1, st, pr, surfaces, igrf, rnd_lct, rnd_adcs, out, out_rec):
    """Advance the plant from its tick to tick ``t1`` and write the outputs at ``t1``; return 0.

    ``st``: the state (row 0) and room for its backup (row 1); ``pr``: the constants; ``out``: the output
    vector (float64), ``out_rec`` the same memory as an output record. A state that has taken no sample
    yet takes those of its tick first (t = 0), through the same code as every later sample. If an output
    at ``t1`` (or the state) would not be finite, the state and the outputs are put back as they were and
    ``1 + k`` is returned, ``k`` the first non-finite output value (``out.size``: the state).
    """
    st[1] = st[0]
    s = st[0]
    out_bk = st[1].out_backup
    for i in range(out.size):
        out_bk[i] = out[i]
    p = pr[0]
    x = s.x
    work = s.rk4
    inertia = p.inertia
    inertia_inv = p.inertia_inv
    w_axes = p.w_axes
    m_res = p.m_res
    t = s.tick
    if s.started == 0:
        samples_at(t, s, p, igrf, rnd_lct, rnd_adcs, True)
        s.started = 1
    sub = p.sub_ticks
    dist = p.disturbances != 0
    mu_gg = p.mu if dist else 0.0
    with_env = dist or p.control_mode == 2
    tau_slow = np.zeros(3)  # SRP + drag, held over a substep (zero without disturbances)
    m_dip = np.empty(3)
    while t < t1:
        t_next = (t // sub + 1) * sub
        if t_next > t1:
            t_next = t1
        environment_at(t, s, p, igrf)
        if dist:
            slow_torques_at(s, p, surfaces)
            for c in range(3):
                tau_slow[c] = s.tau_slow[c]
        for c in range(3):
            m_dip[c] = s.m_mtq[c] + (m_res[c] if dist else 0.0)
        rk4_step(x, (t_next - t) * TICK, inertia, inertia_inv, w_axes, s.tau_wheels, tau_slow, m_dip, s.r_n, s.b_n,
                 mu_gg, with_env, work)
        t = t_next
        s.tick = t
        samples_at(t, s, p, igrf, rnd_lct, rnd_adcs, False)
    write_outputs(s, p, surfaces, igrf, out_rec[0])
    bad = _finite(s, out)
    if bad:
        st[0] = st[1]
        for i in range(out.size):
            out[i] = out_bk[i]
    return bad
