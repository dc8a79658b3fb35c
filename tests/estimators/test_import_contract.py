"""The import contract (pyproject.toml) keeps FMU knowledge out of the estimator cores: a core that
imports the FMU layout of the adapter layer breaks it, as one that imports pythonfmu does."""

import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
BIN = Path(sys.executable).parent


@pytest.fixture(scope="module")
def project_copy(tmp_path_factory):
    dst = tmp_path_factory.mktemp("contract") / "proj"
    shutil.copytree(ROOT, dst, ignore=shutil.ignore_patterns(".venv", ".tmp", "fmus", "results", ".git", "__pycache__",
                                                             "benchmarks", "tests", "docs"))
    return dst


def lint(dst):
    return subprocess.run([str(BIN / "lint-imports"), "--no-cache"], cwd=dst, capture_output=True, text=True,
                          env={"PYTHONPATH": str(dst), "PATH": str(BIN)})


@pytest.mark.parametrize("module, line", [
    ("lct_common.estimator_fmu", "from lct_common.estimator_fmu import L_GYRO, fmu_layout\n"),
    ("lct_common.fmu_adapter", "from lct_common.fmu_adapter import QUAT_NORM_TOL\n"),
])
def test_a_core_that_knows_an_fmu_layout_breaks_the_contract(project_copy, module, line):
    core = project_copy / "estimator_src" / "usque.py"
    clean = core.read_text()
    assert lint(project_copy).returncode == 0  # the copy as it is keeps the contract
    try:
        core.write_text(line + clean)
        proc = lint(project_copy)
    finally:
        core.write_text(clean)
    assert proc.returncode != 0
    assert f"estimator_src.usque -> {module}" in proc.stdout
