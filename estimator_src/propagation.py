"""Quaternion kinematics propagated with the LCT gyro (paper Eq. 6-7, "Discrete-Time Integration
of the Quaternions Kinematics").

Between ADCS updates ``q_dot = 1/2 Xi(q) omega`` (Eq. 6) is integrated at every LCT step with the
gyro rate rotated to body axes, ``omega_B = R_LCT<-B^T omega_gyro`` (Eq. 1; ``R`` is its own
inverse). The gyro sample of ``t`` is held over ``[t, t + h]`` (a zero-order hold, as the gyro
delivers it), for which the exact discrete solution is ``q(t + h) = Omega_bar(omega_B) q(t)``
(Crassidis & Markley 2003, Eq. 29-30; ``lct_common.attitude.quat_propagate``): no truncation
error beyond the hold itself, and the quaternion stays unit.

Reset: at each ADCS update ``q_hat := q_adcs``; the propagation has no other state. With
``reset=False`` it propagates from ``q0`` for the whole run. ``omega_hat`` is the gyro rate in
body axes (the rate used over the step).

Rejected samples: a gyro sample with a component beyond ``estimator_src.base.GYRO_GATE`` (1.1 times
the IAM-20380's 250 deg/s full scale) cannot come from the sensor; the step then holds the previous
step's rate (the compiled step returns ``FMU_GATED`` so that the FMU logs a warning).
"""

from __future__ import annotations

from estimator_src.base import (
    FMU_GATED,
    GYRO_GATE,
    SQ_HAT,
    SW_HAT,
    EstimatorCore,
    SimpleState,
    in_range,
    update_due,
)
from lct_common.attitude import quat_propagate_t
from lct_common.jit import njit


@njit
def propagation_step(st, h, omega_gyro_L, q_adcs, count):
    """``EstimatorCore.step`` compiled on the state buffer (``estimator_src.base.SimpleState``): take
    an ADCS update, then the exact step of Eq. 6-7 for the held rate ``omega_B = R_B<-LCT omega_gyro``
    (``R_B<-LCT = diag(-1, -1, 1)``, Eq. 1),
    with no array allocation."""
    if update_due(st, count):
        for i in range(4):
            st[SQ_HAT + i] = q_adcs[i]
    status = 0
    if in_range(omega_gyro_L, GYRO_GATE):
        w0, w1, w2 = -omega_gyro_L[0], -omega_gyro_L[1], omega_gyro_L[2]
        st[SW_HAT], st[SW_HAT + 1], st[SW_HAT + 2] = w0, w1, w2
    else:
        # a sample beyond the gyro's range is rejected: the previous step's rate is held
        w0, w1, w2 = st[SW_HAT], st[SW_HAT + 1], st[SW_HAT + 2]
        status = FMU_GATED
    st[SQ_HAT], st[SQ_HAT + 1], st[SQ_HAT + 2], st[SQ_HAT + 3] = quat_propagate_t(
        st[SQ_HAT], st[SQ_HAT + 1], st[SQ_HAT + 2], st[SQ_HAT + 3], w0, w1, w2, h)
    return status


class Propagation(SimpleState, EstimatorCore):
    """Gyro propagation of the last ADCS attitude (see the module docstring)."""

    def step(self, h, omega_gyro_L, b_magn_L, b_ref_N, q_adcs, omega_adcs, adcs_count, torque_B):
        """``EstimatorCore.step`` in one compiled call (:func:`propagation_step`)."""
        propagation_step(self._st, h, omega_gyro_L, q_adcs, int(adcs_count))
