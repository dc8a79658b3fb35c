"""The SSP files: checked in = generated, valid against the SSP 1.0 schemas, and what they say."""

from __future__ import annotations

import zipfile

import pytest
from lxml import etree

from orchestrator import ssp_gen

FILES = sorted(ssp_gen.checked_in_files())


def test_every_file_of_ssp_is_generated():
    assert sorted(p.name for p in ssp_gen.SSP_DIR.iterdir()) == FILES


@pytest.mark.parametrize("name", FILES)
def test_checked_in_file_equals_generated(name):
    generated = ssp_gen.checked_in_files()[name]
    checked_in = (ssp_gen.SSP_DIR / name).read_bytes()
    assert checked_in == generated, f"ssp/{name} is stale: run `python -m orchestrator.ssp_gen`"


@pytest.mark.parametrize("name", FILES)
def test_schema(name):
    ssp_gen.validate(ssp_gen.SSP_DIR / name)


def test_schema_check_catches_a_broken_file(tmp_path):
    bad = (ssp_gen.SSP_DIR / "dynamic.ssv").read_text().replace("<ssv:Real ", "<ssv:Float ")
    p = tmp_path / "bad.ssv"
    p.write_text(bad)
    with pytest.raises(Exception, match="Failed to validate"):
        ssp_gen.validate(p)


def test_every_estimator_input_is_connected_to_the_plant_output_of_its_name():
    root = etree.parse(str(ssp_gen.SSP_DIR / "SystemStructure.ssd")).getroot()
    conns = {(c.get("endElement"), c.get("endConnector")): (c.get("startElement"), c.get("startConnector"))
             for c in root.iterfind(".//ssd:Connection", ssp_gen.NS)}
    n_inputs = 0
    for comp in root.iterfind(".//ssd:Component", ssp_gen.NS):
        for con in comp.iterfind("ssd:Connectors/ssd:Connector[@kind='input']", ssp_gen.NS):
            n_inputs += 1
            assert conns[(comp.get("name"), con.get("name"))] == ("plant", con.get("name"))
    # docs/interface.md: 16 Real + adcs_count per estimator, plus torque[1..3] for USQUESD
    assert n_inputs == 5 * 17 + 3 == len(conns)


def test_step_size_hints_and_default_experiment():
    root = etree.parse(str(ssp_gen.SSP_DIR / "SystemStructure.ssd")).getroot()
    hints = {c.get("name"): float(c.find(".//osp:StepSizeHint", ssp_gen.NS).get("value"))
             for c in root.iterfind(".//ssd:Component", ssp_gen.NS)}
    assert hints == {n: 0.005 for n in ("plant", *ssp_gen.ESTIMATORS)}
    de = root.find("ssd:DefaultExperiment", ssp_gen.NS)
    assert (float(de.get("startTime")), float(de.get("stopTime"))) == (0.0, 800.0)
    assert float(de.find(".//osp:FixedStepAlgorithm", ssp_gen.NS).get("baseStepSize")) == 0.005
    # a 1 ms plant makes the base step 1 ms
    fast = ssp_gen.ssd_tree(plant_period_s=0.001)
    assert float(fast.find(".//osp:FixedStepAlgorithm", ssp_gen.NS).get("baseStepSize")) == 0.001


def test_parameter_sets_of_the_scenarios():
    def values(name):   # the scenario's three files together: the plant's, the estimators', the filters'
        out = {}
        for kind in ssp_gen.SET_KINDS:
            root = etree.parse(str(ssp_gen.SSP_DIR / ssp_gen.set_file(name, kind))).getroot()
            assert root.get("name") == name
            out.update({p.get("name"): p[0].get("value") for p in root.iterfind(".//ssv:Parameter", ssp_gen.NS)})
        return out

    dyn, nom = values("dynamic"), values("nominal")
    assert [float(dyn[f"omega0[{i}]"]) for i in (1, 2, 3)] == [0.22, 0.24, 0.24]
    assert [float(nom[f"omega0[{i}]"]) for i in (1, 2, 3)] == [0.01, 0.01, 0.01]
    assert (dyn["control_mode"], nom["control_mode"]) == ("2", "1")
    for v in (dyn, nom):
        assert [float(v[f"q0[{i}]"]) for i in (1, 2, 3, 4)] == [0, 0, 0, 1]
        assert v["reset"] == "true" and v["tuning"] == "0" and v["adcs_knowledge"] == "0"
    assert (dyn["regime"], nom["regime"]) == ("0", "1")
    for name in ("convergence_dynamic", "convergence_nominal"):
        assert values(name)["reset"] == "false"


def test_packed_archive_holds_ssd_ssv_and_fmus(system):
    with zipfile.ZipFile(system.ssp("nominal")) as zf:
        names = set(zf.namelist())
        ssd = etree.fromstring(zf.read("SystemStructure.ssd"))
    assert {"SystemStructure.ssd", *(ssp_gen.set_file(s, k) for s in ssp_gen.SCENARIO_ORDER
                                     for k in ssp_gen.SET_KINDS)} <= names
    assert {f"resources/{system.fmus[c.model_identifier].name}" for c in ssp_gen.components()
            if c.name in system.components} <= names
    # the archive's default (first) parameter set is its scenario
    first = ssd.find(".//ssd:Component/ssd:ParameterBindings/ssd:ParameterBinding", ssp_gen.NS)
    assert first.get("source") == "nominal.ssv"


def test_bindings_reach_only_the_components_they_are_meant_for(full_system):
    from fmpy import read_model_description

    mds = {c.name: {v.name for v in read_model_description(str(full_system.fmus[c.model_identifier])).modelVariables}
           for c in ssp_gen.components()}
    assert ssp_gen.check_bindings(mds) == []
    # a name a binding component lacks is reported (a tool would have to ignore it)
    broken = {**mds, "discretization": mds["discretization"] - {"reset"}}
    assert ssp_gen.check_bindings(broken) == ["dynamic_estimators.ssv: reset is not a variable of discretization",
                                              "convergence_dynamic_estimators.ssv: reset is not a variable of "
                                              "discretization", "nominal_estimators.ssv: reset is not a variable of "
                                              "discretization", "convergence_nominal_estimators.ssv: reset is not a "
                                              "variable of discretization"]


def test_fmu_default_experiments_carry_the_same_step_sizes_as_the_hints(full_system):
    from fmpy import read_model_description

    for c in ssp_gen.components():
        md = read_model_description(str(full_system.fmus[c.model_identifier]))
        assert float(md.defaultExperiment.stepSize) == c.period_s, c.name


def test_regime_parameter_sets_carry_the_plant_scenarios():
    # Scenarios are data (data/paper/scenarios.toml): each regime's .ssv holds exactly those values,
    # which the plant's own acceptance tests read too (orchestrator.paper.scenario).
    from orchestrator.paper import scenario

    for regime in ("dynamic", "nominal"):
        root = etree.parse(str(ssp_gen.SSP_DIR / f"{regime}.ssv")).getroot()
        values = {p.get("name"): p[0].get("value") for p in root.iterfind(".//ssv:Parameter", ssp_gen.NS)}
        for name, value in scenario(regime).items():
            if isinstance(value, list):
                for i, v in enumerate(value, 1):
                    assert float(values[f"{name}[{i}]"]) == v, (regime, name, i)
            else:
                assert float(values[name]) == value, (regime, name)
        assert "k_rate_damp" not in values  # the plant's default detumbling gain


# -- the study system -----------------------------------------------------------------------------
def _study_root():
    return etree.parse(str(ssp_gen.SSP_DIR / ssp_gen.STUDY_SSD)).getroot()


def _inline_values(comp, regime):
    ps = comp.find(f"ssd:ParameterBindings/ssd:ParameterBinding/ssd:ParameterValues/ssv:ParameterSet[@name='{regime}']",
                   ssp_gen.NS)
    if ps is None:
        return None
    return {p.get("name"): p[0].get("value") for p in ps.iterfind(".//ssv:Parameter", ssp_gen.NS)}


def test_study_system_components_and_step_size_hints():
    root = _study_root()
    comps = {c.get("name"): c for c in root.iterfind(".//ssd:Component", ssp_gen.NS)}
    est = list(ssp_gen.ESTIMATORS)
    expected = ["plant", *est, *(f"{e}_determined" for e in est), "usque_noreset", "usquesd_noreset",
                "usque_consistent", "usquesd_consistent"]
    assert list(comps) == expected
    for name, c in comps.items():
        hint = c.find("ssd:Annotations/ssc:Annotation/osp:StepSizeHint", ssp_gen.NS)
        assert hint is not None and float(hint.get("value")) == 0.005, name
        base = name.split("_")[0]
        assert c.get("source") == next(x.source for x in ssp_gen.components() if x.name == base), name


def test_study_system_connections():
    root = _study_root()
    conns = {(c.get("endElement"), c.get("endConnector")): (c.get("startElement"), c.get("startConnector"))
             for c in root.iterfind(".//ssd:Connection", ssp_gen.NS)}
    n_inputs = 0
    for comp in root.iterfind(".//ssd:Component", ssp_gen.NS):
        name = comp.get("name")
        for con in comp.iterfind("ssd:Connectors/ssd:Connector[@kind='input']", ssp_gen.NS):
            n_inputs += 1
            inp = con.get("name")
            expect = inp
            if name.endswith("_determined"):  # the ADCS's own determination instead of q_adcs/omega_adcs
                expect = inp.replace("q_adcs", "q_det").replace("omega_adcs", "omega_det")
            assert conns[(name, inp)] == ("plant", expect), (name, inp)
    # 14 estimator instances of 17 inputs, plus torque[1..3] for the 4 USQUESD instances
    assert n_inputs == 14 * 17 + 4 * 3 == len(conns)
    plant_out = {c.get("name") for c in root.iterfind(".//ssd:Component[@name='plant']/ssd:Connectors/"
                                                      "ssd:Connector[@kind='output']", ssp_gen.NS)}
    assert {f"q_det[{i}]" for i in range(1, 5)} | {f"omega_det[{i}]" for i in range(1, 4)} <= plant_out


def test_study_system_parameter_sets():
    import math

    root = _study_root()
    comps = {c.get("name"): c for c in root.iterfind(".//ssd:Component", ssp_gen.NS)}
    for name, c in comps.items():
        binds = c.findall("ssd:ParameterBindings/ssd:ParameterBinding", ssp_gen.NS)
        assert len(binds) == 2, name
        own = {r: _inline_values(c, r) for r in ("dynamic", "nominal")}
        if name in ("plant", *ssp_gen.ESTIMATORS) or name in ("discretization_determined", "extrapolation_determined",
                                                              "propagation_determined"):
            # the shared regime sets, the default (dynamic) first
            kind = "plant" if name == "plant" else "filters" if name.startswith("usque") else "estimators"
            assert [b.get("source") for b in binds] == [ssp_gen.set_file(r, kind) for r in ("dynamic", "nominal")], \
                name
            assert own == {"dynamic": None, "nominal": None}
            continue
        # inline sets named as the regimes, dynamic first
        names = [b.find("ssd:ParameterValues/ssv:ParameterSet", ssp_gen.NS).get("name") for b in binds]
        assert names == ["dynamic", "nominal"], name
        for k, regime in enumerate(("dynamic", "nominal")):
            v = own[regime]
            assert v["regime"] == str(k) and [float(v[f"q0[{i}]"]) for i in (1, 2, 3, 4)] == [0, 0, 0, 1]
            variant = name.split("_", 1)[1]
            if variant == "determined":
                assert float(v["sigma_reset_att"]) == pytest.approx(math.radians(0.1), rel=1e-15)
                assert v["reset"] == "true" and v["tuning"] == "0"
            elif variant == "noreset":
                assert v["reset"] == "false" and v["tuning"] == "0" and "sigma_reset_att" not in v
            else:
                assert variant == "consistent" and v["tuning"] == "1" and v["reset"] == "true"


def test_study_system_inline_sets_name_only_variables_of_their_fmu(full_system):
    from fmpy import read_model_description

    mds = {mi: {v.name for v in read_model_description(str(p)).modelVariables} for mi, p in full_system.fmus.items()}
    assert ssp_gen.check_study_bindings(mds) == []
    # a name that does not resolve is reported
    broken = {mi: names - {"sigma_reset_att"} if mi == "EstimatorUsque" else names for mi, names in mds.items()}
    assert any("sigma_reset_att" in p for p in ssp_gen.check_study_bindings(broken))


def test_study_archive(full_system, tmp_path):
    from fmpy.ssp.ssd import read_ssd

    from orchestrator import ssp_pack

    ssp = ssp_pack.pack(tmp_path / "study_nominal.ssp", "nominal", fmu_paths=full_system.fmus, study=True)
    with zipfile.ZipFile(ssp) as zf:
        names = set(zf.namelist())
        ssd = etree.fromstring(zf.read("SystemStructure.ssd"))
    assert names == {"SystemStructure.ssd", *(ssp_gen.set_file(r, k) for r in ssp_gen.STUDY_REGIMES
                                              for k in ssp_gen.SET_KINDS), *(c.source for c in ssp_gen.components())}
    assert ssd.get("name") == "cubesat_lct_study"
    # the archive's regime is every component's first (default) set
    for comp in ssd.iterfind(".//ssd:Component", ssp_gen.NS):
        first = comp.find("ssd:ParameterBindings/ssd:ParameterBinding", ssp_gen.NS)
        ps = first.find("ssd:ParameterValues/ssv:ParameterSet", ssp_gen.NS)
        assert (first.get("source") if ps is None else ps.get("name")) in (
            *(ssp_gen.set_file("nominal", k) for k in ssp_gen.SET_KINDS), "nominal")
    # fmpy reads (and schema-checks) it, inline sets included
    system = read_ssd(str(ssp), validate=True).system
    usque_nr = next(e for e in system.elements if e.name == "usque_noreset")
    sets = [ps for b in usque_nr.parameterBindings for ps in b.parameterValues]
    assert [ps.name for ps in sets] == ["nominal", "dynamic"]
    assert {p.name: p.value for p in sets[0].parameters}["reset"] in ("false", False)


def test_standard_archives_do_not_carry_the_study_system(system):
    with zipfile.ZipFile(system.ssp("dynamic")) as zf:
        assert ssp_gen.STUDY_SSD not in zf.namelist()
        assert etree.fromstring(zf.read("SystemStructure.ssd")).get("name") == "cubesat_lct"
