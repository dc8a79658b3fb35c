"""The value fuzzer (fmu_fuzz.py) on the six FMUs: hostile inputs, parameters and step sizes, each case
on a fresh instance in a child process. The CI run takes as many cases as fit in about a minute; the
``slow`` run takes 1000 per FMU (``pytest -m slow -s tests/foundation/test_fuzz_values.py``, or
``python tests/foundation/fmu_fuzz.py fmus/*.fmu --cases 1000``)."""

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


def _check(rep):
    print(rep.line())
    assert rep.cases >= 1, rep.line()
    assert not rep.crashes, rep.crashes[:3]
    assert not rep.hangs, rep.hangs[:3]
    assert rep.nan_with_ok == 0, rep.failures[:5]
    assert not rep.failures, rep.failures[:5]
    # the cases did reach the checks: refused steps were compared with the control run (a case whose
    # initialisation is refused tries one step only, so at least one refusal per two cases)
    assert 2 * rep.refused_steps > rep.cases


@pytest.mark.fmu
@pytest.mark.parametrize("model_id", MODEL_IDS)
def test_fuzz_finds_no_crash_hang_nan_with_ok_or_changed_state(built_fmus, model_id):
    n = CI_CASES.get(model_id, CI_CASES_ESTIMATOR)
    rep = fmu_fuzz.run(built_fmus[model_id], n)
    assert rep.cases == n
    _check(rep)


@pytest.mark.slow
@pytest.mark.fmu
@pytest.mark.parametrize("model_id", MODEL_IDS)
def test_fuzz_1000_cases_per_fmu(built_fmus, model_id):
    rep = fmu_fuzz.run(built_fmus[model_id], 1000)
    assert rep.cases == 1000
    _check(rep)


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
