"""USQUESD: the unscented quaternion estimator with the satellite's dynamics (paper Eq. 13-15,
21-23), built from the USQUE machinery of Crassidis & Markley (2003) with the state of the SDUKF
of VanDyke, Schwartz & Hall (2004): attitude error and angular velocity.

No public implementation exists; this one follows the paper's equations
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
(logged, counted in ``n_repairs``), unit quaternions, and the same gate on the sensors' range
(``estimator_src.base.GYRO_GATE``, ``MAGN_GATE``): a sample beyond it leaves the measurement (its
three rows are dropped; with both sensors rejected the update is skipped; a reference field beyond it
rejects the magnetometer rows), and a torque input beyond ``TORQUE_GATE`` (1 N.m per axis) is replaced
by zero for the step. The rate is measured here,
so without the gate one gyro sample of 1e4 rad/s would pull the rate estimate, and through Eq. 14 every
sigma point, to values that end in NaN.
"""

from __future__ import annotations

import math

import numpy as np

from estimator_src.base import (
    FMU_GATED,
    GYRO_GATE,
    MAGN_GATE,
    TORQUE_GATE,
    EstimatorCore,
    in_range,
)
from estimator_src.tuning import CONSISTENT, DYNAMIC, INERTIA_DEFAULT, UsquesdTuning, usquesd_tuning
from estimator_src.unscented import (
    N_SIGMA,
    R_INERTIA,
    S_DP_NORM,
    FilterState,
    kernel_views,
    reset_attitude,
    unscented_step,
)
from lct_common.attitude import rotate_t, rotvec_step_t
from lct_common.jit import njit

# slots of the parameters ``par`` in the state buffer
P_SIGMA_Q_DP, P_SIGMA_Q_OMEGA, P_SIGMA_GYRO, P_SIGMA_MAGN, P_SR2, P_SRO2 = range(6)
"""sigma_Q_dp, sigma_Q_omega, sigma_gyro, sigma_magn, sigma_reset_att^2, sigma_reset_omega^2."""
F_RESET_RATE, F_HOLD_RATE = 1, 2
"""Slots of ``flags`` after the reset flag (``estimator_src.unscented.F_RESET``): the reset_rate and hold_rate
flags (the inertia has its own row, ``inertia``)."""


@njit
def euler_rate_dot_t(w0, w1, w2, ix, iy, iz, m0, m1, m2):
    """Eq. 14 solved for the rate derivative (diagonal inertia), on components, as a 3-tuple."""
    return ((m0 - (iz - iy) * w2 * w1) / ix, (m1 - (ix - iz) * w0 * w2) / iy, (m2 - (iy - ix) * w1 * w0) / iz)


@njit
def rk4_rate_t(w0, w1, w2, ix, iy, iz, m0, m1, m2, h):
    """One RK4 step of Eq. 14 from ``w`` over ``h`` (torque held), on components: returns the
    midpoint estimate ``w + h/2 w_dot(w)`` (3) used to propagate the attitude, then the end rate (3)."""
    a0, a1, a2 = euler_rate_dot_t(w0, w1, w2, ix, iy, iz, m0, m1, m2)
    t0, t1, t2 = w0 + 0.5 * h * a0, w1 + 0.5 * h * a1, w2 + 0.5 * h * a2
    b0, b1, b2 = euler_rate_dot_t(t0, t1, t2, ix, iy, iz, m0, m1, m2)
    c0, c1, c2 = euler_rate_dot_t(w0 + 0.5 * h * b0, w1 + 0.5 * h * b1, w2 + 0.5 * h * b2, ix, iy, iz, m0, m1, m2)
    d0, d1, d2 = euler_rate_dot_t(w0 + h * c0, w1 + h * c1, w2 + h * c2, ix, iy, iz, m0, m1, m2)
    k = h / 6.0
    return (t0, t1, t2, w0 + k * (a0 + 2.0 * b0 + 2.0 * c0 + d0), w1 + k * (a1 + 2.0 * b1 + 2.0 * c1 + d1),
            w2 + k * (a2 + 2.0 * b2 + 2.0 * c2 + d2))


@njit(inline="always")
def usquesd_measure(st, omega_gyro_L, b_magn_L, b_N):
    """USQUESD's measurement model (``measure`` of ``estimator_src.unscented.unscented_step``), Eq. 15 and 23,
    whitened, with the gate on the sensors' range (module docstring)."""
    q_ref, x, p, chi, qs, s, cnt, l_buf, tmp, q_hat, omega_hat, zs, wk, z, r_diag, u, diag, par, flags = (
        kernel_views(st))
    ig = 1.0 / par[P_SIGMA_GYRO]
    im = 1.0 / par[P_SIGMA_MAGN]
    b0, b1, b2 = b_N[0], b_N[1], b_N[2]
    for k in range(N_SIGMA):
        y0, y1, y2 = rotate_t(qs[k, 0], qs[k, 1], qs[k, 2], qs[k, 3], b0, b1, b2)
        for j in range(3):
            zs[k, j] = chi[k, 3 + j] * ig
        zs[k, 3] = y0 * im
        zs[k, 4] = y1 * im
        zs[k, 5] = y2 * im
    z[0] = -omega_gyro_L[0] * ig
    z[1] = -omega_gyro_L[1] * ig
    z[2] = omega_gyro_L[2] * ig
    z[3] = -b_magn_L[0] * im
    z[4] = -b_magn_L[1] * im
    z[5] = b_magn_L[2] * im
    for j in range(6):
        r_diag[j] = 1.0
    gyro_ok = in_range(omega_gyro_L, GYRO_GATE)
    magn_ok = in_range(b_magn_L, MAGN_GATE) and in_range(b_N, MAGN_GATE)
    if gyro_ok and magn_ok:
        return 6, 0
    if not gyro_ok and not magn_ok:
        return 0, FMU_GATED
    if not gyro_ok:  # the magnetometer rows into the first three columns
        for k in range(N_SIGMA):
            for j in range(3):
                zs[k, j] = zs[k, 3 + j]
        for j in range(3):
            z[j] = z[3 + j]
    return 3, FMU_GATED


@njit(inline="always")
def usquesd_process_noise(par, flags, h):
    """``Q = blkdiag(sigma_Q,dp^2 I, sigma_Q,omega^2 I)`` per step (Eq. 22), split as ``Qbar = Q / 2`` before
    the sigma points are drawn and after the propagation; with a held rate the rate noise acts at the
    sample instants only (after the step), with the midpoint rate during the step (half before, half
    after)."""
    sigma_q_dp, sigma_q_omega = par[P_SIGMA_Q_DP], par[P_SIGMA_Q_OMEGA]
    q_dp = 0.5 * sigma_q_dp * sigma_q_dp
    q_om_post = sigma_q_omega * sigma_q_omega if flags[F_HOLD_RATE] != 0.0 else 0.5 * sigma_q_omega * sigma_q_omega
    q_om_pre = sigma_q_omega * sigma_q_omega - q_om_post
    return q_dp, q_om_pre, q_dp, q_om_post


@njit(inline="always")
def usquesd_propagate(st, h, torque_B):
    """USQUESD's process model (module docstring): each sigma point's rate by one RK4 step of Eq. 14
    (:func:`rk4_rate_t`), its quaternion with its own rate; a torque beyond the gate is rejected."""
    q_ref, x, p, chi, qs, s, cnt, l_buf, tmp, q_hat, omega_hat, zs, wk, z, r_diag, u, diag, par, flags = (
        kernel_views(st))
    inertia = st[R_INERTIA]
    ix, iy, iz = inertia[0], inertia[1], inertia[2]
    hold_rate = flags[F_HOLD_RATE] != 0.0
    status = 0
    if in_range(torque_B, TORQUE_GATE):
        m0, m1, m2 = torque_B[0], torque_B[1], torque_B[2]
    else:  # a torque no actuator of the satellite can give is rejected: the step is torque-free
        m0, m1, m2 = 0.0, 0.0, 0.0
        status = FMU_GATED
    for k in range(N_SIGMA):
        w0, w1, w2 = chi[k, 3], chi[k, 4], chi[k, 5]
        mid0, mid1, mid2, e0, e1, e2 = rk4_rate_t(w0, w1, w2, ix, iy, iz, m0, m1, m2, h)
        if not hold_rate:
            w0, w1, w2 = mid0, mid1, mid2
        qs[k, 0], qs[k, 1], qs[k, 2], qs[k, 3] = rotvec_step_t(w0, w1, w2, h, qs[k, 0], qs[k, 1], qs[k, 2], qs[k, 3])
        chi[k, 3], chi[k, 4], chi[k, 5] = e0, e1, e2
    return status


@njit(inline="always")
def usquesd_outputs(st):
    """``omega_hat``: the predicted rate at ``t + h``; ``diag`` (:func:`usquesd_diagnostics`)."""
    q_ref, x, p, chi, qs, s, cnt, l_buf, tmp, q_hat, omega_hat, zs, wk, z, r_diag, u, diag, par, flags = (
        kernel_views(st))
    for i in range(3):
        omega_hat[i] = x[3 + i]
    usquesd_diagnostics(x, p, s, diag)


@njit
def usquesd_diagnostics(x, p, s, diag):
    """``diag = [sigma_att, sigma_omega, dp_norm]`` from the filter state (the FMU's diagnostic
    outputs, in the order the FMU declares them)."""
    diag[0] = math.sqrt(max(p[0, 0] + p[1, 1] + p[2, 2], 0.0))
    diag[1] = math.sqrt(max(p[3, 3] + p[4, 4] + p[5, 5], 0.0))
    diag[2] = s[S_DP_NORM]


@njit
def usquesd_on_update(st, q_adcs, omega_adcs):
    """The reset at an ADCS update (module docstring) on the state buffer."""
    q_ref, x, p, chi, qs, s, cnt, l_buf, tmp, q_hat, omega_hat, zs, wk, z, r_diag, u, diag, par, flags = (
        kernel_views(st))
    reset_attitude(q_ref, q_hat, x, p, q_adcs, par[P_SR2])
    if flags[F_RESET_RATE] != 0.0:
        sro2 = par[P_SRO2]
        for i in range(3):
            x[3 + i] = omega_adcs[i]
            for j in range(3):
                p[3 + i, 3 + j] = sro2 if i == j else 0.0


@njit
def usquesd_step(st, h, omega_gyro_L, b_magn_L, b_N, q_adcs, omega_adcs, count, torque_B):
    """One USQUESD step (module docstring) on the state buffer ``st`` (``estimator_src.unscented``
    slots), from the samples as the LCT delivers them: the unscented engine
    (``estimator_src.unscented.unscented_step``) with USQUESD's model set, its update's sigma points drawn
    afresh. Afterwards ``q_hat``, ``omega_hat`` (the predicted rate) and ``diag``
    (:func:`usquesd_diagnostics`) of ``st`` hold the outputs at ``t + h``. Allocates nothing. Returns
    ``FMU_REPAIRED`` when a covariance repair is due to be logged, else ``FMU_GATED`` when a sample was
    rejected, else 0."""
    return unscented_step(st, h, omega_gyro_L, b_magn_L, b_N, q_adcs, omega_adcs, count, torque_B, True,
                          usquesd_on_update, usquesd_measure, usquesd_process_noise, usquesd_propagate,
                          usquesd_outputs)


class Usquesd(FilterState, EstimatorCore):
    """USQUESD estimator core (see the module docstring).

    ``tuning``/``regime`` select the preset of :mod:`estimator_src.tuning`; ``overrides`` replace
    fields (``sigma_Q_omega``, ``sigma_Q_dp``, ``sigma_gyro``, ``sigma_magn``, ``omega0``,
    ``sigma_omega0``, ``sigma_dp0``, ``sigma_reset_att``, ``sigma_reset_omega``; negative keeps
    the preset). ``omega0_B`` (3 values, rad/s) sets the initial rate per axis instead of the
    preset's scalar. ``inertia`` is the diagonal principal inertia, kg m^2. ``reset_rate`` and
    ``hold_rate``: see the module docstring.

    The whole filter state lives in one buffer (``estimator_src.unscented.FilterState``); a step is
    one compiled call (:func:`usquesd_step`), and an FMU step one more (:func:`usquesd_fmu_step`).
    """

    _NAME = "USQUESD"
    _N_DIAG = 3
    _STEP = staticmethod(usquesd_step)

    def __init__(self, reset: bool = True, q0=(0.0, 0.0, 0.0, 1.0), tuning: int = CONSISTENT,
                 regime: int = DYNAMIC, tun: UsquesdTuning | None = None, omega0_B=None,
                 inertia=INERTIA_DEFAULT, reset_rate: bool = False, hold_rate: bool = False, **overrides):
        self._init_state()
        super().__init__(reset, q0)
        self.tun = (tun or usquesd_tuning(tuning, regime)).with_overrides(**overrides)
        t = self.tun
        inertia = np.array(inertia, dtype=float)
        if inertia.shape != (3,) or not (inertia > 0.0).all():
            raise ValueError(f"inertia must be three positive principal moments, got {inertia}")
        par = self._v["par"]
        par[P_SIGMA_Q_DP], par[P_SIGMA_Q_OMEGA] = t.sigma_Q_dp, t.sigma_Q_omega
        par[P_SIGMA_GYRO], par[P_SIGMA_MAGN] = t.sigma_gyro, t.sigma_magn
        par[P_SR2], par[P_SRO2] = t.sigma_reset_att**2, t.sigma_reset_omega**2
        self._v["inertia"][:] = inertia
        self.reset_rate = bool(reset_rate)
        self.hold_rate = bool(hold_rate)
        self.q_ref = self.q0
        self.x[3:] = t.omega0 if omega0_B is None else np.asarray(omega0_B, dtype=float)
        self.P = np.diag([t.sigma_dp0**2] * 3 + [t.sigma_omega0**2] * 3)  # Eq. 21
        self.omega_hat = self.x[3:]
        usquesd_diagnostics(self.x, self.P, self.s, self.diag)

    @property
    def inertia(self) -> np.ndarray:
        """Diagonal principal inertia, kg m^2 (a view of the state buffer)."""
        return self._v["inertia"]

    @property
    def reset_rate(self) -> bool:
        return bool(self._v["flags"][F_RESET_RATE])

    @reset_rate.setter
    def reset_rate(self, value):
        self._v["flags"][F_RESET_RATE] = 1.0 if value else 0.0

    @property
    def hold_rate(self) -> bool:
        return bool(self._v["flags"][F_HOLD_RATE])

    @hold_rate.setter
    def hold_rate(self, value):
        self._v["flags"][F_HOLD_RATE] = 1.0 if value else 0.0

