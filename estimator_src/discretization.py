"""Discretization: the ADCS attitude held between updates (paper, "Discretization and Linear
Extrapolation of the Attitude").

``q_hat`` is ``q_adcs`` taken at each ADCS update (a change of ``adcs_count``) and held constant
for the whole 1 s interval; ``omega_hat`` is ``omega_adcs`` held likewise. It is the baseline
every other estimator is compared against (paper Eq. 27).
"""

from __future__ import annotations

from estimator_src.base import (
    S_LAST_COUNT,
    S_STARTED,
    SQ_HAT,
    SW_HAT,
    EstimatorCore,
    SimpleState,
    update_due,
)
from lct_common.jit import njit


@njit
def discretization_step(st, q_adcs, omega_adcs, count):
    """``EstimatorCore.step`` compiled on the state buffer (``estimator_src.base.SimpleState``)."""
    if update_due(st, count):
        for i in range(4):
            st[SQ_HAT + i] = q_adcs[i]
        for i in range(3):
            st[SW_HAT + i] = omega_adcs[i]
    return 0


class Discretization(SimpleState, EstimatorCore):
    """Zero-order hold of the ADCS telemetry. With ``reset=False`` it holds ``q0`` forever."""

    def step(self, h, omega_gyro_L, b_magn_L, b_ref_N, q_adcs, omega_adcs, adcs_count, torque_B):
        """``EstimatorCore.step``: :func:`discretization_step`, called only when there is something to
        do (the first step or a changed count: the call costs more than the hold)."""
        st = self._st
        if st[S_STARTED] == 0.0 or adcs_count != st[S_LAST_COUNT]:
            discretization_step(st, q_adcs, omega_adcs, int(adcs_count))
