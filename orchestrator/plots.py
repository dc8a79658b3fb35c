"""The paper's Figures 7-12 from recorded runs, as PNG (matplotlib, Agg; knows nothing of FMI).

- Figure 7 / 8: the plant's true body rates and attitude quaternion, dynamic / nominal regime.
- Figure 9: USQUE (and USQUESD) without reset against the truth, nominal above, dynamic below,
  with the attitude error on a log scale beside each.
- Figure 10: square roots of the traces of the filters' covariance blocks, nominal regime,
  semi-logarithmic.
- Figure 11 / 12: ``theta_vect`` (Eq. 26) of the five algorithms, nominal / dynamic, log scale,
  with a zoom on the first 100 s and on 5 s at mid-run.

Overview panels thin the 200 Hz samples to at most ``_MAX_POINTS`` per line; zoom panels
show every sample.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from orchestrator.metrics import DEG, theta_vect_deg  # noqa: E402

_MAX_POINTS = 40_000
LABELS = {"discretization": "discretization", "extrapolation": "linear extrapolation",
          "propagation": "quaternion propagation", "usque": "USQUE", "usquesd": "USQUESD"}
COLORS = {"discretization": "tab:gray", "extrapolation": "tab:orange", "propagation": "tab:green",
          "usque": "tab:blue", "usquesd": "tab:red"}
Q_COLORS = ("tab:blue", "tab:orange", "tab:green", "tab:red")


def _thin(n: int) -> slice:
    return slice(None, None, max(1, n // _MAX_POINTS))


def _save(fig, path: Path) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def fig_plant(run, regime: str, path: Path, number: int) -> Path:
    """Figure 7 (dynamic) / 8 (nominal): true body rates and quaternion of the plant."""
    t = run.col("time")
    s = _thin(len(t))
    w = run.block("plant.omega_true", 3)
    q = run.block("plant.q_true", 4)
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(9, 6.5), sharex=True)
    for i in range(3):
        a1.plot(t[s], w[s, i], lw=0.9, label=f"$\\omega_{'xyz'[i]}$")
    a1.set_ylabel("body rate $\\omega$ [rad/s]")
    a1.legend(loc="upper right", ncol=3)
    a1.grid(alpha=0.3)
    for i in range(4):
        a2.plot(t[s], q[s, i], lw=0.9, color=Q_COLORS[i], label=f"$q_{i + 1}$")
    a2.set_ylabel("attitude quaternion $q_{BN}$ [-]")
    a2.set_xlabel("time [s]")
    a2.legend(loc="upper right", ncol=4)
    a2.grid(alpha=0.3)
    fig.suptitle(f"Figure {number}: plant angular velocity and quaternions, {regime} regime")
    fig.tight_layout()
    return _save(fig, path)


def fig9(conv_nominal, conv_dynamic, path: Path, filters=("usque", "usquesd")) -> Path:
    """Figure 9: USQUE without reset against the truth (nominal above, dynamic below)."""
    fig, axes = plt.subplots(2, 2, figsize=(12, 7.5), gridspec_kw={"width_ratios": [1.6, 1]})
    legend_ax = None  # the quaternion legend goes on the first panel that has a run
    for row, (run, regime) in enumerate(((conv_nominal, "nominal"), (conv_dynamic, "dynamic"))):
        aq, ae = axes[row]
        if run is None:
            aq.set_axis_off()
            ae.set_axis_off()
            continue
        t = run.col("time")
        s = _thin(len(t))
        q_true = run.block("plant.q_true", 4)
        q_hat = run.block("usque.q_hat", 4)
        q_hat = q_hat * np.where(np.einsum("ij,ij->i", q_hat, q_true) < 0, -1.0, 1.0)[:, None]
        first = legend_ax is None
        for i in range(4):
            aq.plot(t[s], q_true[s, i], color=Q_COLORS[i], lw=1.6, alpha=0.45,
                    label=f"$q_{i + 1}$ true" if first else None)
            aq.plot(t[s], q_hat[s, i], color=Q_COLORS[i], lw=0.8, ls="--",
                    label=f"$\\hat q_{i + 1}$ USQUE" if first else None)
        if first:
            legend_ax = aq
        aq.set_ylabel("quaternion [-]")
        aq.set_title(f"{regime} regime, USQUE without reset")
        aq.grid(alpha=0.3)
        for f in filters:
            if run.has(f"{f}.q_hat[1]"):
                th = theta_vect_deg(q_true, run.block(f"{f}.q_hat", 4))
                ae.semilogy(t[s], np.maximum(th[s], 1e-8), lw=0.7, color=COLORS[f], label=LABELS[f])
        ae.set_ylim(bottom=1e-4)
        ae.set_ylabel("$\\vartheta_{vect}$ [deg]")
        ae.set_title(f"{regime}: attitude error without reset")
        ae.grid(alpha=0.3, which="both")
        ae.legend(loc="upper right")
    if legend_ax is not None:
        legend_ax.legend(loc="upper right", ncol=4, fontsize=7)
    for a in axes[1]:
        a.set_xlabel("time [s]")
    fig.suptitle("Figure 9: convergence of the filters' quaternions to the true ones (no reset)")
    fig.tight_layout()
    return _save(fig, path)


def fig10(conv_nominal, path: Path) -> Path:
    """Figure 10: square roots of the traces of the covariance blocks, nominal, semi-log."""
    t = conv_nominal.col("time")
    s = _thin(len(t))
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(12, 4.5))
    if conv_nominal.has("usque.sigma_att"):
        a1.semilogy(t[s], conv_nominal.col("usque.sigma_att")[s] * DEG, label="attitude error $\\delta p$ [deg]")
        a1.semilogy(t[s], conv_nominal.col("usque.sigma_bias")[s] * DEG * 3600.0, label="gyro bias $\\beta$ [deg/h]")
    a1.set_title("USQUE")
    if conv_nominal.has("usquesd.sigma_att"):
        a2.semilogy(t[s], conv_nominal.col("usquesd.sigma_att")[s] * DEG, label="attitude error $\\delta p$ [deg]")
        a2.semilogy(t[s], conv_nominal.col("usquesd.sigma_omega")[s] * DEG, label="body rate $\\omega$ [deg/s]")
    a2.set_title("USQUESD")
    for a in (a1, a2):
        a.set_xlabel("time [s]")
        a.set_ylabel("$\\sqrt{\\mathrm{tr}\\,P_{block}}$")
        a.grid(alpha=0.3, which="both")
        if a.get_legend_handles_labels()[0]:
            a.legend(loc="upper right")
        else:
            a.text(0.5, 0.5, "not run", transform=a.transAxes, ha="center", va="center", color="gray")
    fig.suptitle("Figure 10: square roots of the traces of the sub-covariances, nominal regime, no reset")
    fig.tight_layout()
    return _save(fig, path)


def fig_theta(run, regime: str, path: Path, number: int, estimators) -> Path:
    """Figure 11 (nominal) / 12 (dynamic): theta_vect of every algorithm, with zooms."""
    t = run.col("time")
    q_true = run.block("plant.q_true", 4)
    th = {e: np.maximum(theta_vect_deg(q_true, run.block(f"{e}.q_hat", 4)), 1e-7) for e in estimators}
    fig = plt.figure(figsize=(12, 8))
    gs = fig.add_gridspec(2, 2, height_ratios=[1.2, 1])
    top = fig.add_subplot(gs[0, :])
    z1 = fig.add_subplot(gs[1, 0])
    z2 = fig.add_subplot(gs[1, 1])
    s = _thin(len(t))
    for e in estimators:
        top.semilogy(t[s], th[e][s], lw=0.6, color=COLORS.get(e), label=LABELS.get(e, e))
    top.set_title(f"whole run ({t[-1]:.0f} s)")
    mid = 0.5 * t[-1]
    for ax, (lo, hi), title in ((z1, (0.0, min(100.0, t[-1])), "zoom: first 100 s"),
                                (z2, (mid, min(mid + 5.0, t[-1])), "zoom: 5 s at mid-run")):
        m = (t >= lo) & (t <= hi)
        for e in estimators:
            ax.semilogy(t[m], th[e][m], lw=0.7, color=COLORS.get(e), label=LABELS.get(e, e))
        ax.set_title(title)
        ax.set_xlim(lo, hi)
    lo_y = max(1e-7, 0.5 * float(np.percentile(np.concatenate(list(th.values())), 0.5)))
    for ax in (top, z1, z2):
        ax.set_ylim(bottom=lo_y)
        ax.set_xlabel("time [s]")
        ax.set_ylabel("$\\vartheta_{vect}$ [deg]")
        ax.grid(alpha=0.3, which="both")
    top.legend(loc="upper right", ncol=5, fontsize=8)
    fig.suptitle(f"Figure {number}: $\\vartheta_{{vect}}$ of the estimators, {regime} regime (1 Hz ADCS resets)")
    fig.tight_layout()
    return _save(fig, path)
