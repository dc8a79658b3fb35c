"""``lctsim run`` (one co-simulation) and ``lctsim study`` (the paper's study), for ``orchestrator.cli``."""

from __future__ import annotations

import os
import sys
import time
from pathlib import Path

from orchestrator import ssp_gen

ROOT = ssp_gen.ROOT


def _common(p, default_out):
    p.add_argument("--duration", type=float, default=800.0, help="simulated time per run, s (default 800)")
    p.add_argument("--estimators", nargs="+", choices=ssp_gen.ESTIMATORS, default=None,
                   help="estimators to run (default all five)")
    p.add_argument("--seed", type=int, default=ssp_gen.DEFAULT_SEED, help="the plant's random seed (default 1)")
    p.add_argument("--tuning", choices=list(ssp_gen.TUNING_CODE), default="paper",
                   help="filter tuning: the paper's Table 2 or one consistent with the simulated sensors")
    p.add_argument("--adcs-knowledge", choices=list(ssp_gen.KNOWLEDGE_CODE), default="truth",
                   help="what the ADCS sends: the true state at 1 Hz (paper) or its determined one")
    p.add_argument("--plant-step", type=float, default=None, metavar="S",
                   help="plant communication step, s (default: the .ssd's, 0.005)")
    p.add_argument("--window", type=float, default=200.0, help="convergence window excluded from RMSEs, s")
    p.add_argument("--out", type=Path, default=ROOT / default_out, help=f"output folder (default {default_out}/)")
    p.add_argument("--no-build", action="store_true", help="use the FMUs in fmus/ as they are")
    p.add_argument("--native", action="store_true",
                   help="run the estimators' native C FMUs (fmus/native/, the *_native.ssp archives) instead of the "
                        "Python ones")


def _check_args(args) -> None:
    """Refuse option values that cannot give a result, before anything runs."""
    if not args.duration > 0:
        raise SystemExit(f"error: --duration must be positive, got {args.duration:g} s")
    if not 0 <= args.window < args.duration:
        raise SystemExit(f"error: --window ({args.window:g} s) must lie in [0, --duration) = [0, {args.duration:g}) s: "
                         "the RMSEs are taken after it")
    if args.plant_step is not None and not args.plant_step > 0:
        raise SystemExit(f"error: --plant-step must be positive, got {args.plant_step:g} s")


def _prepare(args) -> Path:
    """Build the FMUs (incremental) and pack the scenario archives; return their folder."""
    _check_args(args)
    from orchestrator import ssp_pack
    from orchestrator.build import FMU_DIR, build_all

    if not args.no_build:
        build_all(echo=lambda *_: None)
    ssp_pack.pack_all(FMU_DIR, echo=lambda *_: None)
    return FMU_DIR


def configure_run(p):
    p.add_argument("--scenario", choices=list(ssp_gen.SCENARIO_ORDER), default="dynamic",
                   help="parameter set of ssp/ (default dynamic)")
    p.add_argument("--workers", type=int, default=None,
                   help="processes stepping the FMUs: the plant and the first estimators in one, the other "
                        "estimators in the rest; same results (default: 2 if the machine has 2 cores or more)")
    _common(p, "results/run")


def run_run(args) -> int:
    from orchestrator import report, study

    ssp_dir = _prepare(args)
    regime = args.scenario.replace("convergence_", "")
    tasks = study.plan_separate(ssp_dir, args.duration, args.seed, args.tuning, args.adcs_knowledge,
                                args.estimators, args.plant_step, regimes=(regime,),
                                convergence=args.scenario.startswith("convergence"), determined_table=False,
                                consistent_table=False)
    tasks = [t for t in tasks if t.scenario == args.scenario]
    if args.native:
        from orchestrator.native import use_native

        use_native(tasks)
    workers = args.workers if args.workers is not None else min(2, os.cpu_count() or 1)
    if workers < 1:
        raise SystemExit(f"error: --workers must be at least 1, got {workers}")
    for t in tasks:
        t.workers = workers
    res = study.run_study(tasks, args.out, args.window, jobs=1)
    r = res[tasks[0].name]
    if r["status"] != "ok":
        print(f"error: {r['error']}", file=sys.stderr)
        if r.get("meta") is not None:
            print(f"partial results in {args.out / 'runs'}", file=sys.stderr)
        return 1
    if "table4" in r:
        print(report.table4_text({regime: r}))
    for f, row in r.get("table3", {}).items():
        print(f"{f}: RMSE dp_norm {row['rmse_dp_norm_deg']:.4g} deg, true theta {row['rmse_theta_deg']:.4g} deg, "
              f"converged after {row['convergence_time_s']:.0f} s")
    print(f"real-time factor {r['timing']['real_time_factor']:.0f}; files in {args.out / 'runs'}")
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


def run_study(args) -> int:
    from orchestrator import report, study

    t0 = time.perf_counter()
    ssp_dir = _prepare(args)
    tasks = study.plan(ssp_dir, args.duration, args.seed, args.tuning, args.adcs_knowledge, args.estimators,
                       args.plant_step, determined_table=not args.no_determined,
                       consistent_table=args.consistent, separate=args.separate,
                       parts=args.parts)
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
        "scenarios": "`ssp/dynamic.ssv` (ω0 = [0.22, 0.24, 0.24] rad/s, detumbling by B-dot plus the plant's "
                     "wheel rate damping, |ω| < 0.01 rad/s after ~560 s as in the paper's Figure 7), "
                     "`ssp/nominal.ssv` "
                     "(ω0 = [0.01, 0.01, 0.01] rad/s, Eq. 4 pointing), q0 = [0, 0, 0, 1]; convergence results with "
                     "`reset = false`",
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


COMMANDS = {
    "run": ("co-simulate one scenario from the SSP files and write its results", configure_run, run_run),
    "study": ("the paper's study: both regimes, five estimators, convergence runs, tables, figures, report",
              configure_study, run_study),
}
