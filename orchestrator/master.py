"""The master algorithm: runs an SSP system of FMI 2.0 co-simulation FMUs, each at its own rate.

Reading. ``fmpy.ssp`` parses and schema-checks the ``.ssd`` and its ``.ssv`` parameter sets;
the step sizes (``osp:StepSizeHint``) and the default experiment, which fmpy does not read,
are taken from the same XML here. A component without a hint uses its FMU's default
experiment step size. Parameter sets are chosen by name among each component's bindings, by
default the first (the rule libcosim applies; see ``orchestrator.ssp_gen``).

Time. An integer count of ticks of 1 µs (ICD). Each component's period must be a whole
number of ticks; the loop advances by the greatest common divisor of the periods.

Order at a communication point t (deterministic; sample-and-hold between points):

1. read the outputs of the source components (those no connection feeds: the plant), which
   hold their values at t;
2. if t is a recording point, record the sources' outputs at t and every other component's
   outputs (their estimates at t, from their last step);
3. set the inputs of every sink component due at t from the sources' outputs at t;
4. step every component due at t from t by its period, in the ``.ssd`` order.

This matches the estimators' step semantics (issue 4): the inputs at a step from t are the
sensor samples taken at t; the estimator corrects with them, then propagates to t + h.

Cost. Value references and value buffers are ctypes-compatible numpy arrays built once; the
FMI functions are called through prototypes that take raw addresses, so a batched get or set
costs one C call and no Python list. Source outputs go into one scratch row; sink inputs are
gathered from it with numpy fancy indexing into each sink's own input array.

Failures. Any status other than fmi2OK stops the run with a :class:`CosimError` naming the
component, the call (and the variable for a set), the simulation time and the FMU's last log
messages; what was recorded up to then stays in the :class:`Recording` (``nrows``), which the
caller writes to disk (``orchestrator.recorder``).
"""

from __future__ import annotations

import ctypes
import hashlib
import math
import shutil
import tempfile
import time
import zipfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from lxml import etree

from orchestrator.ssp_gen import NS, OSP_ANNOTATION_TYPE, ticks

STATUS = {0: "fmi2OK", 1: "fmi2Warning", 2: "fmi2Discard", 3: "fmi2Error", 4: "fmi2Fatal", 5: "fmi2Pending"}
TICK_S = 1e-6

# PYFUNCTYPE: the FMI functions are called with the GIL held. fmpy's prototypes (CFUNCTYPE)
# release it around each call, and a pythonfmu FMU takes it straight back (PyGILState_Ensure)
# to run its Python slave: two GIL hand-overs per call for nothing in this single-threaded loop.
# Holding it is also right for native FMUs here (no other Python thread needs to run meanwhile);
# the FMU's logger callback takes the GIL re-entrantly either way.
_IO = ctypes.PYFUNCTYPE(ctypes.c_int, ctypes.c_void_p, ctypes.c_void_p, ctypes.c_size_t, ctypes.c_void_p)
_STEP = ctypes.PYFUNCTYPE(ctypes.c_int, ctypes.c_void_p, ctypes.c_double, ctypes.c_double, ctypes.c_int)


class CosimError(RuntimeError):
    """A co-simulation stopped: ``component``, ``call``, ``variable`` (or None), ``time_s``."""

    def __init__(self, message, component=None, call=None, variable=None, time_s=None):
        super().__init__(message)
        self.component, self.call, self.variable, self.time_s = component, call, variable, time_s


# -- reading the SSP --------------------------------------------------------------------------------------
@dataclass
class ComponentSpec:
    name: str
    source: str
    period_s: float | None
    inputs: list[tuple[str, str]]          # (connector, type)
    outputs: list[tuple[str, str]]
    parameter_sets: dict[str, list[tuple[str, str, str]]]  # set name -> [(name, type, value text)]
    set_order: list[str]


@dataclass
class SystemSpec:
    root: Path                              # directory holding the unpacked SSP
    components: list[ComponentSpec]
    connections: list[tuple[str, str, str, str]]
    start_time_s: float
    stop_time_s: float | None


def _unpack(ssp: Path) -> Path:
    """Unpack an ``.ssp`` once per content into the temporary directory (reused across runs)."""
    ssp = Path(ssp)
    if ssp.is_dir():
        return ssp
    digest = hashlib.sha256(ssp.read_bytes()).hexdigest()[:20]
    dest = Path(tempfile.gettempdir()) / f"lctsim_ssp_{digest}"
    if not (dest / ".complete").exists():
        tmp = Path(tempfile.mkdtemp(prefix="lctsim_unpack_"))
        with zipfile.ZipFile(ssp) as zf:
            zf.extractall(tmp)
        for fmu in (tmp / "resources").glob("*.fmu"):
            with zipfile.ZipFile(fmu) as zf:
                zf.extractall(tmp / "unzipped" / fmu.stem)
        (tmp / ".complete").write_text("ok")
        try:
            tmp.rename(dest)
        except OSError:  # another process unpacked it first
            shutil.rmtree(tmp, ignore_errors=True)
    return dest


def read_system(ssp: Path) -> SystemSpec:
    """Parse (and schema-check, with fmpy) an ``.ssp`` archive."""
    from fmpy.ssp.ssd import Component, read_ssd

    ssp = Path(ssp)
    ssd = read_ssd(str(ssp), validate=True)
    root = _unpack(ssp)
    xml = etree.parse(str(root / "SystemStructure.ssd")).getroot()
    hints = {}
    for comp in xml.iterfind("ssd:System/ssd:Elements/ssd:Component", NS):
        for ann in comp.iterfind("ssd:Annotations/ssc:Annotation", NS):
            if ann.get("type") == OSP_ANNOTATION_TYPE:
                h = ann.find("osp:StepSizeHint", NS)
                if h is not None:
                    hints[comp.get("name")] = float(h.get("value"))
    de = xml.find("ssd:DefaultExperiment", NS)
    start = float(de.get("startTime", 0.0)) if de is not None else 0.0
    stop = float(de.get("stopTime")) if de is not None and de.get("stopTime") is not None else None

    comps = []
    for el in ssd.system.elements:
        if not isinstance(el, Component):
            raise ValueError(f"{ssp}: only FMU components are supported, found {el!r}")
        sets, order = {}, []
        for b in el.parameterBindings:
            for ps in b.parameterValues:
                order.append(ps.name)
                sets[ps.name] = [(p.name, p.type, p.value) for p in ps.parameters]
        con_type = {}
        for c in xml.iterfind(f"ssd:System/ssd:Elements/ssd:Component[@name='{el.name}']/ssd:Connectors/"
                              "ssd:Connector", NS):
            con_type[c.get("name")] = etree.QName(c[0]).localname if len(c) else "Real"
        comps.append(ComponentSpec(
            el.name, el.source, hints.get(el.name),
            [(c.name, con_type[c.name]) for c in el.connectors if c.kind == "input"],
            [(c.name, con_type[c.name]) for c in el.connectors if c.kind == "output"],
            sets, order))
    conns = [(c.startElement, c.startConnector, c.endElement, c.endConnector) for c in ssd.system.connections]
    return SystemSpec(root, comps, conns, start, stop)


# -- one FMU instance -------------------------------------------------------------------------------------
class _Instance:
    """An ``FMU2Slave`` with raw-address FMI calls and a logger that keeps the messages."""

    def __init__(self, spec: ComponentSpec, system: SystemSpec):
        from fmpy import read_model_description
        from fmpy.fmi2 import FMU2Slave

        from orchestrator.fmi_callbacks import logging_callbacks

        self.name = spec.name
        fmu_file = system.root / spec.source
        unzip = system.root / "unzipped" / Path(spec.source).stem
        self.md = read_model_description(str(fmu_file))
        self.model_identifier = self.md.coSimulation.modelIdentifier
        self.vars = {v.name: v for v in self.md.modelVariables}
        de = self.md.defaultExperiment
        self.default_step_s = float(de.stepSize) if de is not None and de.stepSize else None
        self.messages: list[str] = []

        def keep(status, text):  # the last 20 messages, for error reports
            self.messages.append(f"[{STATUS.get(status, status)}] {text}")
            del self.messages[:-20]

        self._cb = logging_callbacks(keep)
        self.fmu = FMU2Slave(guid=self.md.guid, unzipDirectory=str(unzip),
                             modelIdentifier=self.model_identifier, instanceName=spec.name)
        self.fmu.instantiate(callbacks=self._cb, loggingOn=True)
        self.component = self.fmu.component
        dll = self.fmu.dll

        def raw(proto, fname):
            return proto(ctypes.cast(getattr(dll, fname), ctypes.c_void_p).value)

        self.get_real = raw(_IO, "fmi2GetReal")
        self.set_real = raw(_IO, "fmi2SetReal")
        self.get_int = raw(_IO, "fmi2GetInteger")
        self.set_int = raw(_IO, "fmi2SetInteger")
        self.do_step = raw(_STEP, "fmi2DoStep")
        self.alive = True

    def vr(self, name: str) -> int:
        try:
            return self.vars[name].valueReference
        except KeyError:
            raise CosimError(f"{self.name} ({self.model_identifier}): the FMU has no variable {name!r}",
                             self.name) from None

    def log_tail(self, n=3) -> str:
        return " | ".join(self.messages[-n:]) if self.messages else "(no log message)"

    def free(self):
        if self.alive:
            self.alive = False
            try:
                self.fmu.terminate()
            except Exception:  # an instance in an error state may refuse; free it anyway
                pass
            try:
                self.fmu.freeInstance()
            except Exception:
                pass


def _set_start(inst: _Instance, name: str, typ: str, value) -> None:
    """Set one parameter (or input start) value; raises CosimError on a non-OK status."""
    from fmpy.fmi2 import fmi2Boolean, fmi2Integer, fmi2Real, fmi2ValueReference

    var = inst.vars[name]
    vr = (fmi2ValueReference * 1)(var.valueReference)
    if var.type == "Real":
        st = inst.fmu.fmi2SetReal(inst.component, vr, 1, (fmi2Real * 1)(float(value)))
    elif var.type == "Integer":
        st = inst.fmu.fmi2SetInteger(inst.component, vr, 1, (fmi2Integer * 1)(int(value)))
    elif var.type == "Boolean":
        st = inst.fmu.fmi2SetBoolean(inst.component, vr, 1, (fmi2Boolean * 1)(bool(value)))
    else:
        raise CosimError(f"{inst.name}: cannot set {name} of type {var.type}", inst.name, "set", name)
    if st != 0:
        raise CosimError(f"{inst.name} ({inst.model_identifier}): setting parameter {name} = {value!r} returned "
                         f"{STATUS.get(st, st)}; FMU log: {inst.log_tail()}", inst.name, "set", name, 0.0)


def _parse_value(typ: str, text):
    if isinstance(text, str):
        if typ == "Real":
            return float(text)
        if typ == "Integer":
            return int(text)
        if typ == "Boolean":
            return text.strip().lower() in ("true", "1")
    return text


# -- the run --------------------------------------------------------------------------------------------------
@dataclass
class RunConfig:
    ssp: Path
    scenario: str | None = None
    """Parameter set name (default: each component's first binding)."""
    stop_time_s: float | None = None
    """Default: the ``.ssd`` default experiment's stop time."""
    components: list[str] | None = None
    """Components to run (default all); connections to a left-out component are dropped."""
    overrides: dict[str, dict[str, object]] = field(default_factory=dict)
    """Start values on top of the parameter set: component name (or ``"*"``: every component
    that has the variable) -> {variable: value}."""
    periods_s: dict[str, float] = field(default_factory=dict)
    """Step sizes replacing the ``.ssd`` hints, by component name."""
    record_sources: list[str] | None = None
    """Source outputs to record (default every connector output of the sources)."""
    progress: object = None
    """Called as ``progress(t_s)`` about once per simulated second."""
    workers: int = 1
    """Processes that step the components. 1: all in this one. n > 1: the sources (the plant)
    and the first sinks stay here; the other sinks are dealt to n - 1 worker processes (the
    last ``len(sinks) // n`` sinks of the ``.ssd`` order to each, unless ``partition`` says
    otherwise). The results are identical; see :func:`_run_parallel`."""
    partition: list[list[str]] | None = None
    """Names of the sinks of each worker process (one list per worker), instead of the default."""


@dataclass
class Recording:
    """What a run produced: column names, the data rows (``nrows`` of them filled) and facts."""

    columns: list[str]
    data: np.ndarray
    nrows: int = 0
    meta: dict = field(default_factory=dict)
    timing: dict = field(default_factory=dict)
    error: str | None = None

    @property
    def rows(self) -> np.ndarray:
        return self.data[: self.nrows]

    def col(self, name: str) -> np.ndarray:
        return self.rows[:, self.columns.index(name)]

    def block(self, prefix: str, n: int) -> np.ndarray:
        """Columns ``prefix[1..n]`` as an (nrows, n) array."""
        idx = [self.columns.index(f"{prefix}[{i}]") for i in range(1, n + 1)]
        return self.rows[:, idx]


def run(cfg: RunConfig) -> Recording:
    """Run one co-simulation. On failure the returned-by-exception :class:`CosimError` carries the
    partial recording as ``err.recording``."""
    system = read_system(cfg.ssp)
    specs = [c for c in system.components if cfg.components is None or c.name in cfg.components]
    if cfg.components is not None:
        unknown = set(cfg.components) - {c.name for c in system.components}
        if unknown:
            raise ValueError(f"no component(s) {sorted(unknown)} in {cfg.ssp}")
    names = {c.name for c in specs}
    conns = [c for c in system.connections if c[0] in names and c[2] in names]
    sinks = {c[2] for c in conns}
    sources = [c for c in specs if c.name not in sinks]
    for se, _, ee, _ in conns:
        if se in sinks:
            raise ValueError(f"connection {se} -> {ee}: only sources (components without connected inputs) may "
                             "feed others in this master")

    stop = cfg.stop_time_s if cfg.stop_time_s is not None else system.stop_time_s
    if stop is None:
        raise ValueError("no stop time: give one or set the default experiment")
    plan = _schedule(cfg, system, specs, sources, conns, stop)
    groups = _partition(cfg, specs, sources)
    if not groups:
        return _run_here(cfg, system, specs, sources, conns, plan)
    return _run_parallel(cfg, system, specs, sources, conns, plan, groups)


def _run_here(cfg, system, specs, sources, conns, plan, extra_vars=(), alloc=np.zeros, published=None,
              poll=None) -> Recording:
    instances: list[_Instance] = []
    try:
        for spec in specs:
            instances.append(_Instance(spec, system))
        inst = {i.name: i for i in instances}
        meta = _initialise(cfg, system, specs, inst, extra_vars)
        return _loop(cfg, system, specs, sources, conns, inst, meta, plan, alloc, published, poll)
    finally:
        for i in instances:
            i.free()


def _initialise(cfg, system, specs, inst, extra_vars=()) -> dict:
    """Choose the parameter sets, apply them and the overrides, initialise every FMU."""
    applied = {}
    chosen = {}
    all_names = set()
    for spec in specs:
        i = inst[spec.name]
        set_name = cfg.scenario if cfg.scenario is not None else (spec.set_order[0] if spec.set_order else None)
        if set_name is not None and set_name not in spec.parameter_sets:
            if spec.parameter_sets:
                raise ValueError(f"{spec.name}: no parameter set {set_name!r} (has {spec.set_order})")
            set_name = None
        chosen[spec.name] = set_name
        values = {}
        for name, typ, text in spec.parameter_sets.get(set_name, []):
            all_names.add(name)
            if name in i.vars:  # SSP: names that do not resolve in this component are ignored
                values[name] = _parse_value(typ, text)
        for key, ov in cfg.overrides.items():
            if key not in ("*", spec.name):
                continue
            for name, value in ov.items():
                if name in i.vars:
                    values[name] = value
                elif key == spec.name:
                    raise CosimError(f"{spec.name}: override of unknown variable {name!r}", spec.name, "set", name)
        for name, value in values.items():
            _set_start(i, name, i.vars[name].type, value)
        applied[spec.name] = {k: (v if not isinstance(v, np.generic) else v.item()) for k, v in values.items()}
    # A name of the set that no component has is a typo, or belongs to a component left out:
    # kept in the run's facts (the tests require it to be empty for the full system).
    # (``extra_vars``: the variable names of the components that run in worker processes)
    extra = set(extra_vars)
    unresolved = sorted(n for n in all_names if n not in extra and not any(n in inst[s.name].vars for s in specs))
    unmatched = sorted(n for n in cfg.overrides.get("*", {})
                       if n not in extra and not any(n in inst[s.name].vars for s in specs))
    stop = cfg.stop_time_s if cfg.stop_time_s is not None else system.stop_time_s
    if stop is None:
        raise ValueError("no stop time: give one or set the default experiment")
    for spec in specs:
        i = inst[spec.name]
        for call, fn in (("fmi2SetupExperiment", lambda f: f.setupExperiment(startTime=system.start_time_s,
                                                                               stopTime=stop)),
                         ("fmi2EnterInitializationMode", lambda f: f.enterInitializationMode()),
                         ("fmi2ExitInitializationMode", lambda f: f.exitInitializationMode())):
            try:
                fn(i.fmu)
            except Exception as exc:
                raise CosimError(f"{spec.name} ({i.model_identifier}): {call} failed at t = "
                                 f"{system.start_time_s:.6f} s ({exc}); FMU log: {i.log_tail()}",
                                 spec.name, call, None, system.start_time_s) from None
    return {"parameter_sets": chosen, "parameters": applied, "unresolved_parameters": unresolved,
            "unmatched_overrides": unmatched,
            "stop_time_s": stop,
            "start_time_s": system.start_time_s,
            "model_identifiers": {s.name: inst[s.name].model_identifier for s in specs}}


def _default_step_s(system: SystemSpec, spec: ComponentSpec) -> float | None:
    from fmpy import read_model_description

    de = read_model_description(str(system.root / spec.source)).defaultExperiment
    return float(de.stepSize) if de is not None and de.stepSize else None


def _schedule(cfg, system, specs, sources, conns, stop_time_s) -> dict:
    """Periods (ticks), base step, recording period and the layout of the sources' outputs:
    everything the main loop and the worker processes must agree on."""
    period = {}
    for spec in specs:
        p = cfg.periods_s.get(spec.name, spec.period_s or _default_step_s(system, spec))
        if p is None:
            raise ValueError(f"{spec.name}: no step size (no osp:StepSizeHint and no FMU default experiment)")
        period[spec.name] = ticks(p)
    base = 0
    for p in period.values():
        base = math.gcd(base, p)
    t0_ticks = round(system.start_time_s / TICK_S)
    n_ticks = round((stop_time_s - system.start_time_s) / TICK_S)
    for spec in specs:
        if n_ticks % period[spec.name]:
            raise ValueError(f"{spec.name}: duration {n_ticks} µs is not a whole number of its period "
                             f"{period[spec.name]} µs")
    sink_specs = [s for s in specs if s not in sources]
    rec_period = min((period[s.name] for s in sink_specs), default=min(period.values()))
    for s in sink_specs:
        for src in sources:
            if period[s.name] % period[src.name]:
                raise ValueError(f"{s.name}: period {period[s.name]} µs is not a multiple of its source "
                                 f"{src.name}'s {period[src.name]} µs (its inputs would not be sampled at its "
                                 "communication points)")

    src_real, src_int = [], []   # (component, connector)
    wanted = None if cfg.record_sources is None else set(cfg.record_sources)
    out_type = {(src.name, con): typ for src in sources for con, typ in src.outputs}
    # The scratch row is ordered by first use in the sinks' connection order, so that the Real
    # inputs of each sink usually form one contiguous slice of it (the estimators share one
    # input block; USQUESD's torque follows it): such a sink is set straight from the row.
    for se, sc, _, _ in conns:
        key = (se, sc)
        lst = src_real if out_type.get(key, "Real") == "Real" else src_int
        if key not in lst:
            lst.append(key)
    for src in sources:
        for con, typ in src.outputs:
            if wanted is not None and con not in wanted:
                continue
            lst = src_real if typ == "Real" else src_int
            if (src.name, con) not in lst:
                lst.append((src.name, con))
    columns = ["time"] + [f"{c}.{n}" for c, n in src_real] + [f"{c}.{n}" for c, n in src_int]
    for s in sink_specs:
        columns += [f"{s.name}.{n}" for n, typ in s.outputs if typ == "Real"]
    return {"period": period, "base": base, "t0_ticks": t0_ticks, "n_ticks": n_ticks, "rec_period": rec_period,
            "n_rows": n_ticks // rec_period + 1, "src_real": src_real, "src_int": src_int, "columns": columns}


def _sink_inputs(spec, inst, conns, real_pos, int_pos):
    """The connections into ``spec``: ``(position of the source value, value reference)`` lists for
    its Real and its Integer inputs; ``real_pos``/``int_pos`` map (source, connector) to where the
    master keeps that source value."""
    types = dict(spec.inputs)
    rin, iin = [], []
    for se, sc, ee, ec in conns:
        if ee != spec.name:
            continue
        if types.get(ec, "Real") == "Real":
            rin.append((real_pos(se, sc), inst.vr(ec)))
        else:
            iin.append((int_pos(se, sc), inst.vr(ec)))
    return rin, iin


def _loop(cfg, system, specs, sources, conns, inst, meta, plan, alloc=np.zeros, published=None,
          poll=None) -> Recording:
    """The main loop over ``specs`` (the sources and the sinks of this process). ``alloc`` makes
    the recording array (shared memory when worker processes read it), ``published[0]`` receives
    the number of rows recorded so far, ``poll()`` is called about once per simulated second
    (it raises to stop the run)."""
    period, base, t0_ticks, n_ticks = plan["period"], plan["base"], plan["t0_ticks"], plan["n_ticks"]
    rec_period, src_real, src_int = plan["rec_period"], plan["src_real"], plan["src_int"]
    sink_specs = [s for s in specs if s not in sources]

    # Source outputs: one scratch row (Real) and one int32 row (Integer). Every array handed to
    # C below is allocated once; its address is taken once (``.ctypes.data`` costs ~1 µs a call).
    keep: list = []  # the arrays whose addresses are used, kept alive

    def addr(a):
        keep.append(a)
        return a.ctypes.data

    scratch = np.zeros(max(len(src_real), 1))
    iscratch = np.zeros(max(len(src_int), 1), dtype=np.int32)
    src_reads = []   # (instance, component, vr addr, n, value addr, int vr addr, n int, int value addr)
    for src in sources:
        i = inst[src.name]
        rk = [k for k, (c, _) in enumerate(src_real) if c == src.name]
        ik = [k for k, (c, _) in enumerate(src_int) if c == src.name]
        rvr = np.array([i.vr(src_real[k][1]) for k in rk], dtype=np.uint32)
        ivr = np.array([i.vr(src_int[k][1]) for k in ik], dtype=np.uint32)
        src_reads.append((i, i.component, addr(rvr), len(rk), addr(scratch[rk[0]:]) if rk else 0,
                          addr(ivr), len(ik), addr(iscratch[ik[0]:]) if ik else 0))

    # Columns: time, sources' outputs, then every sink's Real outputs.
    columns = ["time"] + [f"{c}.{n}" for c, n in src_real] + [f"{c}.{n}" for c, n in src_int]
    sink_outs = []
    col = len(columns)
    for s in sink_specs:
        i = inst[s.name]
        outs = [n for n, typ in s.outputs if typ == "Real"]
        columns += [f"{s.name}.{n}" for n in outs]
        sink_outs.append((i, addr(np.array([i.vr(n) for n in outs], dtype=np.uint32)), col, len(outs)))
        col += len(outs)
    n_rows = plan["n_rows"]
    data = alloc((n_rows, len(columns)))
    row_bytes = data.strides[0]
    data_addr = addr(data)
    sink_reads = [(i, i.component, vra, data_addr + c0 * 8, n) for i, vra, c0, n in sink_outs]
    rec = Recording(columns, data, 0, dict(meta), {})
    n_real_src = len(src_real)
    n_int_src = len(src_int)

    # Sink inputs: index arrays into the scratch rows, value arrays per sink.
    real_key = {k: j for j, k in enumerate(src_real)}
    int_key = {k: j for j, k in enumerate(src_int)}
    sink_sets = {}
    for s in sink_specs:
        i = inst[s.name]
        rin, iin = _sink_inputs(s, i, conns, lambda se, sc: real_key[(se, sc)], lambda se, sc: int_key[(se, sc)])
        rin.sort()  # by position in the scratch row (the set's value order follows it)
        ridx = np.array([a for a, _ in rin], dtype=np.intp)
        ivals = np.zeros(len(iin), dtype=np.int32)
        rvr = np.array([b for _, b in rin], dtype=np.uint32)
        ivr = np.array([b for _, b in iin], dtype=np.uint32)
        if len(rin) and bool((np.diff(ridx) == 1).all()):
            rvals = scratch[ridx[0]:ridx[-1] + 1]   # a view: the set reads the row itself
            gather = None
        else:
            rvals = np.zeros(len(rin))
            gather = ridx
        sink_sets[s.name] = (i, i.component, gather, rvals, addr(rvr),
                             len(rin), addr(rvals) if len(rin) else 0, np.array([a for a, _ in iin], dtype=np.intp),
                             ivals, addr(ivr), len(iin), addr(ivals), rvr, ivr)

    # Schedule over one hyper-period of base steps.
    hyper = 1
    for p in period.values():
        hyper = math.lcm(hyper, p // base)
    phases = []
    for k in range(hyper):
        tick = k * base
        due = [s for s in specs if tick % period[s.name] == 0]
        due_sinks = [s for s in due if s in sink_specs]
        record = tick % rec_period == 0
        phases.append((record or bool(due_sinks), record,
                       [sink_sets[s.name] for s in due_sinks],
                       [(inst[s.name], inst[s.name].component, period[s.name] * TICK_S) for s in due]))

    step_ns = {s.name: 0 for s in specs}
    io_ns = {s.name: 0 for s in specs}
    n_steps = {s.name: 0 for s in specs}
    perf = time.perf_counter_ns
    progress = cfg.progress
    progress_every = max(1, 1_000_000 // base)
    n_base = n_ticks // base
    t = system.start_time_s
    row = 0
    # Integer inputs are sent only when they change (sample-and-hold: an FMU input keeps the
    # value last set); ``adcs_count`` changes once per ADCS period.
    int_sent = {s.name: None for s in sink_specs}

    def fail(i, call, st, t_s, variable=None):
        var = f" of {variable}" if variable else ""
        err = CosimError(f"{i.name} ({i.model_identifier}): {call}{var} returned {STATUS.get(st, st)} at "
                         f"t = {t_s:.6f} s; FMU log: {i.log_tail()}", i.name, call, variable, t_s)
        rec.nrows = row
        rec.error = str(err)
        err.recording = rec
        return err

    def find_bad_set(i, fn, vrs, vals):
        # The batch failed: set one by one to name the variable the FMU rejected.
        for vr, v in zip(vrs, vals):
            one_vr = np.array([vr], dtype=np.uint32)
            one = np.array([v], dtype=vals.dtype)
            if fn(i.component, one_vr.ctypes.data, 1, one.ctypes.data) != 0:
                return next((n for n, var in i.vars.items() if var.valueReference == vr
                             and var.causality == "input"), str(vr))
        return None

    take = np.take
    wall0 = perf()
    for k in range(n_base + 1):
        read, record, setters, steppers = phases[k % hyper]
        t = (t0_ticks + k * base) * TICK_S
        last = k == n_base
        if read or last:
            for i, comp, rvr, nr, rbuf, ivr, ni, ibuf in src_reads:
                a = perf()
                if nr:
                    st = i.get_real(comp, rvr, nr, rbuf)
                    if st:
                        raise fail(i, "fmi2GetReal", st, t)
                if ni:
                    st = i.get_int(comp, ivr, ni, ibuf)
                    if st:
                        raise fail(i, "fmi2GetInteger", st, t)
                io_ns[i.name] += perf() - a
            int_now = iscratch.tobytes()
        if record or last:
            r = data[row]
            r[0] = t
            r[1:1 + n_real_src] = scratch[:n_real_src]
            r[1 + n_real_src:1 + n_real_src + n_int_src] = iscratch[:n_int_src]
            off = row * row_bytes
            for i, comp, vra, a0, n in sink_reads:
                a = perf()
                st = i.get_real(comp, vra, n, a0 + off)
                io_ns[i.name] += perf() - a
                if st:
                    raise fail(i, "fmi2GetReal", st, t)
            row += 1
            if published is not None:
                published[0] = row
            if last:
                break
        for i, comp, ridx, rvals, rvr, nr, rva, iidx, ivals, ivr, ni, iva, rvr_a, ivr_a in setters:
            a = perf()
            if ridx is not None:
                take(scratch, ridx, out=rvals)
            st = i.set_real(comp, rvr, nr, rva)
            if st:
                raise fail(i, "fmi2SetReal", st, t, find_bad_set(i, i.set_real, rvr_a, rvals))
            if ni and int_sent[i.name] != int_now:
                take(iscratch, iidx, out=ivals)
                st = i.set_int(comp, ivr, ni, iva)
                if st:
                    raise fail(i, "fmi2SetInteger", st, t, find_bad_set(i, i.set_int, ivr_a, ivals))
                int_sent[i.name] = int_now
            io_ns[i.name] += perf() - a
        for i, comp, h in steppers:
            a = perf()
            st = i.do_step(comp, t, h, 1)
            step_ns[i.name] += perf() - a
            n_steps[i.name] += 1
            if st:
                raise fail(i, "fmi2DoStep", st, t)
        if k % progress_every == 0:
            if progress is not None:
                progress(t)
            if poll is not None:
                rec.nrows = row
                try:
                    poll()
                except CosimError as err:
                    err.recording = rec
                    raise
    wall = (perf() - wall0) * 1e-9
    rec.nrows = row
    rec.timing = {
        "wall_s": wall,
        "simulated_s": n_ticks * TICK_S,
        "real_time_factor": n_ticks * TICK_S / wall if wall > 0 else math.inf,
        "components": {
            s.name: {"steps": n_steps[s.name], "period_s": period[s.name] * TICK_S,
                     "do_step_us": step_ns[s.name] / 1e3 / max(n_steps[s.name], 1),
                     "get_set_us": io_ns[s.name] / 1e3 / max(n_steps[s.name], 1)}
            for s in specs},
    }
    rec.meta["periods_s"] = {s.name: period[s.name] * TICK_S for s in specs}
    rec.meta["record_period_s"] = rec_period * TICK_S
    return rec


# -- worker processes ---------------------------------------------------------------------------------------
# The estimators do not feed the plant back (only sources feed sinks in this master), so a sink
# can follow the sources at any distance: its inputs at t are the sources' outputs at t, which
# the main process records anyway. With ``workers`` > 1 the main process records into shared
# memory and publishes the number of rows written after each row; each worker process steps its
# sinks from those rows as soon as they are there, records the sinks' outputs into its own
# shared block and publishes its own count. No handshake per step: the main process never
# waits for a worker until the end. The stores of a row precede the store of its count in
# program order (x86 keeps that order for other cores; the count is read before the row).
# The FMUs, the values they receive and the order of their calls are those of the one-process
# run, so the recording is identical (tests/cosim/test_master.py).

_ABORT, _FAILED = 1, 2


def _partition(cfg, specs, sources) -> list[list[ComponentSpec]]:
    sinks = [s for s in specs if s not in sources]
    if cfg.partition is not None:
        by_name = {s.name: s for s in sinks}
        groups = []
        for names in cfg.partition:
            unknown = [n for n in names if n not in by_name]
            if unknown:
                raise ValueError(f"partition: {unknown} are not sinks of this run (sinks: {sorted(by_name)})")
            groups.append([by_name[n] for n in names])
        flat = [n for g in cfg.partition for n in g]
        if len(flat) != len(set(flat)):
            raise ValueError("partition: a component is in two worker groups")
        return [g for g in groups if g]
    if cfg.workers < 1:
        raise ValueError(f"workers must be at least 1, got {cfg.workers}")
    per = len(sinks) // cfg.workers if cfg.workers > 1 else 0
    groups = []
    for w in range(cfg.workers - 1):
        lo = len(sinks) - (w + 1) * per
        if per:
            groups.insert(0, sinks[lo:lo + per])
    return groups


def _shared(shape, dtype=np.float64):
    from multiprocessing import shared_memory

    nbytes = max(int(np.prod(shape)) * np.dtype(dtype).itemsize, 1)
    shm = shared_memory.SharedMemory(create=True, size=nbytes)
    arr = np.ndarray(shape, dtype=dtype, buffer=shm.buf)
    arr[...] = 0
    return shm, arr


def _run_parallel(cfg, system, specs, sources, conns, plan, groups) -> Recording:
    import multiprocessing as mp

    worker_names = [[s.name for s in g] for g in groups]
    in_worker = {n for g in worker_names for n in g}
    main_specs = [s for s in specs if s.name not in in_worker]
    extra_vars = set()
    from fmpy import read_model_description

    for g in groups:
        for spec in g:
            extra_vars |= {v.name for v in read_model_description(str(system.root / spec.source)).modelVariables}
    n_rows = plan["n_rows"]
    shms = []
    main_ctr_shm, main_ctr = _shared((2,), np.int64)   # rows published, abort flag
    shms.append(main_ctr_shm)
    data_shm = [None]

    def alloc(shape):
        shm, arr = _shared(shape)
        shms.append(shm)
        data_shm[0] = shm
        return arr

    method = "forkserver" if "forkserver" in mp.get_all_start_methods() else "spawn"
    ctx = mp.get_context(method)
    workers = []
    try:
        # The main process's columns are known before its FMUs are loaded: the sources' block
        # comes first in its recording, and that is all a worker reads.
        main_cols = ["time"] + [f"{c}.{n}" for c, n in plan["src_real"]] + \
            [f"{c}.{n}" for c, n in plan["src_int"]]
        for s in main_specs:
            if s not in sources:
                main_cols += [f"{s.name}.{n}" for n, typ in s.outputs if typ == "Real"]
        # The shared recording exists before any FMU is loaded, so the workers load theirs while
        # this process loads its own.
        shared_data = alloc((n_rows, len(main_cols)))
        for g, names in zip(groups, worker_names):
            cols = [f"{s.name}.{n}" for s in g for n, typ in s.outputs if typ == "Real"]
            out_shm, _ = _shared((n_rows, max(len(cols), 1)))
            ctr_shm, ctr = _shared((2,), np.int64)     # rows published, failed flag
            shms += [out_shm, ctr_shm]
            parent, child = ctx.Pipe()
            job = {"ssp": str(cfg.ssp), "cfg": _cfg_dict(cfg), "names": names, "plan": plan,
                   "main_columns": main_cols, "main_ctr": main_ctr_shm.name, "data": data_shm[0].name,
                   "out": out_shm.name, "ctr": ctr_shm.name, "n_out_cols": len(cols)}
            proc = ctx.Process(target=_worker_main, args=(job, child), daemon=True)
            workers.append({"proc": proc, "pipe": parent, "ctr": ctr, "out_shm": out_shm, "cols": cols,
                            "names": names, "job": job, "result": None})
            proc.start()

        def alloc_and_start(shape):
            if tuple(shape) != shared_data.shape:
                raise RuntimeError(f"recording layout {shape} differs from the planned {shared_data.shape}")
            return shared_data

        def poll():
            for w in workers:
                if w["ctr"][1] == _FAILED or (not w["proc"].is_alive() and w["ctr"][0] < n_rows):
                    raise _worker_error(w)

        try:
            rec = _run_here(cfg, system, main_specs, sources, conns, plan, extra_vars, alloc_and_start,
                            main_ctr, poll)
        except BaseException as err:
            main_ctr[1] = _ABORT
            for w in workers:
                _collect(w, timeout=10.0)
            if isinstance(err, CosimError) and getattr(err, "recording", None) is not None:
                err.recording = _merge(err.recording, workers, plan)
            raise
        wall0 = time.perf_counter()
        for w in workers:
            _collect(w, timeout=None)
        for w in workers:
            if w["result"] is None or not w["result"].get("ok"):
                err = _worker_error(w)
                err.recording = _merge(rec, workers, plan)
                raise err
        waited = time.perf_counter() - wall0
        out = _merge(rec, workers, plan)
        out.timing["wall_s"] = rec.timing["wall_s"] + waited
        out.timing["real_time_factor"] = (out.timing["simulated_s"] / out.timing["wall_s"]
                                          if out.timing["wall_s"] > 0 else math.inf)
        out.timing["workers"] = 1 + len(workers)
        out.timing["partition"] = [[s.name for s in main_specs]] + worker_names
        return out
    finally:
        for w in workers:
            if w["proc"].is_alive():
                w["proc"].terminate()
                w["proc"].join(5.0)
        for shm in shms:
            try:
                shm.close()
            except BufferError:   # a view of it is still referenced; the mapping goes with it
                pass
            try:
                shm.unlink()
            except FileNotFoundError:
                pass


def _cfg_dict(cfg) -> dict:
    return {"ssp": str(cfg.ssp), "scenario": cfg.scenario, "stop_time_s": cfg.stop_time_s,
            "overrides": cfg.overrides, "periods_s": cfg.periods_s, "record_sources": cfg.record_sources}


def _collect(w, timeout):
    """Wait for a worker's result (``timeout`` None: as long as it is alive)."""
    if w["proc"].pid is None:   # never started: the main process failed before its loop
        return
    if w["result"] is not None or not w["proc"].is_alive() and not w["pipe"].poll():
        w["proc"].join(1.0)
        return
    deadline = None if timeout is None else time.monotonic() + timeout
    while True:
        if w["pipe"].poll(0.05):
            try:
                w["result"] = w["pipe"].recv()
            except EOFError:
                w["result"] = None
            break
        if not w["proc"].is_alive() or (deadline is not None and time.monotonic() > deadline):
            break
    w["proc"].join(1.0)


def _worker_error(w) -> CosimError:
    r = w["result"]
    if r is None and w["pipe"].poll(1.0):
        try:
            r = w["result"] = w["pipe"].recv()
        except EOFError:
            r = None
    if r and r.get("error"):
        e = r["error"]
        return CosimError(e["message"], e.get("component"), e.get("call"), e.get("variable"), e.get("time_s"))
    code = w["proc"].exitcode
    return CosimError(f"the worker process stepping {w['names']} stopped without a result (exit code {code})",
                      w["names"][0] if w["names"] else None, "worker", None, None)


def _merge(rec: Recording, workers, plan) -> Recording:
    """One recording in the one-process column order, ``nrows`` = rows complete in every process."""
    columns = plan["columns"]
    nrows = rec.nrows
    blocks = [(rec.columns, rec.data)]
    for w in workers:
        n_done = int(w["ctr"][0])
        nrows = min(nrows, n_done)
        arr = np.ndarray((plan["n_rows"], max(len(w["cols"]), 1)), dtype=np.float64, buffer=w["out_shm"].buf)
        blocks.append((w["cols"], arr))
    data = np.zeros((plan["n_rows"], len(columns)))
    where = {c: j for j, c in enumerate(columns)}
    for cols, arr in blocks:
        idx = [where[c] for c in cols]
        if idx:
            data[:nrows, idx] = arr[:nrows, :len(cols)]
    out = Recording(list(columns), data, nrows, dict(rec.meta), dict(rec.timing))
    comps = dict(out.timing.get("components", {}))
    for w in workers:
        r = w["result"] or {}
        comps.update(r.get("timing", {}))
        for key in ("parameter_sets", "parameters", "model_identifiers"):
            if key in r.get("meta", {}):
                out.meta.setdefault(key, {}).update(r["meta"][key])
    out.timing["components"] = comps
    out.error = rec.error
    return out


def _worker_main(job, pipe):  # pragma: no cover - runs in a child process (tests/cosim cover it)
    """Entry point of a worker process: step ``job["names"]`` from the shared recording."""
    import os
    from multiprocessing import shared_memory

    result = {"ok": False}
    shms = []
    try:
        shm_main = shared_memory.SharedMemory(name=job["main_ctr"])
        shm_data = shared_memory.SharedMemory(name=job["data"])
        shm_out = shared_memory.SharedMemory(name=job["out"])
        shm_ctr = shared_memory.SharedMemory(name=job["ctr"])
        shms = [shm_main, shm_data, shm_out, shm_ctr]
        plan = job["plan"]
        main_ctr = np.ndarray((2,), dtype=np.int64, buffer=shm_main.buf)
        src = np.ndarray((plan["n_rows"], len(job["main_columns"])), dtype=np.float64, buffer=shm_data.buf)
        out = np.ndarray((plan["n_rows"], max(job["n_out_cols"], 1)), dtype=np.float64, buffer=shm_out.buf)
        ctr = np.ndarray((2,), dtype=np.int64, buffer=shm_ctr.buf)
        c = job["cfg"]
        cfg = RunConfig(Path(c["ssp"]), scenario=c["scenario"], stop_time_s=c["stop_time_s"],
                        overrides=c["overrides"], periods_s=c["periods_s"], record_sources=c["record_sources"])
        result = _worker_run(cfg, job, plan, main_ctr, src, out, ctr)
    except CosimError as err:
        result = {"ok": False, "error": {"message": str(err), "component": err.component, "call": err.call,
                                         "variable": err.variable, "time_s": err.time_s}}
    except BaseException as err:  # noqa: BLE001 - reported to the main process, which raises it
        result = {"ok": False, "error": {"message": f"worker {job['names']}: {type(err).__name__}: {err}",
                                         "component": job["names"][0] if job["names"] else None,
                                         "call": "worker"}}
    finally:
        if not result.get("ok") and shms:
            try:
                np.ndarray((2,), dtype=np.int64, buffer=shms[3].buf)[1] = _FAILED
            except Exception:  # noqa: BLE001
                pass
        try:
            pipe.send(result)
        except Exception:  # noqa: BLE001
            pass
        for shm in shms:
            try:
                shm.close()
            except BufferError:
                pass
        # pythonfmu's exit-time teardown may abort the interpreter after the work is done
        os._exit(0)


def _worker_run(cfg, job, plan, main_ctr, src, out, ctr) -> dict:
    system = read_system(cfg.ssp)
    specs = [c for c in system.components if c.name in job["names"]]
    instances = []
    try:
        for spec in specs:
            instances.append(_Instance(spec, system))
        inst = {i.name: i for i in instances}
        meta = _initialise(cfg, system, specs, inst)
        period, rec_period, t0_ticks = plan["period"], plan["rec_period"], plan["t0_ticks"]
        n_rows = plan["n_rows"]
        where = {name: j for j, name in enumerate(job["main_columns"])}

        def col_of(source, connector):   # a source value's column in the shared recording
            return where[f"{source}.{connector}"]
        conns = [cn for cn in system.connections if cn[2] in job["names"]]
        reads, sets = [], {}
        col = 0
        keep = []

        def addr(a):
            keep.append(a)
            return a.ctypes.data

        out_addr = addr(out)
        row_bytes = out.strides[0]
        for s in specs:
            i = inst[s.name]
            outs = [n for n, typ in s.outputs if typ == "Real"]
            reads.append((i, i.component, addr(np.array([i.vr(n) for n in outs], dtype=np.uint32)),
                          out_addr + col * 8, len(outs)))
            col += len(outs)
            rin, iin = _sink_inputs(s, i, conns, col_of, col_of)
            rvals, ivals = np.zeros(len(rin)), np.zeros(len(iin), dtype=np.int32)
            rvr = np.array([b for _, b in rin], dtype=np.uint32)
            ivr = np.array([b for _, b in iin], dtype=np.uint32)
            sets[s.name] = (i, i.component, np.array([a for a, _ in rin], dtype=np.intp), rvals, addr(rvr), len(rin),
                            addr(rvals), np.array([a for a, _ in iin], dtype=np.intp), ivals, addr(ivr), len(iin),
                            addr(ivals))
        hyper = 1
        for s in specs:
            hyper = math.lcm(hyper, period[s.name] // rec_period)
        phases = []
        for k in range(hyper):
            tick = k * rec_period
            phases.append([(sets[s.name], period[s.name] * TICK_S) for s in specs if tick % period[s.name] == 0])
        step_ns = {s.name: 0 for s in specs}
        io_ns = {s.name: 0 for s in specs}
        n_steps = {s.name: 0 for s in specs}
        int_sent = {s.name: None for s in specs}
        perf = time.perf_counter_ns
        take = np.take
        avail = 0
        row = 0
        wall0 = perf()
        while row < n_rows:
            if row >= avail:
                spins = 0
                while True:
                    avail = int(main_ctr[0])
                    if avail > row:
                        break
                    if main_ctr[1] == _ABORT:
                        ctr[0] = row
                        return {"ok": False, "aborted": True, "meta": meta}
                    spins += 1
                    if spins > 200:
                        time.sleep(20e-6)
            t = (t0_ticks + row * rec_period) * TICK_S
            srow = src[row]
            off = row * row_bytes
            for i, comp, vra, a0, n in reads:
                a = perf()
                st = i.get_real(comp, vra, n, a0 + off)
                io_ns[i.name] += perf() - a
                if st:
                    ctr[0] = row
                    raise CosimError(f"{i.name} ({i.model_identifier}): fmi2GetReal returned {STATUS.get(st, st)} at "
                                     f"t = {t:.6f} s; FMU log: {i.log_tail()}", i.name, "fmi2GetReal", None, t)
            ctr[0] = row + 1
            if row == n_rows - 1:
                break
            for (i, comp, ridx, rvals, rvr, nr, rva, iidx, ivals, ivr, ni, iva), h in phases[row % hyper]:
                a = perf()
                take(srow, ridx, out=rvals)
                st = i.set_real(comp, rvr, nr, rva)
                if not st and ni:
                    ivals[:] = srow[iidx]
                    key = ivals.tobytes()
                    if int_sent[i.name] != key:
                        st = i.set_int(comp, ivr, ni, iva)
                        int_sent[i.name] = key
                io_ns[i.name] += perf() - a
                if st:
                    ctr[0] = row
                    raise CosimError(f"{i.name} ({i.model_identifier}): fmi2SetReal/fmi2SetInteger returned "
                                     f"{STATUS.get(st, st)} at t = {t:.6f} s; FMU log: {i.log_tail()}",
                                     i.name, "fmi2SetReal", None, t)
                a = perf()
                st = i.do_step(comp, t, h, 1)
                step_ns[i.name] += perf() - a
                n_steps[i.name] += 1
                if st:
                    ctr[0] = row + 1
                    raise CosimError(f"{i.name} ({i.model_identifier}): fmi2DoStep returned {STATUS.get(st, st)} at "
                                     f"t = {t:.6f} s; FMU log: {i.log_tail()}", i.name, "fmi2DoStep", None, t)
            row += 1
        wall = (perf() - wall0) * 1e-9
        timing = {s.name: {"steps": n_steps[s.name], "period_s": period[s.name] * TICK_S,
                           "do_step_us": step_ns[s.name] / 1e3 / max(n_steps[s.name], 1),
                           "get_set_us": io_ns[s.name] / 1e3 / max(n_steps[s.name], 1)} for s in specs}
        return {"ok": True, "rows": n_rows, "timing": timing, "meta": meta, "wall_s": wall}
    finally:
        for i in instances:
            i.free()
