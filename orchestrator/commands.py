"""``lctsim run`` (one co-simulation) and ``lctsim study`` (the paper's study), for ``orchestrator.cli``."""

from __future__ import annotations

import argparse
import math
import os
import sys
import time
from dataclasses import asdict
from pathlib import Path

from orchestrator import ssp_gen

ROOT = ssp_gen.ROOT


def _finite(kind: str):
    """An argparse type: a finite float (``positive``: > 0, else >= 0)."""
    def parse(text):
        try:
            x = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
        if not math.isfinite(x) or (kind == "positive" and x <= 0) or (kind == "nonnegative" and x < 0):
            raise argparse.ArgumentTypeError(f"{text!r} is not a {kind} finite number")
        return x
    return parse


def _common(p, default_out, duration_default=800.0):
    p.add_argument("--duration", type=_finite("positive"), default=duration_default,
                   help="simulated time per run, s" + (f" (default {duration_default:g})" if duration_default else
                                                       " (default: the system's default experiment)"))
    p.add_argument("--estimators", nargs="+", choices=ssp_gen.ESTIMATORS, default=None,
                   help="estimators to run (default all five)")
    p.add_argument("--seed", type=int, default=None,
                   help=f"the plant's random seed (default {ssp_gen.DEFAULT_SEED})")
    p.add_argument("--tuning", choices=list(ssp_gen.TUNING_CODE), default=None,
                   help="filter tuning: the paper's Table 2 (default) or one consistent with the simulated sensors")
    p.add_argument("--adcs-knowledge", choices=list(ssp_gen.KNOWLEDGE_CODE), default=None,
                   help="what the ADCS sends: the true state at 1 Hz (paper, default) or its determined one")
    p.add_argument("--plant-step", type=_finite("positive"), default=None, metavar="S",
                   help="plant communication step, s (default: the .ssd's, 0.005)")
    p.add_argument("--window", type=_finite("nonnegative"), default=None,
                   help="convergence window excluded from RMSEs, s (default 200, or less for short runs)")
    p.add_argument("--out", type=Path, default=ROOT / default_out, help=f"output folder (default {default_out}/)")
    p.add_argument("--no-build", action="store_true", help="use the FMUs in fmus/ as they are")
    p.add_argument("--native", action="store_true",
                   help="run the estimators' native C FMUs (fmus/native/, the *_native.ssp archives) instead of the "
                        "Python ones")


def _check_args(args, duration) -> float:
    """Refuse option values that cannot give a result, before anything runs; return the window."""
    if args.seed is not None and not -2 ** 31 <= args.seed < 2 ** 31:
        raise SystemExit(f"error: --seed {args.seed}: the plant's seed is a 32-bit FMI Integer "
                         f"(-2147483648 to 2147483647)")
    window = args.window
    if window is None:
        window = 200.0 if duration is None or duration > 400.0 else duration / 4
    if duration is not None and not window < duration:
        raise SystemExit(f"error: --window ({window:g} s) must lie in [0, --duration) = [0, {duration:g}) s: "
                         "the RMSEs are taken after it")
    return window


def _prepare(args) -> Path:
    """Build the FMUs (incremental) and pack the scenario archives; return their folder."""
    from orchestrator import ssp_pack
    from orchestrator.build import FMU_DIR, build_all

    if not args.no_build:
        build_all(echo=lambda *_: None)
    ssp_pack.pack_all(FMU_DIR, echo=lambda *_: None)
    return FMU_DIR


def _parse_sets(items) -> dict:
    """``--set component.variable=value`` (``*.variable``: every component that has it)."""
    overrides: dict = {}
    for item in items or []:
        target, eq, value = item.partition("=")
        comp, dot, var = target.partition(".")
        if not eq or not dot or not comp or not var:
            raise SystemExit(f"error: --set {item!r}: expected COMPONENT.VARIABLE=VALUE (e.g. plant.seed=3)")
        overrides.setdefault(comp, {})[var] = value
    return overrides


def configure_run(p):
    p.add_argument("system", nargs="?", type=Path, default=None,
                   help="an .ssp archive, or an .ssd with its FMUs beside it (default: the project's "
                        "fmus/<scenario>.ssp)")
    p.add_argument("--scenario", choices=list(ssp_gen.SCENARIO_ORDER), default=None,
                   help="the project's system with this parameter set (default dynamic)")
    p.add_argument("--parameter-set", default=None, metavar="NAME",
                   help="parameter set of SYSTEM to apply (default: each component's first binding)")
    p.add_argument("--set", action="append", default=[], metavar="COMPONENT.VARIABLE=VALUE",
                   help="a start value on top of the parameter set, checked against the FMU's model description "
                        "(repeatable; '*.variable' sets it in every component that has it)")
    p.add_argument("--start", type=_finite("any"), default=None, metavar="S",
                   help="start time, s (default: the system's default experiment)")
    p.add_argument("--output", nargs="+", default=None, metavar="COMPONENT.VARIABLE",
                   help="outputs to record besides the time (default every output)")
    p.add_argument("--csv-period", type=_finite("positive"), default=None, metavar="S",
                   help="also write the columns thinned to one row every S seconds as CSV")
    p.add_argument("--workers", type=int, default=None,
                   help="processes stepping the FMUs: the plant and the first estimators in one, the other "
                        "estimators in the rest; same results (default: 2 if the machine has 2 cores or more)")
    _common(p, "results/run", duration_default=None)


def run_run(args) -> int:
    from orchestrator import report, study

    duration = args.duration
    window = _check_args(args, duration)
    workers = args.workers if args.workers is not None else min(2, os.cpu_count() or 1)
    if workers < 1:
        raise SystemExit(f"error: --workers must be at least 1, got {workers}")
    overrides: dict = {}
    if args.seed is not None:
        overrides.setdefault("plant", {})["seed"] = args.seed
    if args.adcs_knowledge is not None:
        overrides.setdefault("plant", {})["adcs_knowledge"] = ssp_gen.KNOWLEDGE_CODE[args.adcs_knowledge]
        if args.adcs_knowledge == "determined":
            overrides.setdefault("*", {})["sigma_reset_att"] = ssp_gen.ADCS_KNOWLEDGE_ERROR_RAD
    if args.tuning is not None:
        overrides.setdefault("*", {})["tuning"] = ssp_gen.TUNING_CODE[args.tuning]
    for comp, values in _parse_sets(args.set).items():
        overrides.setdefault(comp, {}).update(values)
    if args.system is None:
        scenario = args.scenario or "dynamic"
        system = _prepare(args) / f"{scenario}.ssp"
        if args.native:
            from orchestrator.native import native_ssp

            system = native_ssp(system)
        parameter_set = args.parameter_set or scenario
        duration = duration or ssp_gen.STOP_TIME_S
        kind = "convergence" if scenario.startswith("convergence") else "table4"
    else:
        if args.scenario is not None:
            raise SystemExit("error: --scenario names one of the project's systems; with SYSTEM use --parameter-set")
        if args.native:
            raise SystemExit("error: --native picks the project's native archives (fmus/*_native.ssp); a SYSTEM "
                             "carries its own FMUs")
        system, parameter_set, kind = args.system, args.parameter_set, "table4"
    components = None
    if args.estimators is not None:
        components = ["plant", *args.estimators]
    periods = {"plant": args.plant_step} if args.plant_step else {}
    name = system.stem
    task = study.Task(name, str(system), parameter_set, "", "", components, overrides, duration, periods,
                      kind=kind, workers=workers, start_time_s=args.start, outputs=args.output)
    res = study.run_task(asdict(task), str(args.out), window, csv_period_s=args.csv_period)
    r = res[name]
    if r["status"] == "interrupted":
        print(r["error"], file=sys.stderr)
        print(f"the {r['rows']} rows recorded until then are in {r['files']['data']}", file=sys.stderr)
        return 130
    if r["status"] != "ok":
        print(f"error: {r['error']}", file=sys.stderr)
        if r.get("files"):
            print(f"partial results ({r['rows']} rows) in {r['files']['data']}", file=sys.stderr)
        return 1
    if "table4" in r:
        print(report.table4_text({"dynamic" if "nominal" not in name else "nominal": r}))
    for f, row in r.get("table3", {}).items():
        print(f"{f}: RMSE dp_norm {row['rmse_dp_norm_deg']:.4g} deg, true theta {row['rmse_theta_deg']:.4g} deg, "
              f"converged after {row['convergence_time_s']:.0f} s")
    rtf = r["timing"].get("real_time_factor") or float("inf")
    size = Path(r["files"]["data"]).stat().st_size
    print(f"{r['rows']} rows, real-time factor {rtf:.0f}, {size / 1e6:.1f} MB "
          f"({size / 1e3 / (r['rows'] * r['meta']['record_period_s']):.1f} kB per simulated second); "
          f"files in {args.out / 'runs'}")
    return 0


def configure_study(p):
    _common(p, "results")
    p.add_argument("--jobs", type=int, default=None, help="parallel processes (default: 2, or fewer cores)")
    p.add_argument("--no-determined", action="store_true", help="skip the adcs_knowledge=determined table")
    p.add_argument("--consistent", action="store_true",
                   help="also run the filters with the tuning consistent with the simulated sensors, beside the "
                        "paper's (their own table; about a third more work)")
    p.add_argument("--parts", type=int, default=1,
                   help="co-simulations per regime over the study system (default 1; more duplicate the plant "
                        "but keep fewer FMUs per process)")
    p.add_argument("--separate", action="store_true",
                   help="one run of the standard system per result (8 runs) instead of one run of the study "
                        "system per regime; the same numbers, slower")
    p.add_argument("--all-outputs", action="store_true",
                   help="record every output of every component (default: the columns the results use, see "
                        "orchestrator/study.py; every output at the full rate doubles the disk)")


def run_study(args) -> int:
    from orchestrator import report, study

    t0 = time.perf_counter()
    args.window = _check_args(args, args.duration)
    args.seed = ssp_gen.DEFAULT_SEED if args.seed is None else args.seed
    args.tuning = args.tuning or "paper"
    args.adcs_knowledge = args.adcs_knowledge or "truth"
    ssp_dir = _prepare(args)
    tasks = study.plan(ssp_dir, args.duration, args.seed, args.tuning, args.adcs_knowledge, args.estimators,
                       args.plant_step, determined_table=not args.no_determined,
                       consistent_table=args.consistent, separate=args.separate,
                       parts=args.parts, all_outputs=args.all_outputs)
    from orchestrator import native

    if args.native:
        native.use_native(tasks)
    results = study.run_study(tasks, args.out, args.window, jobs=args.jobs)
    if args.separate:
        system = ("`ssp/SystemStructure.ssd` (the plant and the five estimators), one run per result "
                  "(`fmus/<scenario>.ssp`)")
        runs = ", ".join(f"`{t.name}`" for t in tasks)
    else:
        system = (f"`ssp/{ssp_gen.STUDY_SSD}` (`fmus/study_<regime>.ssp`): one run per regime of the plant and "
                  "every estimator instance; each result below reads its own instances (see "
                  "`orchestrator/study.py`)")
        runs = "; ".join(f"`{t.name}` → " + ", ".join(f"`{v.name}`" for v in t.result_views()) for t in tasks)
    setup = {
        "system": system,
        "runs": runs,
        "duration": f"{args.duration:g} s per run, plant step "
                    f"{args.plant_step or ssp_gen.DEFAULT_PERIOD_S:g} s, estimators 0.005 s (200 Hz), ADCS 1 Hz",
        "tuning": f"`{args.tuning}` (estimator parameter `tuning` = {ssp_gen.TUNING_CODE[args.tuning]}; "
                  "`paper` = Table 2 as printed)",
        "ADCS knowledge": f"`{args.adcs_knowledge}` for the main tables (`truth`: the true attitude sampled at "
                          "1 Hz, the paper's set-up)",
        "seed": f"plant `seed` = {args.seed} in every run (all random numbers of the plant)",
        "evaluation window": f"{args.window:g} s (RMSEs over t ≥ {args.window:g} s for every algorithm)",
        "truth for the errors": "the plant's `q_true`",
        "scenarios": _scenarios_text(),
        "estimator implementation": native.implementation(tasks[0].ssp),
        "wall time of the study": f"{time.perf_counter() - t0:.1f} s",
    }
    path = report.write_report(args.out, results, setup)
    print(report.table4_text(results))
    if any(k.endswith("_determined") for k in results):
        print("\nwith adcs_knowledge = determined:")
        print(report.table4_text(results, "_determined"))
    failed = [n for n, r in results.items() if r["status"] != "ok"]
    for n in failed:
        print(f"error in run {n}: {results[n]['error']}", file=sys.stderr)
    print(f"\nreport: {path}  ({time.perf_counter() - t0:.1f} s)")
    return 1 if failed else 0


CONTROL_MODES = {1: "Eq. 4 wheel pointing", 2: "detumbling by B-dot plus the plant's wheel rate damping"}
"""The plant's ``control_mode`` values the scenarios use, as the set-up names them."""


def _scenarios_text() -> str:
    """The regimes as they ran: the values ``data/paper/scenarios.toml`` gives the SSP parameter sets."""
    from orchestrator import paper

    parts = []
    for regime in paper.REGIMES:
        sc = paper.scenario(regime)
        parts.append(f"`ssp/{regime}.ssv` (ω0 = {sc['omega0']} rad/s, q0 = {sc['q0']}, "
                     f"{CONTROL_MODES.get(sc['control_mode'], 'control_mode ' + str(sc['control_mode']))})")
    return ", ".join(parts) + "; convergence results with `reset = false`"


def _configure_campaign(p):
    from orchestrator.campaign import command

    command.configure(p)


def _run_campaign(args) -> int:
    from orchestrator.campaign import command

    return command.run(args)


COMMANDS = {
    "campaign": ("many runs of one system over a design of factors, on Dask; one table, statistics, report",
                 _configure_campaign, _run_campaign),
    "run": ("co-simulate one scenario from the SSP files and write its results", configure_run, run_run),
    "study": ("the paper's study: both regimes, five estimators, convergence runs, tables, figures, report",
              configure_study, run_study),
}
