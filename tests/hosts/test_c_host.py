"""The six FMUs in a plain C host (dlopen, no Python on the host side), with only the environment
their ``documentation/host.md`` names: 10 s of the default experiment, outputs equal to fmpy's bit
for bit, exit status 0; a failed start is a clear message through the logger and a NULL instance."""

import os
import subprocess
import sys

import pytest

from orchestrator.runtime import make_runtime, python_build
from tests.hosts.chost import compile_host, plan, run_c, run_fmpy


@pytest.fixture(scope="module")
def host(tmp_path_factory):
    return compile_host(tmp_path_factory.mktemp("chost"))


@pytest.fixture(scope="module")
def documented_env(tmp_path_factory):
    """The lines ``lctsim runtime DIR --link`` prints, and nothing else of this process's environment
    (``HOME`` only, where the compiled-kernel cache lives)."""
    lines = make_runtime(tmp_path_factory.mktemp("runtime"), link=True, echo=lambda *_: None)
    env = dict(line.removeprefix("export ").split("=", 1) for line in lines)
    assert set(env) == {"PYTHONHOME", "PYTHONPATH"}
    env["HOME"] = os.environ.get("HOME", "/root")
    return env


def test_the_runtime_command_prints_the_lines_to_set(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "orchestrator.cli", "runtime", "--link", str(tmp_path / "rt")],
                          capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    assert f"export PYTHONHOME={python_build()['base_prefix']}" in proc.stdout
    assert "export PYTHONPATH=" in proc.stdout
    assert (tmp_path / "rt" / "env.sh").read_text().count("export ") == 2


@pytest.mark.fmu
@pytest.mark.parametrize("model_id", ["CubeSatPlant", "EstimatorDiscretization", "EstimatorExtrapolation",
                                      "EstimatorPropagation", "EstimatorUsque", "EstimatorUsquesd"])
def test_fmu_in_a_c_host_equals_fmpy_bit_for_bit_and_exits_0(built_fmus, host, documented_env, tmp_path, model_id):
    p = plan(built_fmus[model_id], tmp_path, stop=10.0)
    rc, rec, err = run_c(host, p, env=documented_env)
    assert rc == 0, err[-3000:]
    assert "fmi2Error" not in err and "Fatal" not in err, err[-3000:]
    ref = run_fmpy(p)
    assert rec is not None and rec.shape == ref.shape == (2001, len(p.outputs) + 1)
    assert rec.tobytes() == ref.tobytes(), f"{model_id}: the C host's outputs differ from fmpy's"


def _failed_start(host, built_fmus, tmp_path, env, extra_args=()):
    p = plan(built_fmus["EstimatorUsque"], tmp_path, stop=0.1)
    rc, rec, err = run_c(host, p, env=env, extra_args=extra_args)
    assert rc == 4, err  # fmi2Instantiate returned NULL, and the host went on to exit normally
    return err


@pytest.mark.fmu
def test_missing_packages_are_a_message_and_a_null_instance(host, built_fmus, documented_env, tmp_path):
    env = {k: v for k, v in documented_env.items() if k != "PYTHONPATH"}
    err = _failed_start(host, built_fmus, tmp_path, env)
    assert "fmi2Instantiate" in err and "No module named 'numpy'" in err and "PYTHONPATH=(unset)" in err


@pytest.mark.fmu
def test_a_virtual_environment_as_pythonhome_is_a_message_not_a_dead_host(host, built_fmus, documented_env,
                                                                          tmp_path):
    err = _failed_start(host, built_fmus, tmp_path, {**documented_env, "PYTHONHOME": sys.prefix})
    assert "fmi2Instantiate: cannot start Python" in err


@pytest.mark.fmu
@pytest.mark.parametrize("uri", ["", "http://example.com/resources", "file:///nonexistent/resources", "bogus"])
def test_a_bad_resource_uri_is_a_message_and_a_null_instance(host, built_fmus, documented_env, tmp_path, uri):
    err = _failed_start(host, built_fmus, tmp_path, documented_env, extra_args=["-u", uri])
    assert f"fmuResourceLocation '{uri}'" in err


@pytest.mark.fmu
def test_a_broken_resources_folder_is_a_message_and_a_null_instance(host, built_fmus, documented_env, tmp_path):
    p = plan(built_fmus["EstimatorUsque"], tmp_path, stop=0.1)
    (p.fmu_dir / "resources" / "estimator_usque_fmu.py").write_text("def broken(:\n")
    rc, _, err = run_c(host, p, env=documented_env)
    assert rc == 4, err
    assert "fmi2Instantiate: cannot create the Python slave" in err and "SyntaxError" in err


@pytest.mark.slow
@pytest.mark.fmu
def test_a_runtime_folder_with_its_own_packages_runs_every_fmu_in_the_c_host(built_fmus, host, tmp_path_factory):
    # `lctsim runtime DIR` without --link: the packages pip-installed into DIR (about 420 MB)
    lines = make_runtime(tmp_path_factory.mktemp("runtime_full"), echo=lambda *_: None)
    env = dict(line.removeprefix("export ").split("=", 1) for line in lines)
    env["HOME"] = os.environ.get("HOME", "/root")
    for model_id, fmu in sorted(built_fmus.items()):
        p = plan(fmu, tmp_path_factory.mktemp(model_id), stop=10.0)
        rc, rec, err = run_c(host, p, env=env)
        assert rc == 0, err[-3000:]
        assert rec.tobytes() == run_fmpy(p).tobytes(), model_id
