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
from estimator_src.unscented import (
    A_GRP,
    F_GRP,
    N_SIGMA,
    N,
    draw_sigma,
    measurement_update,
    predicted_moments,
    propagate_quat,
    rotate_into,
    to_local_errors,
    unit,
    weights,
)
from lct_common.attitude import dp_to_dq, quat_mult
from lct_common.jit import njit

log = logging.getLogger(__name__)

# indices into the scalar work vector ``s``
S_HAVE_SIGMA, S_DP_NORM, S_REPAIRS, S_SKIPPED = 0, 1, 2, 3


@njit
def usque_step(h, omega_L, y_B, b_N, sigma_v, sigma_u, sigma_magn, q_ref, x, p, chi, qs, s, l_buf, tmp):
    """One USQUE step (module docstring) on preallocated arrays; returns ``q_hat`` at ``t + h``.

    In/out: ``q_ref`` (4), ``x`` (6), ``p`` (6 x 6), ``chi`` (13 x 6), ``qs`` (13 x 4), ``s``
    (scalars: have-sigma flag, dp_norm, repair and skipped-update counters). Work: ``l_buf``,
    ``tmp`` (6 x 6).
    """
    w = weights()
    # -- 1. measurement update at t (Eq. 12) ----------------------------------------------------
    if s[S_HAVE_SIGMA] == 0.0:
        s[S_REPAIRS] += draw_sigma(x, p, q_ref, chi, qs, l_buf, tmp)
    ys = np.empty((N_SIGMA, 3))
    for k in range(N_SIGMA):
        rotate_into(qs[k], b_N, ys[k])
    r2 = sigma_magn * sigma_magn
    if not measurement_update(chi, x, p, ys, y_B, np.array([r2, r2, r2]), w):
        s[S_SKIPPED] += 1.0  # only for a degenerate measurement: keep the prediction
    # -- 2. fold dp into the attitude, then reset dp (Eq. 9, 24) -------------------------------
    s[S_DP_NORM] = math.sqrt(x[0] * x[0] + x[1] * x[1] + x[2] * x[2])
    q_hat = unit(quat_mult(dp_to_dq(x[:3], A_GRP, F_GRP), q_ref))
    x[0] = 0.0
    x[1] = 0.0
    x[2] = 0.0
    # -- 3. sigma points of (x, P + Qbar) about q_hat (Eq. 19) ---------------------------------
    q_att = 0.5 * h * (sigma_v * sigma_v - sigma_u * sigma_u * h * h / 6.0)
    q_bias = 0.5 * h * sigma_u * sigma_u
    for i in range(3):
        p[i, i] += q_att
        p[3 + i, 3 + i] += q_bias
    s[S_REPAIRS] += draw_sigma(x, p, q_hat, chi, qs, l_buf, tmp)
    # -- 4. propagate each sigma point with its own bias ----------------------------------------
    w_b = np.empty(3)
    for k in range(N_SIGMA):
        # omega_B = R_LCT<-B (omega_gyro - beta_k), R = diag(-1, -1, 1) (Eq. 1)
        w_b[0] = -(omega_L[0] - chi[k, 3])
        w_b[1] = -(omega_L[1] - chi[k, 4])
        w_b[2] = omega_L[2] - chi[k, 5]
        qs[k] = propagate_quat(qs[k], w_b, h)
    to_local_errors(chi, qs)
    # -- 5. predicted mean and covariance, plus Qbar again --------------------------------------
    predicted_moments(chi, x, p, w)
    for i in range(3):
        p[i, i] += q_att
        p[3 + i, 3 + i] += q_bias
    q_ref[:] = qs[0]
    s[S_HAVE_SIGMA] = 1.0
    return unit(quat_mult(dp_to_dq(x[:3], A_GRP, F_GRP), q_ref))


@njit
def usque_diagnostics(x, p, s, diag):
    """``diag = [bias_hat (3, LCT), sigma_att, sigma_bias, dp_norm]`` from the filter state (the
    ICD's diagnostic outputs, in the order the FMU declares them)."""
    for i in range(3):
        diag[i] = x[3 + i]
    diag[3] = math.sqrt(max(p[0, 0] + p[1, 1] + p[2, 2], 0.0))
    diag[4] = math.sqrt(max(p[3, 3] + p[4, 4] + p[5, 5], 0.0))
    diag[5] = s[S_DP_NORM]


@njit
def usque_advance(h, omega_L, b_magn_L, b_N, sigma_v, sigma_u, sigma_magn, q_ref, x, p, chi, qs, s, l_buf, tmp,
                  omega_hat, diag):
    """:func:`usque_step` from the samples as the LCT delivers them, with the outputs written in
    place: ``omega_hat`` (body) and ``diag`` (:func:`usque_diagnostics`). Returns ``q_hat``.
    One compiled call per step: the rotations to body axes (R_LCT<-B = diag(-1, -1, 1), Eq. 1)
    and the outputs cost no Python-level array operations."""
    y_B = np.empty(3)
    y_B[0] = -b_magn_L[0]
    y_B[1] = -b_magn_L[1]
    y_B[2] = b_magn_L[2]
    q_hat = usque_step(h, omega_L, y_B, b_N, sigma_v, sigma_u, sigma_magn, q_ref, x, p, chi, qs, s, l_buf, tmp)
    omega_hat[0] = -(omega_L[0] - x[3])
    omega_hat[1] = -(omega_L[1] - x[4])
    omega_hat[2] = omega_L[2] - x[5]
    usque_diagnostics(x, p, s, diag)
    return q_hat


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
        self.diag = np.zeros(6)
        """Diagnostics after the last step: bias_hat (3), sigma_att, sigma_bias, dp_norm."""
        usque_diagnostics(self.x, self.P, self.s, self.diag)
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
        t = self.tun
        self.omega_hat = np.empty(3)
        self.q_hat = usque_advance(h, np.asarray(omega_gyro_L, dtype=float), np.asarray(b_magn_L, dtype=float),
                                   np.asarray(b_ref_N, dtype=float), t.sigma_v, t.sigma_u, t.sigma_magn, self.q_ref,
                                   self.x, self.P, self.chi, self.qs, self.s, self._l, self._tmp, self.omega_hat,
                                   self.diag)
        if self.s[S_REPAIRS] > self._repairs_logged:
            # log the 1st, 10th, 100th, ... repair: a persistent problem shows without flooding
            self._repairs_logged = 10 ** math.ceil(math.log10(self.s[S_REPAIRS] + 0.5)) - 1
            log.warning("USQUE covariance was not positive definite; repaired (%d so far)", int(self.s[S_REPAIRS]))

    # -- diagnostics (ICD) -------------------------------------------------------------------------
    @property
    def bias_hat(self) -> np.ndarray:
        """Estimated gyro bias, rad/s, LCT frame (a copy)."""
        return self.x[3:].copy()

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
