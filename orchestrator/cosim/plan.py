"""The typed plan of a run, checked against the FMUs' model descriptions before any FMU is loaded.

:func:`make_plan` turns what the ``.ssd`` says (:mod:`.ssp_loader`) and the run's options into a
:class:`Plan`: each component with its FMU, period in ticks, value references and the start
values it gets; the connections; the recording columns; the processes the components are dealt
to. Everything a stepping process needs is in the plan, so every process of a run agrees on it.

Rules (each refusal is an :class:`~.ssp_loader.SspError` naming file, element and value):

- every connector is a variable of its FMU with the same causality and type; every connection
  joins an output to an input of the same type, each input fed at most once; only sources
  (components no connection feeds) feed others;
- a component's parameter set is chosen by name among its bindings (default: the first, the rule
  libcosim applies); names of the set that the FMU does not have are ignored (SSP), the others
  must have the variable's type, be settable (a parameter or an input) and lie in its
  ``min``/``max`` (Real values finite, Integer values 32-bit);
- overrides (``component.variable=value``) follow the same checks; ``*`` sets a variable in every
  component that has it;
- periods come from the run's options, ``osp:StepSizeHint`` or the FMU's default experiment, are
  a whole number of 1 µs ticks (docs/interface.md) and divide the duration; a sink's period is a multiple of
  its sources' periods; start and stop times are finite.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from fractions import Fraction
from pathlib import Path

from orchestrator import ssp_gen
from orchestrator.cosim.ssp_loader import SspError, SystemXml

TICK = ssp_gen.TICK_S          # a Fraction: 1 µs (docs/interface.md)
TICK_S = float(TICK)
INT32 = (-(2 ** 31), 2 ** 31 - 1)


@dataclass
class Var:
    name: str
    vr: int
    type: str


@dataclass
class Comp:
    name: str
    model_identifier: str
    guid: str
    unzip_dir: str
    period: int                                     # ticks
    real_outputs: list[Var]
    int_outputs: list[Var]
    inputs: dict[str, Var]                          # connector -> variable
    starts: list[tuple[Var, object]]                # in the order they are set
    parameter_set: str | None
    is_source: bool = False


@dataclass
class Plan:
    components: list[Comp]                          # the .ssd order (the stepping order)
    connections: list[tuple[str, str, str, str]]
    start_time_s: float
    stop_time_s: float
    t0_ticks: int
    n_ticks: int
    base: int
    rec_period: int
    src_real: list[tuple[str, str]]                 # (source, connector), the scratch row's order
    src_int: list[tuple[str, str]]
    columns: list[str]                              # what is recorded, in this order
    groups: list[list[str]]                         # group 0 holds the sources
    meta: dict = field(default_factory=dict)

    @property
    def n_rows(self) -> int:
        return self.n_ticks // self.rec_period + 1

    def comp(self, name: str) -> Comp:
        return next(c for c in self.components if c.name == name)

    def group_columns(self, g: int) -> list[str]:
        """The columns group ``g`` sends: group 0 the time and the sources' values, then every
        group its sinks' recorded Real outputs (a superset of its part of ``columns``)."""
        cols = ["time"] + [f"{c}.{n}" for c, n in self.src_real] + [f"{c}.{n}" for c, n in self.src_int] \
            if g == 0 else []
        for name in self.groups[g]:
            c = self.comp(name)
            if not c.is_source:
                cols += [f"{c.name}.{v.name}" for v in c.real_outputs]
        return cols


def ticks(seconds: float, what: str) -> int:
    if not math.isfinite(seconds) or seconds <= 0:
        raise SspError(f"{what}: {seconds!r} s is not a positive finite step size")
    try:
        return ssp_gen.ticks(seconds)
    except ValueError:
        raise SspError(f"{what}: {seconds!r} s is not a whole number of 1 µs ticks") from None


def parse_value(var, text, where: str):
    """``text`` (a string from a file or the command line, or a Python value) as a value of the
    FMI variable ``var`` (fmpy's ``ScalarVariable``), checked against its type and range."""
    typ = "Integer" if var.type == "Enumeration" else var.type
    if var.causality not in ("parameter", "input") or var.variability == "constant":
        raise SspError(f"{where}: {var.name} is a {var.variability} {var.causality}, not a settable parameter "
                       "or input")
    bad = SspError(f"{where}: {text!r} is not a valid {var.type} value for {var.name}")
    if typ == "Boolean":
        if isinstance(text, bool):
            return text
        if isinstance(text, str) and text.strip().lower() in ("true", "1", "false", "0"):
            return text.strip().lower() in ("true", "1")
        raise bad
    if typ == "Integer":
        if isinstance(text, bool) or isinstance(text, float):
            raise bad
        try:
            value = int(text.strip()) if isinstance(text, str) else int(text)
        except (TypeError, ValueError):
            raise bad from None
        lo, hi = INT32
        if var.min is not None:
            lo = max(lo, int(var.min))
        if var.max is not None:
            hi = min(hi, int(var.max))
        if not lo <= value <= hi:
            raise SspError(f"{where}: {var.name} = {value} is outside its range [{lo}, {hi}]")
        return value
    if typ == "Real":
        if isinstance(text, bool):
            raise bad
        try:
            value = float(text.strip()) if isinstance(text, str) else float(text)
        except (TypeError, ValueError):
            raise bad from None
        if not math.isfinite(value):
            raise SspError(f"{where}: {var.name} = {text!r} is not finite")
        lo = float(var.min) if var.min is not None else -math.inf
        hi = float(var.max) if var.max is not None else math.inf
        if not lo <= value <= hi:
            raise SspError(f"{where}: {var.name} = {value!r} is outside its range [{lo:g}, {hi:g}]")
        return value
    raise SspError(f"{where}: {var.name} is of type {var.type}, which this master cannot set")


_SSV_TYPE = {"Real": "Real", "Integer": "Integer", "Boolean": "Boolean", "Enumeration": "Integer",
             "String": "String"}


def _model_description(system: SystemXml, c):
    from fmpy import read_model_description

    where = f"{system.path}: component {c.name!r} ({c.source})"
    try:
        md = read_model_description(str(system.unpacked[c.source]), validate=False)
    except Exception as exc:  # fmpy raises plain exceptions for bad model descriptions
        raise SspError(f"{where}: unreadable modelDescription.xml ({' '.join(str(exc).split())[:200]})") from None
    if md.fmiVersion != "2.0" or md.coSimulation is None:
        raise SspError(f"{where}: not an FMI 2.0 co-simulation FMU (fmiVersion {md.fmiVersion!r})")
    return md


def make_plan(system: SystemXml, *, parameter_set: str | None = None, stop_time_s: float | None = None,
              start_time_s: float | None = None, components: list[str] | None = None,
              overrides: dict | None = None, periods_s: dict | None = None, outputs: list[str] | None = None,
              workers: int = 1, partition: list[list[str]] | None = None) -> Plan:
    """The checked plan (see the module docstring). ``components``: run only these (connections to
    the others are dropped); ``outputs``: record only these ``component.variable`` columns
    besides the time and the source values the sinks receive."""
    label = system.path
    overrides = dict(overrides or {})
    periods_s = dict(periods_s or {})
    names = [c.name for c in system.components]
    if len(set(names)) != len(names):
        dup = sorted({n for n in names if names.count(n) > 1})
        raise SspError(f"{label}: component name {dup[0]!r} is used twice")
    if components is not None:
        unknown = sorted(set(components) - set(names))
        if unknown:
            raise SspError(f"{label}: no component {unknown[0]!r} (components: {', '.join(names)})")
    xml = [c for c in system.components if components is None or c.name in components]
    keep = {c.name for c in xml}
    for key in list(overrides) + list(periods_s):
        if key != "*" and key not in names:
            raise SspError(f"{label}: no component {key!r} to set (components: {', '.join(names)})")

    mds = {c.name: _model_description(system, c) for c in xml}
    vars_ = {n: {v.name: v for v in md.modelVariables} for n, md in mds.items()}
    connector_type = {}
    for c in xml:
        for con in c.connectors:
            where = f"{label}: component {c.name!r}, connector {con.name!r}"
            v = vars_[c.name].get(con.name)
            if v is None:
                raise SspError(f"{where}: the FMU {mds[c.name].coSimulation.modelIdentifier} has no such variable")
            if con.kind in ("input", "output") and v.causality != con.kind:
                raise SspError(f"{where}: declared {con.kind}, but the FMU's variable is a {v.causality}")
            if _SSV_TYPE.get(v.type) != _SSV_TYPE.get(con.type):
                raise SspError(f"{where}: declared {con.type}, but the FMU's variable is {v.type}")
            connector_type[(c.name, con.name)] = (con.kind, _SSV_TYPE[v.type])
    conns, fed = [], {}
    for se, sc, ee, ec in system.connections:
        where = f"{label}: connection {se}.{sc} -> {ee}.{ec}"
        for e, con in ((se, sc), (ee, ec)):
            if e not in names:
                raise SspError(f"{where}: no component {e!r}")
            if e in keep and (e, con) not in connector_type:
                raise SspError(f"{where}: component {e!r} has no connector {con!r}")
        if se not in keep or ee not in keep:
            continue
        (sk, st), (ek, et) = connector_type[(se, sc)], connector_type[(ee, ec)]
        if sk != "output" or ek != "input":
            raise SspError(f"{where}: connects a {sk} to a {ek} (an output must feed an input)")
        if st != et:
            raise SspError(f"{where}: connects a {st} output to a {et} input")
        if (ee, ec) in fed:
            raise SspError(f"{where}: the input is already fed by {fed[(ee, ec)]}")
        fed[(ee, ec)] = f"{se}.{sc}"
        conns.append((se, sc, ee, ec))
    sinks = {c[2] for c in conns}
    for se, sc, ee, ec in conns:
        if se in sinks:
            raise SspError(f"{label}: connection {se}.{sc} -> {ee}.{ec}: {se!r} is itself fed by others; only "
                           "sources (components without connected inputs) may feed others in this master")

    start = system.start_time_s if start_time_s is None else start_time_s
    stop = system.stop_time_s if stop_time_s is None else stop_time_s
    if stop is None:
        raise SspError(f"{label}: no stop time (the .ssd has no DefaultExperiment stopTime; give one)")
    if not (math.isfinite(start) and math.isfinite(stop)) or stop <= start:
        raise SspError(f"{label}: the run from {start!r} s to {stop!r} s is not a finite, positive interval")
    t0 = Fraction(str(start)) / TICK
    n = Fraction(str(stop)) / TICK - t0
    if t0.denominator != 1 or n.denominator != 1:
        raise SspError(f"{label}: start {start!r} s and stop {stop!r} s must be whole numbers of 1 µs ticks")

    comps = []
    set_names_used: set[str] = set()
    for c in xml:
        md = mds[c.name]
        where = f"{label}: component {c.name!r}"
        if c.name in periods_s:
            period = ticks(float(periods_s[c.name]), f"step size of {c.name!r}")
        elif c.step_size_hint_s is not None:
            period = ticks(c.step_size_hint_s, f"{where}, osp:StepSizeHint")
        elif md.defaultExperiment is not None and md.defaultExperiment.stepSize:
            period = ticks(float(md.defaultExperiment.stepSize), f"{where}: the FMU's default experiment step")
        else:
            raise SspError(f"{where}: no step size (no osp:StepSizeHint and no FMU default experiment)")
        if int(n) % period:
            raise SspError(f"{where}: the duration {int(n)} µs is not a whole number of its period {period} µs")
        set_names = [ps.name for ps in c.parameter_sets]
        chosen = parameter_set if parameter_set is not None else (set_names[0] if set_names else None)
        if chosen is not None and chosen not in set_names:
            if set_names:
                raise SspError(f"{where}: no parameter set {chosen!r} (has {', '.join(set_names)})")
            chosen = None
        values: dict[str, tuple[object, object]] = {}
        for ps in c.parameter_sets:
            if ps.name != chosen:
                continue
            for p in ps.parameters:
                set_names_used.add(p.name)
                v = vars_[c.name].get(p.name)
                if v is None:
                    continue   # SSP: a name that does not resolve in this component is ignored
                if _SSV_TYPE[p.type] != _SSV_TYPE[v.type]:
                    raise SspError(f"{p.where}: a {p.type} value {p.value!r} for the {v.type} variable {p.name}")
                values[p.name] = (v, parse_value(v, p.value, p.where))
            break
        for key in ("*", c.name):
            for name, value in overrides.get(key, {}).items():
                v = vars_[c.name].get(name)
                if v is None:
                    if key == c.name:
                        raise SspError(f"--set {c.name}.{name}: {md.coSimulation.modelIdentifier} has no variable "
                                       f"{name!r}")
                    continue
                values[name] = (v, parse_value(v, value, f"--set {key}.{name}"))
        real_out = [Var(v.name, v.valueReference, "Real") for v in md.modelVariables
                    if v.causality == "output" and v.type == "Real"]
        int_out = [Var(v.name, v.valueReference, "Integer") for v in md.modelVariables
                   if v.causality == "output" and v.type in ("Integer", "Enumeration")]
        declared = {con.name for con in c.connectors if con.kind == "output"}
        # the .ssd's output connectors, in their order, are what the system publishes
        real_out = _ordered([v for v in real_out if v.name in declared], c, "output")
        int_out = _ordered([v for v in int_out if v.name in declared], c, "output")
        inputs = {con.name: Var(con.name, vars_[c.name][con.name].valueReference, connector_type[(c.name, con.name)][1])
                  for con in c.connectors if con.kind == "input"}
        comps.append(Comp(c.name, md.coSimulation.modelIdentifier, md.guid, str(system.unpacked[c.source]), period,
                          real_out, int_out, inputs,
                          [(Var(v.name, v.valueReference, _SSV_TYPE[v.type]), val) for v, val in values.values()],
                          chosen, c.name not in sinks))
    for key, ov in overrides.items():
        if key == "*":
            for name in ov:
                if not any(name in vars_[c.name] for c in xml):
                    raise SspError(f"--set *.{name}: no component has a variable {name!r}")

    sources = [c for c in comps if c.is_source]
    sink_comps = [c for c in comps if not c.is_source]
    for s in sink_comps:
        for src in sources:
            if s.period % src.period:
                raise SspError(f"{label}: component {s.name!r}: period {s.period} µs is not a multiple of its source "
                               f"{src.name!r}'s {src.period} µs (its inputs would not be sampled at its steps)")
    base = 0
    for c in comps:
        base = math.gcd(base, c.period)
    rec_period = min((c.period for c in sink_comps), default=min(c.period for c in comps))

    wanted = None if outputs is None else set(outputs)
    if wanted is not None:
        known = {f"{c.name}.{v.name}" for c in comps for v in c.real_outputs + c.int_outputs}
        unknown = sorted(wanted - known)
        if unknown:
            raise SspError(f"--output {unknown[0]}: not an output of the system (outputs look like "
                           f"{sorted(known)[0]})")
    # The scratch row is ordered by first use in the sinks' connection order, so that the Real
    # inputs of each sink usually form one contiguous slice of it (the estimators share one input
    # block; USQUESD's torque follows it): such a sink is set straight from the row.
    src_real, src_int = [], []
    by_name = {c.name: c for c in comps}
    for se, sc, _, _ in conns:
        lst = src_real if any(v.name == sc for v in by_name[se].real_outputs) else src_int
        if (se, sc) not in lst:
            lst.append((se, sc))
    for src in sources:
        for lst, vs in ((src_real, src.real_outputs), (src_int, src.int_outputs)):
            for v in vs:
                if (wanted is None or f"{src.name}.{v.name}" in wanted) and (src.name, v.name) not in lst:
                    lst.append((src.name, v.name))
    if wanted is not None:
        for s in sink_comps:
            s.real_outputs = [v for v in s.real_outputs if f"{s.name}.{v.name}" in wanted]
    groups = _partition(comps, workers, partition)
    plan = Plan(comps, conns, float(start), float(stop), int(t0), int(n), base, rec_period, src_real, src_int,
                [], groups)
    plan.columns = ["time"] + [f"{c}.{v}" for c, v in src_real] + [f"{c}.{v}" for c, v in src_int] + \
        [f"{s.name}.{v.name}" for s in sink_comps for v in s.real_outputs]
    if wanted is not None:   # the source values the sinks receive are read in any case, kept if asked for
        plan.columns = [c for c in plan.columns if c == "time" or c in wanted]
    plan.meta = {
        "system": label,
        "parameter_sets": {c.name: c.parameter_set for c in comps},
        "parameters": {c.name: {v.name: val for v, val in c.starts} for c in comps},
        "model_identifiers": {c.name: c.model_identifier for c in comps},
        "periods_s": {c.name: c.period * TICK_S for c in comps},
        "record_period_s": rec_period * TICK_S,
        # a name of a chosen set that no component of the run has: a typo, or a component left out
        "unresolved_parameters": sorted(n for n in set_names_used if not any(n in vars_[c.name] for c in xml)),
        "start_time_s": float(start),
        "stop_time_s": float(stop),
    }
    return plan


def _ordered(vs: list[Var], c, kind: str) -> list[Var]:
    order = {con.name: k for k, con in enumerate(c.connectors) if con.kind == kind}
    return sorted(vs, key=lambda v: order[v.name])


def _partition(comps: list[Comp], workers: int, partition) -> list[list[str]]:
    """Group 0: the sources and the sinks not dealt to a worker process. With ``workers`` = n > 1,
    the last ``len(sinks) // n`` sinks of the ``.ssd`` order go to each of n - 1 worker processes,
    unless ``partition`` names each worker's sinks."""
    sinks = [c.name for c in comps if not c.is_source]
    if partition is not None:
        flat = [n for g in partition for n in g]
        unknown = [n for n in flat if n not in sinks]
        if unknown:
            raise SspError(f"partition: {unknown} are not sinks of this run (sinks: {sorted(sinks)})")
        if len(flat) != len(set(flat)):
            raise SspError("partition: a component is in two worker groups")
        groups = [g for g in partition if g]
    else:
        if not isinstance(workers, int) or workers < 1:
            raise SspError(f"workers must be at least 1, got {workers}")
        per = len(sinks) // workers if workers > 1 else 0
        groups = []
        for w in range(workers - 1):
            lo = len(sinks) - (w + 1) * per
            if per:
                groups.insert(0, sinks[lo:lo + per])
    taken = {n for g in groups for n in g}
    return [[c.name for c in comps if c.name not in taken]] + [[n for n in sinks if n in g] for g in groups]


def fmu_dir(plan: Plan, name: str) -> Path:
    return Path(plan.comp(name).unzip_dir)
