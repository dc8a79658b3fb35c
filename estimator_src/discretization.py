"""Discretization: the ADCS attitude held between updates (paper, "Discretization and Linear
Extrapolation of the Attitude").

``q_hat`` is ``q_adcs`` taken at each ADCS update (a change of ``adcs_count``) and held constant
for the whole 1 s interval; ``omega_hat`` is ``omega_adcs`` held likewise. It is the baseline
every other estimator is compared against (paper Eq. 27).
"""

from __future__ import annotations

import numpy as np

from estimator_src.base import EstimatorCore


class Discretization(EstimatorCore):
    """Zero-order hold of the ADCS telemetry. With ``reset=False`` it holds ``q0`` forever."""

    def on_update(self, q_adcs, omega_adcs):
        self.q_hat = np.array(q_adcs, dtype=float)
        self.omega_hat = np.array(omega_adcs, dtype=float)
