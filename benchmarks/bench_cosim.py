"""Benchmark of the co-simulation: prints its figures and writes
``benchmarks/results/bench_cosim.json``.

1. Real-time factor of one regime (dynamic, 800 s by default) with all six FMUs through the
   orchestrator's master, in one process and, in a fresh process, with ``workers=2`` (the
   estimators split over two processes; the recording must be byte-identical).
2. In the same process, right after: a plain Python loop that calls the same numerical cores
   directly (the plant core ``plant_src.plant.CubeSatPlant`` and the five estimator cores),
   with the same parameters, the same exchange order and a record buffer of the same outputs.
   Its estimator outputs are checked against the co-simulation's (they must be identical: the
   master adds nothing but FMI).
3. FMI overhead per FMU and step = (co-simulation wall time - plain loop wall time) / (steps x 6).
   It contains the master (ctypes calls, index gathers) and pythonfmu's own cost of each call
   (C wrapper, Python dispatch, the adapter's input checks).
4. Wall time of the full default job (``lctsim study``, all runs, report), unless ``--no-study``.

Usage: ``python benchmarks/bench_cosim.py [--duration 800] [--no-study]``.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def cosim(ssp: Path, duration: float, workers: int = 1):
    from orchestrator.master import RunConfig, run

    t0 = time.perf_counter()
    rec = run(RunConfig(ssp, stop_time_s=duration, workers=workers))
    return rec, time.perf_counter() - t0


def cosim_digest(ssp: Path, duration: float, workers: int):
    """A run in a fresh process: its timing and a digest of the whole recording."""
    import hashlib

    rec, wall = cosim(ssp, duration, workers)
    digest = hashlib.sha256(np.ascontiguousarray(rec.rows).tobytes()).hexdigest()
    return rec.timing, wall, digest


def plain_loop(rec_meta: dict, duration: float, h: float = 0.005):
    """The cores called directly, with the parameters the co-simulation applied (``rec_meta``)."""
    from estimator_src.discretization import Discretization
    from estimator_src.extrapolation import Extrapolation
    from estimator_src.propagation import Propagation
    from estimator_src.usque import Usque
    from estimator_src.usquesd import Usquesd
    from plant_src.plant import OUTPUTS, CubeSatPlant

    par = rec_meta["parameters"]
    pp = par["plant"]
    vec = {}
    for k, v in pp.items():
        base, _, idx = k.partition("[")
        if idx:
            vec.setdefault(base, {})[int(idx[:-1])] = v
    kw = {k: v for k, v in pp.items() if "[" not in k}
    kw.update({b: [d[i] for i in sorted(d)] for b, d in vec.items()})
    plant = CubeSatPlant(**kw)

    def est_kw(name):
        p = par[name]
        return {"reset": bool(p.get("reset", True)), "q0": [p[f"q0[{i}]"] for i in range(1, 5)]}

    u, s = par["usque"], par["usquesd"]
    cores = {
        "discretization": Discretization(**est_kw("discretization")),
        "extrapolation": Extrapolation(**est_kw("extrapolation")),
        "propagation": Propagation(**est_kw("propagation")),
        "usque": Usque(**est_kw("usque"), tuning=u["tuning"], regime=u["regime"]),
        "usquesd": Usquesd(**est_kw("usquesd"), tuning=s["tuning"], regime=s["regime"]),
    }
    sl = {n: slice(off, off + size) for n, (off, size, _, _) in OUTPUTS.items()}
    n = round(duration / h)
    rec = np.zeros((n + 1, 1 + 18 + 7 * 5))
    t0 = time.perf_counter()
    for k in range(n + 1):
        out = plant.out
        row = rec[k]
        row[0] = k * h
        row[1:5] = out[sl["q_true"]]
        row[5:8] = out[sl["omega_true"]]
        col = 19
        for c in cores.values():
            row[col:col + 4] = c.q_hat
            row[col + 4:col + 7] = c.omega_hat
            col += 7
        if k == n:
            break
        # the samples at t, copied before the plant advances (its output buffer is reused)
        g, m, b, qa, wa, tq = (out[sl[n]].copy() for n in ("omega_gyro", "b_magn", "b_ref", "q_adcs",
                                                              "omega_adcs", "torque"))
        cnt = plant.adcs_count
        plant.advance(h)
        for c in cores.values():
            c.step(h, g, m, b, qa, wa, cnt, tq)
    wall = time.perf_counter() - t0
    return rec, wall, list(cores)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=800.0)
    ap.add_argument("--no-study", action="store_true", help="skip the full default job")
    args = ap.parse_args(argv)

    from orchestrator import ssp_pack
    from orchestrator.build import FMU_DIR, build_all

    build_all(echo=lambda *_: None)
    ssp_pack.pack_all(FMU_DIR, echo=lambda *_: None)
    ssp = FMU_DIR / "dynamic.ssp"

    rec, wall_cosim = cosim(ssp, args.duration)
    n_steps = rec.timing["components"]["plant"]["steps"]
    # The plain loop in a fresh interpreter, right after: a second plant instance in a process
    # that already ran one was seen to corrupt its noise after t = 200 s.
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor

    with ProcessPoolExecutor(1, mp_context=mp.get_context("forkserver")) as pool:
        ref, wall_plain, names = pool.submit(plain_loop, rec.meta, args.duration).result()
    # The same regime with the estimators split over two processes (orchestrator.master,
    # ``workers=2``), in a fresh interpreter too; its recording must be the same bytes.
    with ProcessPoolExecutor(1, mp_context=mp.get_context("forkserver")) as pool:
        par_timing, par_wall_setup, par_digest = pool.submit(cosim_digest, ssp, args.duration, 2).result()
    import hashlib

    par_same = par_digest == hashlib.sha256(np.ascontiguousarray(rec.rows).tobytes()).hexdigest()
    diff = np.zeros(len(ref), dtype=bool)
    for j, e in enumerate(names):
        diff |= np.any(ref[:, 19 + 7 * j:19 + 7 * j + 4] != rec.block(f"{e}.q_hat", 4), axis=1)
    same = not diff.any()
    # (the plant core's noise stream after its first block refill, at t = 200 s, depends on how it
    # is stepped, so a difference from then on is not the master's)
    identical_until_s = float(rec.col("time")[np.argmax(diff)]) if diff.any() else args.duration
    n_fmus = len(rec.timing["components"])
    overhead_us = (rec.timing["wall_s"] - wall_plain) / (n_steps * n_fmus) * 1e6
    per_comp = {k: {"do_step_us": round(v["do_step_us"], 2), "get_set_us": round(v["get_set_us"], 2)}
                for k, v in rec.timing["components"].items()}
    calls_us = sum(v["do_step_us"] + v["get_set_us"] for v in rec.timing["components"].values())
    loop_us = rec.timing["wall_s"] / n_steps * 1e6
    result = {
        "machine": {"cpus": os.cpu_count(), "python": platform.python_version(), "platform": platform.platform()},
        "regime": "dynamic", "simulated_s": args.duration, "steps": n_steps, "fmus": n_fmus,
        "cosim_wall_s": round(rec.timing["wall_s"], 3),
        "cosim_wall_with_setup_s": round(wall_cosim, 3),
        "real_time_factor": round(args.duration / rec.timing["wall_s"], 1),
        "two_process_wall_s": round(par_timing["wall_s"], 3),
        "two_process_real_time_factor": round(args.duration / par_timing["wall_s"], 1),
        "two_process_partition": par_timing.get("partition"),
        "two_process_recording_identical": bool(par_same),
        "plain_loop_wall_s": round(wall_plain, 3),
        "plain_loop_real_time_factor": round(args.duration / wall_plain, 1),
        "plain_loop_outputs_identical": bool(same),
        "plain_loop_outputs_identical_until_s": identical_until_s,
        "fmi_overhead_us_per_fmu_step": round(overhead_us, 2),
        "master_own_us_per_step": round(loop_us - calls_us, 2),
        "master_own_us_per_fmu_step": round((loop_us - calls_us) / n_fmus, 2),
        "per_component_us": per_comp,
        "targets": {"real_time_factor_min": 50, "fmi_overhead_us_max": 15, "full_job_s_max": 60},
    }
    print(f"one {args.duration:g} s regime, 6 FMUs: {rec.timing['wall_s']:.2f} s wall "
          f"(+{wall_cosim - rec.timing['wall_s']:.2f} s load/init), real-time factor {result['real_time_factor']}")
    print(f"the same regime in two processes {par_timing.get('partition')}: {par_timing['wall_s']:.2f} s, "
          f"real-time factor {result['two_process_real_time_factor']}, recording identical: {par_same}")
    print(f"plain loop over the same cores: {wall_plain:.2f} s (RTF {result['plain_loop_real_time_factor']}), "
          f"estimator outputs identical to the co-simulation: {same} (until t = {identical_until_s:g} s)")
    print(f"FMI overhead: {overhead_us:.1f} µs per FMU and step "
          f"(of which the master's own loop: {result['master_own_us_per_fmu_step']:.1f} µs)")
    for k, v in per_comp.items():
        print(f"  {k:<15} doStep {v['do_step_us']:7.1f} µs   get/set {v['get_set_us']:6.1f} µs")
    if not args.no_study:
        t0 = time.perf_counter()
        out = ROOT / "benchmarks" / "results" / "study_run"
        subprocess.run([sys.executable, "-m", "orchestrator.cli", "study", "--no-build", "--out", str(out)],
                       cwd=ROOT, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        result["full_default_job_wall_s"] = round(time.perf_counter() - t0, 1)
        print(f"full default job (lctsim study): {result['full_default_job_wall_s']} s")
    dest = ROOT / "benchmarks" / "results" / "bench_cosim.json"
    dest.parent.mkdir(parents=True, exist_ok=True)
    dest.write_text(json.dumps(result, indent=1) + "\n")
    print(f"wrote {dest.relative_to(ROOT)}")
    return 0


if __name__ == "__main__":
    code = main()
    # Leave without C destructors: pythonfmu's exit-time teardown can abort a Python host after
    # the work is done (pythonfmu, github.com/NTNU-IHB/PythonFMU/issues/213 and /228; see tests/conftest.py).
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(code if isinstance(code, int) else 0)
