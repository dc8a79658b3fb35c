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

import math

import numpy as np

from lct_common.jit import njit
from lct_common.kernel_status import FMU_BAD_INPUT, FMU_GATED, FMU_NONFINITE, FMU_REPAIRED  # noqa: F401

# -- the FMU fast path -----------------------------------------------------------------------------------
# An FMU adapter (lct_common.fmu_adapter.EstimatorSlave) keeps all Real variables in one value array
# ``r``. A core with a compiled step offers ``fmu_kernel() -> (kernel, state)``; the adapter then makes
# a whole step with one call ``kernel(r, state, lay, adcs_count, h, tol)``: check the inputs, step,
# write the outputs into ``r``. ``lay`` (int64) says where the variables are in ``r``:
L_GYRO, L_MAGN, L_BREF, L_QADCS, L_WADCS, L_TORQUE, L_QHAT, L_WHAT, L_DIAG, L_NDIAG, L_NRUNS = range(11)
"""Slots of ``lay``: first index in ``r`` of omega_gyro, b_magn, b_ref, q_adcs, omega_adcs, torque (-1:
none), q_hat, omega_hat, the diagnostics (-1: none), their number, then the number of runs of inputs to
check for finiteness followed by the runs (start, stop), then the number of unit-quaternion inputs
followed by their first indices."""
# Its return codes (lct_common.kernel_status): 0 a plain step; FMU_REPAIRED, FMU_GATED a step with something
# to log; FMU_BAD_INPUT, FMU_NONFINITE - k a refused step that changed nothing. ``state`` is the core's state
# buffer followed by as much room for its backup (:func:`fmu_split`; one argument, so the call costs no
# more than before): an FMU step saves the state there once the inputs have passed their check
# (:func:`fmu_save`), and puts it back when the step would give a non-finite output (:func:`fmu_undo`);
# after an exception the adapter puts it back.

MAX_STEP = 0.1
"""Longest step an estimator takes, s (20 LCT samples). The estimators are discrete filters of the
200 Hz samples, each held over its step: over a longer step a held sample describes nothing, and
USQUESD's RK4 step of Euler's equations needs ``h |omega|`` well below its stability bound of 2.8
(4.8 rad/s, the gyro gate, times 0.1 s is 0.48). A longer step is refused like a bad input."""

# -- the sensors' physical range: a sample beyond it cannot come from the sensor -----------------------------
GYRO_FULL_SCALE = 250.0 * math.pi / 180.0
"""IAM-20380 full-scale range, rad/s (+-250 deg/s; its 16-bit output saturates at 250.1 deg/s)."""
MAGN_FULL_SCALE = 800e-6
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


def fmu_layout(idx: dict, runs, quats) -> np.ndarray:
    """``lay`` from ``idx`` (keys ``gyro, magn, bref, qadcs, wadcs, torque, qhat, what, diag, ndiag``)
    and the check plan: ``runs`` (start, stop) pairs and ``quats`` first indices."""
    head = [idx[k] for k in ("gyro", "magn", "bref", "qadcs", "wadcs", "torque", "qhat", "what", "diag", "ndiag")]
    runs = [int(v) for pair in runs for v in pair]
    return np.array(head + [len(runs) // 2] + runs + [len(quats)] + [int(q) for q in quats], dtype=np.int64)


@njit
def fmu_inputs_ok(r, lay, h, tol):
    """The per-step check of an FMU step: ``h`` in ``(0, MAX_STEP]``, every input of the runs finite,
    every quaternion input of unit norm within ``tol``. Only says yes or no; on no, the adapter's
    slow path names the variable."""
    if not (0.0 < h <= MAX_STEP):
        return False
    n_runs = lay[L_NRUNS]
    for k in range(n_runs):
        for i in range(lay[L_NRUNS + 1 + 2 * k], lay[L_NRUNS + 2 + 2 * k]):
            if not math.isfinite(r[i]):
                return False
    o = L_NRUNS + 1 + 2 * n_runs
    for k in range(lay[o]):
        j = lay[o + 1 + k]
        nq = math.sqrt(r[j] * r[j] + r[j + 1] * r[j + 1] + r[j + 2] * r[j + 2] + r[j + 3] * r[j + 3])
        if not abs(nq - 1.0) <= tol:
            return False
    return True


@njit(inline="always")
def fmu_split(full):
    """``(state, backup)``: the two halves of an FMU step's ``state`` argument (along its first axis)."""
    n = full.shape[0] // 2
    return full[:n], full[n:]


@njit
def fmu_save(st, bk):
    """The state ``st`` of a simple core into its backup ``bk`` (same length), before an FMU step changes it
    (explicit loops: cheaper than an array assignment for a few values)."""
    for i in range(st.shape[0]):
        bk[i] = st[i]


@njit
def fmu_restore(st, bk):
    """The state ``st`` of a simple core back from its backup ``bk``."""
    for i in range(st.shape[0]):
        st[i] = bk[i]


@njit
def fmu_first_nonfinite(lay, q_hat, omega_hat, diag):
    """The slot of the first non-finite output (q_hat, omega_hat, then the diagnostics), or -1."""
    for i in range(4):
        if not math.isfinite(q_hat[i]):
            return i
    for i in range(3):
        if not math.isfinite(omega_hat[i]):
            return 4 + i
    for i in range(lay[L_NDIAG]):
        if not math.isfinite(diag[i]):
            return 7 + i
    return -1


@njit
def fmu_undo(r, st, bk, lay, q_hat, omega_hat, diag):
    """The refusal of a simple core's FMU step after :func:`fmu_write_outputs` found a non-finite output
    (``q_hat``, ``omega_hat``, ``diag``: views of the state ``st``): the state back from ``bk``, the
    outputs as they were, and ``FMU_NONFINITE - k`` (``k``: the first non-finite output slot). Kept out of
    the kernels' usual path: a call with many array arguments costs more than the step of a simple core."""
    k = fmu_first_nonfinite(lay, q_hat, omega_hat, diag)
    fmu_restore(st, bk)
    fmu_write_outputs(r, lay, q_hat, omega_hat, diag)
    return FMU_NONFINITE - k


@njit
def fmu_write_outputs(r, lay, q_hat, omega_hat, diag):
    """``q_hat``, ``omega_hat`` and the first ``lay[L_NDIAG]`` values of ``diag`` into ``r``; True when all
    of them are finite (``v * 0`` is 0 for a finite ``v`` and NaN otherwise: one sum, no branches)."""
    chk = 0.0
    o = lay[L_QHAT]
    for i in range(4):
        r[o + i] = q_hat[i]
        chk += q_hat[i] * 0.0
    o = lay[L_WHAT]
    for i in range(3):
        r[o + i] = omega_hat[i]
        chk += omega_hat[i] * 0.0
    o = lay[L_DIAG]
    for i in range(lay[L_NDIAG]):
        r[o + i] = diag[i]
        chk += diag[i] * 0.0
    return chk == 0.0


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

    def fmu_kernel(self):
        """``(kernel, state)`` of a compiled FMU step (see ``fmu_layout``; ``state``: the state buffer and
        the room for its backup, :func:`fmu_split`), or None: the adapter then calls :meth:`step` with views
        of its value array."""
        return None

    fmu_layout = staticmethod(fmu_layout)

    def undo_fmu_step(self):
        """Put the state back as the compiled FMU step saved it before it failed (the adapter calls this
        after an exception inside the step)."""
        raise NotImplementedError

    def fmu_status(self, status: int) -> str | None:
        """Called by the adapter after a compiled FMU step that returned a positive status; returns a
        warning for the FMU's log, or None."""
        if status == FMU_GATED:
            return (f"a sensor sample beyond its physical range (gyro +-{GYRO_GATE:.3g} rad/s, magnetometer"
                    f" +-{MAGN_GATE:.3g} T per axis) was rejected")
        return None


class SimpleState:
    """The Python face of a simple core's state buffer ``self._st`` (:data:`SIMPLE_SIZE` values): the
    attributes ``q_hat``, ``omega_hat``, ``last_count``, ``n_updates`` and ``reset`` read and write it,
    so the core's compiled step sees them. Mixed in before :class:`EstimatorCore`."""

    _ST_SIZE = SIMPLE_SIZE
    """Length of the buffer (a core may keep more state after the shared slots)."""

    def __init__(self, reset: bool = True, q0=(0.0, 0.0, 0.0, 1.0)):
        # the state and, after it, the backup an FMU step keeps of it (estimator_src.base.fmu_split)
        self._full = np.zeros(2 * self._ST_SIZE)
        self._st = self._full[:self._ST_SIZE]
        super().__init__(reset, q0)

    def undo_fmu_step(self):
        fmu_restore(self._st, self._full[self._ST_SIZE:])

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
