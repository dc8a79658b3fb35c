"""API misuse never corrupts the host: seeded random sequences of wrong calls (``misuse.py``), and
"bad value reference, free, new instance, full run" repeated, each FMU in a child process so that a
crash or a hang fails the test. The CI size is small (100 cases, five repetitions with 0.2 s runs);
the ``slow`` version is the full size (1000 misuse cases per FMU; twenty repetitions with 10 s runs). The
native (C) estimator FMUs get the same, sized by their lower cost."""

import json
import subprocess
import sys
from pathlib import Path

import pytest

from orchestrator.build import discover

HERE = Path(__file__).parent
MODEL_IDS = [s.model_identifier for s in discover()]
NATIVE_IDS = [m for m in MODEL_IDS if m.startswith("Estimator")]


def _misuse(path, cases, seed, repeats, steps, timeout):
    proc = subprocess.run([sys.executable, str(HERE / "misuse.py"), str(path), str(cases), str(seed), str(repeats),
                           str(steps)], capture_output=True, text=True, timeout=timeout)
    assert proc.returncode == 0, f"the child process died (exit code {proc.returncode}): {proc.stderr[-2000:]}"
    res = json.loads(proc.stdout.strip().splitlines()[-1])
    print(f"{res['model']}: {res['cases']} misuse cases, {res['calls']} calls, {res['n_failures']} wrong statuses, "
          f"healthy after: {res['healthy_after']}; {res['repeat']['detail']}")
    assert res["cases"] == cases
    assert res["n_failures"] == 0, res["failures"]
    assert res["healthy_after"], "a clean run after the misuse cases differs from one before them"
    assert res["repeat"]["passed"], res["repeat"]["detail"]
    assert res["repeat"]["detail"].endswith(f"{repeats}/{repeats}")


@pytest.mark.fmu
@pytest.mark.parametrize("model_id", MODEL_IDS)
def test_api_misuse_gives_the_standard_statuses_and_leaves_the_host_healthy(built_fmus, model_id):
    _misuse(built_fmus[model_id], cases=100, seed=2026 + MODEL_IDS.index(model_id), repeats=5, steps=40, timeout=300)


@pytest.mark.slow
@pytest.mark.fmu
@pytest.mark.parametrize("fmu_id", MODEL_IDS + [f"native/{m}" for m in NATIVE_IDS])
def test_api_misuse_full_size(built_fmus, built_native_fmus, fmu_id):
    # a full run after each repetition: the 10 s of the default experiment
    impl, _, model_id = fmu_id.rpartition("/")
    seed = (1001 if impl else 1) + MODEL_IDS.index(model_id)
    _misuse((built_native_fmus if impl else built_fmus)[model_id], cases=1000, seed=seed, repeats=20, steps=2000,
            timeout=1800)


@pytest.mark.fmu
@pytest.mark.parametrize("model_id", NATIVE_IDS)
def test_api_misuse_native(built_native_fmus, model_id):
    _misuse(built_native_fmus[model_id], cases=100, seed=3026 + NATIVE_IDS.index(model_id), repeats=5, steps=100,
            timeout=300)
