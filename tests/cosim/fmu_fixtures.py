"""Building the FMUs the co-simulation tests need, each build in a child process.

(Building in the test process would leave the builder's staged copies of ``lct_common`` in
``sys.modules``.) The stub plant of ``stub_plant/`` stands in for ``CubeSatPlant`` when the
real plant FMU is not built.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
FMU_DIR = ROOT / "fmus"
STUB_SCRIPT = Path(__file__).parent / "stub_plant" / "stub_cubesat_plant_fmu.py"
SWAP_SCRIPT = Path(__file__).parent / "swap_estimator" / "swap_estimator_fmu.py"

_BUILD_STUB = """
import shutil, sys
from pathlib import Path
from orchestrator.build import package_python_fmu
root, script, out = map(Path, sys.argv[1:4])
stage = out / "stage"
shutil.rmtree(stage, ignore_errors=True)
shutil.copytree(root / "lct_common", stage / "lct_common", ignore=shutil.ignore_patterns("__pycache__"))
sys.path.insert(0, str(stage))
print(package_python_fmu(script, out, project_files=[stage / "lct_common"]))
"""


def build_project_fmus() -> dict[str, Path]:
    """``lctsim build`` (incremental); model identifier -> path of every FMU in ``fmus/``."""
    subprocess.run([sys.executable, "-c", "from orchestrator.build import build_all; build_all(echo=lambda *a: None)"],
                   cwd=ROOT, check=True)
    return {p.stem: p for p in FMU_DIR.glob("*.fmu")}


def build_stub_plant(out: Path) -> Path:
    out.mkdir(parents=True, exist_ok=True)
    res = subprocess.run([sys.executable, "-c", _BUILD_STUB, str(ROOT), str(STUB_SCRIPT), str(out)],
                         cwd=ROOT, check=True, capture_output=True, text=True)
    return Path(res.stdout.strip().splitlines()[-1])


def build_swap_estimator(out: Path) -> Path:
    """The stand-in estimator of ``swap_estimator/``: plain pythonfmu, none of the project's code."""
    out.mkdir(parents=True, exist_ok=True)
    code = ("import sys; from pythonfmu.builder import FmuBuilder; "
            "print(FmuBuilder.build_FMU(sys.argv[1], dest=sys.argv[2]))")
    res = subprocess.run([sys.executable, "-c", code, str(SWAP_SCRIPT), str(out)], cwd=out, check=True,
                         capture_output=True, text=True)
    return Path(res.stdout.strip().splitlines()[-1])
