"""USQUE: the UnScented QUaternion Estimator of Crassidis & Markley (2003), as the paper uses it
(Eq. 8-12, 17-20), with the 1 Hz reset to the ADCS attitude.

State and frames
----------------
``x = [dp; beta]`` (stored in this order; Eq. 10 writes ``[beta; dp]``, same values): ``dp`` the
local attitude error as generalised Rodrigues parameters (Eq. 8-9, a = 1, f = 4) relative to a
reference attitude ``q_ref`` (body axes), ``beta`` the gyro bias in the **LCT** frame (rad/s, as
the FMU's ``bias_hat``). Gyro model Eq. 11: ``omega_gyro = R_LCT<-B omega_B + beta + eta_v``,
``beta_dot = eta_u``; the filter propagates with ``omega_B = R_LCT<-B (omega_gyro - beta)``.
Measurement Eq. 12: ``y = A(q) b_ref + v``, with ``y = R_LCT<-B b_magn`` (body), ``R = sigma_magn^2 I``
(T^2; Eq. 20).

One step from ``t`` to ``t + h`` (inputs sampled at ``t``)
-------------------------------------------------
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
let magnetometer noise move an attitude that is in fact known: worse than plain propagation.
The bias is what the filter has learnt across updates; the ADCS does not know it.

Robustness: ``P`` is symmetrised after every update; if a Cholesky factorisation fails, ``P`` is
replaced by its symmetric part with eigenvalues clipped at 1e-12 of the largest (see
``unscented.repair_spd``), the factorisation is retried, and the event is counted
(``n_repairs``) and logged. Quaternions are renormalised at every fold and propagation.

Rejected samples (a gate on the sensors' physical range, ``estimator_src.base.GYRO_GATE`` and
``MAGN_GATE``: 1.1 times the IAM-20380's 250 deg/s and the RM-3100's 800 uT full scale, per axis): a
gyro sample beyond it is replaced by the previous step's corrected rate, ``omega_L = R_LCT<-B
omega_hat + beta``, and a magnetometer sample (or a reference field) beyond it skips the measurement
update (counted with the degenerate ones in ``S_SKIPPED``). Such a sample cannot come from the sensor;
one of 1e4 rad/s would otherwise throw the sigma points around the whole sphere. The FMU logs a
warning; the next ADCS update resets the attitude as usual. A step that still ends with a non-finite
state or output is refused by the FMU step and undone (``estimator_src.unscented.filter_undo``).
"""

from __future__ import annotations

import math

import numpy as np

from estimator_src.base import (
    FMU_GATED,
    GYRO_GATE,
    MAGN_GATE,
    EstimatorCore,
    in_range,
)
from estimator_src.tuning import CONSISTENT, DYNAMIC, UsqueTuning, usque_tuning
from estimator_src.unscented import (
    N_SIGMA,
    S_DP_NORM,
    FilterState,
    kernel_views,
    reset_attitude,
    unscented_step,
)
from lct_common.attitude import rotate_t, rotvec_step_t
from lct_common.jit import njit

# slots of the parameters ``par`` in the state buffer
P_SIGMA_V, P_SIGMA_U, P_SIGMA_MAGN, P_SR2 = range(4)
"""sigma_v, sigma_u, sigma_magn, sigma_reset_att^2."""


@njit(inline="always")
def usque_measure(st, omega_L, b_magn_L, b_N):
    """USQUE's measurement model (``measure`` of ``estimator_src.unscented.unscented_step``), Eq. 12 and 20,
    with the gate on the sensors' range (module docstring); the gyro sample (or the rate held) into ``u``."""
    q_ref, x, p, chi, qs, s, cnt, l_buf, tmp, q_hat, omega_hat, zs, wk, z, r_diag, u, diag, par, flags = (
        kernel_views(st))
    status = 0
    if in_range(omega_L, GYRO_GATE):
        u[0], u[1], u[2] = omega_L[0], omega_L[1], omega_L[2]
    else:
        u[0], u[1], u[2] = -omega_hat[0] + x[3], -omega_hat[1] + x[4], omega_hat[2] + x[5]
        status = FMU_GATED
    if not (in_range(b_magn_L, MAGN_GATE) and in_range(b_N, MAGN_GATE)):
        return 0, FMU_GATED
    b0, b1, b2 = b_N[0], b_N[1], b_N[2]
    for k in range(N_SIGMA):
        zs[k, 0], zs[k, 1], zs[k, 2] = rotate_t(qs[k, 0], qs[k, 1], qs[k, 2], qs[k, 3], b0, b1, b2)
    z[0] = -b_magn_L[0]
    z[1] = -b_magn_L[1]
    z[2] = b_magn_L[2]
    r2 = par[P_SIGMA_MAGN] * par[P_SIGMA_MAGN]
    r_diag[0] = r2
    r_diag[1] = r2
    r_diag[2] = r2
    return 3, status


@njit(inline="always")
def usque_process_noise(par, flags, h):
    """``Qbar = h/2 blkdiag((sigma_v^2 - sigma_u^2 h^2 / 6) I3, sigma_u^2 I3)`` (Eq. 19), before the sigma
    points are drawn and again after the propagation."""
    sigma_v, sigma_u = par[P_SIGMA_V], par[P_SIGMA_U]
    q_att = 0.5 * h * (sigma_v * sigma_v - sigma_u * sigma_u * h * h / 6.0)
    q_bias = 0.5 * h * sigma_u * sigma_u
    return q_att, q_bias, q_att, q_bias


@njit(inline="always")
def usque_propagate(st, h, torque_B):
    """USQUE's process model: each sigma point's quaternion with its own bias,
    ``q_k- = Omega_bar(R_LCT<-B (omega_gyro - beta_k)) q_k`` (Eq. 1: R = diag(-1, -1, 1)); biases kept."""
    q_ref, x, p, chi, qs, s, cnt, l_buf, tmp, q_hat, omega_hat, zs, wk, z, r_diag, u, diag, par, flags = (
        kernel_views(st))
    g0, g1, g2 = u[0], u[1], u[2]
    for k in range(N_SIGMA):
        qs[k, 0], qs[k, 1], qs[k, 2], qs[k, 3] = rotvec_step_t(-(g0 - chi[k, 3]), -(g1 - chi[k, 4]), g2 - chi[k, 5],
                                                               h, qs[k, 0], qs[k, 1], qs[k, 2], qs[k, 3])
    return 0


@njit(inline="always")
def usque_outputs(st):
    """``omega_hat``: the bias-corrected rate in body axes; ``diag`` (:func:`usque_diagnostics`)."""
    q_ref, x, p, chi, qs, s, cnt, l_buf, tmp, q_hat, omega_hat, zs, wk, z, r_diag, u, diag, par, flags = (
        kernel_views(st))
    omega_hat[0] = -(u[0] - x[3])
    omega_hat[1] = -(u[1] - x[4])
    omega_hat[2] = u[2] - x[5]
    usque_diagnostics(x, p, s, diag)


@njit
def usque_diagnostics(x, p, s, diag):
    """``diag = [bias_hat (3, LCT), sigma_att, sigma_bias, dp_norm]`` from the filter state (the
    FMU's diagnostic outputs, in the order the FMU declares them)."""
    for i in range(3):
        diag[i] = x[3 + i]
    diag[3] = math.sqrt(max(p[0, 0] + p[1, 1] + p[2, 2], 0.0))
    diag[4] = math.sqrt(max(p[3, 3] + p[4, 4] + p[5, 5], 0.0))
    diag[5] = s[S_DP_NORM]


@njit
def usque_on_update(st, q_adcs, omega_adcs):
    """The reset at an ADCS update (module docstring) on the state buffer."""
    q_ref, x, p, chi, qs, s, cnt, l_buf, tmp, q_hat, omega_hat, zs, wk, z, r_diag, u, diag, par, flags = (
        kernel_views(st))
    reset_attitude(q_ref, q_hat, x, p, q_adcs, par[P_SR2])


@njit
def usque_step(st, h, omega_L, b_magn_L, b_N, q_adcs, omega_adcs, count, torque_B):
    """One USQUE step (module docstring) on the state buffer ``st`` (``estimator_src.unscented`` slots),
    from the samples as the LCT delivers them: the unscented engine
    (``estimator_src.unscented.unscented_step``) with USQUE's model set. Afterwards ``q_hat``,
    ``omega_hat`` (body) and ``diag`` (:func:`usque_diagnostics`) of ``st`` hold the outputs at
    ``t + h`` (``omega_adcs`` and ``torque_B``, the interface's, are not used). Allocates nothing.
    Returns ``FMU_REPAIRED`` when a covariance repair is due to be logged, else ``FMU_GATED`` when a
    sample was rejected, else 0."""
    return unscented_step(st, h, omega_L, b_magn_L, b_N, q_adcs, omega_adcs, count, torque_B, False, usque_on_update,
                          usque_measure, usque_process_noise, usque_propagate, usque_outputs)


class Usque(FilterState, EstimatorCore):
    """USQUE estimator core (see the module docstring for the algorithm and the reset).

    Parameters: ``tuning`` (0 paper, 1 consistent) and ``regime`` (0 dynamic, 1 nominal) select
    the preset of :mod:`estimator_src.tuning`; ``overrides`` replace individual fields of it
    (``sigma_v``, ``sigma_u``, ``sigma_magn``, ``beta0``, ``sigma_beta0``, ``sigma_dp0``,
    ``sigma_reset_att``; a negative value keeps the preset). ``beta0_L`` (3 values, rad/s) sets
    the initial bias per axis instead of the preset's scalar.

    The whole filter state lives in one buffer (``estimator_src.unscented.FilterState``); a step is
    one compiled call (:func:`usque_step`), and an FMU step one more (:func:`usque_fmu_step`).
    """

    _NAME = "USQUE"
    _STEP = staticmethod(usque_step)

    def __init__(self, reset: bool = True, q0=(0.0, 0.0, 0.0, 1.0), tuning: int = CONSISTENT,
                 regime: int = DYNAMIC, tun: UsqueTuning | None = None, beta0_L=None, **overrides):
        self._init_state()
        super().__init__(reset, q0)
        self.tun = (tun or usque_tuning(tuning, regime)).with_overrides(**overrides)
        t = self.tun
        par = self._v["par"]
        par[P_SIGMA_V], par[P_SIGMA_U], par[P_SIGMA_MAGN] = t.sigma_v, t.sigma_u, t.sigma_magn
        par[P_SR2] = t.sigma_reset_att**2
        self.q_ref = self.q0
        self.x[3:] = t.beta0 if beta0_L is None else np.asarray(beta0_L, dtype=float)
        self.P = np.diag([t.sigma_dp0**2] * 3 + [t.sigma_beta0**2] * 3)  # Eq. 17
        usque_diagnostics(self.x, self.P, self.s, self.diag)

