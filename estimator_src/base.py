"""What every LCT estimator core shares: the ADCS-update detection and the reset policy.

The LCT receives ``q_adcs``/``omega_adcs`` from the ADCS at 1 Hz together with a counter
``adcs_count`` (ICD). A change of the counter is an ADCS update. With ``reset=True`` (the
paper's set-up) the estimator then replaces its attitude by ``q_adcs``; with ``reset=False``
(the paper's convergence study, Table 3) it never does, and starts from its own ``q0``.

Step semantics (``shared/ICD.md``, issue 4): ``step(h, ...)`` is called at a communication
point ``t`` with the inputs sampled at ``t``. The estimator first handles an update and
corrects with the measurements of ``t``, then propagates to ``t + h``; afterwards
``q_hat``/``omega_hat`` are the estimate at ``t + h``.
"""

from __future__ import annotations

import numpy as np


class EstimatorCore:
    """Base class of the estimator cores.

    Subclasses implement :meth:`on_update` (an ADCS update arrived, and ``reset`` is true),
    :meth:`on_first` (the first step: initialise) and :meth:`advance` (correct at ``t``, then
    propagate to ``t + h``). All vectors are float64 arrays; the inputs are in the frames of
    the ICD (gyro and magnetometer in the LCT frame, ``b_ref`` inertial, the rest body).

    Attributes ``q_hat`` (scalar-last q_BN) and ``omega_hat`` (rad/s, body) hold the estimate.
    """

    def __init__(self, reset: bool = True, q0=(0.0, 0.0, 0.0, 1.0)):
        self.reset = bool(reset)
        self.q0 = np.array(q0, dtype=float)
        self.q0 /= np.linalg.norm(self.q0)
        self.q_hat = self.q0.copy()
        self.omega_hat = np.zeros(3)
        self.last_count: int | None = None
        self.n_updates = 0

    def step(self, h, omega_gyro_L, b_magn_L, b_ref_N, q_adcs, omega_adcs, adcs_count, torque_B):
        """Advance the estimate from ``t`` to ``t + h`` (see the module docstring)."""
        count = int(adcs_count)
        if self.last_count is None:
            self.last_count = count
            self.on_first(q_adcs, omega_adcs, count > 0)
        elif count != self.last_count:
            self.last_count = count
            self.n_updates += 1
            if self.reset:
                self.on_update(q_adcs, omega_adcs)
        self.advance(h, omega_gyro_L, b_magn_L, b_ref_N, q_adcs, omega_adcs, torque_B)

    def on_first(self, q_adcs, omega_adcs, have_update: bool):
        """First step: with ``reset`` and an ADCS update available, start from it; else from q0."""
        if self.reset and have_update:
            self.on_update(q_adcs, omega_adcs)

    def on_update(self, q_adcs, omega_adcs):  # pragma: no cover - abstract
        raise NotImplementedError

    def advance(self, h, omega_gyro_L, b_magn_L, b_ref_N, q_adcs, omega_adcs, torque_B):
        """Default: hold the estimate (discretization)."""
