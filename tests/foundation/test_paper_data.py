"""The paper's data files: Table 2 against the filters' ``paper`` presets, and the files' own sums."""

from __future__ import annotations

import math

import pytest

from estimator_src import tuning
from orchestrator import paper


@pytest.mark.parametrize("regime", paper.REGIMES)
@pytest.mark.parametrize("filt", ["usque", "usquesd"])
def test_paper_presets_are_table_2(filt, regime):
    preset = (tuning.usque_tuning if filt == "usque" else tuning.usquesd_tuning)(
        tuning.PAPER, tuning.DYNAMIC if regime == "dynamic" else tuning.NOMINAL)
    table = paper.table2()[filt][regime]
    for field, value in table.items():
        assert getattr(preset, field) == pytest.approx(value, rel=1e-12), (filt, regime, field)


def test_unit_readings_by_hand():
    # 1 deg/h = pi / 648000 rad/s; 0.2 uT = 2e-7 T
    assert paper.table2()["usque"]["nominal"]["sigma_beta0"] == pytest.approx(0.1 * math.pi / 648000, rel=1e-15)
    assert paper.table2()["usquesd"]["dynamic"]["sigma_magn"] == pytest.approx(2e-7, rel=1e-15)


def test_the_tables_hold_every_algorithm_and_regime():
    assert list(paper.table4()) == ["discretization", "extrapolation", "propagation", "usque", "usquesd"]
    assert all(len(v) == 4 and all(x > 0 for x in v.values()) for v in paper.table4().values())
    assert {(f, r) for f, by in paper.table3().items() for r in by} == {
        (f, r) for f in ("usque", "usquesd") for r in paper.REGIMES}
    # Eq. 27 from Table 4: USQUE's theta_vect over discretization's, in percent (0.17 and 3.63 as printed)
    for regime in paper.REGIMES:
        t4 = paper.table4()
        ratio = 100 * t4["usque"][f"rmse_theta_deg_{regime}"] / t4["discretization"][f"rmse_theta_deg_{regime}"]
        assert ratio == pytest.approx(paper.percent_theta()["usque"][regime], abs=0.01), regime
    assert paper.wall_per_step_us() == pytest.approx({"usque": 125.0, "usquesd": 1875.0})


def test_scenarios():
    assert paper.stop_time_s() == 800.0
    assert paper.scenario("dynamic")["omega0"] == [0.22, 0.24, 0.24]
    with pytest.raises(ValueError, match="unknown regime"):
        paper.scenario("cruise")
