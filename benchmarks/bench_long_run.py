"""Benchmark of a long run: memory flat in the run's length, results readable afterwards.

Runs the standard system (``fmus/dynamic.ssp``, plant and five estimators, the default two
stepping processes) for 4 h of simulated time (``--hours``), streaming the rows to a results
file, and samples the resident memory (RSS) of the supervisor and of each stepping process every
15 simulated minutes. Prints the RSS at 1 h and at the end (it must stay within 10 %), the disk
per simulated second, and reads the file back (row count, time axis, an estimator's error);
writes ``benchmarks/results/bench_long_run.json``. About 3 minutes on this project's machine:
run it by hand, not in CI.

Usage: ``python benchmarks/bench_long_run.py [--hours 4] [--workers 2]``.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def rss_mib(pid: int) -> float:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024
    return 0.0


def children(pid: int) -> list[int]:
    kids = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            if int(stat.read_text().rsplit(")", 1)[1].split()[1]) == pid:
                kids.append(int(stat.parent.name))
        except (OSError, ValueError, IndexError):
            pass
    return kids


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--hours", type=float, default=4.0)
    ap.add_argument("--workers", type=int, default=2)
    args = ap.parse_args(argv)

    from orchestrator import metrics, ssp_pack
    from orchestrator.build import FMU_DIR, build_all
    from orchestrator.master import RunConfig, run_to_file
    from orchestrator.results import RunData

    build_all(echo=lambda *_: None)
    ssp_pack.pack_all(FMU_DIR, echo=lambda *_: None)
    stop = args.hours * 3600.0
    samples = []

    def sample(t):
        # (progress comes about once per simulated second: the last call is within 2 s of the end)
        if not samples or t >= samples[-1]["t_s"] + 900.0 or t >= stop - 2.0 > samples[-1]["t_s"]:
            kids = children(os.getpid())
            samples.append({"t_s": t, "wall_s": time.perf_counter() - t0, "supervisor_mib": rss_mib(os.getpid()),
                            "stepping_mib": [rss_mib(k) for k in kids]})

    out = Path(tempfile.mkdtemp(prefix="bench_long_run_"))
    try:
        t0 = time.perf_counter()
        plan, outcome = run_to_file(RunConfig(FMU_DIR / "dynamic.ssp", stop_time_s=stop, workers=args.workers,
                                              progress=sample), out / "long.parquet")
        wall = time.perf_counter() - t0
        assert outcome.status == "ok", outcome.error
        size = (out / "long.parquet").stat().st_size
        t_read = time.perf_counter()
        d = RunData.load(out / "long.parquet")
        t_col = d.col("time")
        err = metrics.estimator_errors(d, "usque", 200.0)
        read_s = time.perf_counter() - t_read
    finally:
        shutil.rmtree(out, ignore_errors=True)

    def total(s):
        return s["supervisor_mib"] + sum(s["stepping_mib"])

    at_1h = min(samples, key=lambda s: abs(s["t_s"] - 3600.0))
    last = samples[-1]
    growth = total(last) / total(at_1h) - 1.0
    result = {
        "simulated_s": stop, "workers": args.workers, "rows": len(t_col), "wall_s": round(wall, 1),
        "real_time_factor": round(outcome.timing["real_time_factor"], 1),
        "rss_at_1h_mib": {"supervisor": round(at_1h["supervisor_mib"], 1),
                          "stepping": [round(x, 1) for x in at_1h["stepping_mib"]], "total": round(total(at_1h), 1),
                          "t_s": at_1h["t_s"]},
        "rss_at_end_mib": {"supervisor": round(last["supervisor_mib"], 1),
                           "stepping": [round(x, 1) for x in last["stepping_mib"]], "total": round(total(last), 1),
                           "t_s": last["t_s"]},
        "rss_growth_1h_to_end": round(growth, 4),
        "rss_flat_within_10_percent": bool(abs(growth) <= 0.10),
        "file_bytes": size, "bytes_per_simulated_s": round(size / stop, 1),
        "read_back": {"rows": len(t_col), "last_time_s": float(t_col[-1]),
                      "time_axis_ok": bool(np.allclose(np.diff(t_col), 0.005)), "seconds": round(read_s, 2),
                      "usque_rmse_theta_deg": err["rmse_theta_deg"]},
        "samples": samples,
    }
    print(f"{args.hours:g} h simulated in {wall:.0f} s (real-time factor {result['real_time_factor']}), "
          f"{args.workers} stepping processes")
    print(f"RSS at t = {at_1h['t_s']:.0f} s: {total(at_1h):.1f} MiB (supervisor {at_1h['supervisor_mib']:.1f}, "
          f"stepping {', '.join(f'{x:.1f}' for x in at_1h['stepping_mib'])})")
    print(f"RSS at t = {last['t_s']:.0f} s: {total(last):.1f} MiB (supervisor {last['supervisor_mib']:.1f}, "
          f"stepping {', '.join(f'{x:.1f}' for x in last['stepping_mib'])}); change {100 * growth:+.1f} %")
    print(f"results: {size / 1e6:.1f} MB, {size / stop / 1e3:.1f} kB per simulated second; read back: "
          f"{len(t_col)} rows to t = {t_col[-1]:.0f} s in {read_s:.1f} s, USQUE RMSE theta "
          f"{err['rmse_theta_deg']:.4g} deg")
    dest = ROOT / "benchmarks" / "results" / "bench_long_run.json"
    dest.parent.mkdir(parents=True, exist_ok=True)
    dest.write_text(json.dumps(result, indent=1) + "\n")
    print(f"wrote {dest.relative_to(ROOT)}")
    return 0 if result["rss_flat_within_10_percent"] else 1


if __name__ == "__main__":
    code = main()
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(code)
