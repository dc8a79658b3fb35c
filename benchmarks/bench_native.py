"""Benchmark of the native (C) estimator FMUs against their Python twins: prints its figures and
writes ``benchmarks/results/bench_native.json``.

1. Per-step cost of each estimator FMU alone, native beside Python, each FMU in a fresh process
   loaded by fmpy's ``FMU2Slave``, fed the same plausible inputs (unit ``q_adcs``, an ADCS update
   every second) for ``--steps`` steps. A step is set the inputs + doStep + get the outputs, timed
   two ways: (a) through fmpy's ``FMU2Slave`` methods (``setReal``, ``setInteger``, ``doStep``,
   ``getReal``: lists converted at every call), and (b) through the same library's FMI functions
   called with arrays built once, as the master calls them (``orchestrator.master``: ctypes
   prototypes on raw addresses); the doStep share is that loop minus the same loop without doStep.
   The figures are CPU time of the process per step (this project's machine is shared: wall time
   per step changed by 3x from one minute to the next, CPU time much less); the wall time is
   written too. Target: native USQUE at most 1/4 of Python's.
   Beside it, the host's floor: a null FMI call (``fmi2GetReal`` of no variable) through the same
   prototype, and four of them (a step's calls) as a fraction of the Python twin's step; and the
   same step called from C (``step_host.c``: dlopen, the same four calls, CPU time; the Python twin
   with the environment ``lctsim runtime --link`` prints), native against Python.
2. The full default study, ``lctsim study`` and ``lctsim study --native`` (``--no-build``), run
   ``--repeat`` times each in this run, alternating; the fastest of each and their ratio (target: at
   least 2x). The breakdown below reads the last run of each.
3. Where each study's time goes, from its own timing files: per regime run, the co-simulation
   loop split into the plant's FMI calls, the estimators' FMI calls and the master's own loop
   (``loop.c`` and the Python handling its returns);
   and what lies outside the loops (processes, loading and initialising the FMUs, writing the
   recordings, metrics, figures, the report) as the study's wall time minus the longer loop, with
   two of its parts measured apart: loading and initialising one regime's FMUs (a one-step run in a
   fresh process, less its loop) and writing one regime's result files again. The per-component
   figures of both studies (doStep +
   get/set per step inside the co-simulation) are printed beside each other.

Usage: ``python benchmarks/bench_native.py [--steps 20000] [--repeat 2] [--no-study]``.
"""

from __future__ import annotations

import argparse
import ctypes
import json
import os
import platform
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

_IO = ctypes.PYFUNCTYPE(ctypes.c_int, ctypes.c_void_p, ctypes.c_void_p, ctypes.c_size_t, ctypes.c_void_p)
_STEP = ctypes.PYFUNCTYPE(ctypes.c_int, ctypes.c_void_p, ctypes.c_double, ctypes.c_double, ctypes.c_int)


def _inputs(md):
    """Input value references and one row of plausible values per 200 steps (1 s)."""
    import numpy as np

    real_in = [v for v in md.modelVariables if v.causality == "input" and v.type == "Real"]
    count_vr = next(v.valueReference for v in md.modelVariables if v.name == "adcs_count")
    rng = np.random.default_rng(0)
    rows = []
    for _ in range(200):
        row = []
        for v in real_in:
            base, _, idx = v.name.partition("[")
            i = int(idx[:-1]) - 1
            if base == "q_adcs":
                row.append([0.0, 0.6, 0.0, 0.8][i])
            elif base in ("omega_gyro", "omega_adcs"):
                row.append(0.01 * (i + 1) + rng.normal(0.0, 2e-3))
            elif base in ("b_magn", "b_ref"):
                row.append(3e-5 * (0.5 + 0.1 * i) + rng.normal(0.0, 2e-8))
            else:
                row.append(rng.normal(0.0, 1e-7))
        rows.append(row)
    return [v.valueReference for v in real_in], count_vr, rows


def step_cost(fmu_path: str, n_steps: int, h: float = 0.005) -> dict:
    """µs per step of one FMU, (a) through FMU2Slave's methods, (b) through raw FMI calls."""
    import numpy as np
    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave

    md = read_model_description(fmu_path)
    unzip = extract(fmu_path)
    in_vrs, count_vr, rows = _inputs(md)
    out_vrs = [v.valueReference for v in md.modelVariables if v.causality == "output" and v.type == "Real"]
    res = {}

    def new():
        s = FMU2Slave(guid=md.guid, unzipDirectory=unzip, modelIdentifier=md.coSimulation.modelIdentifier,
                      instanceName="bench")
        s.instantiate(loggingOn=False)
        s.setupExperiment(startTime=0.0)
        s.enterInitializationMode()
        s.exitInitializationMode()
        return s

    s = new()
    warm = min(2000, n_steps // 4)
    for k in range(n_steps + warm):
        if k == warm:
            c0, w0 = time.process_time(), time.perf_counter()
        s.setReal(in_vrs, rows[k % 200])
        s.setInteger([count_vr], [1 + k // 200])
        s.doStep(currentCommunicationPoint=k * h, communicationStepSize=h)
        s.getReal(out_vrs)
    res["fmpy_api_us"] = (time.process_time() - c0) / n_steps * 1e6
    res["fmpy_api_wall_us"] = (time.perf_counter() - w0) / n_steps * 1e6
    s.terminate()
    s.freeInstance()

    s = new()
    dll, comp = s.dll, s.component

    def raw(proto, name):
        return proto(ctypes.cast(getattr(dll, name), ctypes.c_void_p).value)

    set_real, set_int, get_real, do_step = (raw(_IO, "fmi2SetReal"), raw(_IO, "fmi2SetInteger"),
                                            raw(_IO, "fmi2GetReal"), raw(_STEP, "fmi2DoStep"))
    ivr = np.array(in_vrs, dtype=np.uint32)
    ovr = np.array(out_vrs, dtype=np.uint32)
    cvr = np.array([count_vr], dtype=np.uint32)
    vals = np.ascontiguousarray(rows, dtype=np.float64)
    cnt = np.zeros(1, dtype=np.int32)
    out = np.zeros(len(out_vrs))
    a_ivr, a_ovr, a_cvr, a_cnt, a_out = (ivr.ctypes.data, ovr.ctypes.data, cvr.ctypes.data, cnt.ctypes.data,
                                         out.ctypes.data)
    a_vals = [vals[k].ctypes.data for k in range(200)]
    ni, no = len(in_vrs), len(out_vrs)

    def loop(first, n, step):
        """CPU seconds of n steps from step index ``first``: set, (doStep), get."""
        c = time.process_time()
        for k in range(first, first + n):
            set_real(comp, a_ivr, ni, a_vals[k % 200])
            cnt[0] = 1 + k // 200
            set_int(comp, a_cvr, 1, a_cnt)
            if step and do_step(comp, k * h, h, 1):
                raise RuntimeError("fmi2DoStep failed")
            get_real(comp, a_ovr, no, a_out)
        return time.process_time() - c

    loop(0, warm, True)
    w0 = time.perf_counter()
    with_step = loop(warm, n_steps, True)
    wall = time.perf_counter() - w0
    io_only = loop(warm + n_steps, n_steps, False)  # the same calls without doStep
    res["raw_us"] = with_step / n_steps * 1e6
    res["raw_wall_us"] = wall / n_steps * 1e6
    res["raw_get_set_us"] = io_only / n_steps * 1e6
    res["raw_do_step_us"] = res["raw_us"] - res["raw_get_set_us"]
    # the host's floor: one FMI call that does nothing (fmi2GetReal of no variable) through the same
    # prototype; a step is four calls (set Real, set Integer, doStep, get Real)
    c = time.process_time()
    for _ in range(n_steps):
        get_real(comp, a_ovr, 0, a_out)
    res["null_call_us"] = (time.process_time() - c) / n_steps * 1e6
    res["outputs_finite"] = bool(np.isfinite(out).all())
    return res


def c_host_cost(fmu_path: str, n_steps: int, workdir: Path) -> dict:
    """µs per step of one FMU called from C (``step_host.c``: the same calls as :func:`step_cost`'s raw
    loop, no Python on the host side; a Python FMU gets the environment ``lctsim runtime`` prints)."""
    import shutil
    import zipfile

    import fmpy
    import numpy as np
    from fmpy import read_model_description

    from orchestrator.runtime import make_runtime

    exe = workdir / "step_host"
    if not exe.exists():
        subprocess.run(["cc", "-std=c99", "-O2", "-Wall", "-Wextra", "-Werror",
                        f"-I{Path(fmpy.__file__).parent / 'c-code'}", str(ROOT / "benchmarks" / "step_host.c"),
                        "-ldl", "-o", str(exe)], check=True)
    md = read_model_description(fmu_path)
    ident = md.coSimulation.modelIdentifier
    unzip = workdir / Path(fmu_path).stem
    if unzip.exists():
        shutil.rmtree(unzip)
    with zipfile.ZipFile(fmu_path) as z:
        z.extractall(unzip)
    in_vrs, count_vr, rows = _inputs(md)
    out_vrs = [v.valueReference for v in md.modelVariables if v.causality == "output" and v.type == "Real"]
    inputs = workdir / "inputs.bin"
    np.ascontiguousarray(rows, dtype="<f8").tofile(inputs)
    env = {"HOME": os.environ.get("HOME", "/root")}
    if Path(fmu_path).parent.name != "native":   # a Python FMU: its runtime environment
        lines = make_runtime(workdir / "runtime", link=True, echo=lambda *_: None)
        env.update(dict(line.removeprefix("export ").split("=", 1) for line in lines))
    lib = unzip / "binaries" / "linux64" / f"{ident}.so"
    out = subprocess.run([str(exe), str(lib), md.guid, (unzip / "resources").as_uri(), str(n_steps),
                          str(min(2000, n_steps // 4)), str(inputs), str(count_vr), ",".join(map(str, in_vrs)),
                          ",".join(map(str, out_vrs))], env=env, capture_output=True, text=True, check=True)
    cpu, wall, io = map(float, out.stdout.split())
    return {"c_host_us": cpu, "c_host_wall_us": wall, "c_host_get_set_us": io, "c_host_do_step_us": cpu - io}


def _in_fresh_process(fn, *args):
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor

    with ProcessPoolExecutor(1, mp_context=mp.get_context("forkserver")) as pool:
        return pool.submit(fn, *args).result()


def run_study(out: Path, native: bool) -> float:
    """Wall time of one ``lctsim study``."""
    cmd = [sys.executable, "-m", "orchestrator.cli", "study", "--no-build", "--out", str(out)]
    t0 = time.perf_counter()
    subprocess.run(cmd + (["--native"] if native else []), cwd=ROOT, check=True, stdout=subprocess.DEVNULL,
                   stderr=subprocess.DEVNULL)
    return time.perf_counter() - t0


def load_init_s(ssp: str) -> float:
    """Seconds to load and initialise the study system's FMUs (a run of one step, less its loop)."""
    from orchestrator import study
    from orchestrator.master import RunConfig, run

    (t,) = study.plan(Path(ssp).parent, 0.005, regimes=("dynamic",), consistent_table=False)
    t0 = time.perf_counter()
    rec = run(RunConfig(ssp, scenario=t.scenario, stop_time_s=t.stop_time_s, components=t.components,
                        overrides=t.overrides))
    return time.perf_counter() - t0 - rec.timing["wall_s"]


def where_time_goes(out: Path, study_wall_s: float, ssp: str) -> dict:
    """The study's time by part, from the files it wrote (see the module docstring)."""
    runs = {}
    for regime in ("dynamic", "nominal"):
        summary = json.loads((out / "runs" / f"{regime}.json").read_text())
        timing = json.loads((out / "runs" / f"{regime}.timing.json").read_text())
        per = {k: v["total_us"] for k, v in timing["run_wall_per_step_us"].items()}
        steps = round(timing["simulated_s"] / 0.005)
        plant = per["plant"] * steps * 1e-6
        ests = sum(v for k, v in per.items() if k != "plant") * steps * 1e-6
        loop = timing["wall_s"]
        runs[summary["task"]["name"]] = {
            "cosim_loop_s": round(loop, 2), "plant_fmi_calls_s": round(plant, 2),
            "estimator_fmi_calls_s": round(ests, 2), "master_own_loop_s": round(loop - plant - ests, 2),
            "estimator_instances": len(per) - 1,
        }
    longest = max(r["cosim_loop_s"] for r in runs.values())
    return {"runs": runs, "study_wall_s": round(study_wall_s, 1),
            "outside_the_loops_s": round(study_wall_s - longest, 1),
            "recording_files_one_regime_s": round(recording_write_s(out, "dynamic"), 1),
            "fmu_load_init_one_regime_s": round(_in_fresh_process(load_init_s, ssp), 1),
            "metrics_and_figures_one_regime_s": round(_in_fresh_process(metrics_figures_s, str(out)), 1)}


def metrics_and_figures_s(out: Path) -> float:
    """Seconds to import the plots and draw one regime's figures (7 and 12) and compute its Table 4
    again, from the files the study wrote, in a fresh process (as a study's worker does)."""
    import tempfile

    t0 = time.perf_counter()
    from orchestrator import metrics, plots
    from orchestrator.results import RunData

    data = RunData.load(out / "runs" / "dynamic.json")
    est = ["discretization", "extrapolation", "propagation", "usque", "usquesd"]
    metrics.table4(data, est, 200.0)
    with tempfile.TemporaryDirectory() as tmp:
        plots.fig_plant(data, "dynamic", Path(tmp) / "fig7.png", 7)
        plots.fig_theta(data, "dynamic", Path(tmp) / "fig12.png", 12, est)
    return time.perf_counter() - t0


def metrics_figures_s(out: str) -> float:
    return metrics_and_figures_s(Path(out))


def recording_write_s(out: Path, regime: str) -> float:
    """Seconds to write one regime's run file again (``runs/study_<regime>.parquet``) from the one
    the study wrote (the study writes it while the run goes, in a thread of its own)."""
    import tempfile

    from orchestrator import results

    data = results.RunData.load(out / "runs" / f"study_{regime}.parquet")
    rows = data.rows
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        results.write_rows(Path(tmp) / "run.parquet", data.columns, rows)
        return time.perf_counter() - t0


def per_component(out: Path) -> dict:
    """doStep + get/set per step of every component inside the study's co-simulation (µs)."""
    res = {}
    for regime in ("dynamic", "nominal"):
        timing = json.loads((out / "runs" / f"{regime}.timing.json").read_text())
        res[regime] = {k: round(v["total_us"], 2) for k, v in timing["run_wall_per_step_us"].items()}
    return res


def _rounded(d: dict) -> dict:
    return {k: round(v, 3) if isinstance(v, float) else v for k, v in d.items()}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=20000, help="timed steps per FMU (default 20000)")
    ap.add_argument("--no-study", action="store_true", help="skip the two full studies")
    ap.add_argument("--repeat", type=int, default=2,
                    help="runs of each study, alternating Python and native; the fastest of each counts (default 2)")
    args = ap.parse_args(argv)

    from orchestrator import native, ssp_pack
    from orchestrator.build import FMU_DIR, build_all

    build_all(echo=lambda *_: None)
    ssp_pack.pack_all(FMU_DIR, echo=lambda *_: None)
    result = {"machine": {"cpus": os.cpu_count(), "python": platform.python_version(),
                          "platform": platform.platform(), "load_average_at_start": os.getloadavg()},
              "steps": args.steps, "per_step_us": {},
              "targets": {"usque_native_over_python_max": 0.25, "study_speedup_min": 2.0}}
    print(f"per-step cost (set inputs + doStep + get outputs), CPU time, {args.steps} steps, each FMU in a fresh "
          "process:")
    print(f"  {'FMU':<24} {'fmpy API: Python':>17} {'native':>8} {'ratio':>6}   "
          f"{'raw FMI calls: Python':>21} {'native':>8} {'ratio':>6}")
    for ident in native.MODELS:
        py = _in_fresh_process(step_cost, str(FMU_DIR / f"{ident}.fmu"), args.steps)
        nat = _in_fresh_process(step_cost, str(native.fmu_path(ident)), args.steps)
        r_api, r_raw = nat["fmpy_api_us"] / py["fmpy_api_us"], nat["raw_us"] / py["raw_us"]
        result["per_step_us"][ident] = {"python": _rounded(py), "native": _rounded(nat),
                                        "ratio_fmpy_api": round(r_api, 3), "ratio_raw": round(r_raw, 3)}
        print(f"  {ident:<24} {py['fmpy_api_us']:14.2f} µs {nat['fmpy_api_us']:5.2f} µs {r_api:6.3f}   "
              f"{py['raw_us']:18.2f} µs {nat['raw_us']:5.2f} µs {r_raw:6.3f}")
    import tempfile

    print("the host's floor: a null FMI call (fmi2GetReal of no variable) through the same ctypes prototype; "
          "a step is 4 calls:")
    print("  and the same step called from C (step_host.c, no Python on the host side), CPU time:")
    print(f"  {'FMU':<24} {'null call':>9} {'4 calls / Python step':>22}   {'C host: Python':>14} {'native':>8} "
          f"{'ratio':>6}  {'native doStep':>13}")
    with tempfile.TemporaryDirectory() as tmp:
        for ident in native.MODELS:
            r = result["per_step_us"][ident]
            py_c = c_host_cost(str(FMU_DIR / f"{ident}.fmu"), args.steps, Path(tmp))
            nat_c = c_host_cost(str(native.fmu_path(ident)), args.steps, Path(tmp))
            null = r["native"]["null_call_us"]
            r["floor_4_null_calls_over_python"] = round(4 * null / r["python"]["raw_us"], 3)
            r["c_host"] = {"python": _rounded(py_c), "native": _rounded(nat_c),
                           "ratio": round(nat_c["c_host_us"] / py_c["c_host_us"], 4)}
            print(f"  {ident:<24} {null:6.3f} µs {r['floor_4_null_calls_over_python']:22.3f}   "
                  f"{py_c['c_host_us']:11.2f} µs {nat_c['c_host_us']:5.2f} µs {r['c_host']['ratio']:6.3f}  "
                  f"{nat_c['c_host_do_step_us']:10.2f} µs")
    u = result["per_step_us"]["EstimatorUsque"]
    print(f"  USQUE native/Python: {u['ratio_raw']:.3f} with the master's raw calls, {u['ratio_fmpy_api']:.3f} through "
          f"FMU2Slave's methods (target <= 0.25); native USQUE doStep alone {u['native']['raw_do_step_us']:.2f} µs "
          f"against {u['python']['raw_do_step_us']:.2f} µs")
    if not args.no_study:
        base = ROOT / "benchmarks" / "results"
        out_py, out_nat = base / "study_python", base / "study_native"
        walls_py, walls_nat = [], []
        for _ in range(max(1, args.repeat)):  # alternating: a change of the machine's load hits both
            walls_py.append(run_study(out_py, native=False))
            walls_nat.append(run_study(out_nat, native=True))
        wall_py, wall_nat = min(walls_py), min(walls_nat)
        ssp = FMU_DIR / "study_dynamic.ssp"
        result["study"] = {"python_wall_s": round(wall_py, 1), "native_wall_s": round(wall_nat, 1),
                           "python_walls_s": [round(w, 1) for w in walls_py],
                           "native_walls_s": [round(w, 1) for w in walls_nat],
                           "speedup": round(wall_py / wall_nat, 2),
                           "python": where_time_goes(out_py, wall_py, str(ssp)),
                           "native": where_time_goes(out_nat, wall_nat, str(native.native_ssp(ssp))),
                           "per_component_us": {"python": per_component(out_py), "native": per_component(out_nat)}}
        print(f"full default study (fastest of {len(walls_py)}, alternating; all: Python "
              f"{', '.join(f'{w:.1f}' for w in walls_py)} s, native {', '.join(f'{w:.1f}' for w in walls_nat)} s): "
              f"Python FMUs {wall_py:.1f} s, native FMUs {wall_nat:.1f} s: {wall_py / wall_nat:.2f}x faster "
              "(target >= 2x)")
        for kind in ("python", "native"):
            w = result["study"][kind]
            print(f"  {kind} study ({w['study_wall_s']} s), where the time goes: the two regimes run side by side;")
            for name, r in w["runs"].items():
                print(f"    {name}: co-simulation loop {r['cosim_loop_s']} s = plant FMI calls "
                      f"{r['plant_fmi_calls_s']} s"
                      f" + {r['estimator_instances']} estimator instances' FMI calls {r['estimator_fmi_calls_s']} s"
                      f" + the master's own loop {r['master_own_loop_s']} s")
            print(f"    outside the loops (processes, FMU loading and initialisation, writing the recordings, "
                  f"metrics, figures, report): {w['outside_the_loops_s']} s, of which loading and initialising one "
                  f"regime's FMUs takes {w['fmu_load_init_one_regime_s']} s and writing its result files at most "
                  f"{w['recording_files_one_regime_s']} s, its Table 4 and figures (imports included) "
                  f"{w['metrics_and_figures_one_regime_s']} s")
        pc = result["study"]["per_component_us"]
        print("  per step inside the co-simulation, doStep + get/set (dynamic regime): " + ", ".join(
            f"{k} {pc['python']['dynamic'][k]:.1f} -> {v:.1f} µs" for k, v in pc["native"]["dynamic"].items()))
    result["machine"]["load_average_at_end"] = os.getloadavg()
    print(f"load average (1, 5, 15 min) at the start {result['machine']['load_average_at_start']}, at the end "
          f"{result['machine']['load_average_at_end']} on {os.cpu_count()} cores")
    dest = ROOT / "benchmarks" / "results" / "bench_native.json"
    dest.parent.mkdir(parents=True, exist_ok=True)
    dest.write_text(json.dumps(result, indent=1) + "\n")
    print(f"wrote {dest.relative_to(ROOT)}")
    sys.stdout.flush()
    os._exit(0)  # pythonfmu's teardown at exit can abort after the work is done (README)


if __name__ == "__main__":
    main()
