"""``report.md``: the study's tables beside the paper's, the figures and the set-up (no FMI).

Tables: Table 4 (ours, the paper's, and the ratio ours / paper's) for the paper's set-up and,
as its own table, with the ADCS sending its determined attitude; Eq. 27's %theta; Table 3
(``dp_norm`` and the true error of the runs without reset) with convergence times; each
estimator's wall time per step measured inside the runs beside the paper's MATLAB figures.
Wherever one of our numbers differs from the paper's by more than a factor of two, a short
explanation follows the table.
"""

from __future__ import annotations

import math
from pathlib import Path

from orchestrator import paper

NAMES = {"discretization": "Discretization", "extrapolation": "Linear extrapolation",
         "propagation": "Quaternion propagation", "usque": "USQUE filter", "usquesd": "USQUESD filter"}
REGIMES = ("dynamic", "nominal")


def _f(x, digits=4) -> str:
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "–"
    if x == 0:
        return "0"
    if abs(x) >= 1e-2 and abs(x) < 1e3:
        return f"{x:.{digits}g}"
    return f"{x:.{digits - 1}e}"


def _ratio(ours, paper) -> str:
    if ours is None or paper in (None, 0) or not math.isfinite(ours):
        return "–"
    return f"{ours / paper:.3g}"


def _far(ours, paper, factor=2.0) -> bool:
    return ours is not None and paper and math.isfinite(ours) and not (paper / factor <= ours <= paper * factor)


def explain(e: str) -> str:
    """Why estimator ``e``'s Table 4 figures can differ from the paper's by more than a factor of two (the
    report shows it when they do). Every figure in it comes from where it has its home: the scenarios and
    Table 4 (``data/paper/``) and the filters' tunings with the sensor figures they take from the plant."""
    from estimator_src import tuning
    from estimator_src.tuning import CONSISTENT, NOMINAL, PAPER, usque_tuning

    density_deg = math.degrees(tuning.GYRO_DENSITY)  # deg/s/sqrt(Hz)
    per_sample_deg = math.degrees(tuning.GYRO_SIGMA_SAMPLE)
    arw_1s_deg = density_deg * math.sqrt(1.0)  # the angle random walk over one 1 s ADCS interval
    p4 = paper.table4()["propagation"]
    sv_paper, sv_ours = usque_tuning(PAPER, NOMINAL).sigma_v, usque_tuning(CONSISTENT, NOMINAL).sigma_v
    texts = {
        "discretization": (
            "Discretization holds the last ADCS attitude for 1 s, so its error is the rotation of one ADCS "
            "interval: it scales with the body rate of *our* plant's trajectory (detumbling from "
            f"{paper.scenario('dynamic')['omega0']} rad/s in the dynamic regime, the Eq. 4 pointing loop in the "
            "nominal one), which is not the paper's Simulink trajectory; the RMSE over the evaluation window "
            "follows how fast our controller damps the rates."),
        "extrapolation": (
            "Linear extrapolation continues the change between the last two ADCS updates; its error depends on "
            "how much the rate changes within 2 s, i.e. on our plant's trajectory (see discretization), and on "
            "the reading of the paper's ambiguous wording (stated in the EstimatorExtrapolation readme)."),
        "propagation": (
            "Gyro propagation integrates the LCT gyro over at most 1 s from the ADCS attitude: its error is the "
            f"gyro's angle random walk over one interval. The simulated IAM-20380 ({density_deg:.3g} °/s/√Hz, "
            f"{per_sample_deg:.3g} °/s per {tuning.GYRO_BAND:g} Hz sample) gives about {arw_1s_deg:.2g}° "
            "after 1 s (`docs/notes.md`, gyro noise figures), whatever the regime; the paper's "
            f"{p4['rmse_theta_deg_nominal']:.3g}° in the nominal regime is "
            f"{p4['rmse_theta_deg_nominal'] / arw_1s_deg:.0f} times what its own sensor data allow, and its "
            f"dynamic {p4['rmse_theta_deg_dynamic']:.3g}° is closer."),
        "usque": (
            "With 1 Hz resets the filters can only improve on gyro propagation inside each 1 s interval, using "
            "a magnetometer that cannot observe the rotation about the field: with the paper's Table 2 tuning the "
            f"filter believes a gyro {sv_ours / sv_paper:.0f} times quieter than the simulated one "
            f"(σ_v = {sv_paper:.2e} instead of {sv_ours:.2e} rad/s^½, `docs/notes.md`) and so mostly follows "
            "the gyro (see \"Propagation and the filters\" below, and the `consistent` tuning for what a tuning "
            "matched to the sensors gives)."),
        "usquesd": (
            "As for USQUE; USQUESD propagates the rate with Euler's equations and the plant's total torque and "
            "weighs the gyro as a measurement, so with the paper's σ_gyro (a density used as a per-sample "
            "standard deviation) it trusts its dynamics more than the gyro."),
    }
    return texts[e]


def table4_md(results: dict, knowledge_suffix: str = "") -> tuple[str, list[str]]:
    runs = {r: results.get(r + knowledge_suffix) for r in REGIMES}
    lines = ["| Algorithm | ‖RMSE q_err‖ dyn (ours / paper / ratio) | ‖RMSE q_err‖ nom (ours / paper / ratio) "
             "| RMSE θ_vect dyn [deg] (ours / paper / ratio) | RMSE θ_vect nom [deg] (ours / paper / ratio) |",
             "| --- | --- | --- | --- | --- |"]
    far = []
    for e in NAMES:
        cells = []
        have = False
        for metric in ("rmse_q_err_norm", "rmse_theta_deg"):
            for regime in REGIMES:
                r = runs[regime]
                ours = r.get("table4", {}).get(e, {}).get(metric) if r else None
                have |= ours is not None
                p = paper.table4()[e][f"{metric}_{regime}"]
                cells.append(f"{_f(ours)} / {_f(p)} / {_ratio(ours, p)}")
                if _far(ours, p):
                    far.append(e)
        if have:
            lines.append(f"| {NAMES[e]} | " + " | ".join(cells) + " |")
    return "\n".join(lines), sorted(set(far), key=list(NAMES).index)


def percent_theta_md(results: dict, suffix: str = "") -> str:
    lines = ["| Algorithm | %θ dynamic (ours) | %θ nominal (ours) |", "| --- | --- | --- |"]
    for e in NAMES:
        vals = []
        for regime in REGIMES:
            r = results.get(regime + suffix)
            vals.append(r.get("table4", {}).get(e, {}).get("percent_theta") if r else None)
        if any(v is not None for v in vals):
            lines.append(f"| {NAMES[e]} | {_f(vals[0], 3)} % | {_f(vals[1], 3)} % |")
    for e, by_regime in paper.percent_theta().items():
        lines.append(f"| paper, {NAMES[e]} | {by_regime['dynamic']:g} % | {by_regime['nominal']:g} % |")
    return "\n".join(lines)


def table3_md(results: dict) -> tuple[str, list[str]]:
    lines = ["| Filter | regime | RMSE θ_δp [deg] ours | paper | ratio | RMSE true θ_vect [deg] ours "
             "| convergence time [s] ours | paper |", "| --- | --- | --- | --- | --- | --- | --- | --- |"]
    far = []
    for f in ("usque", "usquesd"):
        for regime in REGIMES:
            r = results.get(f"convergence_{regime}")
            row = r.get("table3", {}).get(f) if r else None
            if not row:
                continue
            p = paper.table3()[f][regime]["rmse_dp_norm_deg"]
            lines.append(f"| {NAMES[f]} | {regime} | {_f(row['rmse_dp_norm_deg'])} | {_f(p)} | "
                         f"{_ratio(row['rmse_dp_norm_deg'], p)} | {_f(row['rmse_theta_deg'])} | "
                         f"{_f(row['convergence_time_s'], 3)} | "
                         f"{paper.table3()[f][regime]['convergence_time_s']:.0f} |")
            if _far(row["rmse_dp_norm_deg"], p):
                far.append(f)
    return "\n".join(lines), sorted(set(far))


def wall_md(results: dict) -> str:
    lines = ["| Component | regime | doStep [µs/step] | doStep + get/set [µs/step] | paper (MATLAB) [µs/step] |",
             "| --- | --- | --- | --- | --- |"]
    runs = []
    for regime in REGIMES:
        r = results.get(regime)
        if not r or "timing" not in r:
            continue
        for name, w in r["timing"]["wall_per_step_us"].items():
            p = paper.wall_per_step_us().get(name)
            paper_us = f"{p:.0f}" if p else "–"
            lines.append(f"| {name} | {regime} | {w['do_step_us']:.1f} | {w['total_us']:.1f} | {paper_us} |")
        t = r["timing"]
        if "run_wall_per_step_us" in t:  # a study-system run: all its instances
            total = sum(w["total_us"] for w in t["run_wall_per_step_us"].values())
            runs.append(f"`{t['run']}`: {len(t['run_wall_per_step_us'])} components, {total:.0f} µs per 5 ms step "
                        f"in all, real-time factor {t['real_time_factor']:.1f}")
    if runs:
        lines += ["", "Whole runs (every instance; each one's figures in `runs/<result>.timing.json`): "
                  + "; ".join(runs) + "."]
    return "\n".join(lines)


def write_report(out_dir: Path, results: dict, setup: dict) -> Path:
    out_dir = Path(out_dir)
    fig_dir = out_dir / "figures"
    parts = ["# Attitude estimation for the LCT: co-simulation results beside the paper's",
             "",
             "Garbagnati, Rüddenklau, Schmidt, *Augmenting Attitude Knowledge for Optical Communication "
             "Terminals on CubeSats by Kalman Filter Based Estimation* (SSC25-RAVIII-06), reproduced with the "
             "CubeSatPlant FMU and the five estimator FMUs co-simulated from the SSP files of `ssp/` (the system: "
             "see the set-up).",
             "", "## Set-up", ""]
    for k, v in setup.items():
        parts.append(f"- **{k}**: {v}")
    failed = {n: r for n, r in results.items() if r.get("status") != "ok"}
    if failed:
        parts += ["", "## Failed runs", ""]
        for n, r in failed.items():
            parts.append(f"- `{n}`: {r.get('error')}")
    t4, far4 = table4_md(results)
    parts += ["", "## Table 4: errors with 1 Hz resets, ADCS sending the truth (the paper's set-up)", "",
              "RMSEs over the evaluation window (see the set-up); ratio = ours / paper's.", "", t4, ""]
    if far4:
        parts += ["Where ours differ from the paper's by more than a factor of two:", ""]
        parts += [f"- **{NAMES[e]}**: {explain(e)}" for e in far4]
        parts.append("")
    parts += ["### Propagation and the filters", "", propagation_md(results), ""]
    parts += ["### Eq. 27: each algorithm's RMSE θ_vect as a percentage of discretization's", "",
              percent_theta_md(results), "",
              "### Physics checks: filters against discretization, and the order of the algorithms", "",
              physics_md(results), ""]
    if any(k.endswith("_determined") for k in results):
        t4d, _ = table4_md(results, "_determined")
        parts += ["## Table 4 with `adcs_knowledge = determined` (the ADCS sends its own Wahba-determined "
                  "attitude)", "",
                  "The truth is still the plant's true attitude; the filters take 0.1° as their attitude "
                  "uncertainty at a reset. Ratios are to the paper's Table 4 (which used the truth).", "", t4d, "",
                  percent_theta_md(results, "_determined"), "", physics_md(results, "_determined"), "",
                  determined_md(results), ""]
    if any(k.endswith("_consistent") for k in results):
        t4c, _ = table4_md(results, "_consistent")
        parts += ["## Table 4 with the filters' `consistent` tuning", "",
                  "The same runs as Table 4 (ADCS sending the truth), with the filters tuned to the sensors the "
                  "plant simulates (estimator parameter `tuning` = 1; the figures are in "
                  "`estimator_src/tuning.py`). Ratios are to the paper's Table 4.", "", t4c, "",
                  percent_theta_md(results, "_consistent"), "", physics_md(results, "_consistent"), ""]
    else:
        parts += ["## The filters with the `consistent` tuning: not run", "",
                  "This study ran the filters with the paper's Table 2 tuning only. `lctsim study --consistent` "
                  "adds them tuned to the sensors the plant simulates (estimator parameter `tuning` = 1) in the "
                  "same runs, with their own table here (it is left out of the default study to keep it under "
                  "a minute on two cores).", ""]
    t3, far3 = table3_md(results)
    parts += ["## Table 3: runs without reset (convergence study)", "",
              "θ_δp = ‖δp‖ (Eq. 24, the filters' `dp_norm`), and the true error of the same runs. Convergence "
              "time: the earliest time after which the 1 s moving RMS of θ_vect stays below twice the RMSE of "
              "the second half of the run (a reading of the paper's Figure 9).", "", t3, ""]
    if far3:
        parts += ["Where ours differ from the paper's by more than a factor of two: ‖δp‖ is the size of each "
                  "measurement update, not the attitude error; it scales with the gain the tuning gives the "
                  "magnetometer and with the step's innovation, so it depends on the tuning (Table 2 vs the "
                  "sensors) more than on the filter. The true error column is the one to compare filters by.", ""]
    parts += ["## Computational cost per step (measured inside the runs)", "", wall_md(results), "",
              "The paper's MATLAB figures are its tic-toc totals for an 800 s run at 200 Hz "
              "(`data/paper/computation.csv`) divided by its steps. Ours are measured around each FMI call "
              "(`estimator implementation` in the set-up says which FMUs ran).", ""]
    figs = [("fig7", "Figure 7: plant angular velocity and quaternions, dynamic regime"),
            ("fig8", "Figure 8: plant angular velocity and quaternions, nominal regime"),
            ("fig9", "Figure 9: convergence of USQUE (and USQUESD) without reset, nominal above, dynamic below"),
            ("fig10", "Figure 10: square roots of the traces of the sub-covariances, nominal, no reset"),
            ("fig11", "Figure 11: θ_vect of the five algorithms, nominal regime, with zooms"),
            ("fig12", "Figure 12: θ_vect of the five algorithms, dynamic regime, with zooms")]
    parts += ["## Figures", ""]
    for key, caption in figs:
        p = fig_dir / f"{key}.png"
        if p.exists():
            parts += [f"![{caption}](figures/{key}.png)", "", f"*{caption}.*", ""]
    parts += ["## Files", "", "In `runs/`: per co-simulation `<run>.parquet` (the recorded columns at 200 Hz, "
              "compressed Parquet: pandas, polars, DuckDB and Dask read it); per result `<result>.json` (what ran, "
              "parameters, metrics, and which columns of which `.parquet` are its data) and `<result>.timing.json` "
              "(wall times). `orchestrator.results.RunData.load(\"runs/<result>.json\")` reads a result's columns.",
              ""]
    path = out_dir / "report.md"
    path.write_text("\n".join(parts))
    return path


def table4_text(results: dict, suffix: str = "") -> str:
    """Table 4 for the terminal."""
    head = f"{'Algorithm':<24}{'|RMSE q_err| dyn':>18}{'nom':>12}{'RMSE theta dyn':>17}{'nom':>12}   (deg)"
    lines = [head, "-" * len(head)]
    for e, name in NAMES.items():
        vals = []
        for metric in ("rmse_q_err_norm", "rmse_theta_deg"):
            for regime in REGIMES:
                r = results.get(regime + suffix)
                vals.append(r.get("table4", {}).get(e, {}).get(metric) if r else None)
        if all(v is None for v in vals):
            continue
        lines.append(f"{name:<24}" + "".join(f"{_f(v):>{w}}" for v, w in zip(vals, (18, 12, 17, 12))))
        p = [paper.table4()[e][f"{m}_{r}"] for m in ("rmse_q_err_norm", "rmse_theta_deg") for r in REGIMES]
        lines.append(f"{'  paper':<24}" + "".join(f"{_f(v):>{w}}" for v, w in zip(p, (18, 12, 17, 12))))
    return "\n".join(lines)


def paper_order(regime: str) -> list[str]:
    """Table 4's algorithms from the largest to the smallest RMSE of theta_vect in ``regime``."""
    return sorted(NAMES, key=lambda e: -paper.table4()[e][f"rmse_theta_deg_{regime}"])


def physics_md(results: dict, suffix: str = "") -> str:
    """The physics checks on one table: the filters against discretization, and the ordering."""
    lines = ["| regime | discretization / USQUE | discretization / USQUESD | ≥ 10× | our order (worst → best) "
             "| Table 4's order |", "| --- | --- | --- | --- | --- | --- |"]
    notes = []
    for regime in REGIMES:
        r = results.get(regime + suffix)
        t4 = r.get("table4") if r else None
        if not t4 or "discretization" not in t4:
            continue
        th = {e: v["rmse_theta_deg"] for e, v in t4.items()}
        ratios = {f: th["discretization"] / th[f] for f in ("usque", "usquesd") if f in th}
        ok = all(x >= 10.0 for x in ratios.values())
        ours = sorted(th, key=lambda e: -th[e])
        order = [e for e in paper_order(regime) if e in th]
        lines.append(f"| {regime} | {_f(ratios.get('usque'), 3)} | {_f(ratios.get('usquesd'), 3)} | "
                     f"{'yes' if ok else 'no'} | {' > '.join(ours)} | {' > '.join(order)} |")
        if not ok and "propagation" in th and suffix == "_determined":
            notes.append(
                f"- **{regime}, filters < 10× better than discretization**: each estimator restarts every second "
                f"from the ADCS's determined attitude, off by its knowledge error; propagation shows that floor "
                f"plus the gyro's walk, {_f(th['propagation'])}° RMS, against discretization's "
                f"{_f(th['discretization'])}°. A filter that cannot remove the ADCS error within one second can be "
                f"at most about {_f(th['discretization'] / th['propagation'], 3)}× better than discretization.")
        elif not ok and "propagation" in th:
            notes.append(
                f"- **{regime}, filters < 10× better than discretization**: discretization's error here is "
                f"{_f(th['discretization'])}°, the rotation of the satellite within one 1 s ADCS interval. Every "
                f"estimate built on the LCT gyro carries the gyro's angle random walk since the last reset: our "
                f"propagation shows it, {_f(th['propagation'])}° RMS. A filter that only keeps that floor (the "
                f"magnetometer cannot observe the rotation about the field, and a reset discards what it learnt) "
                f"can be at most {_f(th['discretization'] / th['propagation'], 3)}× better than discretization. "
                + _paper_rate_note(regime, th["discretization"]))
        if ours != order:
            notes.append(
                f"- **{regime}, order differs from Table 4**: ours is {' > '.join(ours)}. "
                + ("Linear extrapolation beats the gyro-based estimates because the motion is smooth at the 1 s "
                   "scale (two updates predict the next second to better than the gyro noise integrates). "
                   if th.get("extrapolation", 1e9) < th.get("propagation", 0) else "")
                + ("Propagation and the filters are within a few percent of each other: with 1 Hz resets to the "
                   "truth and this tuning the filters follow the gyro (see the explanations above). "
                   if "propagation" in th and abs(th.get("usque", 0) - th["propagation"]) < 0.1 * th["propagation"]
                   else "")
                + ("USQUESD is better than USQUE here: it propagates the rate with Euler's equations and the "
                   "plant's total torque (an exact model in this simulation) and weighs the gyro as a noisy "
                   "measurement, so it averages the gyro noise instead of integrating it; the paper found the "
                   "two filters equal. "
                   if th.get("usquesd", 1e9) < 0.8 * th.get("usque", 0) else ""))
    return "\n".join(lines + ([""] + notes if notes else []))



def _theta(results: dict, run: str, e: str):
    r = results.get(run)
    return r.get("table4", {}).get(e, {}).get("rmse_theta_deg") if r else None


def _rate_from_discretization(theta_deg: float) -> float:
    """The body rate, rad/s, that gives discretization's RMSE ``theta_deg`` when it holds an attitude
    for a 1 s ADCS interval: the angle grows as omega * age with the age uniform on [0, 1) s, whose
    RMS is omega / sqrt(3) s."""
    return math.radians(theta_deg) * math.sqrt(3.0)


def _paper_rate_note(regime: str, ours_discretization_deg: float) -> str:
    p = paper.table4()["discretization"][f"rmse_theta_deg_{regime}"]
    return (f"The paper's ratio needs the satellite to turn faster in this window than ours: its discretization "
            f"error, {_f(p)}°, means about {_f(_rate_from_discretization(p), 2)} rad/s, ours "
            f"{_f(ours_discretization_deg)}° about {_f(_rate_from_discretization(ours_discretization_deg), 2)} rad/s "
            f"({_f(p / ours_discretization_deg, 2)}× slower).")


def propagation_md(results: dict, suffix: str = "") -> str:
    """Gyro propagation against the filters, the paper's ratio beside ours, and why they differ
    when they do (computed from the runs: nothing is said of a run that did not happen)."""
    lines = ["| regime | propagation / USQUE, paper | ours | propagation / USQUESD, paper | ours |",
             "| --- | --- | --- | --- | --- |"]
    follow = []
    for regime in REGIMES:
        p4 = paper.table4()
        col = f"rmse_theta_deg_{regime}"
        prop = _theta(results, regime + suffix, "propagation")
        cells = []
        for f in ("usque", "usquesd"):
            ours = _theta(results, regime + suffix, f)
            cells += [_f(p4["propagation"][col] / p4[f][col], 3),
                      _f(prop / ours, 3) if prop is not None and ours else "–"]
            if prop is not None and ours and abs(ours - prop) < 0.1 * prop:
                follow.append(f"{NAMES[f]} ({regime}: {_f(ours)}° against propagation's {_f(prop)}°)")
        if prop is not None:
            lines.append(f"| {regime} | " + " | ".join(cells) + " |")
    if len(lines) == 2:
        return "Not run (no propagation and filter results)."
    text = "\n".join(lines)
    if follow:
        text += ("\n\nWithin 10 % of gyro propagation: " + "; ".join(follow) + ". With 1 Hz resets to the truth, "
                 "propagation's error is the gyro's angle random walk over at most 1 s, and a filter can improve on "
                 "it only inside each 1 s interval, with a magnetometer that cannot observe the rotation about the "
                 "field. A filter whose tuning assumes a gyro much quieter than the simulated one (the paper's "
                 "Table 2 against the IAM-20380's data sheet, `docs/notes.md`) follows the gyro and equals "
                 "propagation.")
    return text


def determined_md(results: dict) -> str:
    """What the determined ADCS attitude costs each estimator, from the runs that ran."""
    rows = []
    for regime in REGIMES:
        for e in NAMES:
            truth, det = _theta(results, regime, e), _theta(results, f"{regime}_determined", e)
            if truth is not None and det is not None:
                rows.append((regime, e, truth, det))
    if not rows:
        return ""
    lines = ["| regime | algorithm | RMSE θ_vect [deg], truth | determined | ratio |",
             "| --- | --- | --- | --- | --- |"]
    lines += [f"| {r} | {NAMES[e]} | {_f(t)} | {_f(d)} | {_f(d / t, 3)} |" for r, e, t, d in rows]
    floor = {r: min(d for rr, _, _, d in rows if rr == r) for r in {row[0] for row in rows}}
    gyro_based = ("propagation", "usque", "usquesd")
    worse = [r for r in floor if all(d > 2 * t for rr, e, t, d in rows if rr == r and e in gyro_based)]
    if worse:
        lines += ["", "In " + " and ".join(f"the {r} regime" for r in sorted(worse)) + " propagation and the "
                  "filters are more than twice worse with the determined attitude (smallest error of all: "
                  + ", ".join(f"{_f(floor[r])}° {r}" for r in sorted(worse)) + "): each restarts every second from "
                  "an attitude off by the ADCS knowledge error, a floor the filters can lower only by what the "
                  "magnetometer observes within one second, and each reset puts it back."]
    return "\n".join(lines)
