"""The paper's study: one co-simulation per regime over the study system, in parallel processes.

The default study is two 800 s runs, ``study_dynamic`` and ``study_nominal``, each over the study
system of ``orchestrator.ssp_gen.study_components`` (``fmus/study_<regime>.ssp``): one plant and
every estimator instance the paper's tables need (with ``parts`` > 1 in :func:`plan`, a regime's
instances are dealt to that many runs instead, see :func:`_split_views`). Each run's rows are
streamed into ``runs/<run>.parquet`` (:mod:`orchestrator.results`), which is then read as several
*views*, each the columns of one set of components under the estimators' own names (its
``runs/<view>.json`` lists them), evaluated exactly as a separate run of the standard system would be:

- ``dynamic``, ``nominal``: the five estimators fed with the truth (Table 4, Figures 7, 8, 11, 12);
- ``dynamic_determined``, ``nominal_determined``: the ``<estimator>_determined`` instances fed with
  the ADCS's own determined attitude and rate (``q_det``, ``omega_det``); the filters take the ADCS
  knowledge error as their attitude uncertainty at a reset (``sigma_reset_att``): its own Table 4;
- ``dynamic_consistent``, ``nominal_consistent``: ``usque_consistent``, ``usquesd_consistent``
  (``tuning`` = 1, matched to the simulated sensors, ``docs/notes.md``) beside discretization
  and propagation;
- ``convergence_dynamic``, ``convergence_nominal``: ``usque_noreset``, ``usquesd_noreset``
  (``reset`` = false): Table 3, Figures 9, 10.

Why one run can replace eight: the plant's random numbers and its control do not depend on
``adcs_knowledge`` (the ADCS always controls with its own determined attitude; the switch only
chooses what ``q_adcs``/``omega_adcs`` carry), and the FMUs are deterministic and independent of
each other, so every view holds the numbers of the separate run it stands for (``separate=True``
in :func:`plan`, ``lctsim study --separate``, runs those eight runs, for comparison).

Options: ``tuning="consistent"`` gives every filter ``tuning`` = 1 (the ``_consistent`` instances
are then left out: they would repeat the main view); ``knowledge="determined"`` sets the plant's
``adcs_knowledge`` = 1, so the truth-fed instances receive the determined attitude, gives every
filter ``sigma_reset_att``, and leaves out the ``_determined`` instances (the main view is then
named ``<regime>_determined``, as in the separate runs). ``estimators`` keeps only their instances.

Each run is one process task (FMUs run in the host interpreter, so threads would not help);
the parent shows one progress bar over the simulated seconds of all runs, then writes the
report (``orchestrator.report``). Wall times per step are measured per component inside a run;
each view reports those of its own components.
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
ADCS_KNOWLEDGE_ERROR_RAD = ssp_gen.ADCS_KNOWLEDGE_ERROR_RAD
assert math.isclose(ADCS_KNOWLEDGE_ERROR_RAD, math.radians(0.1))


@dataclass
class View:
    """A result read from a run: the components ``components`` (run name -> estimator name)."""

    name: str
    kind: str = "table4"   # or "convergence"
    components: dict = field(default_factory=dict)
    figures: list[str] = field(default_factory=list)
    feeds: dict = field(default_factory=dict)
    """Plant columns read from other plant outputs (``q_adcs`` -> ``q_det``): what the view's
    components received, as the plant of a separate run would have recorded it."""


@dataclass
class Task:
    name: str
    ssp: str
    scenario: str
    regime: str
    knowledge: str
    components: list[str] | None
    overrides: dict = field(default_factory=dict)
    stop_time_s: float = 800.0
    periods_s: dict = field(default_factory=dict)
    figures: list[str] = field(default_factory=list)
    kind: str = "table4"   # or "convergence", or "study" (then ``views``)
    views: list[dict] = field(default_factory=list)
    workers: int = 1
    """Processes stepping this run's components (``orchestrator.master.RunConfig.workers``)."""
    outputs: list | None = None
    """Columns recorded (``orchestrator.master.RunConfig.outputs``; None: every output)."""

    start_time_s: float | None = None
    """Default: the system's default experiment start time."""

    def result_views(self, names=None) -> list[View]:
        """What the run yields: its views, or the run itself under its own name (its estimators:
        the components other than the plant, of ``names`` when the task does not list them)."""
        if self.views:
            return [View(**v) for v in self.views]
        comps = self.components if self.components is not None else list(names or [])
        return [View(self.name, self.kind, {c: c for c in comps if c != "plant"}, list(self.figures))]


_CONVERGENCE_COLUMNS = {"usque": ("dp_norm", "sigma_att", "sigma_bias"),
                        "usquesd": ("dp_norm", "sigma_att", "sigma_omega")}


def study_outputs(estimators: dict[str, str], convergence: list[str]) -> list[str]:
    """The columns a study's results use: the true attitude and rate, every estimate, and the
    convergence instances' diagnostics (``estimators``: component -> estimator; ``convergence``:
    the components without reset). Every other output (the sensor samples, the filters' rates
    and biases, ...) is left out of the study's files: recorded at the full rate they would
    double the study's disk; ``all_outputs`` in :func:`plan` keeps them."""
    out = [f"plant.q_true[{i}]" for i in range(1, 5)] + [f"plant.omega_true[{i}]" for i in range(1, 4)]
    for c in estimators:
        out += [f"{c}.q_hat[{i}]" for i in range(1, 5)]
    for c in convergence:
        out += [f"{c}.{v}" for v in _CONVERGENCE_COLUMNS.get(estimators[c], ())]
    return out


def _figures(regime: str) -> list[str]:
    return [f"fig{7 if regime == 'dynamic' else 8}", f"fig{12 if regime == 'dynamic' else 11}"]


def plan(ssp_dir: Path, duration_s: float = 800.0, seed: int = ssp_gen.DEFAULT_SEED, tuning: str = "paper",
         knowledge: str = "truth", estimators=None, plant_step_s: float | None = None,
         regimes=("dynamic", "nominal"), convergence: bool = True, determined_table: bool = True,
         consistent_table: bool = True, separate: bool = False, parts: int = 1,
         all_outputs: bool = False) -> list[Task]:
    """The runs of a study: ``parts`` per regime over the study system (see the module
    docstring), or with ``separate`` one run of the standard system per result. The runs record
    :func:`study_outputs`, or with ``all_outputs`` every output."""
    if separate:
        return plan_separate(ssp_dir, duration_s, seed, tuning, knowledge, estimators, plant_step_s, regimes,
                             convergence, determined_table, consistent_table, all_outputs)
    estimators = list(estimators or ESTIMATORS)
    filters = [f for f in FILTERS if f in estimators]
    periods = {"plant": plant_step_s} if plant_step_s else {}
    with_determined = determined_table and knowledge == "truth"
    with_consistent = consistent_table and tuning == "paper" and bool(filters)
    with_convergence = convergence and bool(filters)
    tasks = []
    for regime in regimes:
        views = [View(regime if knowledge == "truth" else f"{regime}_{knowledge}", "table4",
                      {e: e for e in estimators}, _figures(regime))]
        if with_determined:
            views.append(View(f"{regime}_determined", "table4", {f"{e}_determined": e for e in estimators},
                              feeds=dict(ssp_gen.DETERMINED_FEEDS)))
        if with_consistent:
            # beside discretization (Eq. 27's reference) and propagation (what the filters must beat
            # inside an interval): the truth-fed instances, which the tuning does not touch
            comps = {e: e for e in ("discretization", "propagation") if e in estimators}
            views.append(View(f"{regime}_consistent", "table4", {**comps, **{f"{f}_consistent": f for f in filters}}))
        if with_convergence:
            views.append(View(f"convergence_{regime}", "convergence", {f"{f}_noreset": f for f in filters}))
        by_name = {c.name: c for c in ssp_gen.study_components()}
        bins = _split_views(views, parts)
        for k, part in enumerate(bins):
            used = {c for v in part for c in v.components}
            comps = ["plant"] + [c for c in ssp_gen.study_component_names() if c in used]
            overrides = _plant_overrides(seed, knowledge)
            for c in comps:
                comp = by_name[c]
                ov = {}
                if comp.is_filter and tuning != "paper" and comp.variant != "consistent":
                    ov["tuning"] = ssp_gen.TUNING_CODE[tuning]
                if comp.is_filter and knowledge == "determined" and comp.variant != "determined":
                    ov["sigma_reset_att"] = ADCS_KNOWLEDGE_ERROR_RAD
                if ov:
                    overrides[c] = ov
            name = f"study_{regime}" if len(bins) == 1 else f"study_{regime}_{k + 1}"
            outputs = None if all_outputs else study_outputs(
                {c: by_name[c].estimator for c in comps if c != "plant"},
                [c for c in comps if c != "plant" and by_name[c].variant == "noreset"])
            tasks.append(Task(name, str(Path(ssp_dir) / f"study_{regime}.ssp"), regime, regime, knowledge,
                              comps, overrides, duration_s, periods, [], "study", [asdict(v) for v in part],
                              outputs=outputs))
    return tasks


def _plant_overrides(seed: int, knowledge: str) -> dict:
    """The plant's values beyond what the scenario's parameter set binds (its seed is
    ``ssp_gen.DEFAULT_SEED`` and its ``adcs_knowledge`` the truth): only those that differ."""
    plant = {}
    if int(seed) != ssp_gen.DEFAULT_SEED:
        plant["seed"] = int(seed)
    if knowledge != "truth":
        plant["adcs_knowledge"] = ssp_gen.KNOWLEDGE_CODE[knowledge]
    return {"plant": plant} if plant else {}


def _split_views(views: list[View], parts: int) -> list[list[View]]:
    """Deal a regime's views to at most ``parts`` runs of the study system, balancing the number
    of estimator instances; views that share an instance stay in one run (the main view first).

    Each run simulates the plant again (deterministically: the same numbers). On a machine with
    more cores than regimes, more parts use them; on two cores one part per regime was as quick
    or quicker (measured on this project's 2-core machine), so the default is one."""
    if parts < 1:
        raise ValueError(f"parts must be at least 1, got {parts}")
    groups: list[list[View]] = []
    for v in views:
        for g in groups:
            if any(set(v.components) & set(w.components) for w in g):
                g.append(v)
                break
        else:
            groups.append([v])

    def size(vs):
        return len({c for w in vs for c in w.components})

    bins: list[list[View]] = [[] for _ in range(min(parts, len(groups)))]
    for g in sorted(groups, key=lambda g: (-size(g), views.index(g[0]))):
        min(bins, key=size).extend(g)
    bins.sort(key=lambda b: min(views.index(v) for v in b))
    for b in bins:
        b.sort(key=views.index)
    return bins


def plan_separate(ssp_dir: Path, duration_s: float = 800.0, seed: int = ssp_gen.DEFAULT_SEED,
                  tuning: str = "paper", knowledge: str = "truth", estimators=None,
                  plant_step_s: float | None = None, regimes=("dynamic", "nominal"), convergence: bool = True,
                  determined_table: bool = True, consistent_table: bool = True, all_outputs: bool = False
                  ) -> list[Task]:
    """The same results as :func:`plan`, each from its own run of the standard system (eight runs
    by default: the study before the study system; ``lctsim run`` uses one of them)."""
    estimators = list(estimators or ESTIMATORS)
    filters = [f for f in FILTERS if f in estimators]
    periods = {"plant": plant_step_s} if plant_step_s else {}
    tasks = []

    def overrides(kn: str, tun: str = tuning) -> dict:
        ov = _plant_overrides(seed, kn)
        every = {}
        if tun != "paper":
            every["tuning"] = ssp_gen.TUNING_CODE[tun]
        if kn == "determined":
            every["sigma_reset_att"] = ADCS_KNOWLEDGE_ERROR_RAD
        return {**ov, "*": every} if every else ov

    knowledges = [knowledge] + (["determined"] if determined_table and knowledge == "truth" else [])
    for kn in knowledges:
        for regime in regimes:
            name = regime if kn == knowledge and kn == "truth" else f"{regime}_{kn}"
            figs = _figures(regime) if kn == knowledge else []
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
    if not all_outputs:
        for t in tasks:
            est = {c: c for c in t.components if c != "plant"}
            t.outputs = study_outputs(est, list(est) if t.kind == "convergence" else [])
    return tasks


def _view_columns(columns: list[str], view: View, identity: bool) -> tuple[list[str], list[int]]:
    """The view's column names (its components under their estimator names) and their indices."""
    if identity:
        return list(columns), list(range(len(columns)))
    names, idx = [], []
    where = {c: j for j, c in enumerate(columns)}
    for j, c in enumerate(columns):
        comp, _, var = c.partition(".")
        base, bracket, index = var.partition("[")
        if comp == "plant" and base in view.feeds:
            names.append(c)
            idx.append(where[f"plant.{view.feeds[base]}{bracket}{index}"])
            continue
        if not var or comp == "plant":
            names.append(c)
        elif comp in view.components:
            names.append(f"{view.components[comp]}.{var}")
        else:
            continue
        idx.append(j)
    return names, idx


def _rename(d: dict, view: View) -> dict:
    return {view.components[k]: v for k, v in d.items() if k in view.components}


def run_task(task: dict, out_dir: str, window_s: float, progress_queue=None, csv_period_s: float | None = None
             ) -> dict[str, dict]:
    """Run one task in this process, streaming its rows into ``runs/<task>.parquet``; write the
    summary (``runs/<view>.json``, reading its columns from that file) and figures of each of its
    views; return their summaries by view name. ``csv_period_s``: also export each view's columns
    thinned to that period (``runs/<view>.csv``)."""
    from orchestrator import metrics, plots, results
    from orchestrator.master import RunConfig, SspError, run_to_file

    task = Task(**task)
    out = Path(out_dir)
    runs = out / "runs"
    last = [0.0]
    views = task.result_views()
    identity = not task.views

    def progress(t):
        if progress_queue is not None and t - last[0] >= 5.0:
            progress_queue.put((task.name, t - last[0]))
            last[0] = t

    cfg = RunConfig(Path(task.ssp), scenario=task.scenario, stop_time_s=task.stop_time_s,
                    start_time_s=task.start_time_s, components=task.components, overrides=task.overrides,
                    periods_s=task.periods_s,
                    progress=progress, workers=task.workers, outputs=task.outputs)
    data_path = runs / f"{task.name}.parquet"
    wall0 = time.perf_counter()
    try:
        plan, outcome = run_to_file(cfg, data_path)
    except (SspError, OSError) as err:
        summary = {"task": asdict(task), "status": "failed", "error": str(err)}
        return {v.name: dict(summary) for v in views}
    finally:
        if progress_queue is not None:
            progress_queue.put((task.name, task.stop_time_s - last[0]))
    if outcome.status != "ok":
        if outcome.status == "interrupted":
            t = outcome.last_time_s
            message = f"interrupted at t = {t:.6f} s" if t is not None else "interrupted before the first row"
        else:
            message = str(outcome.error)
        summary = {"task": asdict(task), "status": outcome.status, "error": message, "meta": plan.meta,
                   "rows": outcome.rows, "last_time_s": outcome.last_time_s, "data": {"file": data_path.name}}
        js = results.write_json(runs / f"{task.name}.json", summary)
        summary["files"] = {"data": str(data_path), "json": str(js),
                            "timing": str(results.write_json(runs / f"{task.name}.timing.json", outcome.timing))}
        return {v.name: dict(summary) for v in views}
    timing_run = outcome.timing
    out_results = {}
    if identity:
        views = task.result_views([c.name for c in plan.components])
    for view in views:
        columns, idx = _view_columns(plan.columns, view, identity)
        mapping = {name: plan.columns[j] for name, j in zip(columns, idx)}
        data_ref = {"file": data_path.name} if identity else {"file": data_path.name,
                                                             "columns": [[k, v] for k, v in mapping.items()]}
        data = results.RunData.open(data_path, None if identity else mapping)
        est = list(view.components.values())
        summary = {"task": asdict(task), "status": "ok", "rows": outcome.rows, "data": data_ref}
        if not identity:
            summary["view"] = asdict(view)
        meta = dict(plan.meta)
        if not identity:
            for key in ("parameter_sets", "parameters", "model_identifiers", "periods_s"):
                if key in meta:
                    meta[key] = {"plant": meta[key]["plant"], **_rename(meta[key], view)}
        summary["meta"] = meta
        # the paper's metrics, where the run has what they need (a user's system may not)
        est = [e for e in est if data.has(f"{e}.q_hat[4]")]
        if data.has("plant.q_true[4]") and est and plan.stop_time_s > window_s:
            if view.kind == "table4":
                summary["table4"] = metrics.table4(data, est, window_s)
            else:
                summary["table3"] = metrics.table3(data, [c for c in est if data.has(f"{c}.dp_norm")], window_s)
            summary["window_s"] = window_s
        timing = dict(timing_run)
        if not identity:
            timing["run"] = task.name
            timing["run_wall_per_step_us"] = metrics.wall_time_per_step(timing_run, [c.name for c in plan.components])
            timing["components"] = {"plant": timing["components"]["plant"],
                                    **_rename(timing["components"], view)}
        timing["wall_per_step_us"] = metrics.wall_time_per_step(timing, est)
        paths = {"data": data_path, "json": results.write_json(runs / f"{view.name}.json", summary),
                 "timing": results.write_json(runs / f"{view.name}.timing.json", timing)}
        # (the figures, file names and wall times go in the returned summary, not in the file:
        # the file is the same for the same seed)
        if csv_period_s:
            paths["csv"] = results.write_csv(data_path, runs / f"{view.name}.csv", csv_period_s,
                                             columns=list(mapping.values()), names=list(mapping))
        figs = {}
        for f in view.figures:
            num = int(f[3:])
            if num in (7, 8):
                figs[f] = str(plots.fig_plant(data, task.regime, out / "figures" / f"{f}.png", num))
            elif num in (11, 12):
                figs[f] = str(plots.fig_theta(data, task.regime, out / "figures" / f"{f}.png", num, est))
        summary["figures"] = figs
        summary["files"] = {k: str(v) for k, v in paths.items()}
        summary["timing"] = timing
        summary["task_wall_s"] = time.perf_counter() - wall0
        out_results[view.name] = summary
    return out_results


def run_study(tasks: list[Task], out_dir: Path, window_s: float = 200.0, jobs: int | None = None,
              show_progress: bool = True) -> dict[str, dict]:
    """Run every task (in ``jobs`` processes), then the figures that combine runs; return the
    summaries by result (view) name."""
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
    if method == "forkserver":
        # the workers' modules imported once, in the fork server (not one FMU among them: the FMUs
        # run in the stepping processes); every worker forked from it starts with them
        ctx.set_forkserver_preload(["__main__", "orchestrator.study", "orchestrator.master", "orchestrator.metrics",
                                    "orchestrator.results", "orchestrator.plots"])
    results: dict[str, dict] = {}
    total = sum(t.stop_time_s for t in tasks)
    with ctx.Manager() as manager:
        q = manager.Queue()
        bar = tqdm(total=round(total), unit="sim s", desc=f"{len(tasks)} runs", disable=not show_progress,
                   smoothing=0.1)
        with ProcessPoolExecutor(max_workers=jobs, mp_context=ctx, max_tasks_per_child=1) as pool:
            # longest first: the five-estimator runs, then the convergence runs
            order = sorted(tasks, key=lambda t: -len(t.components or ()))
            futs = {pool.submit(run_task, asdict(t), str(out_dir), window_s, q): t for t in order}
            pending = set(futs)
            while pending:
                done = {f for f in pending if f.done()}
                for f in done:
                    results.update(f.result())
                    pending.discard(f)
                try:
                    while True:
                        _, dt = q.get(timeout=0.2 if pending else 0.0)
                        bar.update(round(dt))
                except queue_mod.Empty:
                    pass
            for f in as_completed(futs):
                for name, r in f.result().items():
                    results.setdefault(name, r)
            _combined_figures(results, out_dir, pool)
        bar.close()
    return results


def _combined_figure(fig: str, json_paths: list[str | None], path: str) -> str:
    """One figure that combines runs (Figure 9: nominal and dynamic; Figure 10: nominal), in a worker."""
    from orchestrator import plots
    from orchestrator.results import RunData

    runs = [RunData.load(Path(p)) if p else None for p in json_paths]
    return str(getattr(plots, fig)(*runs, Path(path)))


def _combined_figures(results: dict, out_dir: Path, pool) -> None:
    """Figures 9 and 10, each in a worker of ``pool`` (side by side)."""
    def json_of(name):
        r = results.get(name)
        if not r or r.get("status") != "ok":
            return None
        return r["files"]["json"]

    nom, dyn = json_of("convergence_nominal"), json_of("convergence_dynamic")
    futs = {}
    if nom is not None or dyn is not None:
        futs["fig9"] = pool.submit(_combined_figure, "fig9", [nom, dyn], str(out_dir / "figures" / "fig9.png"))
    if nom is not None:
        futs["fig10"] = pool.submit(_combined_figure, "fig10", [nom], str(out_dir / "figures" / "fig10.png"))
    figs = {k: f.result() for k, f in futs.items()}
    for name in ("convergence_nominal", "convergence_dynamic"):
        if name in results:
            results[name].setdefault("figures", {}).update(figs)
