"""The value fuzzer (fmu_fuzz.py) on the six FMUs and the five native (C) estimator FMUs: hostile inputs,
parameters and step sizes, each case on a fresh instance in a child process. The CI run takes as many
cases as fit in about a minute; the ``slow`` run takes 1000 per FMU (``pytest -m slow -s
tests/foundation/test_fuzz_values.py``, or ``python tests/foundation/fmu_fuzz.py fmus/*.fmu
fmus/native/*.fmu --cases 1000``). A native FMU and its Python twin get the same cases (the cases are
drawn from the model identifier), and answer them alike: same statuses, same outputs bit for bit."""

import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).parent))
import fmu_fuzz  # noqa: E402

from orchestrator.build import discover  # noqa: E402

MODEL_IDS = [s.model_identifier for s in discover()]
CI_CASES = {"CubeSatPlant": 400}
"""Cases per FMU in CI: the plant's cases cost about ten times an estimator's (a new plant builds its IGRF grid)."""
CI_CASES_ESTIMATOR = 1000
NATIVE_IDS = [m for m in MODEL_IDS if m.startswith("Estimator")]
CI_CASES_NATIVE = 400
"""Cases per native FMU in CI (about 1 s each on an idle machine: a native case costs a fraction of a Python one)."""
CI_CASES_TWIN = 60
"""Cases per estimator in CI for the native-against-Python comparison (about 1.5 s each, mostly the Python twin)."""


def _check(rep, min_share=0.4):
    print(rep.line())
    assert rep.cases >= 1, rep.line()
    assert not rep.crashes, rep.crashes[:3]
    assert not rep.hangs, rep.hangs[:3]
    assert rep.nan_with_ok == 0, rep.failures[:5]
    assert not rep.failures, rep.failures[:5]
    # the cases did reach the checks: refused steps were compared with the control run (a case whose
    # initialisation is refused tries one step only; the share seen is 0.48-0.59 of the cases, the
    # plant's 0.49-0.51 over 1000)
    assert rep.refused_steps > min_share * rep.cases


@pytest.mark.fmu
@pytest.mark.parametrize("model_id", MODEL_IDS)
def test_fuzz_finds_no_crash_hang_nan_with_ok_or_changed_state(built_fmus, model_id):
    n = CI_CASES.get(model_id, CI_CASES_ESTIMATOR)
    rep = fmu_fuzz.run(built_fmus[model_id], n)
    assert rep.cases == n
    _check(rep)


@pytest.mark.slow
@pytest.mark.fmu
@pytest.mark.parametrize("fmu_id", MODEL_IDS + [f"native/{m}" for m in NATIVE_IDS])
def test_fuzz_1000_cases_per_fmu(built_fmus, built_native_fmus, fmu_id):
    impl, _, model_id = fmu_id.rpartition("/")
    rep = fmu_fuzz.run((built_native_fmus if impl else built_fmus)[model_id], 1000)
    assert rep.cases == 1000
    _check(rep)


@pytest.mark.fmu
@pytest.mark.parametrize("model_id", NATIVE_IDS)
def test_fuzz_native(built_native_fmus, model_id):
    rep = fmu_fuzz.run(built_native_fmus[model_id], CI_CASES_NATIVE)
    assert rep.cases == CI_CASES_NATIVE
    _check(rep)


REPAIR_RTOL = 1e-9
"""After a covariance repair (an eigen-decomposition: Jacobi's in C, LAPACK's in Python) the two agree to
rounding, not bit for bit; the largest relative difference is printed."""


def _twins_alike(native_fmu, python_fmu, n):
    """The same hostile cases on the native FMU and its Python twin: every call (initialisation, each
    step) returns the same status and leaves the same Real outputs, bit for bit (NaN equal to NaN), except
    in a case where a covariance was repaired (then to REPAIR_RTOL)."""
    import math

    nat, py = fmu_fuzz.traces(native_fmu, 0, n), fmu_fuzz.traces(python_fmu, 0, n)
    assert len(nat) == len(py) == n
    kinds, differ, calls, repaired, worst = {}, [], 0, 0, 0.0
    for a, b in zip(nat, py):
        assert a["what"] == b["what"]  # the same case was drawn
        kinds[a["kind"]] = kinds.get(a["kind"], 0) + 1
        calls += len(b["trace"])
        rep = a["repaired"] or b["repaired"]
        repaired += rep
        ok = len(a["trace"]) == len(b["trace"])
        for x, y in zip(a["trace"], b["trace"]):
            if x[:2] != y[:2] or len(x[2]) != len(y[2]):
                ok = False
            elif not fmu_fuzz._same(x[2], y[2]):
                rel = max(abs(u - v) / max(abs(u), abs(v), 1e-300) for u, v in zip(x[2], y[2]) if u != v)
                worst = max(worst, rel)
                ok = ok and rep and rel <= REPAIR_RTOL and all(math.isfinite(u) for u in x[2] + y[2])
            if not ok:
                differ.append((a["case"], a["what"], x, y))
                break
    print(f"{Path(native_fmu).stem}: {n} cases ({kinds}), {calls} calls compared, {len(differ)} differ; "
          f"{repaired} cases with a covariance repair, largest relative difference there {worst:.3g}")
    assert not differ, differ[:3]
    # the cases reached the refusals on both sides
    statuses = {x[1] for t in nat for x in t["trace"]}
    assert {"ok", "discard", "error"} <= statuses, statuses


@pytest.mark.fmu
@pytest.mark.parametrize("model_id", NATIVE_IDS)
def test_a_native_fmu_answers_hostile_cases_as_its_python_twin(built_fmus, built_native_fmus, model_id):
    _twins_alike(built_native_fmus[model_id], built_fmus[model_id], CI_CASES_TWIN)


@pytest.mark.slow
@pytest.mark.fmu
@pytest.mark.parametrize("model_id", NATIVE_IDS)
def test_a_native_fmu_answers_1000_hostile_cases_as_its_python_twin(built_fmus, built_native_fmus, model_id):
    _twins_alike(built_native_fmus[model_id], built_fmus[model_id], 1000)


def test_the_fuzzer_reports_nan_behind_ok_a_crash_and_a_hang_with_their_case(tmp_path, monkeypatch):
    """The fuzzer itself: a NaN output after fmi2OK is a failure (the accepts_nan FMU of the checker's
    tests); a child that dies, or goes silent, in a case is a crash, or a hang, reported with that case,
    and the cases after it still run."""
    import subprocess

    src = tmp_path / "accepts_nan_fmu.py"
    src.write_text((Path(__file__).parent / "broken" / "accepts_nan_fmu.py").read_text())
    subprocess.run([sys.executable, "-m", "pythonfmu", "build", "-f", str(src), "-d", str(tmp_path)], check=True,
                   capture_output=True, cwd=tmp_path)
    (fmu,) = tmp_path.glob("*.fmu")
    rep = fmu_fuzz.run(fmu, 12, per_child=6)
    print(rep.line())
    assert rep.cases == 12 and rep.nan_with_ok > 0 and not rep.crashes and not rep.hangs
    monkeypatch.setenv("LCT_FUZZ_CRASH_AT", "5")
    monkeypatch.setenv("LCT_FUZZ_HANG_AT", "2")
    monkeypatch.setattr(fmu_fuzz, "HANG_S", 3.0)
    rep = fmu_fuzz.run(fmu, 8, per_child=4)
    print(rep.line())
    assert [c[0] for c in rep.crashes] == [5] and rep.hangs == [2] and rep.cases == 8
