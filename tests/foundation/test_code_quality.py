"""Lint and the import contract: the numerical cores never import pythonfmu or fmpy."""

import shutil
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
BIN = Path(sys.executable).parent


def _tool(name):
    path = BIN / name
    return str(path) if path.exists() else shutil.which(name)


def test_ruff_is_clean():
    proc = subprocess.run([_tool("ruff"), "check", "."], cwd=ROOT, capture_output=True, text=True)
    assert proc.returncode == 0, proc.stdout + proc.stderr


def test_cores_do_not_import_fmi_packages():
    proc = subprocess.run([_tool("lint-imports"), "--no-cache"], cwd=ROOT, capture_output=True, text=True)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "1 kept, 0 broken" in proc.stdout


def test_import_contract_catches_a_violation(tmp_path):
    # The contract is real: a core module that imports pythonfmu breaks it.
    dst = tmp_path / "proj"
    shutil.copytree(ROOT, dst, ignore=shutil.ignore_patterns(".venv", ".tmp", "fmus", "results", ".git", "__pycache__"))
    (dst / "estimator_src" / "leak.py").write_text("import pythonfmu\n")
    proc = subprocess.run([_tool("lint-imports"), "--no-cache"], cwd=dst, capture_output=True, text=True,
                          env={"PYTHONPATH": str(dst), "PATH": str(BIN)})
    assert proc.returncode != 0
    assert "estimator_src.leak -> pythonfmu" in proc.stdout
