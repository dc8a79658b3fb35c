"""Benchmark of the CubeSatPlant FMU alone: 800 s at its default 5 ms step through fmpy.

Prints and writes ``benchmarks/results/bench_plant.json``:
- the numba first-call time (compile, or load from the on-disk cache) of the core;
- the core alone (``CubeSatPlant.advance``), 160 000 steps;
- the FMU through fmpy's ``FMU2Slave``: ``doStep`` plus one batched ``fmi2GetReal`` of all Real
  outputs per step (value-reference and value buffers built once, as a master loop does), and
  the same with fmpy's convenience ``getReal(list)`` (which rebuilds the ctypes arrays per call).

Run: ``.venv/bin/python benchmarks/bench_plant.py``

``--against DIR`` (a checkout of another revision with its FMUs built, e.g. ``git worktree add
.tmp/main-ref main`` then ``lctsim build`` there): the core and the FMU of this tree beside DIR's, one
process per tree, in interleaved batches (:data:`BATCHES`), so that both see the same load of a shared
machine; prints the per-step times and the median of the batch ratios, writes
``benchmarks/results/bench_plant_against.json``.
"""

from __future__ import annotations

import json
import os
import shutil
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

T_END = 800.0
H = 0.005


def bench_core() -> dict:
    t0 = time.perf_counter()
    from plant_src.plant import CubeSatPlant

    p = CubeSatPlant()
    p.advance(H)
    first = time.perf_counter() - t0
    p = CubeSatPlant()
    n = int(round(T_END / H))
    hn = round(H * 1e6)
    t0 = time.perf_counter()
    for _ in range(n):
        p.advance_ticks(hn)
    wall = time.perf_counter() - t0
    return {"first_call_s": first, "wall_s": wall, "rtf": T_END / wall, "us_per_step": wall / n * 1e6}


def bench_cold_compile() -> float:
    """Construction plus first step in a fresh process with an empty numba cache (a first-ever load)."""
    import os
    import subprocess
    import tempfile

    code = (
        "import time; t = time.perf_counter(); from plant_src.plant import CubeSatPlant; "
        "p = CubeSatPlant(); p.advance(0.005); print(time.perf_counter() - t)"
    )
    with tempfile.TemporaryDirectory() as cache:
        env = {**os.environ, "LCT_NUMBA_CACHE_DIR": cache}
        out = subprocess.run(
            [sys.executable, "-c", code], cwd=ROOT, env=env, capture_output=True, text=True, check=True
        )
    return float(out.stdout.strip().splitlines()[-1])


def bench_fmu(convenience: bool) -> dict:
    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave, fmi2Real, fmi2ValueReference

    from orchestrator.build import build_all

    (path,) = build_all(only=["CubeSatPlant"], echo=lambda *_: None)
    md = read_model_description(str(path))
    outs = [v.valueReference for v in md.modelVariables if v.causality == "output" and v.type == "Real"]
    d = extract(str(path))
    try:
        t0 = time.perf_counter()
        f = FMU2Slave(guid=md.guid, unzipDirectory=d, modelIdentifier="CubeSatPlant", instanceName="bench")
        f.instantiate()
        f.setupExperiment(startTime=0.0, stopTime=T_END)
        f.enterInitializationMode()
        f.exitInitializationMode()
        f.doStep(currentCommunicationPoint=0.0, communicationStepSize=H)
        init = time.perf_counter() - t0
        n = int(round(T_END / H))
        vr = (fmi2ValueReference * len(outs))(*outs)
        val = (fmi2Real * len(outs))()
        get, comp, do_step = f.fmi2GetReal, f.component, f.fmi2DoStep
        t = H
        t0 = time.perf_counter()
        if convenience:
            for _ in range(n):
                f.doStep(currentCommunicationPoint=t, communicationStepSize=H)
                f.getReal(outs)
                t += H
        else:
            for _ in range(n):
                do_step(comp, t, H, 1)
                get(comp, vr, len(outs), val)
                t += H
        wall = time.perf_counter() - t0
        f.terminate()
        f.freeInstance()
    finally:
        shutil.rmtree(d, ignore_errors=True)
    return {
        "init_s": init,
        "wall_s": wall,
        "rtf": T_END / wall,
        "us_per_step": wall / n * 1e6,
        "n_outputs": len(outs),
        "steps": n,
    }


REPEATS = 3
"""The FMU run is repeated and the fastest kept: the machine is shared, other jobs only slow it down."""


def _best_of(n, fn):
    runs = [fn() for _ in range(n)]
    best = min(runs, key=lambda r: r["wall_s"])
    best["all_wall_s"] = [r["wall_s"] for r in runs]
    return best


BATCHES = 40
"""Batches of the ``--against`` comparison per tree and kind (core, FMU), interleaved."""
BATCH_STEPS = 2000
"""5 ms steps per batch."""

_CHILD = r"""
import os, sys, time
root, kind = sys.argv[1], sys.argv[2]
sys.path.insert(0, root)
H = 0.005
if kind == "core":
    from plant_src.plant import CubeSatPlant

    p = CubeSatPlant()
    p.advance_ticks(5000)

    def steps(n):
        for _ in range(n):
            p.advance_ticks(5000)
else:
    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave, fmi2Real, fmi2ValueReference

    path = os.path.join(root, "fmus", "CubeSatPlant.fmu")
    md = read_model_description(path)
    outs = [v.valueReference for v in md.modelVariables if v.causality == "output" and v.type == "Real"]
    f = FMU2Slave(guid=md.guid, unzipDirectory=extract(path), modelIdentifier="CubeSatPlant", instanceName="b")
    f.instantiate()
    f.setupExperiment(startTime=0.0, stopTime=1e5)
    f.enterInitializationMode()
    f.exitInitializationMode()
    f.doStep(currentCommunicationPoint=0.0, communicationStepSize=H)
    vr, val = (fmi2ValueReference * len(outs))(*outs), (fmi2Real * len(outs))()
    get, comp, do_step = f.fmi2GetReal, f.component, f.fmi2DoStep
    clock = [H]

    def steps(n):
        t = clock[0]
        for _ in range(n):
            do_step(comp, t, H, 1)
            get(comp, vr, len(outs), val)
            t += H
        clock[0] = t
print("ready", flush=True)
for line in sys.stdin:
    n = int(line)
    t0 = time.perf_counter()
    steps(n)
    print((time.perf_counter() - t0) / n * 1e6, flush=True)
sys.stdout.flush()
os._exit(0)
"""


def _interleaved(trees: dict, kind: str) -> dict:
    """Per-step times of ``kind`` (core or FMU) of each tree, one long-lived process per tree, in
    :data:`BATCHES` batches that alternate between the trees (so both see the same machine load)."""
    import statistics
    import subprocess

    procs = {k: subprocess.Popen([sys.executable, "-c", _CHILD, str(r), kind], cwd=r, text=True,
                                 stdin=subprocess.PIPE, stdout=subprocess.PIPE) for k, r in trees.items()}
    for p in procs.values():
        assert p.stdout.readline().strip() == "ready"
    us = {k: [] for k in procs}
    names = list(procs)
    for i in range(BATCHES):
        for k in (names if i % 2 else names[::-1]):
            procs[k].stdin.write(f"{BATCH_STEPS}\n")
            procs[k].stdin.flush()
            us[k].append(float(procs[k].stdout.readline()))
    for p in procs.values():
        p.stdin.close()
        p.wait()
    ratios = [a / b for a, b in zip(us["this"], us["other"])]
    return {"us_per_step": us, "min_us": {k: min(v) for k, v in us.items()},
            "median_us": {k: statistics.median(v) for k, v in us.items()},
            "median_ratio_this_over_other": statistics.median(ratios)}


def against(other: Path):
    """This tree's core and FMU per step beside ``other``'s, in one run (both trees' ``fmus/CubeSatPlant.fmu``
    built: ``lctsim build``)."""
    trees = {"this": ROOT, "other": other.resolve()}
    res = {"this": str(ROOT), "other": str(trees["other"]), "batches": BATCHES, "batch_steps": BATCH_STEPS}
    for kind in ("core", "fmu"):
        r = res[kind] = _interleaved(trees, kind)
        print(f"{kind:4s}: min this {r['min_us']['this']:.2f} / other {r['min_us']['other']:.2f} us/step, median "
              f"this {r['median_us']['this']:.2f} / other {r['median_us']['other']:.2f}, median of the batch "
              f"ratios this/other {r['median_ratio_this_over_other']:.3f} ({BATCHES} interleaved batches of "
              f"{BATCH_STEPS} steps)")
    out = ROOT / "benchmarks" / "results" / "bench_plant_against.json"
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(res, indent=1))
    print("written", out.relative_to(ROOT))


def main():
    if len(sys.argv) == 3 and sys.argv[1] == "--against":
        return against(Path(sys.argv[2]))
    res = {
        "stop_time_s": T_END,
        "step_s": H,
        "cold_compile_s": bench_cold_compile(),
        "core": bench_core(),
        "fmu_fmpy_buffers": _best_of(REPEATS, lambda: bench_fmu(False)),
        "fmu_fmpy_getReal_list": bench_fmu(True),
    }
    c, f, g = res["core"], res["fmu_fmpy_buffers"], res["fmu_fmpy_getReal_list"]
    print(f"numba cold compile (empty cache) + construction + first step: {res['cold_compile_s']:.1f} s")
    print(f"numba cache load + construction + first step: {c['first_call_s']:.2f} s")
    print(
        f"core alone:            {c['wall_s']:.2f} s wall for {T_END:.0f} s  -> {c['rtf']:.0f}x real time "
        f"({c['us_per_step']:.1f} us/step)"
    )
    print(
        f"FMU via fmpy (doStep + fmi2GetReal of {f['n_outputs']} outputs, buffers reused): "
        f"{f['wall_s']:.2f} s "
        f"-> {f['rtf']:.0f}x real time ({f['us_per_step']:.1f} us/step; init {f['init_s']:.2f} s; "
        f"best of {REPEATS}: {', '.join(f'{w:.2f}' for w in f['all_wall_s'])} s)"
    )
    print(
        f"FMU via fmpy (doStep + getReal(list)): {g['wall_s']:.2f} s -> {g['rtf']:.0f}x real time "
        f"({g['us_per_step']:.1f} us/step)"
    )
    out = ROOT / "benchmarks" / "results" / "bench_plant.json"
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(res, indent=1))
    print("written", out.relative_to(ROOT))


if __name__ == "__main__":
    code = main()
    # Leave without C destructors: pythonfmu's exit-time teardown can abort a Python host after
    # the work is done (pythonfmu, github.com/NTNU-IHB/PythonFMU/issues/213 and /228; see tests/conftest.py).
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(code if isinstance(code, int) else 0)
