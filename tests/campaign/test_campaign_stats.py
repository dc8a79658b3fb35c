"""The campaign file's component lists, the report's paper figures, the 10x rate and the empty
(meaningless) figures, on small tables built here (no FMU)."""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest

from orchestrator import paper
from orchestrator.campaign import spec, stats


def _load(tmp_path, body: str) -> spec.Campaign:
    f = tmp_path / "c.toml"
    f.write_text('system = "x.ssp"\nduration_s = 10.0\nwindow_s = 2.0\n' + body)
    return spec.load(f)


def test_a_factor_over_a_list_of_components_sets_each_of_them_only(tmp_path):
    c = _load(tmp_path, '[factors]\n"usque,usquesd.reset" = [true, false]\n"*.tuning" = [0, 1]\n')
    rs = spec.runs(c, "h", None)
    assert len(rs) == 4
    r = rs[1]   # reset true, tuning 1
    assert r.overrides == {"usque": {"reset": True}, "usquesd": {"reset": True}, "*": {"tuning": 1}}
    assert rs[2].overrides["usque"] == rs[2].overrides["usquesd"] == {"reset": False}
    assert "discretization" not in rs[2].overrides
    assert spec.reset_of(rs[2].overrides, "usque") is False
    assert spec.reset_of(rs[2].overrides, "propagation") is None
    assert spec.reset_of({"*": {"reset": False}, "usque": {"reset": True}}, "usque") is True
    with pytest.raises(spec.CampaignError, match="COMPONENT"):
        _load(tmp_path, '[factors]\n"usque,.reset" = [true]\n')


def test_paper_figures_come_from_the_paper_tables():
    t4, t3 = paper.table4(), paper.table3()
    assert stats.paper_value("rmse_theta_deg", "usque", "nominal", True) == t4["usque"]["rmse_theta_deg_nominal"]
    assert stats.paper_value("percent_theta", "usque", "dynamic", True) == pytest.approx(
        100 * 0.0123 / 7.1392)
    assert stats.paper_value("convergence_time_s", "usque", "nominal", False) == 140.0   # Figure 9's text
    assert stats.paper_value("convergence_time_s", "usquesd", "nominal", False) == 160.0
    assert stats.paper_value("rmse_dp_norm_deg", "usque", "dynamic", False) == t3["usque"]["dynamic"][
        "rmse_dp_norm_deg"]
    assert stats.paper_value("convergence_time_s", "usque", "nominal", True) is None   # no such figure
    assert stats.paper_value("rmse_theta_deg", "usque", None, True) is None


def _sweep(rates, percents):
    n = len(rates)
    return pd.DataFrame({"status": ["ok"] * n, "mean_body_rate_rad_s": rates, "usque.percent_theta": percents,
                         "usque.rmse_theta_deg": np.ones(n), "discretization.rmse_theta_deg": np.ones(n)})


def test_tenfold_rate_is_the_log_log_crossing_after_the_last_run_above_ten_percent():
    # %θ falling as 1/rate: 100 % at 0.001 rad/s, so 10 % at 0.01 rad/s exactly
    r = np.array([0.001, 0.003, 0.03, 0.3])
    cross, txt = stats.tenfold(_sweep(r, 0.1 / r), "usque")
    assert cross == pytest.approx(0.01, rel=1e-12)
    # a run above 10 % at a high rate moves the threshold above it
    cross, _ = stats.tenfold(_sweep(r, np.array([100.0, 5.0, 20.0, 2.0])), "usque")
    assert 0.03 < cross < 0.3
    assert stats.tenfold(_sweep(r, np.full(4, 50.0)), "usque")[0] is None
    assert stats.tenfold(_sweep(r, np.full(4, 1.0)), "usque")[0] == 0.001


def test_where_the_paper_regimes_fall_is_computed_against_the_crossing():
    r = np.array([0.001, 0.003, 0.03, 0.3])
    t = _sweep(r, 0.1 / r)
    lines = stats.tenfold_rates(t, [], ["discretization", "usque"], {"dynamic": 0.2, "nominal": 0.005})
    assert len(lines) == 1
    assert "dynamic (0.2 rad/s) above it" in lines[0] and "nominal (0.005 rad/s) below it" in lines[0]


def test_bootstrap_intervals_hold_the_statistic():
    x = np.random.default_rng(3).lognormal(size=20)
    s = stats.summary(x, np.random.default_rng(0))
    assert s["n"] == 20 and s["p5"] < s["median"] < s["p95"]
    assert s["ci_lo"] < s["mean"] < s["ci_hi"] and s["med_lo"] <= s["median"] <= s["med_hi"]
    assert stats.summary(np.array([math.nan]), np.random.default_rng(0)) == {"n": 0}


def test_the_report_tables_split_reset_and_no_reset_and_give_the_paper_beside(tmp_path):
    c = _load(tmp_path, 'parameter_set = "{regime}"\n[factors]\nregime = ["nominal"]\n'
                        '"usque,usquesd.reset" = [true, false]\n')
    rows = []
    for reset in (True, False):
        for s in range(5):
            rows.append({"status": "ok", "regime": "nominal", "usque,usquesd.reset": reset,
                         "usque.rmse_theta_deg": 0.01 + s * 1e-3, "usque.convergence_time_s":
                         math.nan if reset else 100.0 + s})
    t = pd.DataFrame(rows)
    cond = stats.conditions(c, t)
    assert cond == ["usque,usquesd.reset"]   # a single-valued factor is no condition
    md = stats.stats_md(c, t, cond, "convergence_time_s", "conv", ["usque"],
                        lambda v, e: not stats.reset_in(c, v, e))
    # the regime is the campaign's one value of its factor: Figure 9's 140 s beside ours
    body = [ln for ln in md.splitlines() if ln.startswith("| reset")]
    assert len(body) == 1 and body[0].startswith("| reset=False | usque | 5 | 140 |")
    assert "| 102 |" in body[0]   # the median of 100..104
    assert stats.stats_md(c, t, cond, "convergence_time_s", "conv", ["usque"],
                          lambda v, e: stats.reset_in(c, v, e)) == ""   # all NaN with reset: no table
