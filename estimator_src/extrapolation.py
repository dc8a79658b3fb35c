"""Linear extrapolation of the ADCS attitude (paper, "Discretization and Linear Extrapolation of
the Attitude").

The paper: "q_extrap is computed from the two previously computed quaternions with a step size of
0.005 s ... the extrapolation is performed in between the ADCS updates and every 1 s the value of
q_extrap is reset to q_ADCS". Read literally, extrapolating from the two previous *LCT* outputs
would only ever repeat the held value (both equal q_ADCS right after a reset); the sound reading,
taken here, extrapolates from the two most recent *ADCS updates* ``q_{k-1}`` (at ``t_{k-1}``) and
``q_k`` (at ``t_k``), evaluated at every LCT step and restarted from ``q_k`` at each update:

- ``method = 0`` (default, "linear"): linear in the quaternion components, then normalised::

      s = (t - t_k) / (t_k - t_{k-1}),   q_hat(t) = normalise(q_k + s (q_k - q_{k-1}))

  with ``q_{k-1}`` first put in the hemisphere of ``q_k`` (the sign of a quaternion is free);
- ``method = 1`` ("geodesic", slerp-like): the rotation from ``q_{k-1}`` to ``q_k`` continued at
  its constant rate, ``q_hat(t) = dq^s (x) q_k`` with ``dq = q_k (x) q_{k-1}^-1``.

Both agree to first order in the rotation over one interval; the linear one is what the paper
names. Until two updates have arrived the estimate is held (discretization). ``omega_hat`` is
the body rate of that constant-rate rotation, ``phi / (t_k - t_{k-1})`` with ``phi`` the rotation
vector of ``dq`` (``omega_adcs`` until two updates have arrived).

Reset: an update restarts the extrapolation from ``q_k``; nothing else is carried. With
``reset=False`` the ADCS updates are not used at all and the estimate stays at ``q0`` (the
extrapolation has no source of attitude other than the updates).
"""

from __future__ import annotations

import math

import numpy as np

from estimator_src.base import EstimatorCore
from lct_common.attitude import align_hemisphere, error_quat, quat_from_rotvec, quat_mult, quat_normalize
from lct_common.jit import njit

LINEAR, GEODESIC = 0, 1


def rotvec_of(dq: np.ndarray) -> np.ndarray:
    """Rotation vector ``phi`` with ``quat_from_rotvec(phi) = +-dq`` (shorter rotation)."""
    d = dq if dq[3] >= 0.0 else -dq
    nv = math.sqrt(d[0] ** 2 + d[1] ** 2 + d[2] ** 2)
    if nv < 1e-15:
        return 2.0 * d[:3].copy()
    return (2.0 * math.atan2(nv, d[3]) / nv) * d[:3]


@njit
def extrapolate(method, s, q_k, q_km1, phi):
    """``q_hat`` at ``s = (t - t_k) / (t_k - t_{k-1})`` (module docstring), in one compiled call."""
    if method == LINEAR:
        return quat_normalize(q_k + s * (q_k - q_km1))
    return quat_mult(quat_from_rotvec(s * phi), q_k)


class Extrapolation(EstimatorCore):
    """Extrapolation from the two most recent ADCS updates (see the module docstring)."""

    def __init__(self, reset: bool = True, q0=(0.0, 0.0, 0.0, 1.0), method: int = LINEAR):
        super().__init__(reset, q0)
        if int(method) not in (LINEAR, GEODESIC):
            raise ValueError(f"method must be 0 (linear) or 1 (geodesic), got {method}")
        self.method = int(method)
        self.q_k = self.q_hat.copy()
        self.q_km1: np.ndarray | None = None
        self.interval = 0.0  # t_k - t_{k-1}, s (sum of the steps between the two updates)
        self.elapsed = 0.0  # t - t_k, s
        self.phi = np.zeros(3)  # rotation vector from q_{k-1} to q_k, rad
        self.n_updates_used = 0

    def on_update(self, q_adcs, omega_adcs):
        q_new = np.array(q_adcs, dtype=float)
        if self.n_updates_used > 0:
            self.q_km1 = align_hemisphere(self.q_k, q_new)
            self.interval = self.elapsed
            self.phi = rotvec_of(error_quat(q_new, self.q_km1))
        self.n_updates_used += 1
        self.q_k = q_new
        self.elapsed = 0.0
        self.q_hat = q_new.copy()
        self.omega_hat = np.array(omega_adcs, dtype=float)
        if self.q_km1 is not None and self.interval > 0.0:
            self.omega_hat = self.phi / self.interval

    def advance(self, h, omega_gyro_L, b_magn_L, b_ref_N, q_adcs, omega_adcs, torque_B):
        self.elapsed += h
        if self.q_km1 is None or not self.interval > 0.0:
            return
        self.q_hat = extrapolate(self.method, self.elapsed / self.interval, self.q_k, self.q_km1, self.phi)
