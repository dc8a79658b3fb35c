"""Statistics, figures and ``campaign_report.md`` of a campaign's table.

Per estimator and condition (a combination of the list factors other than the seed): the number
of runs, mean, median, 5th and 95th percentiles and a bootstrap 95 % confidence interval of the
mean (2000 resamples, percentile method, fixed seed) of the RMSE of θ_vect and of its ratio to
discretization (Eq. 27's %θ); for the filters the convergence time and the RMSE of ``dp_norm``.

Figures: box plots of RMSE θ_vect per estimator and condition; RMSE θ_vect against the mean body
rate over the window (log-log) with the paper's Table 4 points placed at the rates their
discretization errors imply; the empirical CDF of RMSE θ_vect per estimator.

Where the paper's points go: a zero-order hold of a 1 Hz update errs by ω·t after t seconds, so
its RMSE over an interval T is ω·T/√3; the campaign measures the factor ``k`` = RMSE(discretization)
/ mean rate from its own runs (the median over them) and places the paper's discretization RMSE
of each regime at rate RMSE/k (with T/√3 when the campaign has no discretization).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

ESTIMATOR_ORDER = ("discretization", "extrapolation", "propagation", "usque", "usquesd")
FILTERS = ("usque", "usquesd")
SHORT = {"discretization": "discr.", "extrapolation": "extrap.", "propagation": "propag.", "usque": "USQUE",
         "usquesd": "USQUESD"}
BOOTSTRAP = 2000
DEG = math.pi / 180.0
REGIMES = ("dynamic", "nominal")


def paper_table4() -> dict:
    """The paper's Table 4 RMSE θ_vect (deg) by estimator and regime (``orchestrator.paper``)."""
    from orchestrator import paper

    return {e: {r: v[f"rmse_theta_deg_{r}"] for r in REGIMES} for e, v in paper.table4().items()}


def paper_value(metric: str, estimator: str, regime: str | None, reset: bool) -> float | None:
    """The paper's figure for ``metric`` of ``estimator`` in ``regime``: Table 4 (RMSE θ_vect, and
    its ratio to discretization, Eq. 27) for the runs with reset; Table 3 (RMSE of θ_dp) and the
    convergence times of Figure 9's text for the filters without reset. None where it has none."""
    from orchestrator import paper

    if regime not in REGIMES:
        return None
    if reset:
        t4 = paper_table4()
        if metric == "rmse_theta_deg":
            return t4.get(estimator, {}).get(regime)
        if metric == "percent_theta" and estimator in t4:
            return 100.0 * t4[estimator][regime] / t4["discretization"][regime]
        return None
    t3 = paper.table3().get(estimator, {}).get(regime, {})
    return t3.get(metric)


def summary(x: np.ndarray, rng: np.random.Generator) -> dict:
    """n, mean, median, 5th/95th percentiles, bootstrap 95 % CIs (percentile method) of the mean and the median."""
    x = np.asarray(x, float)
    x = x[np.isfinite(x)]
    if len(x) == 0:
        return {"n": 0}
    boot = rng.choice(x, size=(BOOTSTRAP, len(x)), replace=True)
    means, medians = boot.mean(axis=1), np.median(boot, axis=1)
    return {"n": len(x), "mean": float(x.mean()), "median": float(np.median(x)), "p5": float(np.percentile(x, 5)),
            "p95": float(np.percentile(x, 95)), "ci_lo": float(np.percentile(means, 2.5)),
            "ci_hi": float(np.percentile(means, 97.5)), "med_lo": float(np.percentile(medians, 2.5)),
            "med_hi": float(np.percentile(medians, 97.5))}


def conditions(c, table) -> list[str]:
    """The list factors that define a condition (not the seed, not sampled or derived values)."""
    import re

    swept = {n for e in c.derived.values() for n in re.findall(r"[A-Za-z_][A-Za-z0-9_]*", e)}
    return [k for k, v in c.factors.items() if isinstance(v, list) and k != "plant.seed" and k not in swept
            and table[k].nunique() > 1]


def estimators(table) -> list[str]:
    found = {k.split(".")[0] for k in table.columns if k.endswith(".rmse_theta_deg")}
    return [e for e in ESTIMATOR_ORDER if e in found] + sorted(found - set(ESTIMATOR_ORDER))


def _label(cond: list[str], values) -> str:
    if not cond:
        return "all runs"
    return ", ".join(f"{k.split('.')[-1]}={v}" for k, v in zip(cond, values))


def groups(table, cond):
    """``[(label, {factor: value}, rows)]`` of the finished runs, one per condition."""
    ok = table[table["status"] == "ok"]
    if not cond:
        return [("all runs", {}, ok)]
    out = []
    for k, g in ok.groupby(cond, sort=False):
        k = k if isinstance(k, tuple) else (k,)
        out.append((_label(cond, k), dict(zip(cond, k)), g))
    return out


def regime_of(c, values: dict) -> str | None:
    """The regime of a condition: its ``regime`` factor, or the campaign's fixed parameter set;
    None where the campaign changes the regime's initial state or control (a rate sweep), which
    makes the paper's figures of that regime no reference."""
    moved = [k for k in [*c.fixed, *c.derived, *c.factors]
             if k.split("[")[0] in ("plant.omega0", "plant.q0", "plant.control_mode")]
    if moved:
        return None
    r = values.get("regime")
    one = c.factors.get("regime")
    if r is None and isinstance(one, list) and len(one) == 1:
        r = one[0]
    if r is None and c.parameter_set and "{" not in c.parameter_set:
        r = c.parameter_set
    return r if r in REGIMES else None


def reset_in(c, values: dict, component: str) -> bool:
    """Whether ``component`` is reset at 1 Hz in a condition (a factor, a ``[set]`` value, or the default)."""
    from orchestrator.campaign.spec import point_overrides, reset_of

    return reset_of(point_overrides(c, values), component) is not False


def _fmt(x, digits=4) -> str:
    return "–" if x is None or not np.isfinite(x) else f"{x:.{digits}g}"


def stats_md(c, table, cond, metric: str, title: str, ests, keep=None) -> str:
    """One table: per condition and estimator the paper's figure (where it has one), our median,
    5–95 % range, bootstrap 95 % CI of the median, and the mean with its CI. ``keep(values, e)``
    selects the rows (default all); a column that is all NaN is not shown (see the report's notes)."""
    rng = np.random.default_rng(0)
    lines = [f"**{title}**", "", "| condition | estimator | n | paper | median | 5–95 % | 95 % CI of the median | "
             "mean [95 % CI] |", "|---|---|---|---|---|---|---|---|"]
    n_rows = 0
    for label, values, g in groups(table, cond):
        for e in ests:
            col = f"{e}.{metric}"
            if col not in g or (keep and not keep(values, e)):
                continue
            s = summary(g[col].to_numpy(), rng)
            if s["n"] == 0:
                continue
            p = paper_value(metric, e, regime_of(c, values), reset_in(c, values, e))
            lines.append(f"| {label} | {e} | {s['n']} | {_fmt(p)} | {_fmt(s['median'])} | "
                         f"{_fmt(s['p5'])} – {_fmt(s['p95'])} | [{_fmt(s['med_lo'])}, {_fmt(s['med_hi'])}] | "
                         f"{_fmt(s['mean'])} [{_fmt(s['ci_lo'])}, {_fmt(s['ci_hi'])}] |")
            n_rows += 1
    return "\n".join(lines) if n_rows else ""


def rate_factor(table) -> float:
    """Measured RMSE(discretization) in rad per rad/s of mean body rate (T/√3 for T = 1 s if unmeasured)."""
    ok = table[table["status"] == "ok"]
    if "discretization.rmse_theta_deg" in ok and len(ok):
        k = ok["discretization.rmse_theta_deg"] * DEG / ok["mean_body_rate_rad_s"]
        # runs whose discretization is reset at 1 Hz (a hold of T = 1 s gives 0.58 s; a run
        # without reset gives hundreds)
        k = k[np.isfinite(k) & (k < 2.0)]
        if len(k):
            return float(np.median(k))
    return 1.0 / math.sqrt(3.0)


def paper_rates(table) -> dict:
    k = rate_factor(table)
    return {regime: v * DEG / k for regime, v in paper_table4()["discretization"].items()}


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save(fig, path: Path) -> Path:
    """Save a figure drawn with ``layout="constrained"`` (legends placed outside the axes with
    ``loc="outside ..."`` are part of the layout, so nothing is cut)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    _pyplot().close(fig)
    return path


def _colors():
    return _pyplot().rcParams["axes.prop_cycle"].by_key()["color"]


def fig_box(table, cond, ests, path: Path) -> Path:
    plt = _pyplot()

    gs = groups(table, cond)
    ncol = min(4, len(gs))
    nrow = math.ceil(len(gs) / ncol)
    fig, axes = plt.subplots(nrow, ncol, figsize=(max(5.0, 3.2 * ncol), 3.4 * nrow + 0.6), sharey=True,
                             squeeze=False, layout="constrained")
    for ax in axes.flat[len(gs):]:
        ax.set_visible(False)
    for ax, (label, _v, g) in zip(axes.flat, gs):
        data = [g[f"{e}.rmse_theta_deg"].dropna().to_numpy() for e in ests]
        ax.boxplot(data, whis=(5, 95))
        ax.set_xticks(range(1, len(ests) + 1), [SHORT.get(e, e) for e in ests], rotation=45)
        ax.set_yscale("log")
        ax.set_title(label, fontsize=8)
        ax.grid(True, which="both", alpha=0.3)
    for row in axes:
        row[0].set_ylabel("RMSE θ_vect [deg]")
    fig.suptitle("RMSE θ_vect per estimator and condition (box: quartiles, whiskers: 5-95 %, circles: beyond)",
                 fontsize=9)
    return _save(fig, path)


def fig_rate(table, cond, ests, path: Path) -> Path:
    plt = _pyplot()
    from matplotlib.lines import Line2D

    fig, ax = plt.subplots(figsize=(10, 5.5), layout="constrained")
    markers = "osD^v<>ph*P"
    colors = _colors()
    gs = groups(table, cond)
    for j, (_label, _v, g) in enumerate(gs):
        for i, e in enumerate(ests):
            ax.loglog(g["mean_body_rate_rad_s"], g[f"{e}.rmse_theta_deg"], markers[j % len(markers)], ms=4,
                      color=colors[i % len(colors)], alpha=0.7)
    rates = paper_rates(table)
    paper = paper_table4()
    for i, e in enumerate(ests):
        if e in paper:
            ax.loglog([rates["dynamic"], rates["nominal"]], [paper[e]["dynamic"], paper[e]["nominal"]], "X",
                      ms=10, mec="k", color=colors[i % len(colors)])
    top = ax.get_ylim()[1]
    for regime, r in rates.items():
        ax.axvline(r, color="gray", ls=":", lw=1)
        ax.text(r, top, f" paper {regime}\n {r:.3g} rad/s", fontsize=7, va="top")
    ax.set_xlabel("mean body rate over the window |ω| [rad/s]")
    ax.set_ylabel("RMSE θ_vect [deg]")
    ax.set_title("RMSE against body rate; X: the paper's Table 4 at the rates its discretization RMSE implies",
                 fontsize=8)
    ax.grid(True, which="both", alpha=0.3)
    handles = [Line2D([], [], color=colors[i % len(colors)], marker="o", ls="", label=e) for i, e in enumerate(ests)]
    handles += [Line2D([], [], color="k", marker=markers[j % len(markers)], ls="", label=label)
                for j, (label, _v, _g) in enumerate(gs)]
    handles.append(Line2D([], [], color="gray", marker="X", ms=9, mec="k", ls="", label="paper, Table 4"))
    fig.legend(handles=handles, fontsize=7, loc="outside right upper")
    return _save(fig, path)


def fig_cdf(table, cond, ests, path: Path) -> Path:
    """One panel per estimator, one curve per condition (the legend, outside, names the conditions)."""
    plt = _pyplot()
    from matplotlib.ticker import MaxNLocator, NullFormatter

    ncol = min(3, len(ests))
    nrow = math.ceil(len(ests) / ncol)
    fig, axes = plt.subplots(nrow, ncol, figsize=(4.2 * ncol + 2.5, 3.3 * nrow), squeeze=False,
                             layout="constrained")
    for ax in axes.flat[len(ests):]:
        ax.set_visible(False)
    styles = ["-", "--", ":", "-."]
    colors = _colors()
    gs = groups(table, cond)
    for ax, e in zip(axes.flat, ests):
        for j, (label, _v, g) in enumerate(gs):
            x = np.sort(g[f"{e}.rmse_theta_deg"].dropna().to_numpy())
            if len(x):
                ax.step(np.r_[x[0], x], np.r_[0.0, np.arange(1, len(x) + 1) / len(x)], where="post",
                        ls=styles[(j // len(colors)) % len(styles)], color=colors[j % len(colors)], label=label)
        x = table.loc[table["status"] == "ok", f"{e}.rmse_theta_deg"].to_numpy(float)
        x = x[np.isfinite(x) & (x > 0)]
        if len(x) and x.max() / x.min() > 20.0:
            ax.set_xscale("log")
            ax.xaxis.set_minor_formatter(NullFormatter())   # no crowded minor labels
        else:   # within about a decade a log axis shows one label or none: linear, scientific labels
            ax.xaxis.set_major_locator(MaxNLocator(4))
            ax.ticklabel_format(axis="x", style="sci", scilimits=(-2, 3))
        ax.set_ylim(0, 1.02)
        ax.set_title(e, fontsize=9)
        ax.set_xlabel("RMSE θ_vect [deg]")
        ax.grid(True, which="both", alpha=0.3)
    for row in axes:
        row[0].set_ylabel("fraction of runs ≤ x [-]")
    handles, labels = axes.flat[0].get_legend_handles_labels()
    fig.legend(handles, labels, fontsize=7, loc="outside right upper", title="condition", title_fontsize=7)
    fig.suptitle("Empirical CDF of RMSE θ_vect per estimator, one curve per condition", fontsize=9)
    return _save(fig, path)


def fig_factors(c, table, cond, ests, path: Path) -> Path | None:
    """RMSE θ_vect against each sampled (distribution) factor, one panel per factor; None if the
    campaign samples none."""
    dists = [k for k, v in c.factors.items() if isinstance(v, dict)]
    if not dists:
        return None
    plt = _pyplot()
    from matplotlib.lines import Line2D

    fig, axes = plt.subplots(1, len(dists), figsize=(5.0 * len(dists) + 2.0, 4.2), squeeze=False,
                             layout="constrained")
    markers = "osD^v<>ph*P"
    colors = _colors()
    gs = groups(table, cond)
    for ax, k in zip(axes[0], dists):
        for j, (_label, _v, g) in enumerate(gs):
            for i, e in enumerate(ests):
                ax.plot(g[k], g[f"{e}.rmse_theta_deg"], markers[j % len(markers)], ms=4,
                        color=colors[i % len(colors)], alpha=0.8)
        (dist, _lim), = c.factors[k].items()
        ax.set_xscale("log" if dist == "loguniform" else "linear")
        ax.set_yscale("log")
        unit = _unit(c, k)
        ax.set_xlabel(f"{k}" + (f" [{unit}]" if unit else ""))
        ax.set_ylabel("RMSE θ_vect [deg]")
        ax.grid(True, which="both", alpha=0.3)
    handles = [Line2D([], [], color=colors[i % len(colors)], marker="o", ls="", label=e) for i, e in enumerate(ests)]
    handles += [Line2D([], [], color="k", marker=markers[j % len(markers)], ls="", label=label)
                for j, (label, _v, _g) in enumerate(gs)]
    fig.legend(handles=handles, fontsize=7, loc="outside right upper")
    fig.suptitle("RMSE θ_vect against each sampled factor (Latin hypercube)", fontsize=9)
    return _save(fig, path)


def _unit(c, name: str) -> str:
    """The unit of a ``COMPONENT.VARIABLE`` factor from the system's model description ('' if none)."""
    comp, _, var = name.partition(".")
    try:
        from orchestrator.cosim.ssp_loader import Workspace
        from orchestrator.master import RunConfig, plan_of

        with Workspace() as ws:
            plan = plan_of(RunConfig(c.system, components=[comp], stop_time_s=1.0), ws)
            from fmpy import read_model_description

            comp_ = next(x for x in plan.components if x.name == comp)
            md = read_model_description(comp_.unzip_dir)
            v = next(v for v in md.modelVariables if v.name == var)
            # the project's descriptions end "..., UNIT; valid: ..." (docs/interface.md)
            return v.unit or (v.description or "").split("; valid")[0].rpartition(", ")[2]
    except Exception:   # a label factor, a system that cannot be read here: no unit
        return ""


def tenfold(g, e: str):
    """The lowest rate above which every run of ``g`` has %θ(``e``) ≤ 10 % (10× better than
    discretization): ``(rate, how)`` with ``rate`` None if no such rate was measured, the lowest
    measured rate if all are, else the log-log interpolation of %θ = 10 % between the last run
    above 10 % and the next run."""
    g = g.sort_values("mean_body_rate_rad_s")
    g = g[np.isfinite(g[f"{e}.percent_theta"])]
    r = g["mean_body_rate_rad_s"].to_numpy()
    p = g[f"{e}.percent_theta"].to_numpy()
    if len(r) == 0:
        return None, "no run"
    good = p <= 10.0
    if good.all():
        return float(r[0]), f"at every measured rate (from {r[0]:.3g} rad/s, %θ = {p[0]:.3g} %)"
    if not good[-1]:
        return None, f"at no measured rate up to {r[-1]:.3g} rad/s (%θ = {p[-1]:.3g} % there)"
    k = int(np.flatnonzero(~good)[-1])
    f = math.log(p[k] / 10.0) / math.log(p[k] / p[k + 1])
    cross = math.exp(math.log(r[k]) + f * math.log(r[k + 1] / r[k]))
    return cross, (f"above ≈ {cross:.3g} rad/s (log-log interpolation of %θ = 10 % between the runs at "
                   f"{r[k]:.3g} rad/s, %θ = {p[k]:.3g} %, and {r[k + 1]:.3g} rad/s, %θ = {p[k + 1]:.3g} %)")


def tenfold_rates(table, cond, ests, rates=None) -> list[str]:
    """Per filter and condition: where it is 10× better than discretization, and which of the
    paper's regimes (at the rates ``rates`` its discretization errors imply) lie above that rate."""
    lines = []
    for label, _v, g in groups(table, cond):
        for e in ests:
            if e == "discretization" or f"{e}.percent_theta" not in g:
                continue
            cross, txt = tenfold(g, e)
            if rates:
                where = [f"{k} ({v:.3g} rad/s) " + ("above it" if cross is not None and v >= cross else "below it")
                         for k, v in rates.items()]
                txt += "; the paper's regimes: " + ", ".join(where)
            lines.append(f"- {e}, {label}: {txt}")
    return lines


def rate_table_md(table, cond, ests) -> str:
    """Every run's measured mean rate, RMSE θ_vect of discretization and %θ of the others."""
    others = [e for e in ests if e != "discretization"]
    lines = ["| condition | mean rate [rad/s] | discretization RMSE θ_vect [deg] | " +
             " | ".join(f"{e} %θ [%]" for e in others) + " |", "|---|---|---|" + "---|" * len(others)]
    for label, _v, g in groups(table, cond):
        for _, r in g.sort_values("mean_body_rate_rad_s").iterrows():
            lines.append(f"| {label} | {_fmt(r['mean_body_rate_rad_s'], 3)} | "
                         f"{_fmt(r.get('discretization.rmse_theta_deg'), 3)} | " +
                         " | ".join(_fmt(r[f"{e}.percent_theta"], 3) for e in others) + " |")
    return "\n".join(lines)


def spans_rates(table) -> bool:
    """Whether the runs' mean body rates span more than a decade (a rate sweep)."""
    r = table.loc[table["status"] == "ok", "mean_body_rate_rad_s"].to_numpy(float)
    r = r[np.isfinite(r) & (r > 0)]
    return len(r) >= 3 and r.max() / r.min() > 10.0


def pivot_md(c, table, cond, factor: str, ests, metric: str = "rmse_theta_deg") -> str:
    """Median (5–95 %) of ``metric`` per estimator and condition, one column per value of ``factor``."""
    values = list(dict.fromkeys(table[factor].dropna()))
    rest = [k for k in cond if k != factor]
    name = factor.split(".")[-1]
    lines = ["| condition | estimator | " + " | ".join(f"{name}={v}" for v in values) + " |",
             "|---|---|" + "---|" * len(values)]
    for label, _v, g in groups(table, rest):
        for e in ests:
            cells = []
            for v in values:
                x = g.loc[g[factor] == v, f"{e}.{metric}"].to_numpy(float)
                x = x[np.isfinite(x)]
                cells.append(f"{_fmt(np.median(x))} ({_fmt(np.percentile(x, 5), 3)}–{_fmt(np.percentile(x, 95), 3)})"
                             if len(x) else "–")
            lines.append(f"| {label} | {e} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def _empty_notes(table, ests) -> list[str]:
    """Why some figures of the table are NaN (the engine leaves meaningless figures empty)."""
    from orchestrator.campaign.engine import NOT_RESET, RESET_FILTER

    ok = table[table["status"] == "ok"]
    filt = [e for e in ests if f"{e}.convergence_time_s" in ok]
    notes = []
    if any(ok[f"{e}.rmse_theta_deg"].isna().any() for e in ests if e not in filt):
        notes.append(f"- An estimator other than the filters is empty in the runs where it is not reset: {NOT_RESET}.")
    if any(ok[f"{e}.convergence_time_s"].isna().any() for e in filt):
        notes.append("- A filter's convergence time and RMSE of dp_norm are empty in the runs with reset: "
                     f"{RESET_FILTER}. (A convergence time is also empty where the error never settles.)")
    if "discretization" in ests and ok["discretization.rmse_theta_deg"].isna().any():
        notes.append("- %θ is empty where discretization is not reset: a ratio to a hold that is never updated "
                     "means nothing.")
    return notes


def write_report(c) -> Path:
    import pandas as pd

    table = pd.read_parquet(c.out / "runs.parquet")
    ests = estimators(table)
    cond = conditions(c, table)
    figs = c.out / "figures"
    figs.mkdir(parents=True, exist_ok=True)
    n_ok = int((table["status"] == "ok").sum())
    parts = [f"# Campaign `{c.path.stem}`", "",
             f"{len(table)} runs: {n_ok} ok, {int((table['status'] == 'failed').sum())} failed, "
             f"{int((table['status'] == 'missing').sum())} missing. System `{c.system.name}`, "
             f"{c.duration_s:g} s per run, RMSEs over t ≥ {c.window_s:g} s. "
             f"Table: `runs.parquet` (one row per run). Total wall time of the runs "
             f"{table['wall_time_s'].sum():.0f} s.", "",
             "Statistics per condition: median, 5th–95th percentiles, bootstrap 95 % confidence interval "
             f"({BOOTSTRAP} resamples, percentile method) of the median, and the mean with its interval. "
             "*paper*: Table 4 (runs with the 1 Hz reset: RMSE θ_vect, and its ratio to discretization), "
             "Table 3 (RMSE θ_dp of the filters without reset) and the convergence times stated with Figure 9, "
             "in the condition's regime (data/paper/).", ""]
    if n_ok:
        filt = [e for e in ests if f"{e}.convergence_time_s" in table]

        def with_reset(v, e):   # conditions where every estimator is reset (the others: next section)
            return all(reset_in(c, v, x) for x in ests)

        def no_reset(v, e):
            return not reset_in(c, v, e)

        parts += ["## Runs with the 1 Hz reset", "",
                  stats_md(c, table, cond, "rmse_theta_deg", "RMSE θ_vect [deg] (paper: Table 4)", ests,
                           with_reset), "",
                  stats_md(c, table, cond, "percent_theta", "ratio to discretization %θ (Eq. 27) [%] "
                           "(paper: from Table 4)", [e for e in ests if e != "discretization"], with_reset), ""]
        nr = [stats_md(c, table, cond, "rmse_theta_deg", "true error: RMSE θ_vect [deg] (the paper gives none "
                       "without reset; its Table 3 is the filters' own θ_dp, below)", filt, no_reset),
              stats_md(c, table, cond, "rmse_dp_norm_deg", "RMSE θ_dp = |dp| [deg] (paper: Table 3)", filt, no_reset),
              stats_md(c, table, cond, "convergence_time_s", "convergence time [s] (paper: the text with Figure 9; "
                       "ours: the last time the 1 s moving RMS of θ_vect exceeds twice its RMS over the run's second "
                       "half)", filt, no_reset),
              stats_md(c, table, cond, "percent_theta", "ratio to discretization %θ [%] (discretization with its "
                       "1 Hz reset)", filt, no_reset)]
        nr = [x for x in nr if x]
        if nr:
            parts += ["## The filters without reset (convergence)", ""]
            for x in nr:
                parts += [x, ""]
        if "plant.torque_knowledge" in cond:
            parts += ["## Torque knowledge", "",
                      "Median (5–95 %) RMSE θ_vect [deg] with each torque the plant sends USQUESD (0 the true "
                      "total torque, 1 the actuators as commanded, 2 zero); the other estimators do not use it.", "",
                      pivot_md(c, table, cond, "plant.torque_knowledge",
                               [e for e in ("propagation", "usque", "usquesd") if e in ests]), ""]
        notes = _empty_notes(table, ests)
        if notes:
            parts += ["## Empty figures (NaN in the table)", "", *notes, ""]
        rates = paper_rates(table)
        parts += ["## Body rate", "",
                  f"Measured RMSE(discretization) / mean rate: {rate_factor(table):.4g} s (1/√3 = 0.5774 s for a "
                  "1 s hold at a constant rate). The paper's discretization RMSEs imply " +
                  ", ".join(f"{r:.3g} rad/s ({k})" for k, r in rates.items()) + ".", ""]
        if spans_rates(table):
            parts += ["Where each estimator is 10× better than discretization (%θ ≤ 10 % in every run at and above "
                      "the rate), from these runs:", "", *tenfold_rates(table, cond, ests, rates), "",
                      "The runs (%θ = RMSE θ_vect as a percentage of discretization's, Eq. 27):", "",
                      rate_table_md(table, cond, ests), ""]
        f1 = fig_box(table, cond, ests, figs / "box_rmse.png")
        f2 = fig_rate(table, cond, ests, figs / "rmse_vs_rate.png")
        f3 = fig_cdf(table, cond, ests, figs / "cdf_rmse.png")
        f4 = fig_factors(c, table, cond, ests, figs / "rmse_vs_factors.png")
        parts += ["## Figures", "",
                  f"![RMSE θ_vect per estimator and condition]({f1.relative_to(c.out)})", "",
                  "Box plots of RMSE θ_vect per estimator, one panel per condition (log scale).", "",
                  f"![RMSE against body rate]({f2.relative_to(c.out)})", "",
                  "RMSE θ_vect against the mean body rate over the window, log-log; the crosses are the paper's "
                  "Table 4 values at the rates its discretization errors imply (dotted lines).", "",
                  f"![Empirical CDF]({f3.relative_to(c.out)})", "",
                  "Empirical CDF of RMSE θ_vect, one panel per estimator, one curve per condition.", ""]
        if f4:
            parts += [f"![RMSE against the sampled factors]({f4.relative_to(c.out)})", "",
                      "RMSE θ_vect against each sampled factor of the Latin hypercube, one marker per condition.", ""]
    bad = table[table["status"] != "ok"]
    if len(bad):
        parts += ["## Runs that did not finish", "", "| index | key | status | error |", "|---|---|---|---|"]
        parts += [f"| {r['index']} | `{r['key']}` | {r['status']} | {str(r['error'] or '')[:200]} |"
                  for _, r in bad.iterrows()]
        parts.append("")
    parts += ["## Campaign file", "", "```toml", c.text.rstrip(), "```", ""]
    path = c.out / "campaign_report.md"
    path.write_text("\n".join(parts))
    return path
