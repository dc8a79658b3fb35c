"""The CubeSatPlant FMU in isolation: build, validate, step, two instances, reset, bad input."""

import math
import shutil

import numpy as np
import pytest
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave
from fmpy.validation import validate_fmu

# imported before the build: orchestrator.build imports the FMU script from a temporary staging
# folder and leaves that folder's packages in sys.modules, so later first imports would fail
from orchestrator.paper import REGIMES, scenario

pytestmark = pytest.mark.fmu

ICD_OUTPUTS = {
    "q_true": 4,
    "omega_true": 3,
    "q_adcs": 4,
    "omega_adcs": 3,
    "omega_gyro": 3,
    "b_magn": 3,
    "b_ref": 3,
    "torque": 3,
    "eps_adcs": 3,
}
ICD_PARAMS = {"q0": 4, "omega0": 3, "adcs_period": None, "lct_period": None}


@pytest.fixture(scope="module")
def fmu_path():
    from orchestrator.build import build_all

    (path,) = build_all(only=["CubeSatPlant"], echo=lambda *_: None)
    return str(path)


@pytest.fixture(scope="module")
def unzipped(fmu_path):
    d = extract(fmu_path)
    yield d
    shutil.rmtree(d, ignore_errors=True)


def _names(n, size):
    return [n] if size is None else [f"{n}[{i + 1}]" for i in range(size)]


def test_validates_and_has_the_icd_interface(fmu_path):
    assert validate_fmu(fmu_path) == []
    md = read_model_description(fmu_path)
    assert md.coSimulation.modelIdentifier == "CubeSatPlant"
    assert md.defaultExperiment.stepSize == "0.005" or float(md.defaultExperiment.stepSize) == 0.005
    v = {x.name: x for x in md.modelVariables}
    for n, size in ICD_OUTPUTS.items():
        for name in _names(n, size):
            assert v[name].causality == "output" and v[name].type == "Real", name
    assert v["adcs_count"].causality == "output" and v["adcs_count"].type == "Integer"
    for n, size in ICD_PARAMS.items():
        for name in _names(n, size):
            assert v[name].causality == "parameter" and v[name].type == "Real", name
    for n in ("seed", "adcs_knowledge", "control_mode"):
        assert v[n].causality == "parameter" and v[n].type == "Integer"
    assert v["disturbances"].type == "Boolean"
    for x in md.modelVariables:
        assert x.description, x.name


class _Inst:
    def __init__(self, unzipped, name, params=None):
        self.md = read_model_description(unzipped)
        self.vr = {x.name: x.valueReference for x in self.md.modelVariables}
        self.outs = [
            x.valueReference for x in self.md.modelVariables if x.causality == "output" and x.type == "Real"
        ]
        self.log = []
        self.f = FMU2Slave(
            guid=self.md.guid, unzipDirectory=unzipped, modelIdentifier="CubeSatPlant", instanceName=name
        )
        self.f.instantiate(loggingOn=True)
        self.f.setupExperiment(startTime=0.0)
        self.f.enterInitializationMode()
        for k, val in (params or {}).items():
            if isinstance(val, bool):
                self.f.setBoolean([self.vr[k]], [val])
            elif isinstance(val, int):
                self.f.setInteger([self.vr[k]], [val])
            else:
                self.f.setReal([self.vr[f"{k}[{i + 1}]"] for i in range(len(val))], list(val))
        self.f.exitInitializationMode()
        self.t = 0.0

    def get(self):
        return np.array(self.f.getReal(self.outs))

    def count(self):
        return self.f.getInteger([self.vr["adcs_count"]])[0]

    def steps(self, n, h=0.005):
        for _ in range(n):
            self.f.doStep(currentCommunicationPoint=self.t, communicationStepSize=h)
            self.t += h
        return self.get()


def test_step_two_instances_reset_and_bad_step(unzipped):
    a = _Inst(unzipped, "a")
    b = _Inst(unzipped, "b", {"omega0": [0.22, 0.24, 0.24], "control_mode": 2, "seed": 9})
    assert a.count() == 1 and b.count() == 1
    start_a = a.get()
    ya = a.steps(1000)
    assert np.all(np.isfinite(ya)) and a.count() == 6
    yb = b.steps(1000)
    assert np.all(np.isfinite(yb))
    # independent instances: b's parameters did not leak into a
    c = _Inst(unzipped, "c")
    yc = c.steps(1000)
    np.testing.assert_array_equal(ya, yc)
    assert not np.allclose(ya, yb)
    q = ya[:4]
    assert abs(np.linalg.norm(q) - 1) < 1e-12
    # reset returns to the start state
    a.f.reset()
    a.f.setupExperiment(startTime=0.0)
    a.f.enterInitializationMode()
    a.f.exitInitializationMode()
    np.testing.assert_array_equal(a.get(), start_a)
    a.t = 0.0
    np.testing.assert_array_equal(a.steps(1000), yc)
    # a bad step gives an error status, never a crash, and the instance can still be freed
    from fmpy.fmi1 import FMICallException

    for h in (0.0, -0.005, math.nan):
        with pytest.raises(FMICallException):
            a.f.doStep(currentCommunicationPoint=a.t, communicationStepSize=h)
    for inst in (a, b, c):
        inst.f.terminate()
        inst.f.freeInstance()


def test_bad_parameter_is_an_error_not_a_crash(unzipped):
    # A bad parameter fails fmi2ExitInitializationMode with fmi2Error and a message naming it and its
    # valid range; the instance then refuses to step (fmi2Error: it is not initialised) and frees.
    from fmpy.fmi1 import FMICallException

    from orchestrator.fmi_callbacks import logging_callbacks

    messages = []
    cb = logging_callbacks(lambda status, text: messages.append((status, text)))
    md = read_model_description(unzipped)
    vr = {x.name: x.valueReference for x in md.modelVariables}
    f = FMU2Slave(guid=md.guid, unzipDirectory=unzipped, modelIdentifier="CubeSatPlant", instanceName="bad")
    f.instantiate(callbacks=cb, loggingOn=True)
    f.setupExperiment(startTime=0.0)
    f.enterInitializationMode()
    f.setInteger([vr["control_mode"]], [7])
    with pytest.raises(FMICallException, match="error"):
        f.exitInitializationMode()
    assert any(s == 3 and "parameter control_mode = 7 is invalid; valid: one of 0, 1, 2" in m for s, m in messages), \
        messages
    with pytest.raises(FMICallException, match="error"):
        f.doStep(currentCommunicationPoint=0.0, communicationStepSize=0.005)
    f.freeInstance()


def test_scenario_parameters_are_fmu_parameters(fmu_path):
    md = read_model_description(fmu_path)
    names = {x.name for x in md.modelVariables if x.causality == "parameter"}
    for sc in map(scenario, REGIMES):
        for k, v in sc.items():
            assert (
                (k in names)
                if not isinstance(v, list)
                else all(f"{k}[{i + 1}]" in names for i in range(len(v)))
            )


def test_a_1ms_communication_step_keeps_the_sensors_at_200Hz(unzipped):
    a = _Inst(unzipped, "ms")
    vr_g = [a.vr[f"omega_gyro[{i}]"] for i in (1, 2, 3)]
    seen = []
    for _ in range(2000):  # 2 s
        a.f.doStep(currentCommunicationPoint=a.t, communicationStepSize=0.001)
        a.t += 0.001
        seen.append(a.f.getReal(vr_g))
    seen = np.array(seen)
    changes = np.count_nonzero(np.any(np.diff(seen, axis=0) != 0, axis=1))
    assert 380 <= changes <= 400  # a new sample every 5th step (ties of quantised values aside)
    assert a.count() == 3
    a.f.terminate()
    a.f.freeInstance()
