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
"""

from __future__ import annotations

import numpy as np

from estimator_src.base import EstimatorCore
from lct_common.attitude import R_LCT_B, quat_propagate
from lct_common.jit import njit


@njit
def propagate_gyro(q, omega_gyro_L, h, omega_B):
    """One step: ``omega_B = R_B<-LCT omega_gyro`` (written in place; Eq. 1, ``R_B<-LCT = R_LCT<-B``),
    then the exact step of Eq. 6-7 for the held rate; returns ``q(t + h)``. One compiled call."""
    for i in range(3):
        acc = 0.0
        for j in range(3):
            acc += R_LCT_B[i, j] * omega_gyro_L[j]
        omega_B[i] = acc
    return quat_propagate(q, omega_B, h)


class Propagation(EstimatorCore):
    """Gyro propagation of the last ADCS attitude (see the module docstring)."""

    def on_update(self, q_adcs, omega_adcs):
        self.q_hat = np.array(q_adcs, dtype=float)

    def advance(self, h, omega_gyro_L, b_magn_L, b_ref_N, q_adcs, omega_adcs, torque_B):
        self.omega_hat = np.empty(3)
        self.q_hat = propagate_gyro(self.q_hat, np.asarray(omega_gyro_L, dtype=float), h, self.omega_hat)
