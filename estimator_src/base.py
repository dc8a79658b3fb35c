"""What every LCT estimator core shares: the ADCS-update detection and the reset policy.

The LCT receives ``q_adcs``/``omega_adcs`` from the ADCS at 1 Hz together with a counter
``adcs_count`` (the estimator interface). A change of the counter is an ADCS update. With ``reset=True`` (the
paper's set-up) the estimator then replaces its attitude by ``q_adcs``; with ``reset=False``
(the paper's convergence study, Table 3) it never does, and starts from its own ``q0``.

Step semantics: ``step(h, ...)`` is called at a communication
point ``t`` with the inputs sampled at ``t``. The estimator first handles an update and
corrects with the measurements of ``t``, then propagates to ``t + h``; afterwards
``q_hat``/``omega_hat`` are the estimate at ``t + h``.
"""

from __future__ import annotations

import numpy as np

from lct_common.jit import njit
from lct_common.kernel_status import FMU_BAD_INPUT, FMU_GATED, FMU_NONFINITE, FMU_REPAIRED  # noqa: F401
from plant_src.params import PlantParams

MAX_STEP = 0.1
"""Longest step an estimator takes, s (20 LCT samples). The estimators are discrete filters of the
200 Hz samples, each held over its step: over a longer step a held sample describes nothing, and
USQUESD's RK4 step of Euler's equations needs ``h |omega|`` well below its stability bound of 2.8
(4.8 rad/s, the gyro gate, times 0.1 s is 0.48). A longer step is refused like a bad input."""

# -- the sensors' physical range: a sample beyond it cannot come from the sensor -----------------------------
_SENSORS = PlantParams()  # the sensors' data-sheet figures have one home: the plant's parameter defaults
GYRO_FULL_SCALE = _SENSORS.gyro_full_scale
"""IAM-20380 full-scale range, rad/s, where its output word saturates (2^15 counts / 131 LSB/(deg/s))."""
MAGN_FULL_SCALE = _SENSORS.magn_range
"""RM-3100 measurement range, T (+-800 uT per axis)."""
GATE_MARGIN = 1.1
"""A sample is rejected when a component exceeds the full scale by more than this factor (a margin for
scale-factor error and for a saturated sample, which is a real if clipped measurement)."""
GYRO_GATE = GATE_MARGIN * GYRO_FULL_SCALE
"""Largest accepted gyro component, rad/s (4.80 rad/s = 275 deg/s)."""
MAGN_GATE = GATE_MARGIN * MAGN_FULL_SCALE
"""Largest accepted magnetometer component, T (880 uT); the reference field ``b_ref`` is held to it too."""
TORQUE_GATE = 1.0
"""Largest accepted component of USQUESD's torque input, N.m: 500 times what the four wheels give
(2 mN.m each), far beyond any disturbance of a 6U CubeSat (about 1e-7 N.m)."""


@njit
def in_range(v, gate):
    """True when every component of the 3-vector ``v`` lies in ``[-gate, gate]``."""
    return abs(v[0]) <= gate and abs(v[1]) <= gate and abs(v[2]) <= gate


# -- the state buffer of the simple cores (discretization, propagation) --------------------------------
SQ_HAT, SW_HAT, S_STARTED, S_LAST_COUNT, S_N_UPDATES, S_RESET = 0, 4, 7, 8, 9, 10
SIMPLE_SIZE = 11
"""Slots: q_hat (4), omega_hat (3), started flag, last adcs_count, number of updates, reset flag."""


assert (S_LAST_COUNT, S_N_UPDATES) == (S_STARTED + 1, S_STARTED + 2)  # the counter block of update_taken


@njit
def update_taken(cnt, reset, count):
    """The ADCS-update detection of :meth:`EstimatorCore.step`, compiled, on a counter block
    ``cnt = [started, last count, number of updates]``: True when the core must take the update now
    (first step with ``count > 0``, or a changed count, and ``reset``). Every core's compiled step
    uses it (the filters' ``R_CNT`` row, the simple cores' ``S_STARTED`` slots)."""
    if cnt[0] == 0.0:
        cnt[0] = 1.0
        cnt[1] = count
        return reset and count > 0
    if count != cnt[1]:
        cnt[1] = count
        cnt[2] += 1.0
        return reset
    return False


@njit
def update_due(st, count):
    """:func:`update_taken` on a simple state buffer."""
    return update_taken(st[S_STARTED:S_STARTED + 3], st[S_RESET] != 0.0, count)


class EstimatorCore:
    """Base class of the estimator cores.

    A core keeps its state in a float64 buffer and implements :meth:`step`, one compiled call (its
    only entry point) that takes an ADCS update (:func:`update_taken`), corrects with the samples of
    ``t`` and propagates to ``t + h``. All vectors are float64 arrays; the inputs are in the frames
    of the interface (gyro and magnetometer in the LCT frame, ``b_ref`` inertial, the rest body).

    Attributes ``q_hat`` (scalar-last q_BN) and ``omega_hat`` (rad/s, body) hold the estimate.
    """

    max_step = MAX_STEP
    """Longest step an FMU of the core takes, s."""

    def __init__(self, reset: bool = True, q0=(0.0, 0.0, 0.0, 1.0)):
        self.reset = bool(reset)
        self.q0 = np.array(q0, dtype=float)
        self.q0 /= np.linalg.norm(self.q0)
        self.q_hat = self.q0.copy()
        self.omega_hat = np.zeros(3)
        self.last_count: int | None = None
        self.n_updates = 0

    def step(self, h, omega_gyro_L, b_magn_L, b_ref_N, q_adcs, omega_adcs, adcs_count, torque_B):  # pragma: no cover
        """Advance the estimate from ``t`` to ``t + h`` (see the module docstring)."""
        raise NotImplementedError

    def restore_backup(self):  # pragma: no cover - every core overrides it
        """Put the state back from the backup kept behind it in ``_full`` (a step that failed after saving
        it there)."""
        raise NotImplementedError


class SimpleState:
    """The Python face of a simple core's state buffer ``self._st`` (:data:`SIMPLE_SIZE` values): the
    attributes ``q_hat``, ``omega_hat``, ``last_count``, ``n_updates`` and ``reset`` read and write it,
    so the core's compiled step sees them. Mixed in before :class:`EstimatorCore`."""

    _ST_SIZE = SIMPLE_SIZE
    """Length of the buffer (a core may keep more state after the shared slots)."""

    def __init__(self, reset: bool = True, q0=(0.0, 0.0, 0.0, 1.0)):
        # the state and, after it, the room for a backup of it
        self._full = np.zeros(2 * self._ST_SIZE)
        self._st = self._full[:self._ST_SIZE]
        super().__init__(reset, q0)

    def restore_backup(self):
        self._st[:] = self._full[self._ST_SIZE:]

    @property
    def q_hat(self):
        return self._st[SQ_HAT:SQ_HAT + 4]

    @q_hat.setter
    def q_hat(self, value):
        self._st[SQ_HAT:SQ_HAT + 4] = value

    @property
    def omega_hat(self):
        return self._st[SW_HAT:SW_HAT + 3]

    @omega_hat.setter
    def omega_hat(self, value):
        self._st[SW_HAT:SW_HAT + 3] = value

    @property
    def last_count(self):
        return int(self._st[S_LAST_COUNT]) if self._st[S_STARTED] != 0.0 else None

    @last_count.setter
    def last_count(self, value):
        self._st[S_STARTED] = 0.0 if value is None else 1.0
        self._st[S_LAST_COUNT] = 0.0 if value is None else float(value)

    @property
    def n_updates(self):
        return int(self._st[S_N_UPDATES])

    @n_updates.setter
    def n_updates(self, value):
        self._st[S_N_UPDATES] = value

    @property
    def reset(self):
        return bool(self._st[S_RESET])

    @reset.setter
    def reset(self, value):
        self._st[S_RESET] = 1.0 if value else 0.0
