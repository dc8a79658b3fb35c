"""The paper's error metrics on recorded runs (knows nothing of FMI).

Definitions (paper, "Simulation and Analysis of the Attitude Estimation Methods"):

- Eq. 25, quaternion error ``q_err = q_hat - q_true`` with ``q_hat`` first put in the hemisphere
  of ``q_true`` (``q_hat := -q_hat`` if ``q_hat . q_true < 0``; docs/interface.md), so that the double cover
  does not count as an error. ``||RMSE_q_err||`` is the Euclidean norm of the four per-component
  RMSEs over the evaluation window.
- Eq. 26, ``theta_vect = 2 asin(|d rho|)`` of ``dq = q_true (x) q_hat^-1``, computed in the
  equivalent ``2 atan2(|d rho|, |dq4|)`` form (``lct_common.attitude.error_angles``), in degrees.
- Eq. 27, ``%theta = RMSE_theta(algorithm) / RMSE_theta(discretization) * 100``.
- Table 3: RMSE of ``theta_dp = ||dp||`` (Eq. 24, the filter's ``dp_norm`` output) in the runs
  without reset, and beside it the RMSE of the true ``theta_vect`` of the same runs.

The truth is the plant's ``q_true`` (the paper's "actual" ``q_ADCS`` of its baseline model).
Every RMSE is taken over ``t >= window_s`` (default 200 s, the paper's convergence window),
the same window for every algorithm.

Convergence time (Figure 9's "converged after about 140 s"): the earliest time after which the
1 s moving RMS of ``theta_vect`` stays below ``factor`` (default 2) times the RMSE of the last
half of the run. It is a reading of the paper's eyeballed figure, stated in the report.
"""

from __future__ import annotations

import numpy as np

from lct_common.attitude import error_angles

DEG = 180.0 / np.pi
DEFAULT_WINDOW_S = 200.0


def aligned(q_true: np.ndarray, q_hat: np.ndarray) -> np.ndarray:
    """``q_hat`` row by row put in the hemisphere of ``q_true``."""
    s = np.where(np.einsum("ij,ij->i", q_hat, q_true) < 0.0, -1.0, 1.0)
    return q_hat * s[:, None]


def theta_vect_deg(q_true: np.ndarray, q_hat: np.ndarray) -> np.ndarray:
    """Eq. 26 per sample, degrees."""
    return error_angles(q_true, q_hat) * DEG


def rmse(x: np.ndarray, axis=0) -> np.ndarray:
    return np.sqrt(np.mean(np.square(x), axis=axis))


def window_mask(t: np.ndarray, window_s: float) -> np.ndarray:
    m = t >= window_s - 1e-9
    if not m.any():
        raise ValueError(f"no sample at or after the {window_s} s window (run ends at {t[-1]:.3f} s)")
    return m


def estimator_errors(run, name: str, window_s: float = DEFAULT_WINDOW_S) -> dict:
    """Eq. 25-26 figures of one estimator of a run (``run``: ``col``/``block`` accessors)."""
    t = run.col("time")
    q_true = run.block("plant.q_true", 4)
    q_hat = run.block(f"{name}.q_hat", 4)
    m = window_mask(t, window_s)
    q_err = aligned(q_true, q_hat) - q_true
    theta = theta_vect_deg(q_true, q_hat)
    return {
        "rmse_q_err_norm": float(np.linalg.norm(rmse(q_err[m]))),
        "rmse_q_err": rmse(q_err[m]).tolist(),
        "rmse_theta_deg": float(rmse(theta[m])),
        "max_theta_deg": float(theta[m].max()),
        "mean_theta_deg": float(theta[m].mean()),
    }


def convergence_time_s(t: np.ndarray, theta: np.ndarray, factor: float = 2.0, span_s: float = 1.0) -> float:
    """See the module docstring; NaN if the error never settles."""
    if len(t) < 3:
        return float("nan")
    dt = float(t[1] - t[0])
    n = max(1, round(span_s / dt))
    sq = np.convolve(np.square(theta), np.ones(n) / n, mode="valid")
    mov = np.sqrt(sq)
    tm = t[n - 1:]
    final = float(rmse(theta[len(theta) // 2:]))
    above = np.flatnonzero(mov > factor * final)
    if len(above) == 0:
        return float(tm[0])
    k = above[-1] + 1
    return float(tm[k]) if k < len(tm) else float("nan")


def table4(run, estimators, window_s: float = DEFAULT_WINDOW_S) -> dict:
    """Table 4 (one regime): Eq. 25-26 figures per estimator and Eq. 27's %theta."""
    rows = {e: estimator_errors(run, e, window_s) for e in estimators}
    base = rows.get("discretization", {}).get("rmse_theta_deg")
    for r in rows.values():
        r["percent_theta"] = 100.0 * r["rmse_theta_deg"] / base if base else float("nan")
    return rows


def table3(run, filters, window_s: float = DEFAULT_WINDOW_S) -> dict:
    """Table 3 (one regime, a run without reset): RMSE of ``dp_norm`` and of the true error."""
    t = run.col("time")
    m = window_mask(t, window_s)
    q_true = run.block("plant.q_true", 4)
    out = {}
    for f in filters:
        theta = theta_vect_deg(q_true, run.block(f"{f}.q_hat", 4))
        dp = run.col(f"{f}.dp_norm") * DEG
        # the first row is the initial output, before any update: no dp yet
        out[f] = {
            "rmse_dp_norm_deg": float(rmse(dp[m])),
            "rmse_theta_deg": float(rmse(theta[m])),
            "convergence_time_s": convergence_time_s(t, theta),
            "initial_theta_deg": float(theta[0]),
        }
    return out


def wall_time_per_step(timing: dict, names) -> dict:
    """Each component's wall time per step (µs) measured inside the run: doStep, and with the I/O."""
    comps = timing.get("components", {})
    return {n: {"do_step_us": comps[n]["do_step_us"], "total_us": comps[n]["do_step_us"] + comps[n]["get_set_us"]}
            for n in names if n in comps}
