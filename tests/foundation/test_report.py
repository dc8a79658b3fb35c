"""The report's conclusions follow the numbers it is given, and its paper figures are the data files'."""

from __future__ import annotations

import csv
import math

from orchestrator import paper, report

ALGOS = ("discretization", "extrapolation", "propagation", "usque", "usquesd")


def _run(theta: dict[str, float]) -> dict:
    return {"status": "ok", "table4": {e: {"rmse_theta_deg": t, "rmse_q_err_norm": math.radians(t) / 2,
                                           "percent_theta": 100 * t / theta["discretization"]}
                                       for e, t in theta.items()}}


FOLLOWING = {"discretization": 0.1, "extrapolation": 0.03, "propagation": 0.01, "usque": 0.0101, "usquesd": 0.0099}
"""Filters within 1 % of propagation (they follow the gyro)."""
BEATING = {"discretization": 0.1, "extrapolation": 0.03, "propagation": 0.01, "usque": 0.002, "usquesd": 0.001}
"""Filters five and ten times better than propagation."""


def _report(tmp_path, results) -> str:
    return report.write_report(tmp_path, results, {"seed": 1}).read_text()


def test_the_filters_follow_the_gyro_is_said_only_when_they_do(tmp_path):
    following = _report(tmp_path, {"dynamic": _run(FOLLOWING), "nominal": _run(FOLLOWING)})
    beating = _report(tmp_path, {"dynamic": _run(BEATING), "nominal": _run(BEATING)})
    assert "Within 10 % of gyro propagation" in following
    assert "Within 10 % of gyro propagation" not in beating
    # our ratios propagation / filter are in the table: 0.01 / 0.002 = 5 and 0.01 / 0.001 = 10
    assert "| dynamic | 2.7 | 5 | 2.68 | 10 |" in beating


def test_nothing_is_concluded_of_runs_that_did_not_happen(tmp_path):
    text = _report(tmp_path, {"dynamic": _run(BEATING)})
    assert "| nominal |" not in text.split("### Propagation and the filters")[1].split("###")[0]
    consistent = text.split("## The filters with the `consistent` tuning: not run")[1].split("##")[0]
    assert "beats" not in consistent and "USQUESD" not in consistent
    assert "determined" not in text.split("## Table 3")[0].split("## Table 4")[1].lower().replace(
        "adcs sending the truth", "")


def test_the_determined_floor_is_stated_only_when_every_estimator_pays_it(tmp_path):
    floor = {e: max(t, 0.1) for e, t in BEATING.items()}
    worse = _report(tmp_path, {"dynamic": _run(BEATING), "dynamic_determined": _run(floor)})
    same = _report(tmp_path, {"dynamic": _run(BEATING), "dynamic_determined": _run(BEATING)})
    assert "more than twice worse with the determined attitude (smallest error of all: 0.1° dynamic)" in worse
    assert "more than twice worse" not in same


def test_paper_figures_in_the_report_are_the_data_files(tmp_path):
    with open(paper.DATA_DIR / "table4.csv", newline="") as f:
        rows = {r["algorithm"]: r for r in csv.DictReader(f)}
    assert set(rows) == set(ALGOS)
    text = _report(tmp_path, {"dynamic": _run(BEATING), "nominal": _run(BEATING)})
    # each cell "ours / paper / ratio": the paper's Table 4 value as the file prints it
    line = next(ln for ln in text.splitlines() if ln.startswith("| USQUE filter |"))
    assert f"/ {float(rows['usque']['rmse_theta_deg_nominal']):.4g} /" in line
    assert "/ 1.063e-04 /" in line  # 1.0634e-4, the paper's ||RMSE q_err|| of USQUE, dynamic
    # Eq. 27 and the ordering come from the same files
    assert "| paper, USQUE filter | 0.17 % | 3.63 % |" in text
    assert report.paper_order("dynamic") == ["discretization", "extrapolation", "propagation", "usquesd", "usque"]
    assert report.paper_order("nominal") == ["extrapolation", "discretization", "propagation", "usquesd", "usque"]


def test_the_explanations_take_their_figures_from_their_homes(monkeypatch):
    """The explanation of a Table 4 difference states the paper's figure, the sensor's noise and the
    tunings as the data files and parameters give them: other data give another text."""
    from estimator_src import tuning
    from estimator_src.tuning import NOMINAL, PAPER, usque_tuning

    text = report.explain("propagation")
    nominal = paper.table4()["propagation"]["rmse_theta_deg_nominal"]
    assert f"{nominal:.3g}°" in text
    assert f"{usque_tuning(PAPER, NOMINAL).sigma_v:.2e}" in report.explain("usque")
    assert str(paper.scenario("dynamic")["omega0"]) in report.explain("discretization")

    table = {e: dict(v) for e, v in paper.table4().items()}
    table["propagation"]["rmse_theta_deg_nominal"] = 1.234
    monkeypatch.setattr(paper, "table4", lambda: table)
    assert "1.23°" in report.explain("propagation") and f"{nominal:.3g}°" not in report.explain("propagation")

    monkeypatch.setattr(tuning, "GYRO_DENSITY", math.radians(0.02))
    assert "0.02 °/s/√Hz" in report.explain("propagation")
