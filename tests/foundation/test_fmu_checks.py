"""Every FMU of the project passes the isolation checks; the checker catches broken FMUs."""

import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from orchestrator.build import discover
from orchestrator.fmu_check import check_isolated

BROKEN = Path(__file__).parent / "broken"
MODEL_IDS = [s.model_identifier for s in discover()]


@pytest.mark.fmu
@pytest.mark.parametrize("model_id", MODEL_IDS)
def test_project_fmu_passes_every_check(built_fmus, model_id):
    report = check_isolated(built_fmus[model_id])
    print(report.format())
    names = [r.name for r in report.results]
    assert names == ["validate", "lifecycle", "independence", "reset", "bad_input", "sequential_load",
                     "bad_references", "state"]
    assert report.passed, report.format()


def _build_broken(script, tmp_path):
    # In a child process: FMUs loaded in this process by earlier tests put their bundled copy of
    # pythonfmu (which has no binaries) on sys.path, and an in-process build would pick it up.
    # Packed as the project packs its Python FMUs (pythonfmu's builder, the project's binary).
    src = tmp_path / script
    shutil.copy(BROKEN / script, src)
    subprocess.run([sys.executable, "-c", "import sys; from orchestrator.build import package_python_fmu; "
                    "package_python_fmu(sys.argv[1], sys.argv[2])", str(src), str(tmp_path)],
                   check=True, capture_output=True, cwd=tmp_path)
    (fmu,) = tmp_path.glob("*.fmu")
    return fmu


def _result(report, name):
    return next(r for r in report.results if r.name == name)


@pytest.mark.fmu
def test_checker_rejects_outputs_without_initial_exact(tmp_path):
    report = check_isolated(_build_broken("no_exact_fmu.py", tmp_path))
    r = _result(report, "validate")
    assert not r.passed and "InitialUnknowns" in r.detail
    assert not report.passed


@pytest.mark.fmu
def test_checker_reports_an_exception_in_do_step(tmp_path):
    report = check_isolated(_build_broken("raises_fmu.py", tmp_path))
    r = _result(report, "lifecycle")
    assert not r.passed
    assert "fmi2DoStep" in r.detail and "deliberate failure" in r.detail
    assert _result(report, "validate").passed  # the rest of the FMU is sound


@pytest.mark.fmu
def test_checker_rejects_an_fmu_that_accepts_nan(tmp_path):
    report = check_isolated(_build_broken("accepts_nan_fmu.py", tmp_path))
    r = _result(report, "bad_input")
    assert not r.passed and "u = NaN" in r.detail and "returned OK" in r.detail
    assert _result(report, "lifecycle").passed


@pytest.mark.fmu
def test_checker_detects_state_shared_between_instances(tmp_path):
    report = check_isolated(_build_broken("shared_state_fmu.py", tmp_path))
    r = _result(report, "independence")
    assert not r.passed and "share state" in r.detail


def test_check_command_rejects_a_missing_file(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "orchestrator.cli", "check", str(tmp_path / "nope.fmu")],
                          capture_output=True, text=True)
    assert proc.returncode == 2
    assert "no such FMU file" in proc.stderr


def test_check_reports_a_file_that_is_not_an_fmu(tmp_path):
    bad = tmp_path / "junk.fmu"
    bad.write_text("not a zip")
    report = check_isolated(bad)
    assert not report.passed
    assert report.results[0].name == "load" and "cannot read" in report.results[0].detail
