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
BOOTSTRAP = 2000
DEG = math.pi / 180.0


def paper_table4() -> dict:
    """The paper's Table 4 RMSE θ_vect (deg) by estimator and regime, from where the project keeps it."""
    from orchestrator import report

    t = report.PAPER_TABLE4
    return {e: {"dynamic": v[2], "nominal": v[3]} for e, v in t.items()}


def paper_convergence() -> tuple[dict, dict]:
    """Table 3 (RMSE of dp_norm, deg) and Figure 9's convergence times (s) of the paper."""
    from orchestrator import report

    t3 = {f: {"dynamic": v[0], "nominal": v[1]} for f, v in report.PAPER_TABLE3.items()}
    return t3, report.PAPER_CONVERGENCE_S


def summary(x: np.ndarray, rng: np.random.Generator) -> dict:
    x = np.asarray(x, float)
    x = x[np.isfinite(x)]
    if len(x) == 0:
        return {"n": 0}
    boot = rng.choice(x, size=(BOOTSTRAP, len(x)), replace=True).mean(axis=1)
    return {"n": len(x), "mean": float(x.mean()), "median": float(np.median(x)), "p5": float(np.percentile(x, 5)),
            "p95": float(np.percentile(x, 95)), "ci_lo": float(np.percentile(boot, 2.5)),
            "ci_hi": float(np.percentile(boot, 97.5))}


def conditions(c, table) -> list[str]:
    """The list factors that define a condition (not the seed, not sampled or derived values)."""
    import re

    swept = {n for e in c.derived.values() for n in re.findall(r"[A-Za-z_][A-Za-z0-9_]*", e)}
    return [k for k, v in c.factors.items() if isinstance(v, list) and k != "plant.seed" and k not in swept
            and table[k].nunique() < len(table)]


def estimators(table) -> list[str]:
    found = {k.split(".")[0] for k in table.columns if k.endswith(".rmse_theta_deg")}
    return [e for e in ESTIMATOR_ORDER if e in found] + sorted(found - set(ESTIMATOR_ORDER))


def _label(cond: list[str], values) -> str:
    if not cond:
        return "all runs"
    return ", ".join(f"{k.split('.')[-1]}={v}" for k, v in zip(cond, values))


def groups(table, cond):
    ok = table[table["status"] == "ok"]
    if not cond:
        return [("all runs", ok)]
    return [(_label(cond, k if isinstance(k, tuple) else (k,)), g) for k, g in ok.groupby(cond, sort=False)]


def _fmt(x, digits=4) -> str:
    return "–" if x is None or not np.isfinite(x) else f"{x:.{digits}g}"


def stats_md(table, cond, metric: str, title: str, ests) -> str:
    rng = np.random.default_rng(0)
    lines = [f"**{title}**", "", "| condition | estimator | n | mean | median | 5 % | 95 % | 95 % CI of the mean |",
             "|---|---|---|---|---|---|---|---|"]
    for label, g in groups(table, cond):
        for e in ests:
            col = f"{e}.{metric}"
            if col not in g:
                continue
            s = summary(g[col].to_numpy(), rng)
            if s["n"] == 0:
                continue
            lines.append(f"| {label} | {e} | {s['n']} | {_fmt(s['mean'])} | {_fmt(s['median'])} | {_fmt(s['p5'])} | "
                         f"{_fmt(s['p95'])} | [{_fmt(s['ci_lo'])}, {_fmt(s['ci_hi'])}] |")
    return "\n".join(lines)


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
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    fig.clf()
    _pyplot().close(fig)
    return path


def fig_box(table, cond, ests, path: Path) -> Path:
    plt = _pyplot()

    gs = groups(table, cond)
    ncol = min(4, len(gs))
    nrow = math.ceil(len(gs) / ncol)
    fig, axes = plt.subplots(nrow, ncol, figsize=(max(5, 3.2 * ncol), 3.6 * nrow), sharey=True, squeeze=False)
    for ax in axes.flat[len(gs):]:
        ax.set_visible(False)
    for ax, (label, g) in zip(axes.flat, gs):
        data = [g[f"{e}.rmse_theta_deg"].dropna().to_numpy() for e in ests]
        ax.boxplot(data, whis=(5, 95))
        ax.set_xticks(range(1, len(ests) + 1), [e[:6] for e in ests], rotation=45)
        ax.set_yscale("log")
        ax.set_title(label, fontsize=8)
        ax.grid(True, which="both", alpha=0.3)
    for row in axes:
        row[0].set_ylabel("RMSE θ_vect [deg]")
    fig.suptitle("RMSE θ_vect per estimator and condition (box: quartiles, whiskers: 5-95 %)", fontsize=9)
    return _save(fig, path)


def fig_rate(table, cond, ests, path: Path) -> Path:
    plt = _pyplot()
    from matplotlib.lines import Line2D

    fig, ax = plt.subplots(figsize=(10, 5.5))
    markers = "osD^v<>ph*P"
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    gs = groups(table, cond)
    for j, (_label, g) in enumerate(gs):
        for i, e in enumerate(ests):
            ax.loglog(g["mean_body_rate_rad_s"], g[f"{e}.rmse_theta_deg"], markers[j % len(markers)], ms=4,
                      color=colors[i % len(colors)], alpha=0.7)
    rates = paper_rates(table)
    paper = paper_table4()
    for i, e in enumerate(ests):
        if e in paper:
            ax.loglog([rates["dynamic"], rates["nominal"]], [paper[e]["dynamic"], paper[e]["nominal"]], "X",
                      ms=10, mec="k", color=colors[i % len(colors)])
    for regime, r in rates.items():
        ax.axvline(r, color="gray", ls=":", lw=1)
        ax.text(r, ax.get_ylim()[1], f" paper {regime}\n {r:.3g} rad/s", fontsize=7, va="top")
    ax.set_xlabel("mean body rate over the window |ω| [rad/s]")
    ax.set_ylabel("RMSE θ_vect [deg]")
    ax.set_title("RMSE against body rate; X: the paper's Table 4 at the rates its discretization RMSE implies",
                 fontsize=8)
    ax.grid(True, which="both", alpha=0.3)
    handles = [Line2D([], [], color=colors[i % len(colors)], marker="o", ls="", label=e) for i, e in enumerate(ests)]
    handles += [Line2D([], [], color="k", marker=markers[j % len(markers)], ls="", label=label)
                for j, (label, _) in enumerate(gs)]
    handles.append(Line2D([], [], color="gray", marker="X", ms=9, mec="k", ls="", label="paper, Table 4"))
    ax.legend(handles=handles, fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    return _save(fig, path)


def fig_cdf(table, cond, ests, path: Path) -> Path:
    plt = _pyplot()

    fig, ax = plt.subplots(figsize=(11, 5))
    styles = ["-", "--", ":", "-."]
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for j, (label, g) in enumerate(groups(table, cond)):
        for i, e in enumerate(ests):
            x = np.sort(g[f"{e}.rmse_theta_deg"].dropna().to_numpy())
            if len(x):
                ax.step(x, np.arange(1, len(x) + 1) / len(x), where="post", ls=styles[j % len(styles)],
                        color=colors[i % len(colors)], label=f"{e} ({label})")
    ax.set_xscale("log")
    ax.set_xlabel("RMSE θ_vect [deg]")
    ax.set_ylabel("fraction of runs with RMSE ≤ x")
    ax.set_title("Empirical CDF of RMSE θ_vect per estimator and condition", fontsize=9)
    ax.grid(True, which="both", alpha=0.3)
    n = len(ax.get_lines())
    ax.legend(fontsize=6, loc="upper left", bbox_to_anchor=(1.01, 1.0), ncol=1 + n // 22)
    return _save(fig, path)


def tenfold_rates(table, cond, ests, rates=None) -> list[str]:
    """Per filter and condition: the lowest measured rate above which every run is 10× better than
    discretization (%θ ≤ 10 %), from the runs themselves."""
    lines = []
    for label, g in groups(table, cond):
        g = g.sort_values("mean_body_rate_rad_s")
        for e in ests:
            col = f"{e}.percent_theta"
            if e == "discretization" or col not in g:
                continue
            good = (g[col] <= 10.0).to_numpy()
            cross = 0.0
            r = g["mean_body_rate_rad_s"].to_numpy()
            if good.all():
                txt = f"at every measured rate (from {r[0]:.3g} rad/s)"
            elif not good[-1]:
                txt = f"at no measured rate up to {r[-1]:.3g} rad/s"
            else:
                k = np.flatnonzero(~good)[-1]
                p = g[col].to_numpy()
                # log-log interpolation of %θ = 10 % between the two runs around it
                f = math.log(p[k] / 10.0) / math.log(p[k] / p[k + 1]) if p[k + 1] > 0 and p[k] > p[k + 1] else 1.0
                cross = math.exp(math.log(r[k]) + f * math.log(r[k + 1] / r[k]))
                txt = (f"above ≈ {cross:.3g} rad/s (log-log interpolation between the runs at {r[k]:.3g} rad/s, "
                       f"%θ = {p[k]:.3g} %, and {r[k + 1]:.3g} rad/s, %θ = {p[k + 1]:.3g} %)")
            if rates:
                above = [k for k, v in rates.items() if good[-1] and (good.all() or v > cross)]
                txt += ("; the paper's " + (" and ".join(above) if above else "no") + " regime lies above it"
                        if not (not good[-1]) else "")
            lines.append(f"- {e}, {label}: {txt}")
    return lines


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
             f"{table['wall_time_s'].sum():.0f} s.", ""]
    if n_ok:
        parts += [stats_md(table, cond, "rmse_theta_deg", "RMSE θ_vect [deg]", ests), "",
                  stats_md(table, cond, "percent_theta", "ratio to discretization %θ (Eq. 27) [%]",
                           [e for e in ests if e != "discretization"]), ""]
        filt = [e for e in ests if f"{e}.convergence_time_s" in table]
        if filt:
            t3, conv = paper_convergence()
            parts += [stats_md(table, cond, "convergence_time_s", "convergence time [s] (meaningful for the runs "
                               "without reset)", filt), "",
                      stats_md(table, cond, "rmse_dp_norm_deg", "RMSE dp_norm [deg] (Table 3's figure)", filt), "",
                      "The paper: Table 3 RMSE dp_norm " + "; ".join(
                          f"{f} {t3[f]['dynamic']:.4g}° dynamic, {t3[f]['nominal']:.4g}° nominal" for f in filt
                          if f in t3) + "; Figure 9 convergence " + "; ".join(
                          f"{f} ~{conv[f]['dynamic']:.0f} s dynamic, ~{conv[f]['nominal']:.0f} s nominal"
                          for f in filt if f in conv) + ".", ""]
        rates = paper_rates(table)
        parts += ["## Body rate", "",
                  f"Measured RMSE(discretization) / mean rate: {rate_factor(table):.4g} s (1/√3 = 0.5774 s for a "
                  "1 s hold). The paper's discretization RMSEs imply " +
                  ", ".join(f"{r:.3g} rad/s ({k})" for k, r in rates.items()) + ".", "",
                  "Where each filter is 10× better than discretization (%θ ≤ 10 %), from these runs:", "",
                  *tenfold_rates(table, cond, ests, rates), ""]
        f1 = fig_box(table, cond, ests, figs / "box_rmse.png")
        f2 = fig_rate(table, cond, ests, figs / "rmse_vs_rate.png")
        f3 = fig_cdf(table, cond, ests, figs / "cdf_rmse.png")
        parts += ["## Figures", "",
                  f"![RMSE θ_vect per estimator and condition]({f1.relative_to(c.out)})", "",
                  "Box plots of RMSE θ_vect per estimator, one panel per condition (log scale).", "",
                  f"![RMSE against body rate]({f2.relative_to(c.out)})", "",
                  "RMSE θ_vect against the mean body rate over the window, log-log; the crosses are the paper's "
                  "Table 4 values at the rates its discretization errors imply (dotted lines).", "",
                  f"![Empirical CDF]({f3.relative_to(c.out)})", "",
                  "Empirical CDF of RMSE θ_vect per estimator and condition.", ""]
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
