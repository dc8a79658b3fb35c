"""The paper's study as a set of independent co-simulation runs, run in parallel processes.

Runs of the default study (800 s each, the paper's Table 2 tuning, ADCS sending the truth):

- ``dynamic``, ``nominal``: the plant and the five estimators with 1 Hz resets (Table 4,
  Figures 7, 8, 11, 12);
- ``convergence_dynamic``, ``convergence_nominal``: the plant and the two filters without reset
  (Table 3, Figures 9, 10);
- ``dynamic_determined``, ``nominal_determined``: as the first two with ``adcs_knowledge`` = 1,
  the ADCS sending its own determined attitude (its own Table 4); the filters then take the
  ADCS knowledge error as their attitude uncertainty at a reset (``sigma_reset_att``);
- ``dynamic_consistent``, ``nominal_consistent``: the filters with the ``consistent`` tuning
  (matched to the simulated sensors, ``shared/NOTES.md``) beside discretization and propagation.

Each run is one process task (FMUs run in the host interpreter, so threads would not help);
the parent shows one progress bar over the simulated seconds of all runs, then writes the
report (``orchestrator.report``).
"""

from __future__ import annotations

import math
import os
import queue as queue_mod
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import asdict, dataclass, field
from pathlib import Path

from orchestrator import ssp_gen

ESTIMATORS = list(ssp_gen.ESTIMATORS)
FILTERS = list(ssp_gen.FILTERS)
ADCS_KNOWLEDGE_ERROR_RAD = math.radians(0.1)
"""Attitude uncertainty the filters take at a reset to a *determined* ADCS attitude (the
paper's CubeSat platforms: about 0.1 deg of attitude knowledge)."""


@dataclass
class Task:
    name: str
    ssp: str
    scenario: str
    regime: str
    knowledge: str
    components: list[str]
    overrides: dict = field(default_factory=dict)
    stop_time_s: float = 800.0
    periods_s: dict = field(default_factory=dict)
    figures: list[str] = field(default_factory=list)
    kind: str = "table4"   # or "convergence"


def plan(ssp_dir: Path, duration_s: float = 800.0, seed: int = ssp_gen.DEFAULT_SEED, tuning: str = "paper",
         knowledge: str = "truth", estimators=None, plant_step_s: float | None = None,
         regimes=("dynamic", "nominal"), convergence: bool = True, determined_table: bool = True,
         consistent_table: bool = True) -> list[Task]:
    """The runs of a study (see the module docstring)."""
    estimators = list(estimators or ESTIMATORS)
    filters = [f for f in FILTERS if f in estimators]
    periods = {"plant": plant_step_s} if plant_step_s else {}
    tasks = []

    def overrides(kn: str, tun: str = tuning) -> dict:
        ov = {"plant": {"seed": int(seed), "adcs_knowledge": ssp_gen.KNOWLEDGE_CODE[kn]},
              "*": {"tuning": ssp_gen.TUNING_CODE[tun]}}
        if kn == "determined":
            ov["*"]["sigma_reset_att"] = ADCS_KNOWLEDGE_ERROR_RAD
        return ov

    knowledges = [knowledge] + (["determined"] if determined_table and knowledge == "truth" else [])
    for kn in knowledges:
        for regime in regimes:
            name = regime if kn == knowledge and kn == "truth" else f"{regime}_{kn}"
            figs = []
            if kn == knowledge:
                figs = [f"fig{7 if regime == 'dynamic' else 8}", f"fig{12 if regime == 'dynamic' else 11}"]
            tasks.append(Task(name, str(Path(ssp_dir) / f"{regime}.ssp"), regime, regime, kn,
                              ["plant", *estimators], overrides(kn), duration_s, periods, figs))
    if consistent_table and tuning == "paper" and filters:
        # the filters with the tuning matched to the simulated sensors, beside discretization
        # (Eq. 27's reference) and propagation (what the filters must beat inside an interval)
        comps = ["plant", *[e for e in ("discretization", "propagation") if e in estimators], *filters]
        for regime in regimes:
            tasks.append(Task(f"{regime}_consistent", str(Path(ssp_dir) / f"{regime}.ssp"), regime, regime,
                              knowledge, comps, overrides(knowledge, "consistent"), duration_s, periods))
    if convergence and filters:
        for regime in regimes:
            sc = f"convergence_{regime}"
            tasks.append(Task(sc, str(Path(ssp_dir) / f"{sc}.ssp"), sc, regime, knowledge, ["plant", *filters],
                              overrides(knowledge), duration_s, periods, [], "convergence"))
    return tasks


def run_task(task: dict, out_dir: str, window_s: float, progress_queue=None) -> dict:
    """Run one task in this process; write its files and figures; return its summary."""
    from orchestrator import metrics, plots, recorder
    from orchestrator.master import CosimError, RunConfig, run

    task = Task(**task)
    out = Path(out_dir)
    last = [0.0]

    def progress(t):
        if progress_queue is not None and t - last[0] >= 5.0:
            progress_queue.put((task.name, t - last[0]))
            last[0] = t

    cfg = RunConfig(Path(task.ssp), scenario=task.scenario, stop_time_s=task.stop_time_s,
                    components=task.components, overrides=task.overrides, periods_s=task.periods_s,
                    progress=progress)
    summary = {"task": asdict(task), "status": "ok"}
    wall0 = time.perf_counter()
    try:
        rec = run(cfg)
    except (CosimError, ValueError, OSError) as err:
        rec = getattr(err, "recording", None)
        summary.update(status="failed", error=f"{type(err).__name__}: {err}" if not isinstance(err, CosimError)
                       else str(err))
        if rec is not None:
            summary["meta"] = rec.meta
            recorder.write_run(out / "runs", task.name, rec.columns, rec.rows, summary, rec.timing,
                               rec.meta.get("record_period_s"))
        return summary
    finally:
        if progress_queue is not None:
            progress_queue.put((task.name, task.stop_time_s - last[0]))
    data = recorder.RunData(rec.columns, rec.rows)
    est = [c for c in task.components if c != "plant"]
    summary["meta"] = rec.meta
    if task.kind == "table4":
        summary["table4"] = metrics.table4(data, est, window_s)
    else:
        summary["table3"] = metrics.table3(data, [c for c in est if data.has(f"{c}.dp_norm")], window_s)
    summary["window_s"] = window_s
    timing = dict(rec.timing)
    timing["wall_per_step_us"] = metrics.wall_time_per_step(rec.timing, task.components)
    paths = recorder.write_run(out / "runs", task.name, rec.columns, rec.rows, summary, timing,
                               rec.meta.get("record_period_s"))
    figs = {}
    for f in task.figures:
        num = int(f[3:])
        if num in (7, 8):
            figs[f] = str(plots.fig_plant(data, task.regime, out / "figures" / f"{f}.png", num))
        elif num in (11, 12):
            figs[f] = str(plots.fig_theta(data, task.regime, out / "figures" / f"{f}.png", num, est))
    summary["figures"] = figs
    summary["files"] = {k: str(v) for k, v in paths.items()}
    summary["timing"] = timing
    summary["task_wall_s"] = time.perf_counter() - wall0
    return summary


def run_study(tasks: list[Task], out_dir: Path, window_s: float = 200.0, jobs: int | None = None,
              show_progress: bool = True) -> dict[str, dict]:
    """Run every task (in ``jobs`` processes), then the figures that combine runs."""
    import multiprocessing as mp

    from tqdm import tqdm

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    jobs = jobs or min(len(tasks), os.cpu_count() or 1, 2)
    # One fresh process per run: pythonfmu FMUs loaded into one interpreter share their modules'
    # state, so runs are isolated from each other (an early CubeSatPlant build corrupted a second
    # instance's gyro samples after t = 200 s this way). forkserver children start from a clean
    # interpreter, quicker than spawn.
    method = "forkserver" if "forkserver" in mp.get_all_start_methods() else "spawn"
    ctx = mp.get_context(method)
    for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ.setdefault(var, "1")  # one BLAS thread per worker process
    results: dict[str, dict] = {}
    total = sum(t.stop_time_s for t in tasks)
    with ctx.Manager() as manager:
        q = manager.Queue()
        bar = tqdm(total=round(total), unit="sim s", desc=f"{len(tasks)} runs", disable=not show_progress,
                   smoothing=0.1)
        with ProcessPoolExecutor(max_workers=jobs, mp_context=ctx, max_tasks_per_child=1) as pool:
            # longest first: the five-estimator runs, then the convergence runs
            order = sorted(tasks, key=lambda t: -len(t.components))
            futs = {pool.submit(run_task, asdict(t), str(out_dir), window_s, q): t for t in order}
            pending = set(futs)
            while pending:
                done = {f for f in pending if f.done()}
                for f in done:
                    t = futs[f]
                    results[t.name] = f.result()
                    pending.discard(f)
                try:
                    while True:
                        _, dt = q.get(timeout=0.2 if pending else 0.0)
                        bar.update(round(dt))
                except queue_mod.Empty:
                    pass
            for f in as_completed(futs):
                results.setdefault(futs[f].name, f.result())
        bar.close()
    _combined_figures(results, out_dir)
    return results


def _combined_figures(results: dict, out_dir: Path) -> None:
    from orchestrator import plots, recorder

    def load(name):
        r = results.get(name)
        if not r or r.get("status") != "ok":
            return None
        return recorder.RunData.load(Path(r["files"]["npz"]))

    nom, dyn = load("convergence_nominal"), load("convergence_dynamic")
    figs = {}
    if nom is not None or dyn is not None:
        figs["fig9"] = str(plots.fig9(nom, dyn, out_dir / "figures" / "fig9.png"))
    if nom is not None:
        figs["fig10"] = str(plots.fig10(nom, out_dir / "figures" / "fig10.png"))
    for name in ("convergence_nominal", "convergence_dynamic"):
        if name in results:
            results[name].setdefault("figures", {}).update(figs)
