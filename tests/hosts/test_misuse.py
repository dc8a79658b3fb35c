"""API misuse never corrupts the host: seeded random sequences of wrong calls (``misuse.py``), and
"bad value reference, free, new instance, full run" repeated, each FMU in a child process so that a
crash or a hang fails the test. The CI size is small; the ``slow`` versions are the full size."""

import json
import subprocess
import sys
from pathlib import Path

import pytest

from orchestrator.build import discover

HERE = Path(__file__).parent
MODEL_IDS = [s.model_identifier for s in discover()]


def _child(args, timeout):
    proc = subprocess.run([sys.executable, *args], capture_output=True, text=True, timeout=timeout)
    assert proc.returncode == 0, f"the child process died (exit code {proc.returncode}): {proc.stderr[-2000:]}"
    return json.loads(proc.stdout.strip().splitlines()[-1])


def _fuzz(path, cases, seed, timeout):
    res = _child([str(HERE / "misuse.py"), str(path), str(cases), str(seed)], timeout)
    print(f"{res['model']}: {res['cases']} misuse cases, {res['calls']} calls, {res['n_failures']} wrong statuses, "
          f"healthy after: {res['healthy_after']}")
    assert res["n_failures"] == 0, res["failures"]
    assert res["healthy_after"], "a clean run after the misuse cases differs from one before them"
    assert res["cases"] == cases


_REPEAT = """
import json, sys
from orchestrator.fmu_check import _Harness, check_bad_references
r = check_bad_references(_Harness(sys.argv[1]), repeats=int(sys.argv[2]), n=int(sys.argv[3]))
print(json.dumps({"passed": r.passed, "detail": r.detail}))
"""


def _repeat(path, repeats, steps, timeout):
    res = _child(["-c", _REPEAT, str(path), str(repeats), str(steps)], timeout)
    print(res["detail"])
    assert res["passed"], res["detail"]
    assert res["detail"].endswith(f"{repeats}/{repeats}")


@pytest.mark.fmu
@pytest.mark.parametrize("model_id", MODEL_IDS)
def test_api_misuse_gives_the_standard_statuses_and_leaves_the_host_healthy(built_fmus, model_id):
    _fuzz(built_fmus[model_id], cases=120, seed=2026, timeout=300)


@pytest.mark.fmu
@pytest.mark.parametrize("model_id", MODEL_IDS)
def test_bad_reference_free_new_instance_full_run_twenty_times(built_fmus, model_id):
    _repeat(built_fmus[model_id], repeats=20, steps=40, timeout=300)


@pytest.mark.slow
@pytest.mark.fmu
@pytest.mark.parametrize("model_id", MODEL_IDS)
def test_api_misuse_full_size(built_fmus, model_id):
    _fuzz(built_fmus[model_id], cases=1000, seed=1, timeout=1200)


@pytest.mark.slow
@pytest.mark.fmu
@pytest.mark.parametrize("model_id", MODEL_IDS)
def test_bad_reference_free_new_instance_full_run_twenty_times_full_size(built_fmus, model_id):
    # a full run: the 10 s of the default experiment's step after every repetition
    _repeat(built_fmus[model_id], repeats=20, steps=2000, timeout=1200)
