"""The estimator FMUs' side of the estimator interface: the value-array layout, the per-step input
check and the compiled FMU step of each core, and :class:`EstimatorSlave`, the FMU class the five
estimator FMU scripts subclass.

The cores (``estimator_src``) know nothing of any of this: each offers one compiled
``step(state, ...)`` on its state buffer (with room for a backup behind it); this module wraps it into
an FMU step on the FMU's value array ``r``: check the inputs, save the state, step, write the outputs
and, if one is not finite, put the state back.
"""

from __future__ import annotations

import copy
import math

import numpy as np
from pythonfmu import DefaultExperiment
from pythonfmu.enums import Fmi2Status

from estimator_src.base import GYRO_GATE, MAGN_GATE, MAX_STEP, SQ_HAT, SW_HAT
from estimator_src.discretization import discretization_step
from estimator_src.extrapolation import extrapolation_step
from estimator_src.propagation import propagation_step
from estimator_src.unscented import R_DIAG, R_QHAT, R_WHAT, filter_ok, filter_restore, filter_save
from estimator_src.usque import usque_step
from estimator_src.usquesd import usquesd_step
from lct_common.fmu_adapter import QUAT_NORM_TOL, VectorSlave, inputs_ok
from lct_common.jit import njit, unowned
from lct_common.kernel_status import FMU_BAD_INPUT, FMU_GATED, FMU_NONFINITE, FMU_REPAIRED
from lct_common.ranges import Choice, OrPreset, Quaternion

# An FMU adapter (:class:`EstimatorSlave`) keeps all Real variables in one value array
# ``r``. The FMU class names its core's compiled FMU step in ``fmu_step`` (below, one per core); a
# whole step is then one call ``kernel(r, state, lay, adcs_count, h, tol)``: check the inputs, step,
# write the outputs into ``r``. ``lay`` (int64) says where the variables are in ``r``:
L_GYRO, L_MAGN, L_BREF, L_QADCS, L_WADCS, L_TORQUE, L_QHAT, L_WHAT, L_DIAG, L_NDIAG, L_NRUNS = range(11)
"""Slots of ``lay``: first index in ``r`` of omega_gyro, b_magn, b_ref, q_adcs, omega_adcs, torque (-1:
none), q_hat, omega_hat, the diagnostics (-1: none), their number, then the number of runs of inputs to
check for finiteness followed by the runs (start, stop), then the number of unit-quaternion inputs
followed by their first indices."""
# Its return codes (lct_common.kernel_status): 0 a plain step; FMU_REPAIRED, FMU_GATED a step with something
# to log; FMU_BAD_INPUT, FMU_NONFINITE - k a refused step that changed nothing. ``state`` is the core's state
# buffer followed by as much room for its backup (:func:`fmu_split`; one argument: each costs the call from
# Python): an FMU step saves the state there once the inputs have passed their check (:func:`fmu_save`), and
# puts it back when the step would give a non-finite output (:func:`fmu_undo`); after an exception the
# adapter puts it back.


def fmu_layout(idx: dict, runs, quats) -> np.ndarray:
    """``lay`` from ``idx`` (keys ``gyro, magn, bref, qadcs, wadcs, torque, qhat, what, diag, ndiag``)
    and the check plan: ``runs`` (start, stop) pairs and ``quats`` first indices."""
    head = [idx[k] for k in ("gyro", "magn", "bref", "qadcs", "wadcs", "torque", "qhat", "what", "diag", "ndiag")]
    runs = [int(v) for pair in runs for v in pair]
    return np.array(head + [len(runs) // 2] + runs + [len(quats)] + [int(q) for q in quats], dtype=np.int64)


@njit
def fmu_inputs_ok(r, lay, h, tol):
    """The per-step check of an FMU step: ``h`` in ``(0, MAX_STEP]``, then the adapter's input check
    (``lct_common.fmu_adapter.inputs_ok``) on the runs and quaternion starts stored in ``lay``. Only says
    yes or no; on no, the adapter's slow path names the variable."""
    if not (0.0 < h <= MAX_STEP):
        return False
    n = lay[L_NRUNS]
    o = L_NRUNS + 1 + 2 * n
    return inputs_ok(r, lay[L_NRUNS + 1:o].reshape((n, 2)), lay[o + 1:o + 1 + lay[o]], tol)


@njit(inline="always")
def fmu_split(r, full):
    """``(r, state, backup)``: the value array and the halves of an FMU step's ``state`` argument, without
    their owner (``lct_common.jit.unowned``; the caller holds both): the step's views cost no reference count."""
    full = unowned(full)
    n = full.shape[0] // 2
    return unowned(r), full[:n], full[n:]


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


@njit
def filter_undo(r, st, bk, lay):
    """The refusal of a filter's FMU step whose outputs (:func:`fmu_write_outputs`) or state
    (:func:`filter_ok`) were not all finite: the :data:`SAVED_ROWS` back from ``bk``, the outputs as they
    were, and ``FMU_NONFINITE - k`` (``k``: the first non-finite output slot, or the number of outputs for
    the filter state). Kept out of the usual path (see :func:`fmu_undo`)."""
    q_hat, omega_hat, diag = st[R_QHAT, 0:4], st[R_WHAT, 0:3], st[R_DIAG]
    k = fmu_first_nonfinite(lay, q_hat, omega_hat, diag)
    if k < 0:
        k = 7 + lay[L_NDIAG]
    filter_restore(st, bk)
    fmu_write_outputs(r, lay, q_hat, omega_hat, diag)
    return FMU_NONFINITE - k


@njit(inline="always")
def simple_fmu_end(r, st, bk, lay, status):
    """The end of a simple core's FMU step: the outputs into ``r`` and ``status`` if they are all finite,
    else the refusal (:func:`fmu_undo`)."""
    q_hat, omega_hat = st[SQ_HAT:SQ_HAT + 4], st[SW_HAT:SW_HAT + 3]
    if fmu_write_outputs(r, lay, q_hat, omega_hat, st[0:0]):
        return status
    return fmu_undo(r, st, bk, lay, q_hat, omega_hat, st[0:0])


@njit(inline="always")
def filter_fmu_end(r, st, bk, lay, status, n_diag):
    """The end of a filter's FMU step: the outputs into ``r`` and ``status`` if they and the filter state
    are all finite, else the refusal (:func:`filter_undo`)."""
    if fmu_write_outputs(r, lay, st[R_QHAT, 0:4], st[R_WHAT, 0:3], st[R_DIAG, 0:n_diag]) and filter_ok(st):
        return status
    return filter_undo(r, st, bk, lay)


# One FMU step per core, ``kernel(r, state, lay, count, h, tol)``: check the inputs (``FMU_BAD_INPUT``,
# nothing changed), save the state into its backup (``state``: both, :func:`fmu_split`), the core's step on
# views of ``r``, then the outputs, or the state back (``FMU_NONFINITE - k``).
@njit
def discretization_fmu_step(r, state, lay, count, h, tol):
    r, st, bk = fmu_split(r, state)
    if not fmu_inputs_ok(r, lay, h, tol):
        return FMU_BAD_INPUT
    fmu_save(st, bk)
    qa, wa = lay[L_QADCS], lay[L_WADCS]
    return simple_fmu_end(r, st, bk, lay, discretization_step(st, r[qa:qa + 4], r[wa:wa + 3], count))


@njit
def propagation_fmu_step(r, state, lay, count, h, tol):
    r, st, bk = fmu_split(r, state)
    if not fmu_inputs_ok(r, lay, h, tol):
        return FMU_BAD_INPUT
    fmu_save(st, bk)
    g, qa = lay[L_GYRO], lay[L_QADCS]
    return simple_fmu_end(r, st, bk, lay, propagation_step(st, h, r[g:g + 3], r[qa:qa + 4], count))


@njit
def extrapolation_fmu_step(r, state, lay, count, h, tol):
    r, st, bk = fmu_split(r, state)
    if not fmu_inputs_ok(r, lay, h, tol):
        return FMU_BAD_INPUT
    fmu_save(st, bk)
    qa, wa = lay[L_QADCS], lay[L_WADCS]
    return simple_fmu_end(r, st, bk, lay, extrapolation_step(st, h, r[qa:qa + 4], r[wa:wa + 3], count))


@njit(inline="always")
def filter_fmu_step(step, n_diag, r, state, lay, count, h, tol):
    """A filter's FMU step with its compiled ``step`` (an FMU without a torque input hands it an empty
    slice, which it does not read)."""
    r, st, bk = fmu_split(r, state)
    if not fmu_inputs_ok(r, lay, h, tol):
        return FMU_BAD_INPUT
    filter_save(st, bk)
    g, m, b, qa, wa, tq = lay[L_GYRO], lay[L_MAGN], lay[L_BREF], lay[L_QADCS], lay[L_WADCS], max(lay[L_TORQUE], 0)
    status = step(st, h, r[g:g + 3], r[m:m + 3], r[b:b + 3], r[qa:qa + 4], r[wa:wa + 3], count,
                  r[tq:tq + 3 * (lay[L_TORQUE] >= 0)])
    return filter_fmu_end(r, st, bk, lay, status, n_diag)


@njit
def usque_fmu_step(r, state, lay, count, h, tol):
    return filter_fmu_step(usque_step, 6, r, state, lay, count, h, tol)


@njit
def usquesd_fmu_step(r, state, lay, count, h, tol):
    return filter_fmu_step(usquesd_step, 3, r, state, lay, count, h, tol)


def gated_warning() -> str:
    """The warning logged when a compiled step rejected a sensor sample beyond its physical range (the
    native twins log the same text: ``orchestrator.native`` writes it into their ``ranges.h``)."""
    return (f"a sensor sample beyond its physical range (gyro +-{GYRO_GATE:.3g} rad/s, magnetometer"
            f" +-{MAGN_GATE:.3g} T per axis) was rejected")


class EstimatorSlave(VectorSlave):
    """The estimator interface: inputs from the plant, outputs ``q_hat``/``omega_hat``.

    A subclass sets ``description``, declares its own parameters in ``declare()`` and builds its
    core in ``make_core()``; the core is an ``estimator_src.base.EstimatorCore``.
    """

    uses_torque = False
    fmu_step = None
    """The core's compiled FMU step (this module's ``*_fmu_step``), or None: then :meth:`step` steps the core
    through its Python method on views of the value array."""
    step_size = 0.005
    """Default communication step (LCT rate, 200 Hz), written as the FMU's default experiment."""

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.default_experiment = DefaultExperiment(start_time=0.0, stop_time=800.0, step_size=self.step_size)
        self.v_omega_gyro = self.add_real("omega_gyro", 3, "input", "gyro angular rate, rad/s, LCT frame")
        self.v_b_magn = self.add_real("b_magn", 3, "input", "magnetometer field, T, LCT frame")
        self.v_b_ref = self.add_real("b_ref", 3, "input", "reference geomagnetic field (IGRF), T, N frame")
        self.v_q_adcs = self.add_real("q_adcs", 4, "input", "ADCS attitude q_BN, scalar-last, held at 1 Hz",
                                      start=[0.0, 0.0, 0.0, 1.0])
        self.v_omega_adcs = self.add_real("omega_adcs", 3, "input", "ADCS body rate, rad/s, B frame")
        self.add_int("adcs_count", "input", "number of ADCS updates received; a change is an update")
        if self.uses_torque:
            self.v_torque = self.add_real("torque", 3, "input", "total torque M of Eq. 14, N.m, B frame")
        else:
            self.v_torque = None
        self.declare_quaternion_input("q_adcs", self.v_q_adcs)
        self.v_q_hat = self.add_real("q_hat", 4, "output", "estimated attitude q_BN, scalar-last",
                                     start=[0.0, 0.0, 0.0, 1.0])
        self.v_omega_hat = self.add_real("omega_hat", 3, "output", "estimated body rate, rad/s, B frame")
        self.add_bool("reset", "parameter",
                      "reset the attitude to q_adcs at each ADCS update (false: convergence study)", True)
        self.v_q0 = self.add_real("q0", 4, "parameter", "initial attitude estimate q_BN when no ADCS update"
                                  " is used (reset=false)", start=[0.0, 0.0, 0.0, 1.0], valid=Quaternion())
        self.declare()
        self.core = None

    def declare(self):
        """Declare the estimator's own parameters and diagnostic outputs."""

    # -- the filters' shared declarations ---------------------------------------------------------
    def declare_presets(self, overrides):
        """``tuning`` and ``regime`` (Table 2 presets) and one Real parameter per ``(name, description,
        valid range)`` of ``overrides``, whose negative start value means "take the preset"."""
        self.add_int("tuning", "parameter", "tuning preset: 0 = paper Table 2 as printed, 1 = consistent with"
                     " the simulated sensors", 1, valid=Choice((0, 1), "paper, consistent"))
        self.add_int("regime", "parameter", "Table 2 initial values: 0 = dynamic, 1 = nominal", 0,
                     valid=Choice((0, 1), "dynamic, nominal"))
        self.v_over = {name: self.add_real(name, None, "parameter", desc + "; negative = from the preset", -1.0,
                                           valid=OrPreset(rule))
                       for name, desc, rule in overrides}

    def preset_kwargs(self):
        """The core's keyword arguments for the presets and the overrides declared above."""
        over = {name: float(self._r[vr]) for name, vr in self.v_over.items()}
        return {"tuning": self.tuning, "regime": self.regime, **over}

    def declare_diagnostics(self, first, last):
        """The outputs from slot ``first`` to slot ``last`` (inclusive) receive the core's ``diag`` array,
        in one slice copy per step; the FMU declares them consecutively in ``diag``'s order."""
        self._diag = slice(first, last + 1)

    def make_core(self):  # pragma: no cover - abstract
        raise NotImplementedError

    def start(self):
        self._fast = None
        self.core = self.make_core()
        # views into the value array, made once (it is never reallocated)
        r = self._r
        torque = r[self.v_torque] if self.v_torque is not None else _ZERO3
        self._step_inputs = (r[self.v_omega_gyro], r[self.v_b_magn], r[self.v_b_ref], r[self.v_q_adcs],
                             r[self.v_omega_adcs])
        self._torque_in = torque
        self._q_hat_out = r[self.v_q_hat]
        self._omega_hat_out = r[self.v_omega_hat]
        diag = getattr(self, "_diag", None)
        self._diag_out = r[diag] if diag is not None else None
        self._write_outputs()
        kernel = self.fmu_step if type(self).check_inputs is VectorSlave.check_inputs else None
        if kernel is not None:
            state = self.core._full
            plan = self._check_plan
            runs, quats = (plan[0].tolist(), plan[1].tolist()) if plan is not None else ([], [])
            idx = {"gyro": self.v_omega_gyro.start, "magn": self.v_b_magn.start, "bref": self.v_b_ref.start,
                   "qadcs": self.v_q_adcs.start, "wadcs": self.v_omega_adcs.start,
                   "torque": self.v_torque.start if self.v_torque is not None else -1,
                   "qhat": self.v_q_hat.start, "what": self.v_omega_hat.start,
                   "diag": diag.start if diag is not None else -1,
                   "ndiag": diag.stop - diag.start if diag is not None else 0}
            lay = fmu_layout(idx, runs, quats)
            self._fast = (kernel, r, state, lay)

    _fast = None
    """``(kernel, value array, core state and room for its backup, layout)`` of the compiled FMU step, or
    None."""

    def do_step(self, current_time, step_size):
        fast = self._fast
        if fast is not None and self._started:
            kernel, r, state, lay = fast
            try:
                status = kernel(r, state, lay, self.adcs_count, step_size, QUAT_NORM_TOL)
            except Exception as exc:
                # the kernel saved the state once the inputs had passed their check: put it back
                self.core.restore_backup()
                return self._step_failed(exc, current_time)
            if status == 0:
                return True
            if status > 0:
                msg = self.step_warning(status)
                if msg is not None:
                    self.log(f"[{self.instance_name}] {msg} at t = {current_time:.6f} s", Fmi2Status.warning)
                return True
            if status <= FMU_NONFINITE:
                # the kernel restored the state and left the outputs as they were
                what = self._output_label(FMU_NONFINITE - status)
                self._error(f"the step would make {what} non-finite: step refused, nothing changed", current_time)
                return False
            # refused input (FMU_BAD_INPUT), nothing changed: the Python path below finds and names it
        return VectorSlave.do_step(self, current_time, step_size)

    def step_warning(self, status):
        """The warning for the FMU's log after a compiled step that returned the positive ``status``, or
        None (a covariance repair is logged by the core's own logger, at the 1st, 10th, 100th, ...)."""
        if status == FMU_REPAIRED:
            self.core.log_repairs()
            return None
        if status == FMU_GATED:
            return gated_warning()
        return None

    def snapshot(self):
        core = self.core
        if core is None:
            return None, None
        st = getattr(core, "_st", None)
        return self._r.copy(), (st.copy() if st is not None else copy.deepcopy(core))

    def restore(self, snap):
        r, core = snap
        if r is None:
            return
        self._r[:] = r
        if isinstance(core, np.ndarray):
            self.core._st[...] = core
        else:
            self.core = core

    def step(self, t, h):
        g, m, b, qa, wa = self._step_inputs
        self.core.step(h, g, m, b, qa, wa, self.adcs_count, self._torque_in)
        self._write_outputs()

    def _write_outputs(self):
        core = self.core
        self._q_hat_out[:] = core.q_hat
        self._omega_hat_out[:] = core.omega_hat
        if self._diag_out is not None:
            self._diag_out[:] = core.diag


_ZERO3 = np.zeros(3)
