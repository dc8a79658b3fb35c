"""The co-simulated study: physics on short runs of both regimes, and the full study (slow)."""

from __future__ import annotations

import numpy as np
import pytest

from orchestrator import metrics
from orchestrator.master import RunConfig, run
from orchestrator.results import RunData

pytestmark = pytest.mark.fmu

SHORT_S = 60.0
WINDOW_S = 10.0


@pytest.fixture(scope="module", params=["dynamic", "nominal"])
def short_run(request, full_system):
    rec = run(RunConfig(full_system.ssp(request.param), stop_time_s=SHORT_S))
    data = RunData(rec.columns, rec.rows)
    return request.param, rec, metrics.table4(data, full_system.estimators, WINDOW_S)


def test_every_parameter_of_the_set_reached_a_component(short_run):
    _, rec, _ = short_run
    assert rec.meta["unresolved_parameters"] == []
    assert rec.meta["parameters"]["usque"]["tuning"] == 0 and rec.meta["parameters"]["usque"]["reset"] is True


def test_filters_beat_discretization_by_an_order_of_magnitude(short_run):
    """Over 10-60 s, while the nominal satellite still damps its initial 0.01 rad/s per axis, and in
    the dynamic tumble. (Over the paper's window, 200-800 s, the nominal regime gives only ~3x: the
    report's physics check explains why; ``test_full_study`` runs it.)"""
    regime, _, t4 = short_run
    d = t4["discretization"]["rmse_theta_deg"]
    for f in ("usque", "usquesd"):
        assert t4[f]["rmse_theta_deg"] * 10.0 <= d, (regime, f, t4[f]["rmse_theta_deg"], d)


def test_ordering_of_the_methods_that_ignore_the_filters_tuning(short_run):
    """Table 4's order among discretization, extrapolation and propagation; the filters are
    at least as good as extrapolation. (Whether they beat propagation depends on the tuning:
    the report discusses it.)"""
    regime, _, t4 = short_run
    th = {e: t4[e]["rmse_theta_deg"] for e in t4}
    assert th["discretization"] > th["extrapolation"] > th["propagation"], (regime, th)
    assert max(th["usque"], th["usquesd"]) < th["extrapolation"], (regime, th)
    # propagation's error is the gyro's angle random walk over <= 1 s: 0.01 deg/s/sqrt(Hz) over
    # the mean ~0.5 s since the last reset gives an RMS of about 0.01 deg (docs/notes.md)
    assert 0.003 < th["propagation"] < 0.03


def test_errors_are_consistent_between_eq25_and_eq26(short_run):
    # for small errors |q_err| ~ theta/2 (in rad): the two columns of Table 4 must agree
    _, _, t4 = short_run
    for e, r in t4.items():
        assert r["rmse_q_err_norm"] == pytest.approx(np.radians(r["rmse_theta_deg"]) / 2, rel=0.02), e


@pytest.mark.slow
def test_full_study(tmp_path):
    """The main job on its defaults (800 s, both regimes, five estimators, convergence runs,
    the determined table): every table and figure of the report exists."""
    from orchestrator.cli import main

    out = tmp_path / "results"
    assert main(["study", "--out", str(out)]) == 0
    text = (out / "report.md").read_text()
    # every table has its rows, with numbers of ours (a heading alone is written whatever ran)
    for row in ("| USQUE filter | ", "| USQUESD filter | dynamic | ", "| USQUESD filter | nominal | ",
                "| usque | dynamic | ", "| usquesd | nominal | "):
        assert text.count(row) >= 1, row
    table4_rows = [ln for ln in text.splitlines() if ln.startswith("| Discretization | ") and " / " in ln]
    assert len(table4_rows) == 2  # Table 4 and Table 4 with the determined attitude
    assert "– /" not in text.split("## Table 3")[0]  # no missing value of ours in the Table 4s
    for k in (7, 8, 9, 10, 11, 12):
        assert (out / "figures" / f"fig{k}.png").stat().st_size > 10_000
        assert f"figures/fig{k}.png" in text
    d = RunData.load(out / "runs" / "dynamic.json")
    t4 = metrics.table4(d, ["discretization", "usque", "usquesd"])
    assert t4["usque"]["rmse_theta_deg"] * 10 <= t4["discretization"]["rmse_theta_deg"]
