"""The plant's one numba kernel per communication step, over preallocated arrays.

:func:`advance` integrates from the current tick to ``t1`` on the fixed RK4 grid, takes the LCT
sensor samples at every multiple of ``lct_period``, runs the ADCS (sensors, Wahba, telemetry,
control) at every multiple of ``adcs_period`` and finally writes the outputs at ``t1``.
Time is an integer count of microsecond ticks (docs/interface.md). Index constants below lay out the packed
parameter (``pf``, ``pi``), state (``aux``, ``ist``) and output (``out``) arrays.
"""

from __future__ import annotations

import math

import numpy as np

from lct_common.attitude import (
    align_hemisphere,
    attitude_matrix,
    attitude_matrix_into,
    quat_from_matrix,
    quat_propagate,
)
from lct_common.jit import njit
from plant_src.adcs import bdot_dipole, pointing_law, wahba_svd, wheel_torques
from plant_src.dynamics import rk4_step
from plant_src.environment import igrf_interp, in_eclipse, sun_position
from plant_src.orbit import lvlh_matrix, orbit_rv
from plant_src.sensors import gyro_sample, magn_sample, noisy_direction
from plant_src.torques import drag_torque_add, srp_torque_add

TICK = 1e-6
"""Seconds per tick."""

# ---- float parameters pf -----------------------------------------------------------------------
(
    F_A,
    F_N,
    F_U0,
    F_MU,
    F_JD0,
    F_GMST0,
    F_WE,
    F_RHO,
    F_CD,
    F_PSUN,
    F_MMAX,
    F_KBDOT,
    F_K1,
    F_K2,
    F_KRD,
    F_TAUMAX,
    F_HMAX,
    F_TAUNOISE,
    F_SUNSIG,
    F_MAGASIG,
    F_HORSIG,
    F_HORFOV,
    F_STARSIG,
    F_STARSEP,
    F_STARRATE,
    F_STARSUN,
    F_STAREARTH,
    F_GYRASIG,
    F_MAGNSIG,
    F_MAGNRES,
    F_MAGNRANGE,
    F_GCNT,
    F_GMAX,
    F_GSIG,
    F_IGRFDT,
    F_JW,
) = range(36)
N_PF = 36
# ---- int parameters pi ---------------------------------------------------------------------------
I_MODE, I_GAINFORM, I_KNOW, I_DIST, I_LCT, I_ADCS, I_SUB, I_NSURF, I_TORQK = range(9)
N_PI = 9
# ---- int state ist -------------------------------------------------------------------------------
S_T, S_COUNT, S_RL, S_RA, S_BPREV = range(5)
N_IST = 5
# ---- float state aux -----------------------------------------------------------------------------
A_TAU = 0  # wheel motor torques (4)
A_MTQ = 4  # magnetorquer dipole (3)
A_QDET = 7  # determined attitude (4)
A_WDET = 11  # determined rate (3)
A_BPREV = 14  # previous ADCS magnetometer sample, B (3)
A_WLPREV = 17  # true LCT-frame rate at the previous LCT sample (3)
A_NPREV = 20  # gyro noise held since the previous LCT sample (3)
A_GYRO = 23  # gyro output (3)
A_MAGN = 26  # magnetometer output (3)
A_QADCS = 29  # telemetry attitude (4)
A_WADCS = 33  # telemetry rate (3)
A_NVEC = 36  # vector observations used by the last determination
A_TAUC = 37  # wheel motor torques as commanded, without their torque error (4; torque_knowledge 1)
N_AUX = 41
# ---- packed float state fs = [x (11) | aux | xg (3x4) | RK4 work (5x11)] -----------------------------
FS_X = 0
FS_AUX = 11
FS_XG = FS_AUX + N_AUX
FS_WORK = FS_XG + 12
FS_ENV = FS_WORK + 55
N_ENV = 18
FS_SCR = FS_ENV + N_ENV
N_SCR = 32
N_FS = FS_SCR + N_SCR
# env cache: [tick, r_n(3), v_n(3), b_n(3), sun_n(3), eclipse, tau_slow(3), tau valid]
E_TICK, E_R, E_V, E_B, E_SUN, E_ECL, E_TAU, E_TAUOK = 0, 1, 4, 7, 10, 13, 14, 17
# ---- packed constants fc ---------------------------------------------------------------------------
C_I, C_IINV, C_W, C_WPINV, C_PQ, C_MRES, C_PHI, C_G0, C_G1, C_GN, C_GBL, C_GBA, C_SURF = (
    0,
    9,
    18,
    30,
    42,
    48,
    51,
    67,
    71,
    75,
    79,
    82,
    85,
)
# ---- outputs out -----------------------------------------------------------------------------------
O_Q, O_W, O_QADCS, O_WADCS, O_GYRO, O_MAGN, O_BREF, O_TORQUE, O_EPS = 0, 4, 7, 11, 14, 17, 20, 23, 26
O_QDET, O_WDET, O_HW, O_TAUW, O_MTQ, O_RN, O_ECL, O_WSPD, O_TEXT, O_NVEC = (
    29,
    33,
    36,
    40,
    44,
    47,
    50,
    51,
    55,
    58,
)
N_OUT = 59
N_RND_LCT = 6
N_RND_ADCS = 22
N_SAVED = FS_WORK + N_ENV
"""Values of ``fs`` a step carries to the next one: ``x``, ``aux``, ``xg`` (``fs[:FS_WORK]``) and the
environment cache (``fs[FS_ENV:FS_SCR]``); the RK4 work and the scratch space are written before read."""
N_BACKUP = N_SAVED + N_IST + N_OUT
"""Length of the backup :func:`advance` keeps of ``fs``, ``ist`` and ``out`` behind the state in ``fs``,
whose full length is ``N_FS + N_BACKUP`` (ticks stay exact in float64 up to 2^53 us, 285 years)."""


@njit
def mv3_into(a, v, out):
    """out = a v for a 3x3 matrix (no allocation)."""
    v0, v1, v2 = v[0], v[1], v[2]
    for r in range(3):
        out[r] = a[r, 0] * v0 + a[r, 1] * v1 + a[r, 2] * v2


@njit
def mv3(a, v):
    """3x3 matrix times 3-vector without BLAS (numba's @ calls BLAS: slow for tiny sizes)."""
    out = np.empty(3)
    for r in range(3):
        out[r] = a[r, 0] * v[0] + a[r, 1] * v[1] + a[r, 2] * v[2]
    return out


@njit
def mv_n(a, v):
    """(3, n) matrix times n-vector without BLAS."""
    out = np.zeros(3)
    for c in range(a.shape[1]):
        for r in range(3):
            out[r] += a[r, c] * v[c]
    return out


@njit
def mm3t(a, b):
    """a @ b.T for 3x3 matrices without BLAS."""
    out = np.empty((3, 3))
    for r in range(3):
        for c in range(3):
            out[r, c] = a[r, 0] * b[c, 0] + a[r, 1] * b[c, 1] + a[r, 2] * b[c, 2]
    return out


@njit
def _env(t_s, pf, pq, igrf, r_n, v_n, b_n):
    orbit_rv(t_s, pf[F_A], pf[F_N], pf[F_U0], pq, r_n, v_n)
    igrf_interp(igrf, pf[F_IGRFDT], t_s, b_n)
    return sun_position(pf[F_JD0] + t_s / 86400.0)


@njit
def _env_cached(tick, env, pf, pq, igrf):
    """Environment at ``tick`` into the cache ``env`` (computed once per tick)."""
    if env[E_TICK] == tick:
        return
    t_s = tick * TICK
    r_n = env[E_R : E_R + 3]
    v_n = env[E_V : E_V + 3]
    b_n = env[E_B : E_B + 3]
    sun = _env(t_s, pf, pq, igrf, r_n, v_n, b_n)
    for c in range(3):
        env[E_SUN + c] = sun[c]
    env[E_ECL] = 1.0 if in_eclipse(r_n, sun) else 0.0
    env[E_TAUOK] = 0.0
    env[E_TICK] = tick


@njit
def _tau_cached(tick, env, x, pf, pq, surfaces, scr):
    """SRP + drag torque at ``tick`` for the state ``x`` of that tick (cached with the environment)."""
    if env[E_TAUOK] == 0.0:
        _slow_torques(
            x,
            pf,
            surfaces,
            env[E_R : E_R + 3],
            env[E_V : E_V + 3],
            env[E_SUN : E_SUN + 3],
            env[E_ECL] != 0.0,
            env[E_TAU : E_TAU + 3],
            scr,
        )
        env[E_TAUOK] = 1.0


@njit
def _slow_torques(x, pf, surfaces, r_n, v_n, sun_n, eclipse, out, scr):
    """SRP + drag torque (B frame) at the state ``x`` into ``out`` (``scr``: scratch, no allocation)."""
    a = scr[0:9].reshape((3, 3))
    attitude_matrix_into(x, a)
    tmp = scr[18:21]
    vb = scr[21:24]
    dsx = sun_n[0] - r_n[0]
    dsy = sun_n[1] - r_n[1]
    dsz = sun_n[2] - r_n[2]
    d = math.sqrt(dsx * dsx + dsy * dsy + dsz * dsz)
    tmp[0] = dsx / d
    tmp[1] = dsy / d
    tmp[2] = dsz / d
    mv3_into(a, tmp, vb)  # Sun direction, B
    p = 0.0 if eclipse else pf[F_PSUN] * (1.495978707e11 / d) ** 2
    out[0] = 0.0
    out[1] = 0.0
    out[2] = 0.0
    srp_torque_add(vb, p, surfaces, out)
    we = pf[F_WE]
    tmp[0] = v_n[0] + we * r_n[1]  # velocity relative to the co-rotating atmosphere
    tmp[1] = v_n[1] - we * r_n[0]
    tmp[2] = v_n[2]
    mv3_into(a, tmp, vb)
    drag_torque_add(vb, pf[F_RHO], pf[F_CD], surfaces, out)


@njit
def _restore(fs, ist, out, bk):
    """``fs`` (what a step carries on), ``ist`` and ``out`` back from the backup :func:`advance` wrote."""
    for i in range(FS_WORK):
        fs[i] = bk[i]
    for i in range(N_ENV):
        fs[FS_ENV + i] = bk[FS_WORK + i]
    for i in range(N_IST):
        ist[i] = np.int64(bk[N_SAVED + i])
    for i in range(N_OUT):
        out[i] = bk[N_SAVED + N_IST + i]


@njit
def advance(t1, fs, fc, pf, pi, ist, igrf, rnd_lct, rnd_adcs, out):
    """Advance the plant from tick ``ist[S_T]`` to tick ``t1`` and write the outputs at ``t1``; return 0.

    ``fs``: packed float state (FS_*), then room for the backup (:data:`N_BACKUP`); ``fc``: packed
    constants (C_*), ``pf``/``pi``: parameters. If an output at ``t1`` (or the state) would not be
    finite, ``fs``, ``ist`` and ``out`` are put back as they were (:func:`_restore`) and ``1 + k`` is
    returned, ``k`` the first non-finite output slot (``N_OUT``: the state). The backup is written
    here, not by a call: a call that passes the arrays costs more than the copy.
    """
    bk = fs[N_FS:]
    for i in range(FS_WORK):
        bk[i] = fs[i]
    for i in range(N_ENV):
        bk[FS_WORK + i] = fs[FS_ENV + i]
    for i in range(N_IST):
        bk[N_SAVED + i] = ist[i]
    for i in range(N_OUT):
        bk[N_SAVED + N_IST + i] = out[i]
    x = fs[FS_X : FS_X + 11]
    aux = fs[FS_AUX : FS_AUX + N_AUX]
    xg = fs[FS_XG : FS_XG + 12].reshape((3, 4))
    work = fs[FS_WORK : FS_WORK + 55].reshape((5, 11))
    inertia = fc[C_I : C_I + 9].reshape((3, 3))
    inertia_inv = fc[C_IINV : C_IINV + 9].reshape((3, 3))
    w_axes = fc[C_W : C_W + 12].reshape((3, 4))
    w_pinv = fc[C_WPINV : C_WPINV + 12].reshape((4, 3))
    pq = fc[C_PQ : C_PQ + 6].reshape((2, 3))
    m_res = fc[C_MRES : C_MRES + 3]
    phi = fc[C_PHI : C_PHI + 16].reshape((4, 4))
    g0 = fc[C_G0 : C_G0 + 4]
    g1 = fc[C_G1 : C_G1 + 4]
    gn = fc[C_GN : C_GN + 4]
    gyro_bias_l = fc[C_GBL : C_GBL + 3]
    gyro_bias_adcs = fc[C_GBA : C_GBA + 3]
    surfaces = fc[C_SURF : C_SURF + 9 * pi[I_NSURF]].reshape((pi[I_NSURF], 9))
    t = ist[S_T]
    sub = pi[I_SUB]
    lct = pi[I_LCT]
    adcs = pi[I_ADCS]
    dist = pi[I_DIST] != 0
    mode = pi[I_MODE]
    mu_gg = pf[F_MU] if dist else 0.0
    with_env = dist or mode == 2
    env = fs[FS_ENV : FS_ENV + N_ENV]
    scr = fs[FS_SCR : FS_SCR + N_SCR]
    zero3 = np.zeros(3)
    m_dip = np.empty(3)
    while t < t1:
        t_next = (t // sub + 1) * sub
        if t_next > t1:
            t_next = t1
        _env_cached(t, env, pf, pq, igrf)
        if dist:
            _tau_cached(t, env, x, pf, pq, surfaces, scr)
            tau_slow = env[E_TAU : E_TAU + 3]
        else:
            tau_slow = zero3
        for c in range(3):
            m_dip[c] = aux[A_MTQ + c] + (m_res[c] if dist else 0.0)
        rk4_step(
            x,
            (t_next - t) * TICK,
            inertia,
            inertia_inv,
            w_axes,
            aux[A_TAU : A_TAU + 4],
            tau_slow,
            m_dip,
            env[E_R : E_R + 3],
            env[E_B : E_B + 3],
            mu_gg,
            with_env,
            work,
        )
        t = t_next
        if t % lct == 0:
            _env_cached(t, env, pf, pq, igrf)
            do_lct(
                x,
                t * TICK,
                pf,
                pq,
                igrf,
                phi,
                g0,
                g1,
                gn,
                gyro_bias_l,
                aux,
                xg,
                ist,
                rnd_lct,
                env[E_B : E_B + 3],
                scr,
            )
        if t % adcs == 0:
            do_adcs(
                x, t * TICK, pf, pi, inertia, w_axes, w_pinv, pq, igrf, gyro_bias_adcs, aux, ist, rnd_adcs
            )
    ist[S_T] = t
    write_outputs(x, t, pf, pi, inertia, w_axes, pq, surfaces, m_res, igrf, aux, out, env, scr)
    # finite outputs and state: v * 0 is 0 for a finite v, NaN otherwise (one sum, no branches)
    chk = 0.0
    for i in range(N_OUT):
        chk += out[i] * 0.0
    for i in range(FS_WORK):
        chk += fs[i] * 0.0
    if chk == 0.0:
        return 0
    k = N_OUT
    for i in range(N_OUT):
        if not math.isfinite(out[i]):
            k = i
            break
    _restore(fs, ist, out, bk)
    return 1 + k


@njit
def do_lct(x, t_s, pf, pq, igrf, phi, g0, g1, gn, gyro_bias_l, aux, xg, ist, rnd_lct, b_n, scr):
    """LCT gyroscope and magnetometer samples at ``t_s`` (paper Table 1, Eq. 5); no allocation."""
    j = ist[S_RL]
    ist[S_RL] = j + 1
    w_l = scr[24:27]
    w_l[0] = -x[4] + gyro_bias_l[0]  # R_LCT<-B = diag(-1, -1, 1)
    w_l[1] = -x[5] + gyro_bias_l[1]
    w_l[2] = x[6] + gyro_bias_l[2]
    gyro_sample(
        xg,
        aux[A_WLPREV : A_WLPREV + 3],
        w_l,
        aux[A_NPREV : A_NPREV + 3],
        phi,
        g0,
        g1,
        gn,
        pf[F_GMAX],
        pf[F_GCNT],
        aux[A_GYRO : A_GYRO + 3],
    )
    for c in range(3):
        aux[A_WLPREV + c] = w_l[c]
        aux[A_NPREV + c] = pf[F_GSIG] * rnd_lct[j, c]
    a = scr[0:9].reshape((3, 3))
    attitude_matrix_into(x, a)
    b_l = scr[27:30]
    mv3_into(a, b_n, b_l)
    b_l[0] = -b_l[0]
    b_l[1] = -b_l[1]
    magn_sample(b_l, rnd_lct[j, 3:6], pf[F_MAGNSIG], pf[F_MAGNRES], pf[F_MAGNRANGE], aux[A_MAGN : A_MAGN + 3])


@njit
def _angle(u, v):
    nu = math.sqrt(u @ u)
    nv = math.sqrt(v @ v)
    c = (u @ v) / (nu * nv)
    return math.acos(min(1.0, max(-1.0, c)))


@njit
def do_adcs(x, t_s, pf, pi, inertia, w_axes, w_pinv, pq, igrf, gyro_bias_adcs, aux, ist, rnd_adcs):
    """One ADCS cycle at ``t_s``: sensors, Wahba determination, telemetry, control commands."""
    j = ist[S_RA]
    ist[S_RA] = j + 1
    rn = rnd_adcs[j]
    q = x[:4].copy()
    w = x[4:7].copy()
    a_true = attitude_matrix(q)
    r_n = np.empty(3)
    v_n = np.empty(3)
    b_n = np.empty(3)
    sun_n = _env(t_s, pf, pq, igrf, r_n, v_n, b_n)
    ecl = in_eclipse(r_n, sun_n)
    bb = np.zeros((5, 3))
    rr = np.zeros((5, 3))
    ww = np.zeros(5)
    k = 0
    # sun sensor (off in eclipse)
    s_rel = sun_n - r_n
    s_unit = s_rel / math.sqrt(s_rel @ s_rel)
    if not ecl:
        bb[k] = noisy_direction(a_true @ s_unit, pf[F_SUNSIG], rn[0:3])
        rr[k] = s_unit
        ww[k] = 1.0 / pf[F_SUNSIG] ** 2
        k += 1
    # ADCS magnetometer (also the B-dot input)
    b_b = a_true @ b_n
    b_meas = np.empty(3)
    for c in range(3):
        b_meas[c] = b_b[c] + pf[F_MAGASIG] * rn[3 + c]
    bnorm = math.sqrt(b_n @ b_n)
    bb[k] = b_meas / math.sqrt(b_meas @ b_meas)
    rr[k] = b_n / bnorm
    ww[k] = (bnorm / pf[F_MAGASIG]) ** 2
    k += 1
    # horizon sensor: nadir direction, field of view about +Z_B
    nadir_n = -r_n / math.sqrt(r_n @ r_n)
    nadir_b = a_true @ nadir_n
    if nadir_b[2] > math.cos(pf[F_HORFOV]):
        bb[k] = noisy_direction(nadir_b, pf[F_HORSIG], rn[6:9])
        rr[k] = nadir_n
        ww[k] = 1.0 / pf[F_HORSIG] ** 2
        k += 1
    # star tracker along +Y_B: two star directions in its field, when not blinded and not too fast
    bore_n = a_true[1, :].copy()
    wn = math.sqrt(w @ w)
    ok_st = wn < pf[F_STARRATE] and _angle(bore_n, nadir_n) > pf[F_STAREARTH]
    if ok_st and not ecl and _angle(bore_n, s_unit) < pf[F_STARSUN]:
        ok_st = False
    if ok_st:
        sd = math.sin(pf[F_STARSEP])
        cd = math.cos(pf[F_STARSEP])
        e1 = np.array([sd, cd, 0.0])
        e2 = np.array([0.0, cd, sd])
        bb[k] = noisy_direction(e1, pf[F_STARSIG], rn[9:12])
        rr[k] = a_true.T @ e1
        ww[k] = 1.0 / pf[F_STARSIG] ** 2
        k += 1
        bb[k] = noisy_direction(e2, pf[F_STARSIG], rn[12:15])
        rr[k] = a_true.T @ e2
        ww[k] = 1.0 / pf[F_STARSIG] ** 2
        k += 1
    period = pi[I_ADCS] * TICK
    q_prev = aux[A_QDET : A_QDET + 4].copy()
    a_det, ok = wahba_svd(bb, rr, ww, k)
    aux[A_NVEC] = k if ok else 0
    if ok:
        q_det = align_hemisphere(quat_from_matrix(a_det), q_prev)
    else:
        q_det = quat_propagate(q_prev, aux[A_WDET : A_WDET + 3].copy(), period)
        a_det = attitude_matrix(q_det)
    for c in range(4):
        aux[A_QDET + c] = q_det[c]
    w_det = np.empty(3)
    for c in range(3):
        w_det[c] = w[c] + gyro_bias_adcs[c] + pf[F_GYRASIG] * rn[15 + c]
        aux[A_WDET + c] = w_det[c]
    # telemetry to the LCT
    if pi[I_KNOW] == 0:
        for c in range(4):
            aux[A_QADCS + c] = q[c]
        for c in range(3):
            aux[A_WADCS + c] = w[c]
    else:
        for c in range(4):
            aux[A_QADCS + c] = q_det[c]
        for c in range(3):
            aux[A_WADCS + c] = w_det[c]
    ist[S_COUNT] += 1
    # control
    mode = pi[I_MODE]
    h_w = x[7:11].copy()
    if mode == 1 or mode == 2:
        if mode == 1:
            a_ln = lvlh_matrix(r_n, v_n)
            u = pointing_law(a_det, w_det, a_ln, pf[F_N], inertia, pf[F_K1], pf[F_K2], pi[I_GAINFORM])
            for c in range(3):
                aux[A_MTQ + c] = 0.0
        else:
            if ist[S_BPREV] != 0:
                m = bdot_dipole(b_meas, aux[A_BPREV : A_BPREV + 3], period, pf[F_KBDOT], pf[F_MMAX])
            else:
                m = np.zeros(3)
            ist[S_BPREV] = 1
            for c in range(3):
                aux[A_BPREV + c] = b_meas[c]
                aux[A_MTQ + c] = m[c]
            u = -pf[F_KRD] * (inertia @ w_det)
        # pointing also cancels the wheels' gyroscopic torque, detumbling does not (wheel_torques)
        tau = wheel_torques(
            u,
            w_det,
            h_w,
            w_axes,
            w_pinv,
            pf[F_TAUMAX],
            pf[F_HMAX],
            period,
            rn[18:22],
            pf[F_TAUNOISE],
            mode == 1,
        )
        for c in range(4):
            aux[A_TAU + c] = tau[c]
        if pi[I_TORQK] == 1:
            # the same law without the wheels' torque error: what the ADCS commanded
            tau_c = wheel_torques(u, w_det, h_w, w_axes, w_pinv, pf[F_TAUMAX], pf[F_HMAX], period, rn[18:22], 0.0,
                                  mode == 1)
            for c in range(4):
                aux[A_TAUC + c] = tau_c[c]
    else:
        for c in range(4):
            aux[A_TAU + c] = 0.0
            aux[A_TAUC + c] = 0.0
        for c in range(3):
            aux[A_MTQ + c] = 0.0


@njit
def write_outputs(x, tick, pf, pi, inertia, w_axes, pq, surfaces, m_res, igrf, aux, out, env, scr):
    """All outputs at ``tick`` (state ``x`` at that time); ``env``: environment cache, ``scr``: scratch."""
    _env_cached(tick, env, pf, pq, igrf)
    r_n = env[E_R : E_R + 3]
    v_n = env[E_V : E_V + 3]
    b_n = env[E_B : E_B + 3]
    ecl = env[E_ECL] != 0.0
    dist = pi[I_DIST] != 0
    a = scr[0:9].reshape((3, 3))
    attitude_matrix_into(x, a)
    tx = 0.0
    ty = 0.0
    tz = 0.0
    if dist:
        _tau_cached(tick, env, x, pf, pq, surfaces, scr)
        tx, ty, tz = env[E_TAU], env[E_TAU + 1], env[E_TAU + 2]
        # gravity gradient 3 mu / |r|^5 r_B x (I r_B)
        rb = scr[18:21]
        mv3_into(a, r_n, rb)
        ir = scr[21:24]
        mv3_into(inertia, rb, ir)
        rn2 = rb[0] * rb[0] + rb[1] * rb[1] + rb[2] * rb[2]
        c = 3.0 * pf[F_MU] / (rn2 * rn2 * math.sqrt(rn2))
        tx += c * (rb[1] * ir[2] - rb[2] * ir[1])
        ty += c * (rb[2] * ir[0] - rb[0] * ir[2])
        tz += c * (rb[0] * ir[1] - rb[1] * ir[0])
    if dist or pi[I_MODE] == 2:
        bb = scr[18:21]
        mv3_into(a, b_n, bb)
        k = 1.0 if dist else 0.0
        mx = aux[A_MTQ] + k * m_res[0]
        my = aux[A_MTQ + 1] + k * m_res[1]
        mz = aux[A_MTQ + 2] + k * m_res[2]
        tx += my * bb[2] - mz * bb[1]
        ty += mz * bb[0] - mx * bb[2]
        tz += mx * bb[1] - my * bb[0]
    w0, w1, w2 = x[4], x[5], x[6]
    hx = hy = hz = 0.0
    ux = uy = uz = 0.0
    for c in range(4):
        hx += w_axes[0, c] * x[7 + c]
        hy += w_axes[1, c] * x[7 + c]
        hz += w_axes[2, c] * x[7 + c]
        ux += w_axes[0, c] * aux[A_TAU + c]
        uy += w_axes[1, c] * aux[A_TAU + c]
        uz += w_axes[2, c] * aux[A_TAU + c]
        out[O_Q + c] = x[c]
        out[O_QADCS + c] = aux[A_QADCS + c]
        out[O_QDET + c] = aux[A_QDET + c]
        out[O_HW + c] = x[7 + c]
        out[O_TAUW + c] = aux[A_TAU + c]
        out[O_WSPD + c] = x[7 + c] / pf[F_JW] - (w_axes[0, c] * w0 + w_axes[1, c] * w1 + w_axes[2, c] * w2)
    # M = tau_ext - W tau_m - omega x (W h_w)  (Eq. 14 with wheels)
    if pi[I_TORQK] == 0:
        out[O_TORQUE + 0] = tx - ux - (w1 * hz - w2 * hy)
        out[O_TORQUE + 1] = ty - uy - (w2 * hx - w0 * hz)
        out[O_TORQUE + 2] = tz - uz - (w0 * hy - w1 * hx)
    elif pi[I_TORQK] == 1:
        # the actuators as commanded: torquer dipole x b_B, commanded wheel torques, their momentum
        bc = scr[24:27]
        mv3_into(a, b_n, bc)
        mx, my, mz = aux[A_MTQ], aux[A_MTQ + 1], aux[A_MTQ + 2]
        cx = cy = cz = 0.0
        for c in range(4):
            cx += w_axes[0, c] * aux[A_TAUC + c]
            cy += w_axes[1, c] * aux[A_TAUC + c]
            cz += w_axes[2, c] * aux[A_TAUC + c]
        out[O_TORQUE + 0] = (my * bc[2] - mz * bc[1]) - cx - (w1 * hz - w2 * hy)
        out[O_TORQUE + 1] = (mz * bc[0] - mx * bc[2]) - cy - (w2 * hx - w0 * hz)
        out[O_TORQUE + 2] = (mx * bc[1] - my * bc[0]) - cz - (w0 * hy - w1 * hx)
    else:
        for c in range(3):
            out[O_TORQUE + c] = 0.0
    out[O_TEXT] = tx
    out[O_TEXT + 1] = ty
    out[O_TEXT + 2] = tz
    # Eq. 16 from A_BN A_d^T, A_d = A_LN (rows x_L, y_L, z_L)
    rn = math.sqrt(r_n[0] ** 2 + r_n[1] ** 2 + r_n[2] ** 2)
    zl0, zl1, zl2 = -r_n[0] / rn, -r_n[1] / rn, -r_n[2] / rn
    h0 = r_n[1] * v_n[2] - r_n[2] * v_n[1]
    h1 = r_n[2] * v_n[0] - r_n[0] * v_n[2]
    h2 = r_n[0] * v_n[1] - r_n[1] * v_n[0]
    hn = math.sqrt(h0 * h0 + h1 * h1 + h2 * h2)
    yl0, yl1, yl2 = -h0 / hn, -h1 / hn, -h2 / hn
    xl0 = yl1 * zl2 - yl2 * zl1
    xl1 = yl2 * zl0 - yl0 * zl2
    xl2 = yl0 * zl1 - yl1 * zl0
    # at[r, c] = a[r, :] . d[c, :] with d rows x_L, y_L, z_L
    at12 = a[1, 0] * zl0 + a[1, 1] * zl1 + a[1, 2] * zl2
    at21 = a[2, 0] * yl0 + a[2, 1] * yl1 + a[2, 2] * yl2
    at20 = a[2, 0] * xl0 + a[2, 1] * xl1 + a[2, 2] * xl2
    at02 = a[0, 0] * zl0 + a[0, 1] * zl1 + a[0, 2] * zl2
    at01 = a[0, 0] * yl0 + a[0, 1] * yl1 + a[0, 2] * yl2
    at10 = a[1, 0] * xl0 + a[1, 1] * xl1 + a[1, 2] * xl2
    out[O_EPS] = 0.5 * (at12 - at21)
    out[O_EPS + 1] = 0.5 * (at20 - at02)
    out[O_EPS + 2] = 0.5 * (at01 - at10)
    for c in range(3):
        out[O_W + c] = x[4 + c]
        out[O_WADCS + c] = aux[A_WADCS + c]
        out[O_GYRO + c] = aux[A_GYRO + c]
        out[O_MAGN + c] = aux[A_MAGN + c]
        out[O_BREF + c] = b_n[c]
        out[O_WDET + c] = aux[A_WDET + c]
        out[O_MTQ + c] = aux[A_MTQ + c]
        out[O_RN + c] = r_n[c]
    out[O_ECL] = 1.0 if ecl else 0.0
    out[O_NVEC] = aux[A_NVEC]
