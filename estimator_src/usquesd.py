"""USQUESD: the unscented quaternion estimator with the satellite's dynamics (paper Eq. 13-15,
21-23), built from the USQUE machinery of Crassidis & Markley (2003) with the state of the SDUKF
of VanDyke, Schwartz & Hall (2004): attitude error and angular velocity.

No public implementation exists (``shared/NOTES.md``); this one follows the paper's equations
with the same unscented steps as :mod:`estimator_src.usque`.

State and models
----------------
``x = [dp; omega]`` (stored in this order; Eq. 13 writes ``[omega; dp]``, same values): ``dp`` the
local attitude error (generalised Rodrigues parameters, a = 1, f = 4) about ``q_ref``, ``omega``
the body rate (rad/s, B frame).

- Rate (Eq. 14), Euler's equations with the diagonal inertia ``I = diag(Ix, Iy, Iz)`` and the
  plant's total torque ``M`` (input ``torque``, B frame, held over the step)::

      Ix wx_dot = Mx - (Iz - Iy) wz wy,  Iy wy_dot = My - (Ix - Iz) wx wz,  Iz wz_dot = Mz - (Iy - Ix) wy wx

  integrated over ``h`` for every sigma point with one classical Runge-Kutta-4 step.
- Attitude: each sigma point's quaternion is propagated with its *own* rate, held over ``h``
  (exact quaternion step for that rate). Which rate is a parameter, ``hold_rate``:
  ``False`` (default) the Runge-Kutta midpoint value ``omega_i + h/2 omega_dot(omega_i)``, second
  order in ``h`` for a rate that changes continuously within the step, as a rigid body's does;
  ``True`` the rate at ``t`` (``omega_i``), as USQUE and the gyro propagation hold the gyro
  sample: exact for a rate that is constant between samples and jumps at them. (With the
  midpoint, a rate jump at a sample is read as a rate that already changed during the previous
  step, and the attitude is corrected by ``h/2`` times the jump.)
- Measurements (Eq. 15): ``[R_LCT<-B omega_gyro; R_LCT<-B b_magn] = [omega; A(q) b_ref] + v``,
  ``R = blkdiag(sigma_gyro^2 I, sigma_magn^2 I)`` (Eq. 23). The two blocks differ by ten orders
  of magnitude (rad/s against T); the update is computed on the measurement whitened by
  ``diag(1/sigma_gyro, 1/sigma_magn)``, which leaves the gain and the posterior mathematically
  unchanged and keeps ``Pyy`` well conditioned.
- Process noise (Eq. 22) ``Q = blkdiag(sigma_Q,dp^2 I, sigma_Q,omega^2 I)`` is a per-step
  covariance; as in USQUE it is split as ``Qbar = Q / 2``, added when the sigma points are drawn
  and again to the predicted covariance, so one step adds ``Q``. With ``hold_rate=True`` the
  rate part is added whole to the predicted covariance: a rate held over the step changes only
  at the sample instants, so its noise must not reach the attitude of the same step.
- Initialisation (Eq. 21): ``x0 = [0; omega0 (each axis)]``,
  ``P0 = blkdiag(sigma_dp0^2 I, sigma_omega0^2 I)``.

The step from ``t`` to ``t + h`` is USQUE's (measurement update at ``t``, fold and reset of ``dp``,
sigma points of ``P + Qbar``, propagation, predicted moments plus ``Qbar``) with one difference:
the measurement update draws its sigma points afresh from the predicted ``(x, P)`` instead of
reusing the propagated ones. The rate is measured directly, and the reused points would not
carry the process noise added after the propagation, so ``Pyy`` and ``Pxy`` would miss it (with
a held rate all of the rate noise is added there). ``omega_hat`` after the step is the
predicted rate at ``t + h``.

Reset at an ADCS update (``reset=True``)
-----------------------------------------
``q_ref := q_adcs``, ``dp := 0``, attitude block of ``P`` := ``sigma_reset_att^2 I``, cross terms
zeroed (see :mod:`estimator_src.usque` for why). The rate is kept with its covariance by default:
it is the filter's own estimate, learnt from the gyro and the dynamics over many updates. With
``reset_rate=True`` the rate is set to ``omega_adcs`` and its block to ``sigma_reset_omega^2 I``
(useful when the ADCS sends a good rate).

Robustness as in USQUE: symmetrised covariance, repair of a failed Cholesky factorisation
(logged, counted in ``n_repairs``), unit quaternions.
"""

from __future__ import annotations

import logging
import math

import numpy as np

from estimator_src.base import EstimatorCore
from estimator_src.tuning import CONSISTENT, DYNAMIC, INERTIA_DEFAULT, UsquesdTuning, usquesd_tuning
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

S_HAVE_SIGMA, S_DP_NORM, S_REPAIRS, S_SKIPPED = 0, 1, 2, 3


@njit
def euler_rate_dot(w, inertia, m, out):
    """Eq. 14 solved for the rate derivative (diagonal inertia), written into ``out``."""
    ix, iy, iz = inertia[0], inertia[1], inertia[2]
    out[0] = (m[0] - (iz - iy) * w[2] * w[1]) / ix
    out[1] = (m[1] - (ix - iz) * w[0] * w[2]) / iy
    out[2] = (m[2] - (iy - ix) * w[1] * w[0]) / iz


@njit
def rk4_rate(w, inertia, m, h, w_mid, w_end):
    """One RK4 step of Eq. 14 from ``w`` over ``h`` (torque held): ``w_end``; and the midpoint
    estimate ``w + h/2 w_dot(w)`` used to propagate the attitude: ``w_mid``."""
    k1 = np.empty(3)
    k2 = np.empty(3)
    k3 = np.empty(3)
    k4 = np.empty(3)
    tmp = np.empty(3)
    euler_rate_dot(w, inertia, m, k1)
    for j in range(3):
        tmp[j] = w[j] + 0.5 * h * k1[j]
        w_mid[j] = tmp[j]
    euler_rate_dot(tmp, inertia, m, k2)
    for j in range(3):
        tmp[j] = w[j] + 0.5 * h * k2[j]
    euler_rate_dot(tmp, inertia, m, k3)
    for j in range(3):
        tmp[j] = w[j] + h * k3[j]
    euler_rate_dot(tmp, inertia, m, k4)
    for j in range(3):
        w_end[j] = w[j] + h / 6.0 * (k1[j] + 2.0 * k2[j] + 2.0 * k3[j] + k4[j])


@njit
def usquesd_step(h, omega_B_meas, y_B, b_N, torque_B, inertia, sigma_q_dp, sigma_q_omega, sigma_gyro,
                 sigma_magn, hold_rate, q_ref, x, p, chi, qs, s, l_buf, tmp):
    """One USQUESD step (module docstring) on preallocated arrays; returns ``q_hat`` at ``t + h``.

    ``omega_B_meas`` and ``y_B`` are the gyro and magnetometer samples already rotated to body
    axes. In/out arrays as in :func:`estimator_src.usque.usque_step`.
    """
    w = weights()
    # -- 1. measurement update at t, Eq. 15, whitened -----------------------------------------
    # Unlike USQUE, the sigma points are drawn afresh from the predicted (x, P): the rate is
    # measured directly, and its process noise added after the propagation must appear in Pyy.
    s[S_REPAIRS] += draw_sigma(x, p, q_ref, chi, qs, l_buf, tmp)
    zs = np.empty((N_SIGMA, 6))
    ig = 1.0 / sigma_gyro
    im = 1.0 / sigma_magn
    yk = np.empty(3)
    for k in range(N_SIGMA):
        rotate_into(qs[k], b_N, yk)
        for j in range(3):
            zs[k, j] = chi[k, 3 + j] * ig
            zs[k, 3 + j] = yk[j] * im
    z = np.empty(6)
    for j in range(3):
        z[j] = omega_B_meas[j] * ig
        z[3 + j] = y_B[j] * im
    if not measurement_update(chi, x, p, zs, z, np.ones(6), w):
        s[S_SKIPPED] += 1.0
    # -- 2. fold and reset dp ------------------------------------------------------------------
    s[S_DP_NORM] = math.sqrt(x[0] * x[0] + x[1] * x[1] + x[2] * x[2])
    q_hat = unit(quat_mult(dp_to_dq(x[:3], A_GRP, F_GRP), q_ref))
    x[0] = 0.0
    x[1] = 0.0
    x[2] = 0.0
    # -- 3. sigma points of P + Qbar, Qbar = Q / 2 (Eq. 22) --------------------------------------
    # with a held rate the rate noise acts at the sample instants only (after the step); with the
    # midpoint rate it acts during the step: half before the propagation, half after
    q_dp = 0.5 * sigma_q_dp * sigma_q_dp
    q_om_post = sigma_q_omega * sigma_q_omega if hold_rate else 0.5 * sigma_q_omega * sigma_q_omega
    q_om_pre = sigma_q_omega * sigma_q_omega - q_om_post
    for i in range(3):
        p[i, i] += q_dp
        p[3 + i, 3 + i] += q_om_pre
    s[S_REPAIRS] += draw_sigma(x, p, q_hat, chi, qs, l_buf, tmp)
    # -- 4. propagate rate (Eq. 14) and attitude of every sigma point with its own rate --------
    w_mid = np.empty(3)
    w_end = np.empty(3)
    for k in range(N_SIGMA):
        rk4_rate(chi[k, 3:], inertia, torque_B, h, w_mid, w_end)
        qs[k] = propagate_quat(qs[k], chi[k, 3:] if hold_rate else w_mid, h)
        for j in range(3):
            chi[k, 3 + j] = w_end[j]
    to_local_errors(chi, qs)
    # -- 5. predicted moments plus Qbar ---------------------------------------------------------
    predicted_moments(chi, x, p, w)
    for i in range(3):
        p[i, i] += q_dp
        p[3 + i, 3 + i] += q_om_post
    q_ref[:] = qs[0]
    s[S_HAVE_SIGMA] = 1.0
    return unit(quat_mult(dp_to_dq(x[:3], A_GRP, F_GRP), q_ref))


@njit
def usquesd_diagnostics(x, p, s, diag):
    """``diag = [sigma_att, sigma_omega, dp_norm]`` from the filter state (the ICD's diagnostic
    outputs, in the order the FMU declares them)."""
    diag[0] = math.sqrt(max(p[0, 0] + p[1, 1] + p[2, 2], 0.0))
    diag[1] = math.sqrt(max(p[3, 3] + p[4, 4] + p[5, 5], 0.0))
    diag[2] = s[S_DP_NORM]


@njit
def usquesd_advance(h, omega_gyro_L, b_magn_L, b_N, torque_B, inertia, sigma_q_dp, sigma_q_omega, sigma_gyro,
                    sigma_magn, hold_rate, q_ref, x, p, chi, qs, s, l_buf, tmp, omega_hat, diag):
    """:func:`usquesd_step` from the samples as the LCT delivers them, with the outputs written in
    place: ``omega_hat`` (the predicted rate, body) and ``diag`` (:func:`usquesd_diagnostics`).
    Returns ``q_hat``. One compiled call per step, the rotations to body axes included
    (R_LCT<-B = diag(-1, -1, 1) is its own inverse, Eq. 1)."""
    w_b = np.empty(3)
    y_b = np.empty(3)
    w_b[0] = -omega_gyro_L[0]
    w_b[1] = -omega_gyro_L[1]
    w_b[2] = omega_gyro_L[2]
    y_b[0] = -b_magn_L[0]
    y_b[1] = -b_magn_L[1]
    y_b[2] = b_magn_L[2]
    q_hat = usquesd_step(h, w_b, y_b, b_N, torque_B, inertia, sigma_q_dp, sigma_q_omega, sigma_gyro, sigma_magn,
                         hold_rate, q_ref, x, p, chi, qs, s, l_buf, tmp)
    for i in range(3):
        omega_hat[i] = x[3 + i]
    usquesd_diagnostics(x, p, s, diag)
    return q_hat


class Usquesd(EstimatorCore):
    """USQUESD estimator core (see the module docstring).

    ``tuning``/``regime`` select the preset of :mod:`estimator_src.tuning`; ``overrides`` replace
    fields (``sigma_Q_omega``, ``sigma_Q_dp``, ``sigma_gyro``, ``sigma_magn``, ``omega0``,
    ``sigma_omega0``, ``sigma_dp0``, ``sigma_reset_att``, ``sigma_reset_omega``; negative keeps
    the preset). ``omega0_B`` (3 values, rad/s) sets the initial rate per axis instead of the
    preset's scalar. ``inertia`` is the diagonal principal inertia, kg m^2. ``reset_rate`` and
    ``hold_rate``: see the module docstring.
    """

    def __init__(self, reset: bool = True, q0=(0.0, 0.0, 0.0, 1.0), tuning: int = CONSISTENT,
                 regime: int = DYNAMIC, tun: UsquesdTuning | None = None, omega0_B=None,
                 inertia=INERTIA_DEFAULT, reset_rate: bool = False, hold_rate: bool = False, **overrides):
        super().__init__(reset, q0)
        self.tun = (tun or usquesd_tuning(tuning, regime)).with_overrides(**overrides)
        t = self.tun
        self.inertia = np.array(inertia, dtype=float)
        if self.inertia.shape != (3,) or not (self.inertia > 0.0).all():
            raise ValueError(f"inertia must be three positive principal moments, got {inertia}")
        self.reset_rate = bool(reset_rate)
        self.hold_rate = bool(hold_rate)
        self.q_ref = self.q0.copy()
        self.x = np.zeros(N)
        self.x[3:] = t.omega0 if omega0_B is None else np.asarray(omega0_B, dtype=float)
        self.P = np.diag([t.sigma_dp0**2] * 3 + [t.sigma_omega0**2] * 3)  # Eq. 21
        self.chi = np.zeros((N_SIGMA, N))
        self.qs = np.zeros((N_SIGMA, 4))
        self.s = np.zeros(4)
        self._l = np.zeros((N, N))
        self._tmp = np.zeros((N, N))
        self.omega_hat = self.x[3:].copy()
        self.diag = np.zeros(3)
        """Diagnostics after the last step: sigma_att, sigma_omega, dp_norm."""
        usquesd_diagnostics(self.x, self.P, self.s, self.diag)
        self._repairs_logged = 0

    def on_update(self, q_adcs, omega_adcs):
        self.q_ref = np.array(q_adcs, dtype=float)
        self.q_hat = self.q_ref.copy()
        self.x[:3] = 0.0
        self.P[:3, :] = 0.0
        self.P[:, :3] = 0.0
        sr2 = self.tun.sigma_reset_att**2
        self.P[0, 0] = self.P[1, 1] = self.P[2, 2] = sr2
        if self.reset_rate:
            self.x[3:] = omega_adcs
            self.P[3:, 3:] = np.eye(3) * self.tun.sigma_reset_omega**2
        self.s[S_HAVE_SIGMA] = 0.0

    def advance(self, h, omega_gyro_L, b_magn_L, b_ref_N, q_adcs, omega_adcs, torque_B):
        t = self.tun
        self.omega_hat = np.empty(3)
        self.q_hat = usquesd_advance(h, np.asarray(omega_gyro_L, dtype=float), np.asarray(b_magn_L, dtype=float),
                                     np.asarray(b_ref_N, dtype=float), np.asarray(torque_B, dtype=float),
                                     self.inertia, t.sigma_Q_dp, t.sigma_Q_omega, t.sigma_gyro, t.sigma_magn,
                                     self.hold_rate, self.q_ref, self.x, self.P, self.chi, self.qs, self.s, self._l,
                                     self._tmp, self.omega_hat, self.diag)
        if self.s[S_REPAIRS] > self._repairs_logged:
            # log the 1st, 10th, 100th, ... repair: a persistent problem shows without flooding
            self._repairs_logged = 10 ** math.ceil(math.log10(self.s[S_REPAIRS] + 0.5)) - 1
            log.warning("USQUESD covariance was not positive definite; repaired (%d so far)",
                        int(self.s[S_REPAIRS]))

    @property
    def sigma_att(self) -> float:
        return math.sqrt(max(self.P[0, 0] + self.P[1, 1] + self.P[2, 2], 0.0))

    @property
    def sigma_omega(self) -> float:
        return math.sqrt(max(self.P[3, 3] + self.P[4, 4] + self.P[5, 5], 0.0))

    @property
    def dp_norm(self) -> float:
        return float(self.s[S_DP_NORM])

    @property
    def n_repairs(self) -> int:
        return int(self.s[S_REPAIRS])
