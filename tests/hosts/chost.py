"""Run an FMU in the plain C host (``fmi2_host.c``) and, for comparison, in fmpy the same way.

Both runs do the same calls in the same order: instantiate, set up the experiment, enter
initialisation, set the given parameters, exit initialisation, then at every communication point
``t_k = k * h`` read the chosen Real outputs and step by ``h``; time is never a float sum. The C host
writes its record as raw float64 so the comparison is bit for bit.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import zipfile
from dataclasses import dataclass
from pathlib import Path

import fmpy
import numpy as np
from fmpy.fmi2 import FMU2Slave

HERE = Path(__file__).parent
SOURCE = HERE / "fmi2_host.c"
HEADERS = Path(fmpy.__file__).parent / "c-code"


def compile_host(build_dir: Path) -> Path:
    """Compile the host with the system C compiler (``cc``) into ``build_dir``; return its path."""
    cc = shutil.which("cc")
    if cc is None:
        raise RuntimeError("no C compiler (cc) on PATH")
    build_dir.mkdir(parents=True, exist_ok=True)
    exe = build_dir / "fmi2_host"
    subprocess.run([cc, "-std=c99", "-Wall", "-Wextra", "-Werror", "-O2", f"-I{HEADERS}", str(SOURCE),
                    "-ldl", "-o", str(exe)], check=True, capture_output=True, text=True)
    return exe


@dataclass
class Plan:
    """What to run: the extracted FMU, its identity, the step, the stop time, the outputs and the
    parameters (``{name: value}``, typed by the model description)."""

    fmu_dir: Path
    model_id: str
    guid: str
    outputs: list[tuple[str, int]]      # (name, value reference) of the Real outputs recorded
    reals: dict[int, float]
    integers: dict[int, int]
    booleans: dict[int, bool]
    stop: float
    step: float


def plan(fmu: Path, workdir: Path, stop: float = 10.0, step: float | None = None,
         parameters: dict | None = None) -> Plan:
    """Extract ``fmu`` into ``workdir`` and plan a run of every Real output (default experiment step)."""
    md = fmpy.read_model_description(str(fmu))
    fmu_dir = workdir / md.coSimulation.modelIdentifier
    if fmu_dir.exists():
        shutil.rmtree(fmu_dir)
    with zipfile.ZipFile(fmu) as z:
        z.extractall(fmu_dir)
    by_name = {v.name: v for v in md.modelVariables}
    outputs = [(v.name, v.valueReference) for v in md.modelVariables
               if v.causality == "output" and v.type == "Real"]
    reals, integers, booleans = {}, {}, {}
    for name, value in (parameters or {}).items():
        v = by_name[name]
        {"Real": reals, "Integer": integers, "Boolean": booleans}[v.type][v.valueReference] = value
    if step is None:
        step = float(md.defaultExperiment.stepSize)
    return Plan(fmu_dir, md.coSimulation.modelIdentifier, md.guid, outputs, reals, integers, booleans,
                stop, step)


def run_c(exe: Path, p: Plan, env: dict | None = None, timeout: float = 300.0, extra_args=()):
    """Run the plan in the C host. Returns ``(returncode, record or None, stderr)``; the record has
    one row per communication point: ``t`` then the outputs."""
    out = p.fmu_dir.parent / f"{p.model_id}.c_host.bin"
    if out.exists():
        out.unlink()
    args = [str(exe), "-m", p.model_id, "-g", p.guid, "-T", repr(p.stop), "-H", repr(p.step), "-w", str(out)]
    for _, vr in p.outputs:
        args += ["-o", str(vr)]
    args += [a for vr, v in p.reals.items() for a in ("-r", f"{vr}={float(v).hex()}")]
    args += [a for vr, v in p.integers.items() for a in ("-i", f"{vr}={int(v)}")]
    args += [a for vr, v in p.booleans.items() for a in ("-b", f"{vr}={int(bool(v))}")]
    args += list(extra_args) + [str(p.fmu_dir)]
    proc = subprocess.run(args, env=env if env is not None else os.environ.copy(), capture_output=True,
                          text=True, timeout=timeout, stdin=subprocess.DEVNULL)
    rec = None
    if out.exists() and out.stat().st_size:
        rec = np.fromfile(out, dtype="<f8").reshape(-1, len(p.outputs) + 1)
    return proc.returncode, rec, proc.stderr


def run_fmpy(p: Plan) -> np.ndarray:
    """The same run through fmpy's ``FMU2Slave`` in this process; the record as :func:`run_c`'s."""
    s = FMU2Slave(guid=p.guid, unzipDirectory=str(p.fmu_dir), modelIdentifier=p.model_id,
                  instanceName="instance")
    s.instantiate(loggingOn=False)
    n = int(p.stop / p.step + 0.5)
    s.setupExperiment(startTime=0.0, stopTime=n * p.step)
    s.enterInitializationMode()
    if p.reals:
        s.setReal(list(p.reals), [float(v) for v in p.reals.values()])
    if p.integers:
        s.setInteger(list(p.integers), [int(v) for v in p.integers.values()])
    if p.booleans:
        s.setBoolean(list(p.booleans), [bool(v) for v in p.booleans.values()])
    s.exitInitializationMode()
    vrs = [vr for _, vr in p.outputs]
    rows = []
    for k in range(n + 1):
        t = k * p.step
        rows.append([t, *s.getReal(vrs)])
        if k < n:
            s.doStep(currentCommunicationPoint=t, communicationStepSize=p.step)
    s.terminate()
    s.freeInstance()
    return np.array(rows)
