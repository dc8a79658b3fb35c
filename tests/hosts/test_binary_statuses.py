"""The statuses the FMUs' binary gives for what a slave does: ``exit_initialization_mode()`` returning
False is fmi2Error and the error state; ``do_step()`` returning False is fmi2Discard and the instance
steps on; an exception is fmi2Error with the traceback logged and the error state; ``fmi2Reset``
leaves the error state. A minimal slave (``contract_fmu.py``) packed as the project packs its FMUs."""

import subprocess
import sys
from pathlib import Path

import pytest
from fmpy import extract, read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import FMU2Slave

from orchestrator.fmi_callbacks import logging_callbacks

HERE = Path(__file__).parent
OK, DISCARD, ERROR = 0, 2, 3


@pytest.fixture(scope="module")
def contract(tmp_path_factory):
    out = tmp_path_factory.mktemp("contract")
    proc = subprocess.run([sys.executable, "-c", "import sys; from orchestrator.build import package_python_fmu; "
                           "print(package_python_fmu(sys.argv[1], sys.argv[2]))", str(HERE / "contract_fmu.py"),
                           str(out)], check=True, capture_output=True, text=True, cwd=out)
    fmu = Path(proc.stdout.strip().splitlines()[-1])
    md = read_model_description(str(fmu))
    return md, extract(str(fmu))


class Instance:
    def __init__(self, md, unzipdir):
        self.messages = []
        self._cb = logging_callbacks(lambda st, text: self.messages.append((st, text)))
        self.f = FMU2Slave(guid=md.guid, unzipDirectory=unzipdir, modelIdentifier="Contract", instanceName="c")
        self.f.instantiate(callbacks=self._cb, loggingOn=True)
        self.vr = {v.name: v.valueReference for v in md.modelVariables}

    def status(self, call, *args):
        try:
            call(*args)
        except FMICallException as exc:
            return int(exc.status)
        return OK

    def init(self, refuse=False):
        self.f.setupExperiment(startTime=0.0)
        self.f.enterInitializationMode()
        self.f.setBoolean([self.vr["refuse_init"]], [refuse])
        return self.status(self.f.exitInitializationMode)

    def step(self, u, t=0.0):
        self.f.setReal([self.vr["u"]], [u])
        return self.status(self.f.doStep, t, 0.1)

    def log(self):
        return [m for s, m in self.messages if s >= ERROR]


@pytest.mark.fmu
def test_a_refused_initialisation_is_fmi2error_and_reset_recovers(contract):
    c = Instance(*contract)
    assert c.init(refuse=True) == ERROR
    log = c.log()
    assert "refuse_init is set" in log[0] and "fmi2ExitInitializationMode: refused by the model" in log[1]
    assert c.status(c.f.doStep, 0.0, 0.1) == ERROR and "error state" in c.log()[-1]
    assert c.status(c.f.reset) == OK
    assert c.init() == OK and c.step(2.0) == OK and c.f.getReal([c.vr["y"]]) == [2.0]
    c.f.freeInstance()


@pytest.mark.fmu
def test_a_refused_step_is_fmi2discard_changes_nothing_and_the_next_step_runs(contract):
    c = Instance(*contract)
    assert c.init() == OK and c.step(1.0) == OK
    assert c.step(-1.0, 0.1) == DISCARD and "step refused" in c.log()[-1]
    assert c.f.getReal([c.vr["y"]]) == [1.0]
    assert c.step(3.0, 0.1) == OK and c.f.getReal([c.vr["y"]]) == [3.0]
    c.f.freeInstance()


@pytest.mark.fmu
def test_an_exception_is_fmi2error_with_its_traceback_then_the_error_state(contract):
    c = Instance(*contract)
    assert c.init() == OK and c.step(1.0) == OK
    assert c.step(1000.0, 0.1) == ERROR
    msg = c.log()[-1]
    assert "fmi2DoStep: Python exception" in msg and "ValueError: u = 1000.0 is far too large" in msg
    assert "contract_fmu.py" in msg  # the traceback
    assert c.f.getReal([c.vr["y"]]) == [1.0]  # Get* stays allowed
    assert c.status(c.f.setReal, [c.vr["u"]], [1.0]) == ERROR  # neither Set* nor doStep in the error state
    assert c.status(c.f.doStep, 0.1, 0.1) == ERROR
    assert c.status(c.f.reset) == OK and c.init() == OK and c.step(5.0) == OK
    c.f.freeInstance()
    fresh = Instance(*contract)  # and the process is healthy: a new instance runs as a clean one
    assert fresh.init() == OK and fresh.step(7.0) == OK and fresh.f.getReal([fresh.vr["y"]]) == [7.0]
    fresh.f.freeInstance()
