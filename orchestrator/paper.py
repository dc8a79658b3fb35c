"""The paper's published figures and scenarios, read from ``data/paper/`` (no FMI).

Garbagnati, Rüddenklau, Schmidt, SSC25-RAVIII-06. Each file holds one table as printed:

- ``table2.csv``: Table 2, the filters' tuning and initial values as printed, each with the unit
  the project reads it in (``as_printed`` says where that is a reading) for one regime or both;
- ``table4.csv``: Table 4, per algorithm ``||RMSE q_err||`` (dimensionless) and RMSE of
  theta_vect (deg) in the dynamic and nominal regimes (1 Hz resets, RMSE after 200 s);
- ``table3.csv``: Table 3, the filters' RMSE of theta_dp = ||dp|| (Eq. 24, deg) per regime,
  with the convergence times read in the text beside Figure 9 (s);
- ``eq27.csv``: Eq. 27's %theta (USQUE's RMSE theta_vect as a percentage of discretization's);
- ``computation.csv``: the MATLAB tic-toc total per 800 s run (s) and its number of 200 Hz steps;
- ``scenarios.toml``: the two regimes' plant initial state and control mode (the SSP parameter
  sets are generated from it by ``orchestrator.ssp_gen``).
"""

from __future__ import annotations

import csv
from functools import cache

import tomllib

from estimator_src import tuning

DATA_DIR = tuning.DATA_DIR
REGIMES = tuning.REGIMES


def _rows(name: str) -> list[dict[str, str]]:
    with open(DATA_DIR / name, newline="") as f:
        return list(csv.DictReader(f))


table2 = tuning.table2
"""Table 2 in SI: ``{filter: {regime: {field: value}}}`` (read by ``estimator_src.tuning``, whose presets
it is, and which the estimator FMUs carry)."""


@cache
def table4() -> dict[str, dict[str, float]]:
    """Table 4: ``{algorithm: {"rmse_q_err_norm_dynamic": ..., "rmse_theta_deg_nominal": ..., ...}}``."""
    return {r.pop("algorithm"): {k: float(v) for k, v in r.items()} for r in _rows("table4.csv")}


@cache
def table3() -> dict[str, dict[str, dict[str, float]]]:
    """Table 3: ``{filter: {regime: {"rmse_dp_norm_deg": ..., "convergence_time_s": ...}}}``."""
    out: dict = {}
    for r in _rows("table3.csv"):
        out.setdefault(r["filter"], {})[r["regime"]] = {k: float(r[k]) for k in ("rmse_dp_norm_deg",
                                                                                   "convergence_time_s")}
    return out


@cache
def percent_theta() -> dict[str, dict[str, float]]:
    """Eq. 27: ``{algorithm: {regime: percent}}``."""
    out: dict = {}
    for r in _rows("eq27.csv"):
        out.setdefault(r["algorithm"], {})[r["regime"]] = float(r["percent_theta"])
    return out


@cache
def wall_per_step_us() -> dict[str, float]:
    """The MATLAB run time of each filter per 200 Hz step, µs."""
    return {r["filter"]: float(r["matlab_run_s"]) / float(r["run_steps"]) * 1e6 for r in _rows("computation.csv")}


@cache
def _scenarios() -> dict:
    with open(DATA_DIR / "scenarios.toml", "rb") as f:
        return tomllib.load(f)


def scenario(regime: str) -> dict:
    """The plant's parameter values of ``regime`` (a copy; keys are plant FMU parameter names)."""
    data = _scenarios()
    if regime not in REGIMES:
        raise ValueError(f"unknown regime {regime!r}; known: {list(REGIMES)}")
    return {k: (list(v) if isinstance(v, list) else v) for k, v in data[regime].items()}


def stop_time_s() -> float:
    """The duration of both scenarios, s."""
    return float(_scenarios()["stop_time_s"])
