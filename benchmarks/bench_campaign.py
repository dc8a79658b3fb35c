"""Benchmark of a campaign on Dask: prints its figures and writes
``benchmarks/results/bench_campaign.json``.

The same 16 runs (seeds 1..16 of the dynamic regime, 100 s, the plant and the five estimators)
on a LocalCluster of 1 worker and then of 2 workers (one thread each), in one go:

- speed-up = wall time on 1 worker / wall time on 2 workers (target >= 1.8 on 2 cores);
- scheduling overhead per run = (wall time x workers - sum of the runs' own wall times) / runs:
  what the campaign adds around the co-simulations (Dask, the table, cluster start excluded);
- peak memory per worker: the maximum resident set of each worker process and, separately, of
  the stepping processes it started (``getrusage`` of the worker and of its children).

Usage: ``python benchmarks/bench_campaign.py [--runs 16] [--duration 100]``.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import shutil
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def _peak_rss_mb():
    import resource

    return {"worker_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
            "children_mb": resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024}


def one(system: Path, workers: int, runs: int, duration: float, tmp: Path) -> dict:
    import pandas as pd

    from orchestrator.campaign import engine, spec

    f = tmp / f"w{workers}.toml"
    f.write_text(f'system = "{system}"\nparameter_set = "dynamic"\nduration_s = {duration}\nwindow_s = {duration / 4}\n'
                 f'seeds = {runs}\noutput = "{tmp / f"out{workers}"}"\n')
    c = spec.load(f)
    client, cluster = engine.start_client(None, workers)
    try:
        client.wait_for_workers(workers)
        load_start = os.getloadavg()[0]
        t0 = time.perf_counter()
        res = engine.execute(c, client, show_progress=False, echo=lambda *_: None)
        wall = time.perf_counter() - t0
        mem = client.run(_peak_rss_mb)
    finally:
        client.close()
        cluster.close()
    t = pd.read_parquet(res["table"])
    assert res["ok"] == runs, res
    return {"workers": workers, "wall_s": wall, "runs": runs, "sum_run_wall_s": float(t["wall_time_s"].sum()),
            "load_average_1min_start_end": [load_start, os.getloadavg()[0]],
            "overhead_per_run_s": (wall * workers - float(t["wall_time_s"].sum())) / runs,
            "peak_memory_per_worker": mem, "table": t.drop(columns=["wall_time_s", "worker", "attempts"])}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=16)
    ap.add_argument("--duration", type=float, default=100.0)
    args = ap.parse_args(argv)
    from orchestrator import ssp_pack
    from orchestrator.build import FMU_DIR, build_all

    build_all(echo=lambda *_: None)
    ssp_pack.pack_all(FMU_DIR, echo=lambda *_: None)
    tmp = Path(tempfile.mkdtemp(prefix="bench-campaign-"))
    try:
        r1 = one(FMU_DIR / "dynamic.ssp", 1, args.runs, args.duration, tmp)
        r2 = one(FMU_DIR / "dynamic.ssp", 2, args.runs, args.duration, tmp)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    import pandas as pd

    pd.testing.assert_frame_equal(r1.pop("table"), r2.pop("table"))   # same numbers on 1 and 2 workers
    speedup = r1["wall_s"] / r2["wall_s"]
    out = {"runs": args.runs, "duration_s": args.duration, "cpu_count": os.cpu_count(),
           "machine": platform.platform(), "load_average_at_end": os.getloadavg(),
           "one_worker": r1, "two_workers": r2, "speedup": speedup}
    for r in (r1, r2):
        mem = r["peak_memory_per_worker"]
        print(f"{r['workers']} worker(s): {r['runs']} runs of {args.duration:g} s in {r['wall_s']:.1f} s; "
              f"scheduling overhead {r['overhead_per_run_s'] * 1e3:.0f} ms per run; load average (1 min) "
              f"{r['load_average_1min_start_end'][0]:.1f} at the start, {r['load_average_1min_start_end'][1]:.1f} "
              f"at the end; peak memory per worker " +
              ", ".join(f"{m['worker_mb']:.0f} MB (its stepping processes {m['children_mb']:.0f} MB)"
                        for m in mem.values()))
    print(f"speed-up 2 workers / 1 worker: {speedup:.2f} (target >= 1.8); load average at the end "
          f"{os.getloadavg()[0]:.1f} on {os.cpu_count()} cores; same table on 1 and 2 workers")
    dest = ROOT / "benchmarks" / "results"
    dest.mkdir(parents=True, exist_ok=True)
    (dest / "bench_campaign.json").write_text(json.dumps(out, indent=2, default=str))
    print(f"written {dest / 'bench_campaign.json'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
