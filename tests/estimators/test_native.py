"""The native (C) estimator FMUs in isolation: their model descriptions are their Python twins', they
carry buildable sources, they need no Python (no libpython, a plain C host with an empty
environment), pass ``lctsim check``, and keep the FMI status discipline (errors named, refused steps
change nothing, no non-finite output behind fmi2OK, fmi2Reset).

The equality of their outputs with the twins' inside the study system is in
``tests/cosim/test_native_cosim.py``.
"""

from __future__ import annotations

import ctypes
import math
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest
from lxml import etree

from orchestrator import native

pytestmark = pytest.mark.fmu

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "tests" / "hosts"))
sys.path.insert(0, str(ROOT / "tests" / "cosim"))

import chost  # noqa: E402
from fmu_fixtures import build_project_fmus  # noqa: E402

MODELS = list(native.MODELS)
ALLOWED_DIFFERENCES = {"guid", "generationTool", "generationDateAndTime", "needsExecutionTool"}
"""Attributes of the model description's root and ``CoSimulation`` that may differ from the twin's."""


@pytest.fixture(scope="module")
def built():
    """``lctsim build`` (incremental): the Python FMUs of ``fmus/`` and their native twins."""
    py = build_project_fmus()
    return {m: (py[m], native.fmu_path(m)) for m in MODELS}


def _md(path):
    with zipfile.ZipFile(path) as zf:
        return etree.fromstring(zf.read("modelDescription.xml"))


def _attrs(el):
    return {k: v for k, v in el.attrib.items()}


def _variables(root):
    out = []
    for sv in root.find("ModelVariables"):
        (typed,) = list(sv)
        out.append((_attrs(sv), typed.tag, _attrs(typed)))
    return out


@pytest.mark.parametrize("model", MODELS)
def test_the_native_model_description_is_the_python_twins_but_for_guid_and_tool(built, model):
    py, nat = (_md(p) for p in built[model])
    assert _variables(nat) == _variables(py)  # names, value references, causality, variability, types, starts
    assert len(_variables(nat)) > 20
    assert etree.tostring(nat.find("ModelStructure")) == etree.tostring(py.find("ModelStructure"))
    assert etree.tostring(nat.find("DefaultExperiment")) == etree.tostring(py.find("DefaultExperiment"))
    for el_n, el_p in ((nat, py), (nat.find("CoSimulation"), py.find("CoSimulation"))):
        a, b = _attrs(el_n), _attrs(el_p)
        changed = {k for k in a.keys() | b.keys() if a.get(k) != b.get(k)}
        assert changed <= ALLOWED_DIFFERENCES, changed
    assert nat.get("guid") != py.get("guid")
    assert nat.get("generationTool") == native.GENERATION_TOOL
    assert nat.find("CoSimulation").get("needsExecutionTool") == "false"
    assert nat.find("CoSimulation").get("canGetAndSetFMUstate") == "false"
    assert nat.find("CoSimulation").get("modelIdentifier") == model


@pytest.mark.parametrize("model", MODELS)
def test_the_native_fmu_carries_sources_that_build_with_cc_alone(built, model, tmp_path):
    nat = built[model][1]
    md = _md(nat)
    listed = [f.get("name") for f in md.find("CoSimulation").find("SourceFiles")]
    with zipfile.ZipFile(nat) as zf:
        zf.extractall(tmp_path / "fmu")
        names = zf.namelist()
    assert f"binaries/linux64/{model}.so" in names
    bd = etree.parse(str(tmp_path / "fmu" / "sources" / "buildDescription.xml")).getroot()
    (conf,) = bd.findall("BuildConfiguration")
    assert conf.get("modelIdentifier") == model
    assert [s.get("name") for s in conf.find("SourceFileSet")] == listed
    assert all(f"sources/{f}" in names for f in listed)
    # the sources alone (no project, no fmpy headers elsewhere) build a working library
    src = tmp_path / "fmu" / "sources"
    lib = tmp_path / f"{model}.so"
    subprocess.run(["cc", "-std=c99", "-O2", "-fPIC", "-shared", f"-I{src}", *[str(src / f) for f in listed],
                    "-lm", "-o", str(lib)], check=True, capture_output=True)
    dll = ctypes.CDLL(str(lib))
    dll.fmi2GetVersion.restype = ctypes.c_char_p
    assert dll.fmi2GetVersion() == b"2.0"


@pytest.mark.parametrize("model", MODELS)
def test_the_native_binary_links_no_python(built, model, tmp_path):
    with zipfile.ZipFile(built[model][1]) as zf:
        so = zf.extract(f"binaries/linux64/{model}.so", tmp_path)
    ldd = subprocess.run(["ldd", so], capture_output=True, text=True, check=True).stdout
    libs = {line.split()[0] for line in ldd.splitlines() if line.strip()}
    assert not any("python" in lib for lib in libs), ldd
    assert {lib.split(".so")[0] for lib in libs} <= {"linux-vdso", "libm", "libc", "/lib64/ld-linux-x86-64"}, ldd


@pytest.fixture(scope="module")
def host(tmp_path_factory):
    return chost.compile_host(tmp_path_factory.mktemp("host"))


PARAMETERS = {
    "EstimatorDiscretization": {"reset": False, "q0[1]": 0.6, "q0[4]": 0.8},
    "EstimatorExtrapolation": {"method": 1},
    "EstimatorPropagation": {"q0[2]": 1.0, "q0[4]": 1.0},
    "EstimatorUsque": {"tuning": 0, "regime": 1, "beta0": 1e-4},
    "EstimatorUsquesd": {"tuning": 1, "hold_rate": True, "inertia[3]": 0.05},
}


@pytest.mark.parametrize("model", MODELS)
def test_the_native_fmu_runs_in_a_plain_c_host_with_an_empty_environment(built, host, model, tmp_path):
    p = chost.plan(built[model][1], tmp_path, stop=2.0, parameters=PARAMETERS[model])
    rc, rec, err = chost.run_c(host, p, env={})
    assert rc == 0, err
    assert "fmi2Error" not in err and "fmi2Discard" not in err, err
    ref = chost.run_fmpy(p)
    assert rec.shape == ref.shape == (401, len(p.outputs) + 1)
    assert np.array_equal(rec, ref)  # bit for bit
    assert np.isfinite(rec).all()
    # the parameters reached the model: the estimate is not the start value everywhere
    q_hat = rec[:, [1 + k for k, (n, _) in enumerate(p.outputs) if n.startswith("q_hat")]]
    assert np.ptp(q_hat) > 0.0 or model in ("EstimatorDiscretization", "EstimatorExtrapolation")
    if model == "EstimatorDiscretization":  # reset = false holds the normalised q0
        assert np.array_equal(q_hat[-1], [0.6, 0.0, 0.0, 0.8])


def test_lctsim_check_passes_on_every_native_fmu(built):
    from orchestrator.fmu_check import CHECKS, check_isolated

    for model in MODELS:
        rep = check_isolated(built[model][1], timeout_s=120)
        assert rep.passed, rep.format()
        assert len(rep.results) == len(CHECKS) >= 8  # every check ran, none was skipped


# -- the FMI status discipline, through the raw FMI functions -------------------------------------------
OK, DISCARD, ERROR = 0, 2, 3


class Raw:
    """A native FMU instance driven through its raw FMI functions, its log kept."""

    def __init__(self, fmu: Path, tmp: Path, name="raw", guid=None):
        from fmpy import read_model_description
        from fmpy.fmi2 import FMU2Slave

        from orchestrator.fmi_callbacks import logging_callbacks

        self.md = read_model_description(str(fmu))
        self.vr = {v.name: v.valueReference for v in self.md.modelVariables}
        self.out = [v.valueReference for v in self.md.modelVariables if v.causality == "output"]
        with zipfile.ZipFile(fmu) as zf:
            zf.extractall(tmp / name)
        self.log: list[tuple[int, str]] = []
        self._cb = logging_callbacks(lambda status, text: self.log.append((status, text)))
        self.slave = FMU2Slave(guid=guid or self.md.guid, unzipDirectory=str(tmp / name),
                               modelIdentifier=self.md.coSimulation.modelIdentifier, instanceName=name)
        self.slave.instantiate(callbacks=self._cb, loggingOn=True)
        self.c = self.slave.component
        self.dll = self.slave.dll

    def call(self, fname, *args):
        self.log.clear()
        return getattr(self.dll, fname)(self.c, *args)

    def set_real(self, names_values: dict):
        vrs = (ctypes.c_uint * len(names_values))(*[self.vr[n] for n in names_values])
        vals = (ctypes.c_double * len(names_values))(*names_values.values())
        return self.call("fmi2SetReal", vrs, len(names_values), vals)

    def get_real(self, vrs):
        buf = (ctypes.c_double * len(vrs))()
        st = self.call("fmi2GetReal", (ctypes.c_uint * len(vrs))(*vrs), len(vrs), buf)
        return st, list(buf)

    def set_int(self, name, value):
        return self.call("fmi2SetInteger", (ctypes.c_uint * 1)(self.vr[name]), 1, (ctypes.c_int * 1)(value))

    def init(self):
        assert self.call("fmi2SetupExperiment", 0, 0.0, 0.0, 0, 0.0) == OK
        assert self.call("fmi2EnterInitializationMode") == OK
        return self.call("fmi2ExitInitializationMode")

    def step(self, t, h=0.005):
        return self.call("fmi2DoStep", ctypes.c_double(t), ctypes.c_double(h), 1)

    def errors(self):
        return " | ".join(m for s, m in self.log if s >= ERROR)

    def feed(self, k):
        """Plausible inputs at step k (an ADCS update every 200 steps)."""
        self.set_real({"omega_gyro[1]": 0.01, "omega_gyro[2]": -0.02 + 1e-5 * k, "omega_gyro[3]": 0.03,
                       "b_magn[1]": 2e-5, "b_magn[2]": -1e-5, "b_magn[3]": 3e-5,
                       "b_ref[1]": -2e-5, "b_ref[2]": 1e-5, "b_ref[3]": 3e-5,
                       "q_adcs[1]": 0.0, "q_adcs[2]": 0.6, "q_adcs[3]": 0.0, "q_adcs[4]": 0.8})
        self.set_int("adcs_count", 1 + k // 200)

    def free(self):
        self.dll.fmi2FreeInstance(self.c)


def _setup_raw_prototypes(r: Raw):
    r.dll.fmi2DoStep.argtypes = [ctypes.c_void_p, ctypes.c_double, ctypes.c_double, ctypes.c_int]


@pytest.fixture
def usque(built, tmp_path):
    r = Raw(built["EstimatorUsque"][1], tmp_path)
    _setup_raw_prototypes(r)
    yield r
    r.free()


def test_bad_arguments_and_wrong_state_calls_return_fmi2error_naming_the_call(usque):
    r = usque
    assert r.step(0.0) == ERROR and "fmi2DoStep" in r.errors() and "instantiated" in r.errors()
    assert r.get_real([0])[0] == ERROR and "fmi2GetReal" in r.errors()
    assert r.init() == OK
    st, _ = r.get_real([10_000])
    assert st == ERROR and "fmi2GetReal" in r.errors() and "10000" in r.errors()
    st, _ = r.get_real([r.vr["adcs_count"]])
    assert st == ERROR and "adcs_count" in r.errors() and "not a Real" in r.errors()
    assert r.call("fmi2GetReal", None, 3, None) == ERROR and "vr is NULL" in r.errors()
    assert r.set_real({"q_hat[1]": 0.5}) == ERROR and "q_hat[1]" in r.errors() and "output" in r.errors()
    assert r.set_real({"sigma_v": 1.0}) == ERROR and "sigma_v" in r.errors() and "parameter" in r.errors()
    state = ctypes.c_void_p()
    assert r.call("fmi2GetFMUstate", ctypes.byref(state)) == ERROR and "fmi2GetFMUstate" in r.errors()
    assert r.call("fmi2EnterInitializationMode") == ERROR and "fmi2EnterInitializationMode" in r.errors()
    assert r.call("fmi2CancelStep") == ERROR
    model_exchange = 0
    assert r.dll.fmi2Instantiate(b"x", model_exchange, r.md.guid.encode(), b"", ctypes.byref(r._cb), 0, 1) is None
    assert any("fmuType" in m for _, m in r.log)


def test_a_wrong_guid_is_refused_at_instantiation(built, tmp_path):
    with pytest.raises(Exception, match="instantiate"):
        Raw(built["EstimatorPropagation"][1], tmp_path, guid="{not-the-guid}")


def test_a_refused_step_returns_discard_names_the_input_and_changes_nothing(built, tmp_path):
    a, b = Raw(built["EstimatorUsque"][1], tmp_path, "a"), Raw(built["EstimatorUsque"][1], tmp_path, "b")
    for r in (a, b):
        _setup_raw_prototypes(r)
        assert r.init() == OK
    try:
        for k in range(300):
            for r in (a, b):
                r.feed(k)
            if k == 150:  # a refuses a NaN gyro sample, then a non-unit q_adcs, then a zero step
                _, before = a.get_real(a.out)
                for bad, why in (({"omega_gyro[2]": float("nan")}, "omega_gyro[2]"),
                                 ({"q_adcs[1]": 0.5}, "q_adcs"),
                                 ({}, "step size")):
                    a.feed(k)
                    a.set_real(bad)
                    st = a.step(k * 0.005, 0.0 if not bad else 0.005)
                    assert st == DISCARD, why
                    assert why in a.errors()
                    assert a.get_real(a.out)[1] == before
                # a step longer than the 0.1 s an estimator takes is refused too
                a.feed(k)
                assert a.step(k * 0.005, 0.1000001) == DISCARD and "exceeds the longest" in a.errors()
                assert a.get_real(a.out)[1] == before
                a.feed(k)
            for r in (a, b):
                assert r.step(k * 0.005) == OK, r.errors()
        # the refused steps left no trace: a equals b, which never saw them
        assert a.get_real(a.out)[1] == b.get_real(b.out)[1]
    finally:
        a.free()
        b.free()


def test_a_bad_parameter_fails_initialisation_and_every_step_until_reset(usque):
    r = usque
    assert r.call("fmi2SetupExperiment", 0, 0.0, 0.0, 0, 0.0) == OK
    assert r.call("fmi2EnterInitializationMode") == OK
    assert r.call("fmi2SetInteger", (ctypes.c_uint * 1)(r.vr["tuning"]), 1, (ctypes.c_int * 1)(7)) == OK
    assert r.call("fmi2ExitInitializationMode") == ERROR
    assert "parameter tuning = 7 is invalid; valid: one of 0, 1 (paper, consistent)" in r.errors()
    r.feed(0)
    assert r.step(0.0) == ERROR and "cannot step" in r.errors() and "tuning" in r.errors()
    # fmi2Reset: start values back (tuning = 1), a good initialisation, steps again
    assert r.call("fmi2Reset") == OK
    assert r.init() == OK
    r.feed(0)
    assert r.step(0.0) == OK


def test_an_absurd_gyro_sample_is_rejected_inside_the_step_with_a_warning(built, tmp_path):
    """1e300 rad/s is far beyond the gyro's range (1.1 x 250 deg/s): the step is made without it
    (status OK, the rate of the previous step held, as the Python twin does) and a warning names the gate."""
    r = Raw(built["EstimatorUsque"][1], tmp_path)
    _setup_raw_prototypes(r)
    try:
        assert r.init() == OK
        r.feed(0)
        assert r.step(0.0) == OK
        r.feed(1)
        r.set_real({"omega_gyro[1]": 1e300})
        assert r.step(0.005) == OK
        assert any(s == 1 and "beyond its physical range" in m for s, m in r.log), r.log
        _, out = r.get_real(r.out)
        assert all(math.isfinite(x) for x in out)
    finally:
        r.free()


def test_fmi2reset_gives_a_new_instances_outputs_and_trajectory(built, tmp_path):
    r = Raw(built["EstimatorUsquesd"][1], tmp_path)
    _setup_raw_prototypes(r)
    try:
        runs = []
        for _ in range(2):
            assert r.init() == OK
            rows = [r.get_real(r.out)[1]]
            for k in range(250):
                r.feed(k)
                assert r.step(k * 0.005) == OK
                rows.append(r.get_real(r.out)[1])
            runs.append(rows)
            assert r.call("fmi2Terminate") == OK
            assert r.call("fmi2Reset") == OK
        assert runs[0] == runs[1]
        assert runs[0][0] != runs[0][-1]
    finally:
        r.free()


def test_every_c_function_cites_its_equation_or_source():
    """The comment above each function of estimator_src/native/*.c cites the paper's equation ("Eq. N") or
    table, Crassidis & Markley 2003, or (the plumbing) FMI 2.0; the fmi2* functions are the FMI 2.0 API."""
    import re

    cite = re.compile(r"Eq\. ?\d|Table \d|Crassidis & Markley 2003|FMI 2\.0")
    missing, n = [], 0
    for path in sorted(native.SRC_DIR.glob("*.c")):
        lines = path.read_text().splitlines()
        for i, line in enumerate(lines):
            m = re.match(r"^(?:static )?(?:inline )?(?:const )?[a-zA-Z_][\w \*]*?\b(\w+)\(.*\)\s*\{?$", line)
            if not m or line.startswith((" ", "#", "/", "}")) or m.group(1).startswith("fmi2"):
                continue
            n += 1
            j, block = i - 1, []
            while j >= 0 and lines[j].strip().startswith(("/*", "*")):
                block.insert(0, lines[j])
                if lines[j].strip().startswith("/*"):
                    break
                j -= 1
            if not cite.search(" ".join(block)):
                missing.append(f"{path.name}:{i + 1} {m.group(1)}")
    assert n > 50
    assert missing == []


def test_no_shared_mutable_state_and_no_allocation_after_instantiation():
    """The C keeps no mutable global or static data (several instances side by side) and allocates
    only in fmi2Instantiate."""
    import re

    for path in sorted(native.SRC_DIR.glob("*.[ch]")):
        text = path.read_text()
        file_scope = r"^(static\s+)?(?!const)(?!typedef)(?!extern)[a-zA-Z_][\w\s\*]*\s\w+(\[[^\]]*\])*\s*(=[^;]*)?;$"
        for m in re.finditer(file_scope, text, re.M):
            pytest.fail(f"{path.name}: file-scope variable {m.group(0)!r}")
        for m in re.finditer(r"^\s+static\s+(?!const)[^(]*;", text, re.M):
            pytest.fail(f"{path.name}: mutable static {m.group(0).strip()!r}")
        allocs = re.findall(r"\b(malloc|calloc|realloc)\(", text)
        if path.name == "fmi2_wrapper.c":
            assert allocs == ["calloc"]
        else:
            assert allocs == [], path.name
    assert shutil.which("cc")


TWIN_CASES = [
    ("EstimatorDiscretization", {}),
    ("EstimatorExtrapolation", {"method": 0}),
    ("EstimatorExtrapolation", {"method": 1}),
    ("EstimatorPropagation", {"reset": False, "q0[1]": 0.2, "q0[4]": 0.9}),
    ("EstimatorUsque", {"tuning": 0, "regime": 1, "sigma_v": 1e-4, "beta0": 2e-4}),
    ("EstimatorUsque", {"reset": False, "q0[3]": 0.5, "q0[4]": 0.5, "sigma_dp0": 0.3}),
    ("EstimatorUsquesd", {"hold_rate": True, "reset_rate": True, "sigma_reset_omega": 1e-3, "inertia[2]": 0.05}),
    ("EstimatorUsquesd", {"tuning": 0, "regime": 1, "sigma_Q_omega": 1e-6, "omega0": 0.05}),
]


@pytest.mark.parametrize(("model", "params"), TWIN_CASES, ids=lambda x: x if isinstance(x, str) else
                         ",".join(f"{k}={v}" for k, v in x.items()) or "defaults")
def test_the_native_fmu_equals_its_twin_with_parameters_the_study_does_not_use(built, model, params):
    """Options and overrides outside the study system (geodesic extrapolation, held rate, rate reset,
    other presets and overrides), on the inputs of ``lctsim check`` (a constant-rate rotation, an ADCS
    update per second): every output bit for bit the Python twin's, from the start values on."""
    from orchestrator.fmu_check import _Harness

    rows = []
    for path in built[model]:
        hx = _Harness(path)
        inst = hx.new()
        try:
            inst.init(params, hx.vars)
            first = inst.fmu.getReal(hx.real_out)
            rows.append([first, *hx.drive(inst, 600, seed=7)])
        finally:
            inst.free()
    py, nat = (np.array(r) for r in rows)
    assert py.shape == nat.shape == (601, len(hx.real_out))
    assert np.array_equal(py, nat), f"largest difference {np.max(np.abs(py - nat)):.3g}"
    assert np.ptp(py[:, 0]) > 0.0  # the estimate moves
