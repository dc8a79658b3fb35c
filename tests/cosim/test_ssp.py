"""The SSP files: checked in = generated, valid against the SSP 1.0 schemas, and what they say."""

from __future__ import annotations

import zipfile

import pytest
from lxml import etree

from orchestrator import ssp_gen

FILES = sorted(ssp_gen.generate())


@pytest.mark.parametrize("name", FILES)
def test_checked_in_file_equals_generated(name):
    generated = ssp_gen.generate()[name]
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
    # ICD: 16 Real + adcs_count per estimator, plus torque[1..3] for USQUESD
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
    def values(name):
        root = etree.parse(str(ssp_gen.SSP_DIR / f"{name}.ssv")).getroot()
        return {p.get("name"): p[0].get("value") for p in root.iterfind(".//ssv:Parameter", ssp_gen.NS)}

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
    assert {"SystemStructure.ssd", *(f"{s}.ssv" for s in ssp_gen.SCENARIO_ORDER)} <= names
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


def test_fmu_default_experiments_carry_the_same_step_sizes_as_the_hints(full_system):
    from fmpy import read_model_description

    for c in ssp_gen.components():
        md = read_model_description(str(full_system.fmus[c.model_identifier]))
        assert float(md.defaultExperiment.stepSize) == c.period_s, c.name


def test_regime_parameter_sets_carry_the_plant_scenarios():
    # Scenarios are data: each regime's .ssv holds exactly the plant's scenario values
    # (plant_src.scenarios), so the study and the plant's own acceptance tests run the same regime.
    from plant_src.scenarios import scenario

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
