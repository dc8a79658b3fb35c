"""The co-simulation system described once, in code, and written as SSP 1.0 files into ``ssp/``.

What the files say (``docs/interface.md``):

- ``SystemStructure.ssd``: the plant ``CubeSatPlant`` and the five estimators as components
  (FMU sources ``resources/<ModelIdentifier>.fmu``), their connectors, one connection from the
  plant to every estimator input of docs/interface.md, each component's period as the Open Simulation
  Platform annotation ``<osp:StepSizeHint value="..."/>`` (what libcosim reads), a default
  experiment (0 to 800 s) whose OSP annotation gives libcosim's fixed-step base step (the
  greatest common divisor of the periods).
- ``<scenario>.ssv``, ``<scenario>_estimators.ssv``, ``<scenario>_filters.ssv``: one parameter
  set per scenario (``dynamic``, ``nominal`` and the convergence study's ``convergence_dynamic``,
  ``convergence_nominal`` with every filter at ``reset=false``), in one file per kind of
  component: the plant's values, those of discretization, extrapolation and propagation, and
  those of the two filters. Each component binds only its kind's files, and each file holds bare
  FMU variable names of that kind only.

How the parameter sets are chosen. SSP 1.0 has no notion of alternative parameter sets, and
libcosim (the second engine this system must run in) reads only component-level bindings,
without ``prefix`` or parameter mappings, and treats the bindings of a component as named
alternatives: the set whose ``ParameterSet/@name`` is asked for, by default the first one.
The orchestrator follows the same rule (``orchestrator.master``), so the same ``.ssd`` runs the
same scenario in both tools; the default (first) scenario is written first. Packing a
scenario's ``.ssp`` (``orchestrator.ssp_pack``) rewrites the ``.ssd`` with that scenario first,
so a tool that can only use the default set runs the intended one.

A name of a set is a variable of every component that binds it (:func:`check_bindings` tests
this against the real model descriptions), so no tool meets a name it must ignore. ``q0`` is in
every kind's file: the plant's initial attitude and the estimators' initial estimate are equal,
as in the paper (scenario section and Table 2: both [0, 0, 0, 1]).

The study system (``StudySystem.ssd``, packed as ``SystemStructure.ssd`` of
``fmus/study_<regime>.ssp``; :func:`study_components`): the same plant (with the extra connectors
``q_det``, ``omega_det``, its determined attitude and rate) and every estimator instance the
paper's study needs, so that one run per regime gives every table (``orchestrator.study``). Its
parameter sets follow the same rule, chosen by name among each component's bindings, the first
by default; the names are the regimes (``dynamic``, ``nominal``). The plant and the instances
without values of their own (the truth-fed estimators, the non-filters fed with the
determination) bind the regime's shared files of their kind; every other instance binds, per regime, its own
inline ``ssv:ParameterSet`` of the same name: the estimator values of the regime's set and
``q0``, with its own values on top (``sigma_reset_att`` = 0.1 deg for ``usque_determined`` and
``usquesd_determined``, ``reset`` = false for ``*_noreset``, ``tuning`` = 1 for ``*_consistent``).
Inline sets hold only variables of their component (:func:`check_study_bindings`). Both fmpy
(``read_ssd``) and libcosim read inline ``ParameterValues``. ``SystemStructure.ssd``, its ``.ssv``
files and their archives are unchanged by the study system.

Run ``python -m orchestrator.ssp_gen`` to rewrite the checked-in files;
``tests/cosim/test_ssp.py`` checks that they equal what :func:`write_all` writes.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from fractions import Fraction
from pathlib import Path

from lxml import etree

from orchestrator import paper

ROOT = Path(__file__).resolve().parent.parent
SSP_DIR = ROOT / "ssp"

NS = {
    "ssd": "http://ssp-standard.org/SSP1/SystemStructureDescription",
    "ssc": "http://ssp-standard.org/SSP1/SystemStructureCommon",
    "ssv": "http://ssp-standard.org/SSP1/SystemStructureParameterValues",
    "osp": "http://opensimulationplatform.com/SSP/OSPAnnotations",
}
OSP_ANNOTATION_TYPE = "com.opensimulationplatform"
TICK_S = Fraction(1, 1_000_000)
"""The master's time base (docs/interface.md: 1 tick = 1 µs); every period is a whole number of ticks."""

STOP_TIME_S = paper.stop_time_s()
DEFAULT_PERIOD_S = 0.005


@dataclass(frozen=True)
class Var:
    """An FMI variable of docs/interface.md: ``name`` (vector base name), length ``n`` (None: scalar), type."""

    name: str
    n: int | None = None
    type: str = "Real"

    def scalars(self) -> list[str]:
        return [self.name] if self.n is None else [f"{self.name}[{i}]" for i in range(1, self.n + 1)]


PLANT_OUTPUTS = (
    Var("q_true", 4), Var("omega_true", 3), Var("q_adcs", 4), Var("omega_adcs", 3),
    Var("adcs_count", None, "Integer"), Var("omega_gyro", 3), Var("b_magn", 3), Var("b_ref", 3),
    Var("torque", 3), Var("eps_adcs", 3),
)
ESTIMATOR_INPUTS = (
    Var("omega_gyro", 3), Var("b_magn", 3), Var("b_ref", 3), Var("q_adcs", 4), Var("omega_adcs", 3),
    Var("adcs_count", None, "Integer"),
)
ESTIMATOR_OUTPUTS = (Var("q_hat", 4), Var("omega_hat", 3))
USQUE_DIAGNOSTICS = (Var("bias_hat", 3), Var("sigma_att"), Var("sigma_bias"), Var("dp_norm"))
USQUESD_DIAGNOSTICS = (Var("sigma_att"), Var("sigma_omega"), Var("dp_norm"))


@dataclass(frozen=True)
class Component:
    name: str
    model_identifier: str
    inputs: tuple[Var, ...]
    outputs: tuple[Var, ...]
    period_s: float = DEFAULT_PERIOD_S
    is_plant: bool = False
    is_filter: bool = False
    estimator: str = ""
    """The estimator this component is an instance of (its name in the standard system)."""
    variant: str = "truth"
    """What distinguishes it in the study system: ``truth``, ``determined``, ``noreset``, ``consistent``."""
    feeds: tuple[tuple[str, str], ...] = ()
    """(input vector, plant output vector) where the plant output has another name."""
    own_parameters: tuple[tuple[str, object], ...] = ()
    """Values on top of the regime's parameter set (the study system's extra components)."""

    @property
    def source(self) -> str:
        return f"resources/{self.model_identifier}.fmu"


def components(plant_period_s: float = DEFAULT_PERIOD_S, estimator_period_s: float = DEFAULT_PERIOD_S
               ) -> tuple[Component, ...]:
    """The system: the plant and the five estimators of docs/interface.md, in the master's stepping order."""
    est = estimator_period_s
    return (
        Component("plant", "CubeSatPlant", (), PLANT_OUTPUTS, plant_period_s, is_plant=True, estimator=""),
        Component("discretization", "EstimatorDiscretization", ESTIMATOR_INPUTS, ESTIMATOR_OUTPUTS, est,
                  estimator="discretization"),
        Component("extrapolation", "EstimatorExtrapolation", ESTIMATOR_INPUTS, ESTIMATOR_OUTPUTS, est,
                  estimator="extrapolation"),
        Component("propagation", "EstimatorPropagation", ESTIMATOR_INPUTS, ESTIMATOR_OUTPUTS, est,
                  estimator="propagation"),
        Component("usque", "EstimatorUsque", ESTIMATOR_INPUTS, ESTIMATOR_OUTPUTS + USQUE_DIAGNOSTICS, est,
                  is_filter=True, estimator="usque"),
        Component("usquesd", "EstimatorUsquesd", ESTIMATOR_INPUTS + (Var("torque", 3),),
                  ESTIMATOR_OUTPUTS + USQUESD_DIAGNOSTICS, est, is_filter=True, estimator="usquesd"),
    )


ESTIMATORS = tuple(c.name for c in components() if not c.is_plant)
FILTERS = tuple(c.name for c in components() if c.is_filter)

ADCS_KNOWLEDGE_ERROR_RAD = math.radians(0.1)
"""Attitude uncertainty the filters take at a reset to a *determined* ADCS attitude (the
paper's CubeSat platforms: about 0.1 deg of attitude knowledge)."""

DETERMINED_FEEDS = (("q_adcs", "q_det"), ("omega_adcs", "omega_det"))
"""The plant outputs the ``_determined`` estimators read as their ADCS inputs: the ADCS's own
determined attitude and rate, held at 1 Hz whatever ``adcs_knowledge`` (what ``q_adcs`` and
``omega_adcs`` carry when ``adcs_knowledge`` = 1)."""
STUDY_PLANT_OUTPUTS = PLANT_OUTPUTS + (Var("q_det", 4), Var("omega_det", 3))
STUDY_VARIANTS = ("truth", "determined", "noreset", "consistent")


def study_components(plant_period_s: float = DEFAULT_PERIOD_S, estimator_period_s: float = DEFAULT_PERIOD_S
                     ) -> tuple[Component, ...]:
    """The study system: one plant and every estimator instance the paper's study needs.

    - the five estimators fed with the truth (``q_adcs``, the plant at ``adcs_knowledge`` = 0):
      Table 4, Figures 11, 12;
    - ``<estimator>_determined``: the five fed with the ADCS's determined attitude and rate
      (:data:`DETERMINED_FEEDS`); the filters take :data:`ADCS_KNOWLEDGE_ERROR_RAD` as their
      attitude uncertainty at a reset: Table 4 with a determined ADCS attitude;
    - ``usque_noreset``, ``usquesd_noreset``: the filters with ``reset`` = false (Table 3,
      Figures 9, 10);
    - ``usque_consistent``, ``usquesd_consistent``: the filters with ``tuning`` = 1 (its table,
      beside the truth-fed discretization and propagation).

    The plant's random numbers and control do not depend on ``adcs_knowledge`` (the ADCS controls
    with its own determined attitude), so these runs share one plant trajectory.
    """
    base = components(plant_period_s, estimator_period_s)
    plant = replace(base[0], outputs=STUDY_PLANT_OUTPUTS)
    est = base[1:]
    out = [plant, *est]
    for c in est:
        own = (("sigma_reset_att", ADCS_KNOWLEDGE_ERROR_RAD),) if c.is_filter else ()
        out.append(replace(c, name=f"{c.name}_determined", variant="determined", feeds=DETERMINED_FEEDS,
                           own_parameters=own))
    for variant, own in (("noreset", (("reset", False),)), ("consistent", (("tuning", TUNING_CODE["consistent"]),))):
        out += [replace(c, name=f"{c.name}_{variant}", variant=variant, own_parameters=own)
                for c in est if c.is_filter]
    return tuple(out)


def study_component_names(estimators=None, variants=STUDY_VARIANTS) -> list[str]:
    """The study system's components that instantiate ``estimators`` (default all) in ``variants``."""
    keep = set(estimators or ESTIMATORS)
    return [c.name for c in study_components() if c.is_plant or (c.estimator in keep and c.variant in variants)]


def connections(comps: tuple[Component, ...]) -> list[tuple[str, str, str, str]]:
    """(start element, start connector, end element, end connector): plant -> every estimator input."""
    plant = next(c for c in comps if c.is_plant)
    out_names = {s for v in plant.outputs for s in v.scalars()}
    conns = []
    for c in comps:
        feeds = dict(c.feeds)
        for v in c.inputs:
            src = replace(v, name=feeds.get(v.name, v.name))
            for s, o in zip(v.scalars(), src.scalars()):
                if o not in out_names:
                    raise ValueError(f"{c.name}.{s} has no plant output {o} to connect to")
                conns.append((plant.name, o, c.name, s))
    return conns


# -- scenarios: the parameter sets -------------------------------------------------------------------
@dataclass(frozen=True)
class Scenario:
    name: str
    description: str
    plant: dict = field(default_factory=dict)
    estimators: dict = field(default_factory=dict)


def _plant_regimes() -> dict[str, dict]:
    """Plant parameter values per regime, from the paper's scenarios in ``data/paper/scenarios.toml``."""
    return {name: paper.scenario(name) for name in paper.REGIMES}


REGIME_CODE = {"dynamic": 0, "nominal": 1}
TUNING_CODE = {"paper": 0, "consistent": 1}
KNOWLEDGE_CODE = {"truth": 0, "determined": 1}
DEFAULT_SEED = 1


SCENARIO_PLANT_EXTRA: dict[str, dict] = {
    # Plant values the study adds to the paper's scenarios (none today). The dynamic regime is
    # the plant's own detumbling mode: B-dot on the magnetorquers plus wheel rate damping at the
    # plant's default gain (0.006 1/s), which brings |omega| below 0.01 rad/s after ~560 s — the
    # time scale of the paper's Figure 7 ("lower than 1e-2 rad/s after about 800 s"). B-dot alone
    # with 0.2 A.m2 torquers would still leave ~0.33 rad/s at 800 s; set the plant parameter
    # ``k_rate_damp = 0`` for that variant.
    "dynamic": {},
    "nominal": {},
}


def scenarios() -> dict[str, Scenario]:
    regimes = _plant_regimes()
    out = {}
    for regime in ("dynamic", "nominal"):
        plant = {**regimes[regime], **SCENARIO_PLANT_EXTRA[regime]}
        plant.setdefault("seed", DEFAULT_SEED)
        plant.setdefault("adcs_knowledge", KNOWLEDGE_CODE["truth"])
        est = {"regime": REGIME_CODE[regime], "tuning": TUNING_CODE["paper"]}
        out[regime] = Scenario(regime, f"{regime} regime, 1 Hz resets to the ADCS attitude (paper Table 4)",
                               plant, {**est, "reset": True})
        out[f"convergence_{regime}"] = Scenario(
            f"convergence_{regime}", f"{regime} regime, filters without reset (paper Table 3, Figures 9-10)",
            plant, {**est, "reset": False})
    return out


SCENARIO_ORDER = ("dynamic", "nominal", "convergence_dynamic", "convergence_nominal")


def parameter_values(sc: Scenario) -> list[tuple[str, str, object]]:
    """Flat (scalar name, SSP type, value) list of a scenario's parameter set."""
    rows = []
    for group in (sc.plant, sc.estimators):
        for name in sorted(group):
            value = group[name]
            if isinstance(value, (list, tuple)):
                for i, v in enumerate(value, start=1):
                    rows.append((f"{name}[{i}]", "Real", float(v)))
            elif isinstance(value, bool):
                rows.append((name, "Boolean", value))
            elif isinstance(value, int):
                rows.append((name, "Integer", value))
            else:
                rows.append((name, "Real", float(value)))
    return rows


SET_KINDS = ("plant", "estimators", "filters")
"""A scenario's parameter set comes in one file per kind of component that binds it:
``<scenario>.ssv`` (the plant), ``<scenario>_estimators.ssv`` (discretization, extrapolation,
propagation), ``<scenario>_filters.ssv`` (USQUE, USQUESD); each holds only variables its
components have, and all three are named as the scenario."""


def set_kind(c: Component) -> str:
    return "plant" if c.is_plant else "filters" if c.is_filter else "estimators"


def set_file(scenario: str, kind: str) -> str:
    return f"{scenario}.ssv" if kind == "plant" else f"{scenario}_{kind}.ssv"


def kind_set(sc: Scenario, kind: str) -> Scenario:
    """The part of scenario ``sc`` for components of ``kind`` (see :data:`SET_KINDS`)."""
    if kind == "plant":
        return Scenario(sc.name, sc.description, dict(sc.plant), {})
    est = {"q0": sc.plant["q0"], "reset": sc.estimators["reset"]}
    if kind == "filters":
        est.update(sc.estimators)
    return Scenario(sc.name, f"{sc.description}; the {kind}' values", {}, est)


# -- XML ---------------------------------------------------------------------------------------------------
def _q(prefix: str, tag: str) -> str:
    return f"{{{NS[prefix]}}}{tag}"


def _fmt(x: float) -> str:
    return repr(float(x))


def ticks(period_s: float) -> int:
    """A period as a whole number of ticks (docs/interface.md); raises if it is not one."""
    f = Fraction(str(period_s)) / TICK_S
    if f.denominator != 1 or f <= 0:
        raise ValueError(f"period {period_s} s is not a positive whole number of {float(TICK_S)} s ticks")
    return int(f)


def base_step_s(comps) -> float:
    g = 0
    for c in comps:
        g = math.gcd(g, ticks(c.period_s))
    return float(g * TICK_S)


def ssd_tree(default_scenario: str = "dynamic", plant_period_s: float = DEFAULT_PERIOD_S,
             estimator_period_s: float = DEFAULT_PERIOD_S, stop_time_s: float = STOP_TIME_S,
             include: tuple[str, ...] | None = None):
    """The ``.ssd``; ``include`` keeps only the named components (tests with a partial system)."""
    comps = tuple(c for c in components(plant_period_s, estimator_period_s) if include is None or c.name in include)
    order = [default_scenario] + [s for s in SCENARIO_ORDER if s != default_scenario]
    return _system_tree(comps, lambda c: [set_file(sc, set_kind(c)) for sc in order], "cubesat_lct",
                        "6U CubeSat plant with ADCS and LCT sensors, and five LCT attitude estimators",
                        stop_time_s)


STUDY_REGIMES = ("dynamic", "nominal")


def study_parameter_set(c: Component, regime: str) -> Scenario | None:
    """The study system's own parameter set of component ``c`` in ``regime`` (None: it binds the
    regime's shared ``<regime>.ssv``): the estimators' values of that set and ``q0``, with the
    component's own values on top. Named as the regime, so a run chooses it by the same name."""
    if not c.own_parameters:
        return None
    sc = scenarios()[regime]
    values = {"q0": sc.plant["q0"], **sc.estimators, **dict(c.own_parameters)}
    what = ", ".join(f"{k} = {str(v).lower() if isinstance(v, bool) else v}" for k, v in c.own_parameters)
    return Scenario(regime, f"{sc.description}; {c.name}: {what}", {}, values)


def study_ssd_tree(default_regime: str = "dynamic", plant_period_s: float = DEFAULT_PERIOD_S,
                   estimator_period_s: float = DEFAULT_PERIOD_S, stop_time_s: float = STOP_TIME_S,
                   include: tuple[str, ...] | None = None):
    """The study system's ``.ssd`` (:func:`study_components`), with ``default_regime`` first."""
    comps = tuple(c for c in study_components(plant_period_s, estimator_period_s)
                  if include is None or c.name in include)
    order = [default_regime] + [r for r in STUDY_REGIMES if r != default_regime]

    def bindings(c):
        out = []
        for regime in order:
            ps = study_parameter_set(c, regime)
            out.append(set_file(regime, set_kind(c)) if ps is None else ssv_tree(ps, inline=True))
        return out

    return _system_tree(comps, bindings, "cubesat_lct_study",
                        "The paper's study in one run per regime: the CubeSat plant and every estimator "
                        "instance (fed with the truth, with the ADCS's determined attitude, without reset, "
                        "with the consistent tuning; orchestrator/ssp_gen.py)", stop_time_s)


def _system_tree(comps, bindings, name: str, description: str, stop_time_s: float):
    """An ``.ssd``: ``bindings(component)`` lists its parameter sets, each an ``.ssv`` file name or an
    ``ssv:ParameterSet`` tree to write inline."""
    root = etree.Element(_q("ssd", "SystemStructureDescription"), nsmap=dict(NS), version="1.0", name=name)
    system = etree.SubElement(root, _q("ssd", "System"), name=name, description=description)
    elements = etree.SubElement(system, _q("ssd", "Elements"))
    for c in comps:
        e = etree.SubElement(elements, _q("ssd", "Component"), name=c.name, type="application/x-fmu-sharedlibrary",
                             source=c.source)
        cons = etree.SubElement(e, _q("ssd", "Connectors"))
        for kind, group in (("input", c.inputs), ("output", c.outputs)):
            for v in group:
                for s in v.scalars():
                    con = etree.SubElement(cons, _q("ssd", "Connector"), name=s, kind=kind)
                    etree.SubElement(con, _q("ssc", v.type))
        binds = etree.SubElement(e, _q("ssd", "ParameterBindings"))
        for b in bindings(c):
            if isinstance(b, str):
                etree.SubElement(binds, _q("ssd", "ParameterBinding"), source=b)
            else:
                pv = etree.SubElement(etree.SubElement(binds, _q("ssd", "ParameterBinding")),
                                      _q("ssd", "ParameterValues"))
                pv.append(b)
        ann = etree.SubElement(etree.SubElement(e, _q("ssd", "Annotations")), _q("ssc", "Annotation"),
                               type=OSP_ANNOTATION_TYPE)
        etree.SubElement(ann, _q("osp", "StepSizeHint"), value=_fmt(c.period_s))
    conns = etree.SubElement(system, _q("ssd", "Connections"))
    for se, sc_, ee, ec in connections(comps):
        etree.SubElement(conns, _q("ssd", "Connection"), startElement=se, startConnector=sc_, endElement=ee,
                         endConnector=ec)
    de = etree.SubElement(root, _q("ssd", "DefaultExperiment"), startTime="0.0", stopTime=_fmt(stop_time_s))
    ann = etree.SubElement(etree.SubElement(de, _q("ssd", "Annotations")), _q("ssc", "Annotation"),
                           type=OSP_ANNOTATION_TYPE)
    # The osp namespace is declared on the root: libcosim's parser (boost property_tree) would
    # take an xmlns attribute on osp:Algorithm for an algorithm element.
    alg = etree.SubElement(ann, _q("osp", "Algorithm"))
    etree.SubElement(alg, _q("osp", "FixedStepAlgorithm"), baseStepSize=_fmt(base_step_s(comps)))
    return root


def ssv_tree(sc: Scenario, inline: bool = False):
    """A parameter set: an ``.ssv`` file's root, or (``inline``) one to put in an ``.ssd``, whose
    root declares the namespaces."""
    nsmap = None if inline else {"ssv": NS["ssv"], "ssc": NS["ssc"]}
    root = etree.Element(_q("ssv", "ParameterSet"), nsmap=nsmap, version="1.0",
                         name=sc.name, description=sc.description)
    params = etree.SubElement(root, _q("ssv", "Parameters"))
    for name, typ, value in parameter_values(sc):
        p = etree.SubElement(params, _q("ssv", "Parameter"), name=name)
        text = ("true" if value else "false") if typ == "Boolean" else (str(value) if typ == "Integer"
                                                                           else _fmt(value))
        etree.SubElement(p, _q("ssv", typ), value=text)
    return root


def to_bytes(tree) -> bytes:
    return etree.tostring(tree, xml_declaration=True, encoding="UTF-8", pretty_print=True)


def generate(default_scenario: str = "dynamic", **kw) -> dict[str, bytes]:
    """File name -> content of every file of the SSP description (``kw``: see :func:`ssd_tree`)."""
    files = {"SystemStructure.ssd": to_bytes(ssd_tree(default_scenario, **kw))}
    for name, sc in scenarios().items():
        for kind in SET_KINDS:
            files[set_file(name, kind)] = to_bytes(ssv_tree(kind_set(sc, kind)))
    return files


STUDY_SSD = "StudySystem.ssd"
"""The study system's checked-in ``.ssd`` (packed as ``SystemStructure.ssd`` of ``study_<regime>.ssp``)."""


def generate_study(default_regime: str = "dynamic", **kw) -> dict[str, bytes]:
    """The files of a study archive: its ``SystemStructure.ssd`` and the shared regime sets it binds."""
    files = {"SystemStructure.ssd": to_bytes(study_ssd_tree(default_regime, **kw))}
    for regime in STUDY_REGIMES:
        for kind in SET_KINDS:
            files[set_file(regime, kind)] = to_bytes(ssv_tree(kind_set(scenarios()[regime], kind)))
    return files


def checked_in_files() -> dict[str, bytes]:
    """Every file of ``ssp/``: the standard system, its parameter sets and the study system."""
    return {**generate(), STUDY_SSD: to_bytes(study_ssd_tree())}


def write_all(out_dir: Path = SSP_DIR, **kw) -> list[Path]:
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = []
    files = {**generate(**kw), STUDY_SSD: to_bytes(study_ssd_tree(**kw))}
    for name, data in files.items():
        p = out_dir / name
        p.write_bytes(data)
        paths.append(p)
    return paths


# -- checks -----------------------------------------------------------------------------------------------
def validate(path: Path) -> None:
    """Schema check with fmpy's SSP 1.0 schemas; raises with the schema's messages."""
    from fmpy.ssp.ssd import validate_tree

    path = Path(path)
    schema = {".ssd": "SystemStructureDescription.xsd", ".ssv": "SystemStructureParameterValues.xsd"}[path.suffix]
    validate_tree(etree.parse(str(path)).getroot(), schema)


def check_bindings(model_descriptions: dict[str, object]) -> list[str]:
    """Problems of the parameter sets against the FMUs' model descriptions (variable names by
    component name): every name of a set must be a variable of every component that binds it,
    and every variable the scenario sets must reach some component."""
    problems = []
    comps = components()
    for sc in scenarios().values():
        reached = set()
        for c in comps:
            names = model_descriptions.get(c.name)
            if names is None:
                continue
            for name, _, _ in parameter_values(kind_set(sc, set_kind(c))):
                if name in names:
                    reached.add(name)
                else:
                    problems.append(f"{set_file(sc.name, set_kind(c))}: {name} is not a variable of {c.name}")
        for name, _, _ in parameter_values(sc):
            if name not in reached:
                problems.append(f"{sc.name}: {name} is a variable of no component")
    return problems


def check_study_bindings(model_descriptions: dict[str, object]) -> list[str]:
    """Problems of the study system's own parameter sets against the FMUs' model descriptions
    (by model identifier): every name of a component's own set must be a variable of its FMU, and
    every component's own values must differ from the shared set (else it would bind that)."""
    problems = []
    for c in study_components():
        for regime in STUDY_REGIMES:
            ps = study_parameter_set(c, regime)
            if ps is None:
                continue
            names = model_descriptions.get(c.model_identifier)
            if names is None:
                problems.append(f"{c.name}: no model description of {c.model_identifier}")
                continue
            for name, _, _ in parameter_values(ps):
                if name not in names:
                    problems.append(f"{STUDY_SSD} {c.name} ({regime}): {name} is not a variable of "
                                    f"{c.model_identifier}")
            shared = scenarios()[regime].estimators
            if all(shared.get(k) == v for k, v in c.own_parameters):
                problems.append(f"{c.name} ({regime}): its own values equal the shared set's")
    return problems


if __name__ == "__main__":
    for p in write_all():
        validate(p)
        print(f"wrote {p.relative_to(ROOT)}")
