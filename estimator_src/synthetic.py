"""Synthetic truth and sensor samples for testing and benchmarking the estimator cores.

Deliberately independent of the estimators' code paths: attitude maths here goes through
``scipy.spatial.transform.Rotation`` (with the interface's ``A(q) = Rotation.from_quat(q).as_matrix().T``)
and the kinematics of paper Eq. 2 written out, never through ``lct_common.attitude``.

Two kinds of truth, sampled at the LCT interval ``dt``:

- :func:`piecewise_rate_truth`: a prescribed body rate held constant over each sample interval
  (what a zero-order-held gyro sample describes exactly); the attitude is composed exactly,
  ``A_{k+1} = exp(-[omega_k dt x]) A_k``.
- :func:`rigid_body_truth`: a rigid body with diagonal inertia under a prescribed torque, Euler's
  equations (paper Eq. 14) and the kinematics (Eq. 2) integrated together by an adaptive
  8th-order Runge-Kutta (``scipy.integrate.solve_ivp``, DOP853, rtol 1e-12).

:func:`sensors` adds what the LCT sees: gyro ``R_LCT<-B omega_B + beta_LCT + noise``,
magnetometer ``R_LCT<-B A(q) b_N + noise`` (Eq. 5) with ``b_N`` a tilted dipole along a 522 km
circular orbit (so it turns with the orbit), and the ADCS telemetry: the truth sampled every
``adcs_period`` and held, with ``adcs_count`` counting the updates (the first one at t = 0).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.integrate import solve_ivp
from scipy.spatial.transform import Rotation

R_LCT_B = np.diag([-1.0, -1.0, 1.0])  # paper Eq. 1, written again on purpose
R_EARTH = 6371.2e3
MU_EARTH = 3.986004418e14
INERTIA_BOX = np.array([8.0 / 12.0 * (0.2**2 + 0.3**2), 8.0 / 12.0 * (0.1**2 + 0.3**2),
                        8.0 / 12.0 * (0.1**2 + 0.2**2)])


@dataclass
class Truth:
    """Samples at ``t[k] = k dt``: ``q[k]`` (q_BN, scalar-last), ``omega_B[k]`` (rad/s; for the
    piecewise truth the rate over ``[t_k, t_k + dt]``), ``torque_B[k]`` (N m), ``b_N[k]`` (T)."""

    dt: float
    t: np.ndarray
    q: np.ndarray
    omega_B: np.ndarray
    torque_B: np.ndarray
    b_N: np.ndarray


def dipole_field_N(t, altitude=522.17e3, inclination=1.7016960206944713, u0=0.3, b0=3.0e-5,
                   tilt=0.17453292519943295):
    """Tilted-dipole field (T, inertial axes) along a circular orbit, at times ``t`` (s).

    Defaults: sun-synchronous-like inclination 97.5 deg, dipole tilted by 10 deg.
    """
    t = np.atleast_1d(np.asarray(t, dtype=float))
    r = R_EARTH + altitude
    u = u0 + np.sqrt(MU_EARTH / r**3) * t
    r_hat = np.stack([np.cos(u), np.sin(u) * np.cos(inclination), np.sin(u) * np.sin(inclination)], axis=1)
    m_hat = np.array([np.sin(tilt), 0.0, -np.cos(tilt)])
    scale = b0 * (R_EARTH / r) ** 3
    return scale * (3.0 * (r_hat @ m_hat)[:, None] * r_hat - m_hat[None, :])


def _quat_from_A(a):
    """q_BN (scalar-last) of attitude matrices ``a`` (inertial to body), shape (N, 3, 3)."""
    return Rotation.from_matrix(np.transpose(a, (0, 2, 1))).as_quat()


def _A_from_quat(q):
    return np.transpose(Rotation.from_quat(q).as_matrix(), (0, 2, 1))


def piecewise_rate_truth(duration, dt, omega_B, q0=(0.0, 0.0, 0.0, 1.0), field=dipole_field_N):
    """Truth for a rate held over each interval. ``omega_B`` is an (N, 3) array or ``f(t) -> (N, 3)``."""
    n = int(round(duration / dt)) + 1
    t = np.arange(n) * dt
    w = np.asarray(omega_B(t) if callable(omega_B) else omega_B, dtype=float)
    w = np.broadcast_to(w, (n, 3)).copy()
    steps = Rotation.from_rotvec(-w * dt).as_matrix()  # exp(-[phi x]) per interval
    a = np.empty((n, 3, 3))
    a[0] = _A_from_quat(np.asarray(q0, dtype=float)[None, :])[0]
    for k in range(n - 1):
        a[k + 1] = steps[k] @ a[k]
    q = _quat_from_A(a)
    return Truth(dt, t, q, w, np.zeros((n, 3)), field(t))


def _omega_kin(w):
    """Paper Eq. 2: q_dot = 1/2 M(w) q."""
    wx, wy, wz = w
    return 0.5 * np.array([[0.0, wz, -wy, wx], [-wz, 0.0, wx, wy], [wy, -wx, 0.0, wz], [-wx, -wy, -wz, 0.0]])


def default_torque(t):
    """A slowly varying torque of a few 1e-5 N m (body axes)."""
    return 2e-5 * np.array([np.sin(0.21 * t), np.cos(0.13 * t + 0.4), np.sin(0.17 * t + 1.1)])


def rigid_body_truth(duration, dt, omega0_B, q0=(0.0, 0.0, 0.0, 1.0), inertia=INERTIA_BOX,
                     torque=default_torque, field=dipole_field_N):
    """Truth of a rigid body (Euler's equations, Eq. 14, with ``torque(t)`` in N m, body axes)."""
    inertia = np.asarray(inertia, dtype=float)
    n = int(round(duration / dt)) + 1
    t = np.arange(n) * dt

    def rhs(tt, y):
        w, q = y[:3], y[3:]
        m = torque(tt)
        w_dot = (m - np.cross(w, inertia * w)) / inertia
        return np.concatenate([w_dot, _omega_kin(w) @ q])

    y0 = np.concatenate([np.asarray(omega0_B, dtype=float), np.asarray(q0, dtype=float)])
    sol = solve_ivp(rhs, (0.0, t[-1]), y0, method="DOP853", t_eval=t, rtol=1e-12, atol=1e-14)
    if not sol.success:
        raise RuntimeError(sol.message)
    w = sol.y[:3].T.copy()
    q = sol.y[3:].T
    q = q / np.linalg.norm(q, axis=1, keepdims=True)
    tq = np.array([torque(tt) for tt in t])
    return Truth(dt, t, q, w, tq, field(t))


@dataclass
class Samples:
    """Estimator inputs per sample ``k`` (the interface's frames and units)."""

    omega_gyro_L: np.ndarray
    b_magn_L: np.ndarray
    b_ref_N: np.ndarray
    q_adcs: np.ndarray
    omega_adcs: np.ndarray
    adcs_count: np.ndarray
    torque_B: np.ndarray


def sensors(truth: Truth, rng=None, sigma_gyro=0.0, bias_L=(0.0, 0.0, 0.0), sigma_magn=0.0,
            adcs_period=1.0):
    """LCT sensor samples and 1 Hz ADCS telemetry (the truth) for ``truth``.

    ``sigma_gyro`` (rad/s) and ``sigma_magn`` (T) are per-sample white-noise standard deviations.
    """
    n = truth.t.size
    rng = np.random.default_rng(0) if rng is None else rng
    gyro = truth.omega_B @ R_LCT_B.T + np.asarray(bias_L, dtype=float)
    if sigma_gyro > 0.0:
        gyro = gyro + sigma_gyro * rng.standard_normal((n, 3))
    b_B = np.einsum("nij,nj->ni", _A_from_quat(truth.q), truth.b_N)
    magn = b_B @ R_LCT_B.T
    if sigma_magn > 0.0:
        magn = magn + sigma_magn * rng.standard_normal((n, 3))
    m = int(round(adcs_period / truth.dt))
    k_upd = (np.arange(n) // m) * m
    return Samples(gyro, magn, truth.b_N.copy(), truth.q[k_upd].copy(), truth.omega_B[k_upd].copy(),
                   (np.arange(n) // m + 1).astype(np.int64), truth.torque_B.copy())


def run_core(core, truth: Truth, s: Samples, n=None):
    """Step ``core`` through the samples; returns (N, 4) ``q_hat`` aligned with ``truth.t``.

    Row 0 is the estimate before the first step; row ``k + 1`` is the estimate at ``t_{k+1}``
    after the step of sample ``k``.
    """
    n = truth.t.size if n is None else n
    out = np.empty((n, 4))
    out[0] = core.q_hat
    for k in range(n - 1):
        core.step(truth.dt, s.omega_gyro_L[k], s.b_magn_L[k], s.b_ref_N[k], s.q_adcs[k], s.omega_adcs[k],
                  s.adcs_count[k], s.torque_B[k])
        out[k + 1] = core.q_hat
    return out


def angle_errors(q_true, q_hat):
    """Rotation angle (rad) between rows of ``q_true`` and ``q_hat`` (scipy; sign-independent)."""
    return (Rotation.from_quat(q_true) * Rotation.from_quat(q_hat).inv()).magnitude()
