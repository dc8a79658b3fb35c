"""Sensor models: the LCT's gyroscope and magnetometer (paper Table 1, Eq. 5) and the ADCS's
vector sensors and gyro.

LCT gyroscope, IAM-20380 (paper, "LCT's Sensors"), per LCT axis:

    omega_LCT --[H1: wn = 2 pi 1000 rad/s, zeta = sqrt(2)/2]--> y1 (deg/s)
    u2 = 131 LSB/(deg/s) * (y1 + n_k),  n_k white, std = ND sqrt(1/T) (held over a sample, T = 5 ms)
    u2 --[H2: 177 Hz, zeta = sqrt(2)/2]--> y2 (counts) -> saturate +-2^15 -> round -> ZOH
    omega_gyro = counts / 131 (deg/s) in rad/s, LCT frame.

Both second-order filters, ``H(s) = wn^2 / (s^2 + 2 zeta wn s + wn^2)``, are in series and are
discretised exactly over one sample period T (matrix exponential of the 4-state cascade):
the true rate enters as a first-order hold (linear between the samples: the rigid body's rate is
smooth on 5 ms), the held noise as a zero-order hold. The sample at ``t_k`` is the output of
``H2`` at ``t_k`` — the noise drawn at ``t_k`` only shows from the next sample on, like the
paper's Simulink noise block followed by a continuous filter and a sampler.

LCT magnetometer, RM-3100: ``b_LCT = R_LCT<-B A(q) b_N`` (Eq. 5) + white noise (20 nT, Table 1),
quantised to the 26 nT step, saturated at +-800 uT, sampled at 200 Hz. The paper's additional
"discrete state-space block" is not specified further and is not modelled.

ADCS vector sensors (at the ADCS period, 1 Hz): each measured direction is the true body
direction plus isotropic Gaussian noise of ``sigma`` per axis, renormalised (a perpendicular
error of ``sigma`` per axis).
"""

from __future__ import annotations

import math

import numpy as np
from scipy.linalg import expm

from lct_common.jit import njit


def second_order(wn: float, zeta: float) -> tuple[np.ndarray, np.ndarray]:
    """(A, B) of ``H(s) = wn^2/(s^2 + 2 zeta wn s + wn^2)`` with state [y, dy/dt]."""
    return np.array([[0.0, 1.0], [-wn * wn, -2.0 * zeta * wn]]), np.array([0.0, wn * wn])


def gyro_discretisation(T, wn1, z1, wn2, z2, counts_per_rads):
    """Exact discretisation of the gyro cascade over one sample period ``T``.

    State ``x = [y1, dy1, y2, dy2]`` with y1 in rad/s and y2 in counts. Returns ``(Phi, G0, G1, Gn)``:
    ``x(T) = Phi x(0) + G0 u(0) + G1 (u(T) - u(0)) + Gn n`` for the rate input ``u`` linear over
    the interval and the noise ``n`` (rad/s) held constant.
    """
    a1, b1 = second_order(wn1, z1)
    a2, b2 = second_order(wn2, z2)
    a = np.zeros((4, 4))
    a[:2, :2] = a1
    a[2:, 2:] = a2
    a[2:, 0] = b2 * counts_per_rads  # u2 = k (y1 + n)
    b_u = np.zeros(4)
    b_u[:2] = b1
    b_n = np.zeros(4)
    b_n[2:] = b2 * counts_per_rads
    # Augmented exponential: d/dt [x, u, du, n] with du = (u(T)-u(0))/T constant (first-order hold)
    m = np.zeros((7, 7))
    m[:4, :4] = a * T
    m[:4, 4] = b_u * T
    m[:4, 6] = b_n * T
    m[4, 5] = 1.0  # u grows by du * T over the step (du scaled by T below)
    e = expm(m)
    phi = e[:4, :4]
    g0 = e[:4, 4]
    g1 = e[:4, 5]  # response to the ramp u(t) = (t/T) * (u(T)-u(0))
    gn = e[:4, 6]
    return phi, g0, g1, gn


@njit
def gyro_sample(xg, w_prev_l, w_now_l, noise_prev, phi, g0, g1, gn, count_max, counts_per_rads, out_l):
    """Advance the three gyro channels one sample and write the measured rate (rad/s, LCT) to ``out_l``.

    ``xg`` (3, 4) filter states; ``w_prev_l``/``w_now_l`` the true LCT-frame rate at the previous
    and the current sample; ``noise_prev`` the noise held since the previous sample.
    """
    for c in range(3):
        du = w_now_l[c] - w_prev_l[c]
        u0 = w_prev_l[c]
        nz = noise_prev[c]
        x0, x1, x2, x3 = xg[c, 0], xg[c, 1], xg[c, 2], xg[c, 3]
        for i in range(4):
            xg[c, i] = (
                g0[i] * u0
                + g1[i] * du
                + gn[i] * nz
                + phi[i, 0] * x0
                + phi[i, 1] * x1
                + phi[i, 2] * x2
                + phi[i, 3] * x3
            )
    gyro_output(xg, count_max, counts_per_rads, out_l)


@njit
def gyro_output(xg, count_max, counts_per_rads, out_l):
    """The measured rate (rad/s, LCT frame) of the three filter states ``xg``: ``y2`` saturated at
    ``[-count_max, count_max - 1]`` counts, rounded to a whole count, over ``counts_per_rads``."""
    for c in range(3):
        y = xg[c, 2]
        if y > count_max - 1.0:
            y = count_max - 1.0
        elif y < -count_max:
            y = -count_max
        out_l[c] = math.floor(y + 0.5) / counts_per_rads


@njit
def gyro_steady_state(xg, w_l, noise, counts_per_rads):
    """Filter states of a gyro that has seen the constant rate ``w_l`` (plus held ``noise``) forever."""
    for c in range(3):
        xg[c, 0] = w_l[c]
        xg[c, 1] = 0.0
        xg[c, 2] = counts_per_rads * (w_l[c] + noise[c])
        xg[c, 3] = 0.0


@njit
def magn_sample(b_lct_true, noise_std_normals, sigma, resolution, b_range, out):
    """RM-3100 measurement (T, LCT frame) of the true field ``b_lct_true``."""
    for c in range(3):
        v = b_lct_true[c] + sigma * noise_std_normals[c]
        v = math.floor(v / resolution + 0.5) * resolution
        if v > b_range:
            v = b_range
        elif v < -b_range:
            v = -b_range
        out[c] = v


@njit
def noisy_direction(v, sigma, normals):
    """Unit vector of ``v`` perturbed by isotropic noise ``sigma`` per axis (small-angle sensor error)."""
    n = math.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2])
    out = np.empty(3)
    for c in range(3):
        out[c] = v[c] / n + sigma * normals[c]
    m = math.sqrt(out[0] * out[0] + out[1] * out[1] + out[2] * out[2])
    for c in range(3):
        out[c] /= m
    return out


@njit
def _angle(u, v):
    """Angle between two vectors, rad."""
    nu = math.sqrt(u @ u)
    nv = math.sqrt(v @ v)
    c = (u @ v) / (nu * nv)
    return math.acos(min(1.0, max(-1.0, c)))


@njit
def adcs_observations(pr, a_true, w, r_n, b_n, sun_n, ecl, rn, bb, rr, ww):
    """The ADCS's vector observations at one cycle (module docstring): body directions ``bb``, reference
    directions ``rr`` (N frame), weights ``ww = 1/sigma^2`` in rows 0..k-1; returns ``(k, b_meas)``, the
    ADCS magnetometer's field (T, B frame, also the B-dot input).

    Sun sensor (off in eclipse); magnetometer; horizon sensor (nadir, field of view ``horizon_fov`` about
    +Z_B); star tracker along +Y_B (two stars ``star_sep`` off its boresight) when the rate is below
    ``star_rate_max`` and neither the Earth nor the Sun is within its exclusion angle. ``rn``: the cycle's
    normal draws (3 per sensor direction).
    """
    k = 0
    s_rel = sun_n - r_n
    s_unit = s_rel / math.sqrt(s_rel @ s_rel)
    if not ecl:
        bb[k] = noisy_direction(a_true @ s_unit, pr.sun_sigma, rn[0:3])
        rr[k] = s_unit
        ww[k] = 1.0 / pr.sun_sigma ** 2
        k += 1
    b_b = a_true @ b_n
    b_meas = np.empty(3)
    for c in range(3):
        b_meas[c] = b_b[c] + pr.adcs_mag_sigma * rn[3 + c]
    bnorm = math.sqrt(b_n @ b_n)
    bb[k] = b_meas / math.sqrt(b_meas @ b_meas)
    rr[k] = b_n / bnorm
    ww[k] = (bnorm / pr.adcs_mag_sigma) ** 2
    k += 1
    nadir_n = -r_n / math.sqrt(r_n @ r_n)
    nadir_b = a_true @ nadir_n
    if nadir_b[2] > math.cos(pr.horizon_fov):
        bb[k] = noisy_direction(nadir_b, pr.horizon_sigma, rn[6:9])
        rr[k] = nadir_n
        ww[k] = 1.0 / pr.horizon_sigma ** 2
        k += 1
    bore_n = a_true[1, :].copy()
    wn = math.sqrt(w @ w)
    ok_st = wn < pr.star_rate_max and _angle(bore_n, nadir_n) > pr.star_earth_excl
    if ok_st and not ecl and _angle(bore_n, s_unit) < pr.star_sun_excl:
        ok_st = False
    if ok_st:
        sd = math.sin(pr.star_sep)
        cd = math.cos(pr.star_sep)
        e1 = np.array([sd, cd, 0.0])
        e2 = np.array([0.0, cd, sd])
        bb[k] = noisy_direction(e1, pr.star_sigma, rn[9:12])
        rr[k] = a_true.T @ e1
        ww[k] = 1.0 / pr.star_sigma ** 2
        k += 1
        bb[k] = noisy_direction(e2, pr.star_sigma, rn[12:15])
        rr[k] = a_true.T @ e2
        ww[k] = 1.0 / pr.star_sigma ** 2
        k += 1
    return k, b_meas
