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

from estimator_src.base import (
    SIMPLE_SIZE,
    SQ_HAT,
    SW_HAT,
    EstimatorCore,
    SimpleState,
    update_due,
)
from lct_common.attitude import quat_mult_t, rotvec_quat_t
from lct_common.jit import njit

LINEAR, GEODESIC = 0, 1

# the state after the shared slots of estimator_src.base.SimpleState
X_QK, X_QKM1, X_HAVE_KM1, X_INTERVAL, X_ELAPSED, X_PHI, X_N_USED, X_METHOD = (
    SIMPLE_SIZE, SIMPLE_SIZE + 4, SIMPLE_SIZE + 8, SIMPLE_SIZE + 9, SIMPLE_SIZE + 10, SIMPLE_SIZE + 11,
    SIMPLE_SIZE + 14, SIMPLE_SIZE + 15)
"""Slots: q_k (4), q_{k-1} (4), whether q_{k-1} exists, t_k - t_{k-1} (s), t - t_k (s), phi (3, rad), the
number of updates used, the method."""
X_SIZE = SIMPLE_SIZE + 16


def rotvec_of(dq: np.ndarray) -> np.ndarray:
    """Rotation vector ``phi`` with ``quat_from_rotvec(phi) = +-dq`` (shorter rotation)."""
    return np.array(rotvec_of_t(dq[0], dq[1], dq[2], dq[3]))


@njit
def rotvec_of_t(d0, d1, d2, d3):
    """:func:`rotvec_of` on components, as a 3-tuple."""
    if d3 < 0.0:
        d0, d1, d2, d3 = -d0, -d1, -d2, -d3
    nv = math.sqrt(d0 * d0 + d1 * d1 + d2 * d2)
    if nv < 1e-15:
        return 2.0 * d0, 2.0 * d1, 2.0 * d2
    k = 2.0 * math.atan2(nv, d3) / nv
    return k * d0, k * d1, k * d2


@njit
def extrapolation_on_update(st, q_adcs, omega_adcs):
    """An ADCS update (module docstring) on the state buffer."""
    if st[X_N_USED] > 0.0:
        # q_{k-1}: the previous update in the hemisphere of the new one (align_hemisphere)
        dot = 0.0
        for i in range(4):
            dot += st[X_QK + i] * q_adcs[i]
        sign = -1.0 if dot < 0.0 else 1.0
        for i in range(4):
            st[X_QKM1 + i] = sign * st[X_QK + i]
        st[X_HAVE_KM1] = 1.0
        st[X_INTERVAL] = st[X_ELAPSED]
        # phi of dq = q_k (x) q_{k-1}^-1 (error_quat)
        e0, e1, e2, e3 = quat_mult_t(q_adcs[0], q_adcs[1], q_adcs[2], q_adcs[3],
                                     -st[X_QKM1], -st[X_QKM1 + 1], -st[X_QKM1 + 2], st[X_QKM1 + 3])
        st[X_PHI], st[X_PHI + 1], st[X_PHI + 2] = rotvec_of_t(e0, e1, e2, e3)
    st[X_N_USED] += 1.0
    for i in range(4):
        st[X_QK + i] = q_adcs[i]
        st[SQ_HAT + i] = q_adcs[i]
    st[X_ELAPSED] = 0.0
    interval = st[X_INTERVAL]
    for i in range(3):
        st[SW_HAT + i] = st[X_PHI + i] / interval if st[X_HAVE_KM1] != 0.0 and interval > 0.0 else omega_adcs[i]


@njit
def extrapolation_step(st, h, q_adcs, omega_adcs, count):
    """``EstimatorCore.step`` compiled on the state buffer: take an ADCS update, then extrapolate to
    ``t + h``."""
    if update_due(st, count):
        extrapolation_on_update(st, q_adcs, omega_adcs)
    # q_hat at t + h (module docstring); held until two updates
    st[X_ELAPSED] += h
    interval = st[X_INTERVAL]
    if st[X_HAVE_KM1] == 0.0 or not interval > 0.0:
        return 0
    s = st[X_ELAPSED] / interval
    if st[X_METHOD] == LINEAR:
        q1 = st[X_QK] + s * (st[X_QK] - st[X_QKM1])
        q2 = st[X_QK + 1] + s * (st[X_QK + 1] - st[X_QKM1 + 1])
        q3 = st[X_QK + 2] + s * (st[X_QK + 2] - st[X_QKM1 + 2])
        q4 = st[X_QK + 3] + s * (st[X_QK + 3] - st[X_QKM1 + 3])
        n = math.sqrt(q1 * q1 + q2 * q2 + q3 * q3 + q4 * q4)
        if not (n > 0.0) or not math.isfinite(n):
            raise ValueError("quaternion with zero or non-finite norm")
        st[SQ_HAT], st[SQ_HAT + 1], st[SQ_HAT + 2], st[SQ_HAT + 3] = q1 / n, q2 / n, q3 / n, q4 / n
    else:
        r1, r2, r3, r4 = rotvec_quat_t(s * st[X_PHI], s * st[X_PHI + 1], s * st[X_PHI + 2])
        st[SQ_HAT], st[SQ_HAT + 1], st[SQ_HAT + 2], st[SQ_HAT + 3] = quat_mult_t(
            r1, r2, r3, r4, st[X_QK], st[X_QK + 1], st[X_QK + 2], st[X_QK + 3])
    return 0


class Extrapolation(SimpleState, EstimatorCore):
    """Extrapolation from the two most recent ADCS updates (see the module docstring). The state
    lives in a buffer (``estimator_src.base.SimpleState`` and the ``X_*`` slots); a step is one
    compiled call (:func:`extrapolation_step`)."""

    _ST_SIZE = X_SIZE

    def __init__(self, reset: bool = True, q0=(0.0, 0.0, 0.0, 1.0), method: int = LINEAR):
        super().__init__(reset, q0)
        if int(method) not in (LINEAR, GEODESIC):
            raise ValueError(f"method must be 0 (linear) or 1 (geodesic), got {method}")
        self.method = int(method)
        self._st[X_METHOD] = self.method
        self._st[X_QK:X_QK + 4] = self.q_hat

    @property
    def q_k(self) -> np.ndarray:
        return self._st[X_QK:X_QK + 4]

    @property
    def q_km1(self) -> np.ndarray | None:
        return self._st[X_QKM1:X_QKM1 + 4] if self._st[X_HAVE_KM1] else None

    @property
    def interval(self) -> float:
        """``t_k - t_{k-1}``, s (sum of the steps between the two updates)."""
        return float(self._st[X_INTERVAL])

    @property
    def elapsed(self) -> float:
        """``t - t_k``, s."""
        return float(self._st[X_ELAPSED])

    @property
    def phi(self) -> np.ndarray:
        """Rotation vector from ``q_{k-1}`` to ``q_k``, rad."""
        return self._st[X_PHI:X_PHI + 3]

    def step(self, h, omega_gyro_L, b_magn_L, b_ref_N, q_adcs, omega_adcs, adcs_count, torque_B):
        """``EstimatorCore.step`` in one compiled call (:func:`extrapolation_step`)."""
        extrapolation_step(self._st, h, q_adcs, omega_adcs, int(adcs_count))
