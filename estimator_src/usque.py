"""USQUE: the UnScented QUaternion Estimator of Crassidis & Markley (2003), as the paper uses it
(Eq. 8-12, 17-20), with the 1 Hz reset to the ADCS attitude.

State and frames
----------------
``x = [dp; beta]`` (stored in this order; Eq. 10 writes ``[beta; dp]``, same values): ``dp`` the
local attitude error as generalised Rodrigues parameters (Eq. 8-9, a = 1, f = 4) relative to a
reference attitude ``q_ref`` (body axes), ``beta`` the gyro bias in the **LCT** frame (rad/s, as
the ICD's ``bias_hat``). Gyro model Eq. 11: ``omega_gyro = R_LCT<-B omega_B + beta + eta_v``,
``beta_dot = eta_u``; the filter propagates with ``omega_B = R_LCT<-B (omega_gyro - beta)``.
Measurement Eq. 12: ``y = A(q) b_ref + v``, with ``y = R_LCT<-B b_magn`` (body), ``R = sigma_magn^2 I``
(T^2; Eq. 20).

One step from ``t`` to ``t + h`` (inputs sampled at ``t``; ``shared/NOTES.md``, USQUE step by step)
-----------------------------------------------------------------------------------------------
1. Measurement update at ``t`` with the sigma points propagated in the previous step (no redraw);
   after a reset or at the first step, sigma points are drawn from ``(x, P)`` instead:
   ``y_i = A(q_i) b_ref``, ``y_bar = sum W_i y_i``, ``Pyy = sum W_i (y_i - y_bar)(.)^T + R``,
   ``Pxy = sum W_i (chi_i - x)(y_i - y_bar)^T``, ``K = Pxy Pyy^-1``, ``x += K (y - y_bar)``,
   ``P -= K Pyy K^T``.
2. Fold: ``q_hat = dq(dp) (x) q_ref`` (Eq. 9), normalised; ``dp_norm = |dp|`` (Eq. 24); ``dp := 0``.
3. Sigma points ``chi_0 = x``, ``chi_i, chi_{i+6} = x +- col_i(L)``, ``L = chol_lower(7 (P + Qbar))``
   (n = 6, lambda = 1); ``q_i = dq(dp_i) (x) q_hat``.
4. Each propagated with its own bias: ``q_i- = Omega_bar(R (omega_gyro - beta_i)) q_i`` (exact
   for the held sample); local errors relative to the propagated centre
   ``dq_i = q_i- (x) (q_0-)^-1`` with the sign of ``dq_i`` flipped when ``dq4 < 0``,
   ``dp_i = 4 drho_i / (1 + dq4_i)``; biases carried unchanged.
5. ``x = sum W_i chi_i`` (``W_0 = 1/7``, ``W_i = 1/14``), ``P = sum W_i (chi_i - x)(.)^T + Qbar``,
   ``q_ref = q_0-``; the output ``q_hat`` at ``t + h`` is ``dq(x_dp) (x) q_ref``.
``Qbar = h/2 blkdiag((sigma_v^2 - sigma_u^2 h^2 / 6) I3, sigma_u^2 I3)`` (Eq. 19), added at step 3
and again at step 5, which is why it carries ``h/2``.

Reset at an ADCS update (``reset=True``)
-----------------------------------------
``q_ref := q_adcs``, ``dp := 0``; the attitude block of ``P`` is set to ``sigma_reset_att^2 I``
(the update's own uncertainty) and the attitude-bias cross terms are zeroed; the bias and its
covariance are kept. Keeping the old attitude block would make the filter believe it is still
uncertain by its old amount (about the field direction, which the magnetometer cannot see) and
let magnetometer noise move an attitude that is in fact known: worse than plain propagation
(``shared/NOTES.md``). The bias is what the filter has learnt across updates; the ADCS does not
know it.

Robustness: ``P`` is symmetrised after every update; if a Cholesky factorisation fails, ``P`` is
replaced by its symmetric part with eigenvalues clipped at 1e-12 of the largest (see
``unscented.repair_spd``), the factorisation is retried, and the event is counted
(``n_repairs``) and logged. Quaternions are renormalised at every fold and propagation.
"""

from __future__ import annotations

import logging
import math

import numpy as np

from estimator_src.base import EstimatorCore
from estimator_src.tuning import CONSISTENT, DYNAMIC, UsqueTuning, usque_tuning
from estimator_src.unscented import LAMBDA, chol_lower, chol_solve_right, repair_spd, symmetrize
from lct_common.attitude import dp_to_dq, dq_to_dp, quat_from_rotvec, quat_inv, quat_mult, rotate
from lct_common.jit import njit

log = logging.getLogger(__name__)

A_GRP, F_GRP = 1.0, 4.0  # Eq. 8: a = 1, f = 2 (a + 1)
N = 6
N_SIGMA = 2 * N + 1

# indices into the scalar work vector ``s``
S_HAVE_SIGMA, S_DP_NORM, S_REPAIRS, S_SKIPPED = 0, 1, 2, 3


@njit
def _weights():
    w = np.full(N_SIGMA, 0.5 / (N + LAMBDA))
    w[0] = LAMBDA / (N + LAMBDA)
    return w


@njit
def _unit(q):
    n = math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
    for i in range(4):
        q[i] /= n
    return q


@njit
def _factor(p, scale, l_out, tmp):
    """``l_out = chol_lower(scale p)``, repairing ``p`` once if needed. Returns 1 if repaired."""
    for i in range(p.shape[0]):
        for j in range(p.shape[0]):
            tmp[i, j] = scale * p[i, j]
    if chol_lower(tmp, l_out):
        return 0
    repair_spd(p)
    for i in range(p.shape[0]):
        for j in range(p.shape[0]):
            tmp[i, j] = scale * p[i, j]
    if not chol_lower(tmp, l_out):
        raise ValueError("covariance not positive definite after repair")
    return 1


@njit
def _draw(x, p, q_center, chi, qs, l_buf, tmp):
    """Sigma points of (x, p) about ``q_center``: ``chi`` (13 x 6) and their quaternions ``qs``."""
    rep = _factor(p, N + LAMBDA, l_buf, tmp)
    for j in range(N):
        chi[0, j] = x[j]
    for i in range(N):
        for j in range(N):
            chi[1 + i, j] = x[j] + l_buf[j, i]
            chi[1 + N + i, j] = x[j] - l_buf[j, i]
    for k in range(N_SIGMA):
        qs[k] = quat_mult(dp_to_dq(chi[k, :3], A_GRP, F_GRP), q_center)
    return rep


@njit
def usque_step(h, omega_L, y_B, b_N, sigma_v, sigma_u, sigma_magn, q_ref, x, p, chi, qs, s, l_buf, tmp):
    """One USQUE step (module docstring) on preallocated arrays; returns ``q_hat`` at ``t + h``.

    In/out: ``q_ref`` (4), ``x`` (6), ``p`` (6 x 6), ``chi`` (13 x 6), ``qs`` (13 x 4), ``s``
    (scalars: have-sigma flag, dp_norm, repair and skipped-update counters). Work: ``l_buf``,
    ``tmp`` (6 x 6).
    """
    w = _weights()
    # -- 1. measurement update at t (Eq. 12) ----------------------------------------------------
    if s[S_HAVE_SIGMA] == 0.0:
        s[S_REPAIRS] += _draw(x, p, q_ref, chi, qs, l_buf, tmp)
    ys = np.empty((N_SIGMA, 3))
    y_bar = np.zeros(3)
    for k in range(N_SIGMA):
        ys[k] = rotate(qs[k], b_N)
        y_bar += w[k] * ys[k]
    pyy = np.zeros((3, 3))
    pxy = np.zeros((N, 3))
    r2 = sigma_magn * sigma_magn
    for k in range(N_SIGMA):
        dy = ys[k] - y_bar
        dx = chi[k] - x
        for i in range(3):
            for j in range(3):
                pyy[i, j] += w[k] * dy[i] * dy[j]
            for j in range(N):
                pxy[j, i] += w[k] * dx[j] * dy[i]
    for i in range(3):
        pyy[i, i] += r2
    lyy = np.empty((3, 3))
    if chol_lower(pyy, lyy):
        gain = np.empty((N, 3))
        chol_solve_right(lyy, pxy, gain)
        innov = y_B - y_bar
        for i in range(N):
            x[i] += gain[i, 0] * innov[0] + gain[i, 1] * innov[1] + gain[i, 2] * innov[2]
        # P -= K Pyy K^T = K Pxy^T (K Pyy = Pxy)
        for i in range(N):
            for j in range(i, N):
                d = gain[i, 0] * pxy[j, 0] + gain[i, 1] * pxy[j, 1] + gain[i, 2] * pxy[j, 2]
                p[i, j] -= d
                if j != i:
                    p[j, i] = p[i, j]
        symmetrize(p)
    else:  # only for a non-finite or degenerate measurement: skip it, keep the prediction
        s[S_SKIPPED] += 1.0
    # -- 2. fold dp into the attitude, then reset dp (Eq. 9, 24) -------------------------------
    s[S_DP_NORM] = math.sqrt(x[0] * x[0] + x[1] * x[1] + x[2] * x[2])
    q_hat = _unit(quat_mult(dp_to_dq(x[:3], A_GRP, F_GRP), q_ref))
    x[0] = 0.0
    x[1] = 0.0
    x[2] = 0.0
    # -- 3. sigma points of (x, P + Qbar) about q_hat (Eq. 19) ---------------------------------
    q_att = 0.5 * h * (sigma_v * sigma_v - sigma_u * sigma_u * h * h / 6.0)
    q_bias = 0.5 * h * sigma_u * sigma_u
    for i in range(3):
        p[i, i] += q_att
        p[3 + i, 3 + i] += q_bias
    s[S_REPAIRS] += _draw(x, p, q_hat, chi, qs, l_buf, tmp)
    # -- 4. propagate each sigma point with its own bias ----------------------------------------
    w_b = np.empty(3)
    for k in range(N_SIGMA):
        # omega_B = R_LCT<-B (omega_gyro - beta_k), R = diag(-1, -1, 1) (Eq. 1)
        w_b[0] = -(omega_L[0] - chi[k, 3])
        w_b[1] = -(omega_L[1] - chi[k, 4])
        w_b[2] = omega_L[2] - chi[k, 5]
        # Omega_bar(w) q = q_w (x) q with q_w = quat_from_rotvec(w h): the exact step for the
        # held rate (Crassidis & Markley 2003, Eq. 29-30), written without a 4x4 matrix product
        for j in range(3):
            w_b[j] *= h
        qs[k] = _unit(quat_mult(quat_from_rotvec(w_b), qs[k]))
    q0_inv = quat_inv(qs[0])
    chi[0, 0] = 0.0
    chi[0, 1] = 0.0
    chi[0, 2] = 0.0
    for k in range(1, N_SIGMA):
        chi[k, :3] = dq_to_dp(quat_mult(qs[k], q0_inv), A_GRP, F_GRP)  # sign flip when dq4 < 0
    # -- 5. predicted mean and covariance -----------------------------------------------------
    for j in range(N):
        acc = 0.0
        for k in range(N_SIGMA):
            acc += w[k] * chi[k, j]
        x[j] = acc
    for i in range(N):
        for j in range(i, N):
            acc = 0.0
            for k in range(N_SIGMA):
                acc += w[k] * (chi[k, i] - x[i]) * (chi[k, j] - x[j])
            p[i, j] = acc
            p[j, i] = acc
    for i in range(3):
        p[i, i] += q_att
        p[3 + i, 3 + i] += q_bias
    q_ref[:] = qs[0]
    s[S_HAVE_SIGMA] = 1.0
    return _unit(quat_mult(dp_to_dq(x[:3], A_GRP, F_GRP), q_ref))


class Usque(EstimatorCore):
    """USQUE estimator core (see the module docstring for the algorithm and the reset).

    Parameters: ``tuning`` (0 paper, 1 consistent) and ``regime`` (0 dynamic, 1 nominal) select
    the preset of :mod:`estimator_src.tuning`; ``overrides`` replace individual fields of it
    (``sigma_v``, ``sigma_u``, ``sigma_magn``, ``beta0``, ``sigma_beta0``, ``sigma_dp0``,
    ``sigma_reset_att``; a negative value keeps the preset). ``beta0_L`` (3 values, rad/s) sets
    the initial bias per axis instead of the preset's scalar.
    """

    def __init__(self, reset: bool = True, q0=(0.0, 0.0, 0.0, 1.0), tuning: int = CONSISTENT,
                 regime: int = DYNAMIC, tun: UsqueTuning | None = None, beta0_L=None, **overrides):
        super().__init__(reset, q0)
        self.tun = (tun or usque_tuning(tuning, regime)).with_overrides(**overrides)
        t = self.tun
        self.q_ref = self.q0.copy()
        self.x = np.zeros(N)
        self.x[3:] = t.beta0 if beta0_L is None else np.asarray(beta0_L, dtype=float)
        self.P = np.diag([t.sigma_dp0**2] * 3 + [t.sigma_beta0**2] * 3)  # Eq. 17
        self.chi = np.zeros((N_SIGMA, N))
        self.qs = np.zeros((N_SIGMA, 4))
        self.s = np.zeros(4)
        self._l = np.zeros((N, N))
        self._tmp = np.zeros((N, N))
        self.bias_hat = self.x[3:].copy()
        self._repairs_logged = 0

    def on_update(self, q_adcs, omega_adcs):
        self.q_ref = np.array(q_adcs, dtype=float)
        self.q_hat = self.q_ref.copy()
        self.x[:3] = 0.0
        sr2 = self.tun.sigma_reset_att**2
        self.P[:3, :] = 0.0
        self.P[:, :3] = 0.0
        self.P[0, 0] = self.P[1, 1] = self.P[2, 2] = sr2
        self.s[S_HAVE_SIGMA] = 0.0

    def advance(self, h, omega_gyro_L, b_magn_L, b_ref_N, q_adcs, omega_adcs, torque_B):
        y_B = np.array([-b_magn_L[0], -b_magn_L[1], b_magn_L[2]])  # R_LCT<-B b_magn (Eq. 1)
        t = self.tun
        self.q_hat = usque_step(h, np.asarray(omega_gyro_L, dtype=float), y_B, np.asarray(b_ref_N, dtype=float),
                                t.sigma_v, t.sigma_u, t.sigma_magn, self.q_ref, self.x, self.P, self.chi, self.qs,
                                self.s, self._l, self._tmp)
        self.bias_hat = self.x[3:].copy()
        self.omega_hat = np.array([-(omega_gyro_L[0] - self.x[3]), -(omega_gyro_L[1] - self.x[4]),
                                   omega_gyro_L[2] - self.x[5]])
        if self.s[S_REPAIRS] > self._repairs_logged:
            self._repairs_logged = int(self.s[S_REPAIRS])
            log.warning("USQUE covariance was not positive definite; repaired (%d so far)", self._repairs_logged)

    # -- diagnostics (ICD) -------------------------------------------------------------------------
    @property
    def sigma_att(self) -> float:
        return math.sqrt(max(self.P[0, 0] + self.P[1, 1] + self.P[2, 2], 0.0))

    @property
    def sigma_bias(self) -> float:
        return math.sqrt(max(self.P[3, 3] + self.P[4, 4] + self.P[5, 5], 0.0))

    @property
    def dp_norm(self) -> float:
        return float(self.s[S_DP_NORM])

    @property
    def n_repairs(self) -> int:
        return int(self.s[S_REPAIRS])
