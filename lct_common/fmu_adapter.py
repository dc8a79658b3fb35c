"""The FMI plumbing every FMU of the project shares, written once.

An FMU script subclasses :class:`VectorSlave`, declares its variables with
:meth:`VectorSlave.add_real` (scalars and ``name[1..n]`` vectors), ``add_int`` and
``add_bool``, and implements three hooks:

- ``start()``: build the numerical core from the parameters (called when initialisation
  mode is left, and again after an FMI reset);
- ``step(t, h)``: advance the core from ``t`` to ``t + h`` reading inputs and writing outputs
  through the views returned by ``add_real``;
- optionally ``check_inputs()``: return an error message or ``None``.

What the base class does for every FMU:

- all Real variables live in one float64 array indexed by value reference, so a batched
  ``fmi2GetReal``/``fmi2SetReal`` is one numpy gather or scatter, and the core reads its
  inputs as array views with no per-variable Python call;
- outputs are declared ``initial="exact"`` so that the model description validates
  (without it, ``fmpy validate`` finds the model structure's initial unknowns incomplete);
- before each step the Real inputs are checked for NaN/inf, ``q_adcs`` (if declared) for a
  unit norm, and the step size for being positive and at most the core's ``max_step``; after it
  the Real outputs for being finite. A failure, or any exception inside the core, refuses the
  step (fmi2Discard, pythonfmu's only non-fatal failure status) with an error-level log message
  that names the variable, the output (or the exception) and the simulation time, never as a
  crash of the host, and leaves the instance exactly as before the step (:meth:`snapshot`,
  :meth:`restore`; the compiled steps keep their own backup): the next step goes on normally;
- every parameter declared with a ``valid`` rule (``lct_common.ranges``) is checked when
  initialisation ends; a bad one is logged with its name and range, ``exit_initialization_mode``
  returns False and every step is refused (no exception ever reaches pythonfmu);
- ``fmi2Reset`` needs nothing here: pythonfmu 0.7.0 answers it by creating the slave anew (its
  wrapper never calls a Python ``reset``), so start values and core come back with the new
  instance (``lctsim check`` tests it);
- batched ``fmi2SetReal``/``fmi2GetReal`` of increasing references (what the master sends) are one
  ``struct.pack_into`` into / one ``tolist`` or ``struct.unpack_from`` of the value array.

The estimators' subclass, ``lct_common.estimator_fmu.EstimatorSlave``, adds a fast path: ``do_step``
is one compiled call that checks the inputs (:func:`inputs_ok`), steps the core and writes the outputs
into the value array; only a refused step goes through the Python path above, which names the reason.
"""

from __future__ import annotations

import math
import struct
import traceback

import numpy as np
from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability
from pythonfmu.enums import Fmi2Initial, Fmi2Status
from pythonfmu.variables import Boolean, Integer, Real

from lct_common.jit import njit
from lct_common.ranges import check, describe

_CAPACITY = 512
QUAT_NORM_TOL = 1e-6
"""Largest accepted | |q_adcs| - 1 |: the plant sends normalised quaternions in float64."""


@njit
def inputs_ok(r, runs, quat_starts, tol):
    """The per-step input check in one pass: every value in the ``runs`` (rows ``[start, stop)``)
    finite, and every quaternion starting at an index of ``quat_starts`` of unit norm within
    ``tol``. Only says yes or no; on no, :meth:`VectorSlave._validate_inputs` names the variable."""
    for k in range(runs.shape[0]):
        for i in range(runs[k, 0], runs[k, 1]):
            if not math.isfinite(r[i]):
                return False
    for k in range(quat_starts.shape[0]):
        j = quat_starts[k]
        nq = math.sqrt(r[j] * r[j] + r[j + 1] * r[j + 1] + r[j + 2] * r[j + 2] + r[j + 3] * r[j + 3])
        if not abs(nq - 1.0) <= tol:
            return False
    return True


class VectorSlave(Fmi2Slave):
    """Base class of the project's FMUs (see the module docstring)."""

    author = "cubesat-lct contributors"
    license = "MIT"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.author = VectorSlave.author
        self.license = VectorSlave.license
        self._r = np.zeros(_CAPACITY)
        self._is_real = np.zeros(_CAPACITY, dtype=bool)
        self._inputs: list[tuple[str, slice]] = []
        self._quat_inputs: list[tuple[str, slice]] = []
        self._failed = False
        self._idx_cache: dict[tuple, tuple] = {}
        self._last_get = (None, None, None, None, None)
        self._last_set = (None, None, None, None)
        self._bytes = memoryview(self._r).cast("B")  # the value array as bytes, for struct.pack_into
        self._int_names: dict[int, str] = {}
        self._outputs: list[tuple[str, slice]] = []
        self._valid: list[tuple[str, object, object]] = []  # (name, rule, Real view or None: an attribute)
        self._started = False

    # -- declaration -------------------------------------------------------------------------------
    def add_real(self, name, n=None, causality="output", description="", start=0.0, variability=None, valid=None):
        """Declare a Real scalar (``n=None``) or the vector ``name[1..n]``; return its array view.

        ``causality`` is one of ``input``, ``output``, ``parameter``, ``local``. Parameters are
        ``fixed`` (set before initialisation); inputs and outputs are ``continuous``. ``valid``: the
        parameter's rule (``lct_common.ranges``), checked when initialisation ends and appended to
        the description.
        """
        if valid is not None:
            description = describe(description, valid)
        caus = getattr(Fmi2Causality, causality)
        if variability is None:
            variability = "fixed" if causality == "parameter" else "continuous"
        var = getattr(Fmi2Variability, variability)
        names = [name] if n is None else [f"{name}[{i + 1}]" for i in range(n)]
        starts = np.broadcast_to(np.asarray(start, dtype=float), (len(names),))
        first = len(self.vars)
        for k, full in enumerate(names):
            vr = len(self.vars)
            kw = {"causality": caus, "description": description, "variability": var}
            if causality == "output":
                kw["initial"] = Fmi2Initial.exact
            self._r[vr] = starts[k]
            self._is_real[vr] = True
            self.register_variable(
                Real(full, start=float(starts[k]), getter=self._getter(vr), setter=self._setter(vr), **kw),
                nested=False,
            )
        view = slice(first, first + len(names))
        if causality == "input":
            self._inputs.append((name, view))
        elif causality == "output":
            self._outputs.append((name, view))
        if valid is not None:
            self._valid.append((name, valid, view))
        if n is None:
            return first
        return view

    def _getter(self, vr):
        return lambda: float(self._r[vr])

    def _setter(self, vr):
        def set_(v):
            self._r[vr] = v

        return set_

    def add_int(self, name, causality="parameter", description="", start=0, variability=None, valid=None):
        return self._add_other(Integer, int, name, causality, description, start, variability, valid)

    def add_bool(self, name, causality="parameter", description="", start=False, variability=None):
        return self._add_other(Boolean, bool, name, causality, description, start, variability, None)

    def _add_other(self, cls, cast, name, causality, description, start, variability, valid):
        if valid is not None:
            description = describe(description, valid)
            self._valid.append((name, valid, None))
        caus = getattr(Fmi2Causality, causality)
        if variability is None:
            variability = "fixed" if causality == "parameter" else "discrete"
        kw = {"causality": caus, "description": description,
              "variability": getattr(Fmi2Variability, variability)}
        if causality == "output":
            kw["initial"] = Fmi2Initial.exact
        setattr(self, name, cast(start))
        if cls is Integer:
            self._int_names[len(self.vars)] = name
        self.register_variable(cls(name, start=cast(start), **kw), nested=False)

    def declare_quaternion_input(self, name, view):
        """Mark an input vector as a unit quaternion, checked before every step."""
        self._quat_inputs.append((name, view))

    def r(self, view):
        """The array view of a declared Real vector (inputs: read; outputs: write)."""
        return self._r[view]

    # -- hooks for subclasses ------------------------------------------------------------------------
    def start(self):  # pragma: no cover - every FMU overrides it
        raise NotImplementedError

    def step(self, t, h):  # pragma: no cover
        raise NotImplementedError

    def check_inputs(self):
        return None

    # -- FMI ---------------------------------------------------------------------------------------------
    def exit_initialization_mode(self):
        """Check every parameter against its valid range, then build the core (``start``).

        Returns True, or logs the reason (error level: each bad parameter with its valid range, or the
        exception of ``start``) and returns False, which an FMI wrapper reports as fmi2Error. It never
        raises: pythonfmu 0.7.0's C++ wrapper releases the instance's Python objects when an exception
        reaches it, and again when the host frees the instance, a use-after-free that later crashes the
        host. pythonfmu's wrapper ignores the return value, so the reason is also kept and every later
        step is refused with it.
        """
        self._started = False
        try:
            problems = self.parameter_problems()
        except Exception as exc:  # a check that cannot even read a value: still no exception into pythonfmu
            problems = [f"the parameters could not be checked: {type(exc).__name__}: {exc}"]
        if problems:
            for msg in problems:
                self._error(msg)
            more = f" (and {len(problems) - 1} more)" if len(problems) > 1 else ""
            return self._init_failed(problems[0] + more)
        try:
            self.start()
        except Exception as exc:
            return self._init_failed(f"initialisation failed: {type(exc).__name__}: {exc}", log=True)
        self._failed = False
        self._started = True
        return True

    def _init_failed(self, why, log=False):
        self._init_error = why
        if log:
            self._error(why)
        self._failed = True
        return False

    def parameter_problems(self) -> list[str]:
        """One message per parameter outside its declared valid range (empty: all valid). A
        subclass adds the constraints between parameters."""
        out = []
        for name, rule, view in self._valid:
            value = getattr(self, name) if view is None else self._r[view]
            msg = check(name, value, rule)
            if msg is not None:
                out.append(msg)
        return out

    def do_step(self, current_time, step_size):
        why = self._refusal(current_time, step_size)
        if why is not None:
            self._error(why, current_time)
            return False
        snap = self.snapshot()
        try:
            self.step(current_time, step_size)
        except Exception as exc:
            self.restore(snap)
            return self._step_failed(exc, current_time)
        bad = self._nonfinite_output()
        if bad is not None:
            self.restore(snap)
            self._error(f"the step would make output {bad} non-finite: step refused, nothing changed",
                        current_time)
            return False
        return True

    def _refusal(self, current_time, step_size):
        """Why a step must be refused before it is tried (no instance, bad step size or inputs), or None."""
        if self._failed:
            why = getattr(self, "_init_error", None) or "initialisation failed"
            return f"the instance cannot step: {why}; set valid parameters and reset it, or free it"
        if not self._started:
            return "fmi2DoStep before initialisation ended (fmi2ExitInitializationMode)"
        if not (step_size > 0.0) or not math.isfinite(step_size):
            return f"communication step size must be positive and finite, got {step_size!r}"
        longest = getattr(getattr(self, "core", None), "max_step", math.inf)
        if step_size > longest:
            return f"communication step size {step_size!r} s exceeds the longest this FMU takes, {longest:g} s"
        return self._validate_inputs()

    def snapshot(self):
        """What a refused step restores (the value array; subclasses add their core's state)."""
        return self._r.copy()

    def restore(self, snap):
        self._r[:] = snap

    def _nonfinite_output(self):
        """The name of the first Real output that is not finite, or None."""
        r = self._r
        for name, view in self._outputs:
            vals = r[view]
            if not np.isfinite(vals).all():
                if view.stop - view.start == 1:
                    return name
                return f"{name}[{int(np.flatnonzero(~np.isfinite(vals))[0]) + 1}]"
        return None

    def _output_label(self, k):
        """The name of the ``k``-th Real output slot in declaration order (``name[i]`` for vectors)."""
        for name, view in self._outputs:
            n = view.stop - view.start
            if k < n:
                return name if n == 1 else f"{name}[{k + 1}]"
            k -= n
        return "the core's internal state"

    def _step_failed(self, exc, current_time):
        """An exception inside the core (whose state the caller has restored): log it, with where it
        was raised, and refuse the step; the instance stays usable."""
        tb = traceback.extract_tb(exc.__traceback__)[-1]
        self._error(f"{type(exc).__name__} in step: {exc} ({tb.filename.rsplit('/', 1)[-1]}:"
                    f"{tb.lineno}); step refused, nothing changed", current_time)
        return False

    def _validate_inputs(self):
        # The fast check (one compiled pass over all inputs); the search that names the
        # variable runs only when it fails.
        plan = self._check_plan
        if plan is not None and not inputs_ok(self._r, *plan):
            msg = self._describe_bad_input()
            if msg is not None:
                return msg
        return self.check_inputs()

    def _describe_bad_input(self):
        r = self._r
        for name, view in self._inputs:
            vals = r[view]
            if not np.isfinite(vals).all():
                bad = int(np.flatnonzero(~np.isfinite(vals))[0])
                label = name if view.stop - view.start == 1 else f"{name}[{bad + 1}]"
                return f"input {label} is not finite ({float(vals[bad])!r})"
        for name, view in self._quat_inputs:
            q = r[view]
            nq = math.hypot(*q.tolist())  # no overflow for huge components
            if not abs(nq - 1.0) <= QUAT_NORM_TOL:
                return f"input {name} is not a unit quaternion (norm {nq:.9g})"
        return None

    @property
    def _check_plan(self):
        """Arguments of :func:`inputs_ok` after the value array (None: nothing to check), built
        once after the declarations: the contiguous runs of inputs and the quaternion starts."""
        try:
            return self.__dict__["_plan"]
        except KeyError:
            pass
        runs = []
        for _, view in sorted(self._inputs, key=lambda nv: nv[1].start):
            if runs and runs[-1][1] == view.start:
                runs[-1][1] = view.stop
            else:
                runs.append([view.start, view.stop])
        quats = [view.start for _, view in self._quat_inputs]
        plan = None
        if runs or quats:
            plan = (np.array(runs, dtype=np.int64).reshape(-1, 2), np.array(quats, dtype=np.int64), QUAT_NORM_TOL)
        self.__dict__["_plan"] = plan
        return plan

    def _error(self, msg, t=None):
        where = f" at t = {t:.6f} s" if t is not None else ""
        self.log(f"[{self.instance_name}] {msg}{where}", Fmi2Status.error)

    # Batched access: one struct pack/unpack (or gather/scatter) on the value array. A request is
    # resolved once (checked, and turned into a view when its references are consecutive, as the
    # master's mostly are) and cached; the request the host repeats every step is recognised by a list
    # comparison.
    def _selection(self, vrs):
        """``(view, idx, getter, setter, offset)`` for a request: ``view`` the array view of consecutive
        references (else None), ``idx`` the index array; for increasing references, ``getter`` a
        ``struct.Struct`` that reads them from byte ``offset`` of the value array, skipping the gaps,
        and ``setter`` one that writes them, if every gap is a non-Real slot (its pad bytes then land
        in a slot nothing reads, e.g. ``adcs_count``'s between ``omega_adcs`` and ``torque``), else None."""
        key = tuple(vrs)
        sel = self._idx_cache.get(key)
        if sel is None:
            idx = np.asarray(key, dtype=np.intp)
            if idx.size and (idx.min() < 0 or idx.max() >= len(self.vars) or not self._is_real[idx].all()):
                raise TypeError(f"value references {list(key)} are not all Real variables")
            consecutive = idx.size > 0 and bool((np.diff(idx) == 1).all())
            getter = setter = None
            if idx.size > 0 and bool((np.diff(idx) > 0).all()):
                fmt, run, gaps_unused = "=", 1, True
                for a, b in zip(idx[:-1], idx[1:]):
                    if b == a + 1:
                        run += 1
                        continue
                    fmt += f"{run}d{(b - a - 1) * 8}x"
                    gaps_unused = gaps_unused and not self._is_real[a + 1:b].any()
                    run = 1
                getter = struct.Struct(fmt + f"{run}d")
                setter = getter if gaps_unused else None
            sel = (self._r[idx[0]:idx[-1] + 1] if consecutive else None, idx, getter, setter,
                   int(idx[0]) * 8 if idx.size else 0)
            self._idx_cache[key] = sel
        return sel

    def get_real(self, vrs):
        last_vrs, view, getter, offset, idx = self._last_get
        if vrs != last_vrs:
            view, idx, getter, _, offset = self._selection(vrs)
            self._last_get = (list(vrs), view, getter, offset, idx)
        if view is not None:
            return view.tolist()
        if getter is not None:
            return list(getter.unpack_from(self._bytes, offset))
        return self._r[idx].tolist()

    def set_real(self, vrs, values):
        last_vrs, setter, offset, idx = self._last_set
        if vrs != last_vrs:
            _, idx, _, setter, offset = self._selection(vrs)
            self._last_set = (list(vrs), setter, offset, idx)
        if setter is not None:
            try:
                setter.pack_into(self._bytes, offset, *values)
                return
            except struct.error:
                pass  # not a sequence of as many numbers: numpy says why (and raises as before)
        self._r[idx] = values

    def set_integer(self, vrs, values):
        # the master sets one Integer input (adcs_count) every step: skip pythonfmu's generic loop
        if len(vrs) == 1:
            name = self._int_names.get(vrs[0])
            if name is not None:
                setattr(self, name, values[0])
                return
        super().set_integer(vrs, values)
