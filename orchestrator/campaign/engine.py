"""A campaign on Dask distributed: one task per co-simulation run, one table of results, resume.

Each task runs one co-simulation with the co-simulation core (``orchestrator.master.run_to_file``)
into a private folder of its worker, computes the paper's metrics on it (``orchestrator.metrics``)
and returns one row; the recording is deleted, or with ``record`` moved to ``<out>/runs/<key>.parquet``
(on a worker of another machine, that folder must be shared, or it stays on that machine).
The system file travels to the workers with a worker plugin (every worker, also one that joins
later, writes it once into its own folder), so a cluster on other machines needs only the
project installed, not the files.

The client writes each finished row at once into ``<out>/rows/<key>.json``; the table
``<out>/runs.parquet`` is assembled from those files, in the design's order. Running the same
campaign again skips the runs whose row says ``ok`` and runs again the missing and failed ones;
every run gets two attempts per campaign (a failure is retried once), and a run that fails twice
is recorded with its error while the campaign goes on. A worker lost mid-run (killed, crashed)
makes Dask run that task on another worker; the row is keyed by the run, so nothing is doubled.
"""

from __future__ import annotations

import json
import os
import shutil
import socket
import tempfile
import time
from pathlib import Path

from orchestrator.campaign import spec

PLUGIN = "lctsim-system"
ATTEMPTS = 2
MEASURED = ("wall_time_s", "worker", "attempts")
"""Columns that describe how a run went, not what it gave (they differ between identical campaigns)."""


def ship_system(data: bytes, suffix: str, digest: str):
    """A worker plugin carrying the system file (see :class:`ShipSystem`)."""
    from distributed import WorkerPlugin

    class ShipSystem(_Ship, WorkerPlugin):
        pass

    return ShipSystem(data, suffix, digest)


class _Ship:
    """Worker plugin: the system file's bytes, written once into each worker's folder."""

    name = PLUGIN

    def __init__(self, data: bytes, suffix: str, digest: str):
        self.data, self.suffix, self.digest = data, suffix, digest
        self.path = None

    def setup(self, worker):
        d = Path(worker.local_directory) / "lctsim"
        d.mkdir(parents=True, exist_ok=True)
        p = d / f"{self.digest}{self.suffix}"
        if not p.exists():
            tmp = p.with_suffix(".part")
            tmp.write_bytes(self.data)
            tmp.replace(p)
        self.path = str(p)
        self.data = b""  # the file is on disk now

    def teardown(self, worker):
        pass


def outputs_for(components: list[str]) -> list[str]:
    """The columns the campaign's metrics need (the study's choice, with ``dp_norm`` of every filter)."""
    from orchestrator import ssp_gen, study

    est = {c: c for c in components if c != "plant" and c in ssp_gen.ESTIMATORS}
    return study.study_outputs(est, [c for c in est if c in ssp_gen.FILTERS])


def system_components(system: Path, parameter_set: str | None, components) -> list[str]:
    """The components of the system (checked into a plan; no FMU is loaded)."""
    from orchestrator.cosim.ssp_loader import Workspace
    from orchestrator.master import RunConfig, plan_of

    with Workspace() as ws:
        plan = plan_of(RunConfig(system, scenario=parameter_set, components=components, stop_time_s=1.0), ws)
    return [c.name for c in plan.components]


NOT_RESET = ("without its 1 Hz reset an ADCS-update estimator has no measurement: discretization holds q0, "
             "extrapolation stays at q0, propagation integrates the gyro open loop from q0, so its error is "
             "set by q0 and the window, not by the estimator")
RESET_FILTER = ("Table 3 and Figure 9 describe runs without reset: with the 1 Hz reset the filter's attitude is "
                "replaced every second, so its convergence time and dp_norm say nothing of its convergence")


def metrics_of(data, window_s: float, keep=None, resets=None) -> dict:
    """Every metric of a recorded run, flat: ``<estimator>.<metric>`` and the mean body rate.

    ``resets``: component -> its ``reset`` start value (missing or None: reset, the systems' default).
    A meaningless figure is NaN (the report says why): every metric of an estimator other than
    the filters run without reset (:data:`NOT_RESET`), %θ when discretization is not reset, and
    the convergence time and RMSE of ``dp_norm`` of a filter run with reset (:data:`RESET_FILTER`).
    """
    import numpy as np

    from orchestrator import metrics

    resets = resets or {}
    on = {c: resets.get(c) is not False for c in data.components()}
    nan = float("nan")
    t = data.col("time")
    m = metrics.window_mask(t, window_s)
    w = data.block("plant.omega_true", 3)
    row = {"mean_body_rate_rad_s": float(np.linalg.norm(w[m], axis=1).mean())}
    est = [c for c in data.components() if c != "plant" and data.has(f"{c}.q_hat[4]")]
    filt = [e for e in est if data.has(f"{e}.dp_norm")]
    for e, r in metrics.table4(data, est, window_s).items():
        blank = e not in filt and not on[e]
        for k in ("rmse_theta_deg", "rmse_q_err_norm", "percent_theta", "max_theta_deg"):
            row[f"{e}.{k}"] = nan if blank or (k == "percent_theta" and not on.get("discretization", False)) else r[k]
    for f, r in metrics.table3(data, filt, window_s).items():
        row[f"{f}.rmse_dp_norm_deg"] = nan if on[f] else r["rmse_dp_norm_deg"]
        row[f"{f}.convergence_time_s"] = nan if on[f] else r["convergence_time_s"]
    if keep:
        row = {k: v for k, v in row.items() if k == "mean_body_rate_rad_s" or k.rpartition(".")[2] in keep}
    return row


def run_one(run: dict, job: dict) -> dict:
    """One Dask task: one co-simulation, its metrics as one row (runs on a worker)."""
    from orchestrator.master import RunConfig, SspError, run_to_file
    from orchestrator.results import RunData

    try:
        from distributed import get_worker

        w = get_worker()
        system = Path(w.plugins[PLUGIN].path)
        where = w.address
    except (ImportError, ValueError, KeyError):
        system, where = Path(job["system"]), "local"
    row = {"index": run["index"], "key": run["key"], **run["factors"], "status": "ok", "error": "",
           "worker": f"{socket.gethostname()} {where}"}
    t0 = time.perf_counter()
    tmp = Path(tempfile.mkdtemp(prefix="lctsim-run-"))
    try:
        cfg = RunConfig(system, scenario=run["parameter_set"], stop_time_s=job["duration_s"],
                        components=job["components"], overrides=run["overrides"], outputs=job["outputs"], workers=1)
        path = tmp / f"{run['key']}.parquet"
        try:
            _, outcome = run_to_file(cfg, path)
        except (SspError, OSError) as err:
            row.update(status="failed", error=str(err))
            return row
        if outcome.status != "ok":
            row.update(status="failed", error=str(outcome.error or outcome.status))
            return row
        data = RunData.open(path)
        resets = {c: spec.reset_of(run["overrides"], c) for c in data.components()}
        row.update(metrics_of(data, job["window_s"], job.get("metrics"), resets))
        if job.get("record"):
            dest = Path(job["out"]) / "runs"
            dest.mkdir(parents=True, exist_ok=True)
            shutil.move(str(path), dest / path.name)
        return row
    except Exception as err:   # a bad value, a metric on a broken run: recorded, the campaign goes on
        row.update(status="failed", error=f"{type(err).__name__}: {err}")
        return row
    finally:
        row["wall_time_s"] = time.perf_counter() - t0
        shutil.rmtree(tmp, ignore_errors=True)


def prepare(c: spec.Campaign) -> tuple[list[spec.Run], dict]:
    """The campaign's runs and the job description every task gets."""
    if not c.system.exists():
        raise spec.CampaignError(f"{c.path}: system {c.system} does not exist")
    ps = c.parameter_set.format(**spec.points(c)[0]) if c.parameter_set else None
    try:
        comps = system_components(c.system, ps, c.components)
    except (ValueError, OSError) as err:
        raise spec.CampaignError(f"{c.path}: system {c.system}: {err}") from None
    outputs = outputs_for(comps)
    digest = spec.file_hash(c.system)
    job = {"system": str(c.system), "system_sha256": digest, "duration_s": c.duration_s, "window_s": c.window_s,
           "components": c.components, "outputs": outputs, "metrics": c.metrics, "record": c.record,
           "out": str(c.out)}
    return spec.runs(c, digest, outputs), job


def read_rows(out: Path) -> dict[str, dict]:
    rows = {}
    for p in sorted((out / "rows").glob("*.json")):
        try:
            r = json.loads(p.read_text())
        except (OSError, json.JSONDecodeError):
            continue   # a row cut by a crash mid-write is run again
        rows[r["key"]] = r
    return rows


def _write_row(out: Path, row: dict) -> None:
    d = out / "rows"
    d.mkdir(parents=True, exist_ok=True)
    tmp = d / f".{row['key']}.tmp"
    tmp.write_text(json.dumps(row, sort_keys=True))
    tmp.replace(d / f"{row['key']}.json")


def write_table(out: Path, runs: list[spec.Run], factor_names: list[str]) -> Path:
    """``<out>/runs.parquet``: one row per run of the design (missing runs: status ``missing``)."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    have = read_rows(out)
    rows = []
    for r in runs:
        rows.append(have.get(r.key) or {"index": r.index, "key": r.key, **r.factors, "status": "missing"})
    metric_cols = sorted({k for row in rows for k in row} - set(factor_names) -
                         {"index", "key", "status", "error", *MEASURED})
    cols = ["index", "key", *factor_names, *metric_cols, "status", "error", *MEASURED]
    data = {k: [row.get(k) for row in rows] for k in cols}
    for k in metric_cols + ["wall_time_s"]:
        data[k] = pa.array([float("nan") if v is None else float(v) for v in data[k]], pa.float64())
    path = out / "runs.parquet"
    tmp = out / ".runs.parquet.tmp"
    pq.write_table(pa.table(data), tmp)
    tmp.replace(path)
    return path


def start_client(scheduler: str | None, workers: int | None):
    """A client of ``scheduler`` (``tcp://HOST:PORT``), or of a new LocalCluster on 127.0.0.1 with
    one single-threaded worker process per core (FMUs of one process share its interpreter)."""
    from distributed import Client, LocalCluster

    for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ.setdefault(var, "1")
    if scheduler:
        try:
            return Client(scheduler, timeout="20s"), None
        except OSError as err:
            raise spec.CampaignError(f"cannot reach the scheduler {scheduler}: {err}") from None
    cluster = LocalCluster(n_workers=workers or os.cpu_count() or 1, threads_per_worker=1, processes=True,
                           host="127.0.0.1", dashboard_address=None, silence_logs=40)
    return Client(cluster), cluster


def execute(c: spec.Campaign, client, show_progress: bool = True, echo=print) -> dict:
    """Run the campaign's missing and failed runs on ``client``; write the table; return counts."""
    from distributed import as_completed
    from tqdm import tqdm

    runs, job = prepare(c)
    c.out.mkdir(parents=True, exist_ok=True)
    (c.out / "campaign.toml").write_text(c.text)
    have = read_rows(c.out)
    todo = [r for r in runs if have.get(r.key, {}).get("status") != "ok"]
    echo(f"{len(runs)} runs in the design, {len(runs) - len(todo)} already done, {len(todo)} to run")
    client.register_plugin(ship_system(c.system.read_bytes(), c.system.suffix, job["system_sha256"]), name=PLUGIN)
    from dataclasses import asdict

    attempts = {r.key: 0 for r in todo}
    by_key = {r.key: r for r in todo}
    failed = done = 0
    bar = tqdm(total=len(todo), unit="run", disable=not show_progress, smoothing=0.1, desc=c.path.stem)

    def submit(r):
        attempts[r.key] += 1
        return client.submit(run_one, asdict(r), job, key=f"run-{r.key}-{attempts[r.key]}", pure=False)

    futures = as_completed([submit(r) for r in todo])
    try:
        for fut in futures:
            try:
                row = fut.result()
            except Exception as err:   # the task itself died (e.g. on every worker that tried it)
                key = fut.key.split("-")[1]
                r = by_key[key]
                row = {"index": r.index, "key": key, **r.factors, "status": "failed",
                       "error": f"{type(err).__name__}: {err}", "worker": "", "wall_time_s": float("nan")}
            key = row["key"]
            if row["status"] != "ok" and attempts[key] < ATTEMPTS:
                futures.add(submit(by_key[key]))
                continue
            row["attempts"] = attempts[key]
            _write_row(c.out, row)
            done += row["status"] == "ok"
            failed += row["status"] != "ok"
            bar.update(1)
            bar.set_postfix_str(f"done {done}, failed {failed}, remaining {len(todo) - done - failed}")
    finally:
        bar.close()
        table = write_table(c.out, runs, c.factor_names)
    return {"runs": len(runs), "skipped": len(runs) - len(todo), "executed": len(todo), "ok": done,
            "failed": failed, "table": table, "executed_keys": [r.key for r in todo]}
