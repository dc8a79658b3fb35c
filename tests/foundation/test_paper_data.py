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


def test_the_tunings_type_no_figure_of_their_own():
    """Every number of the presets comes from the data files or the plant's parameter defaults: the only
    numeric literals of ``estimator_src/tuning.py`` are unit factors, squares, and the 12 of a uniform error's
    variance (``res^2 / 12``)."""
    import ast

    tree = ast.parse(open(tuning.__file__).read())
    numbers = {n.value for n in ast.walk(tree) if isinstance(n, ast.Constant) and type(n.value) in (int, float)}
    assert numbers <= {0, 1, 2, 12.0, 180.0, 3600.0, 1e-6}, sorted(numbers)  # 2: the squares


@pytest.mark.parametrize("regime", [tuning.DYNAMIC, tuning.NOMINAL])
def test_consistent_tuning_has_the_simulated_sensors_figures(regime):
    """The consistent figures as the tuning's docstring derives them by hand from the plant's sensors
    (IAM-20380 0.01 deg/s/sqrt(Hz) at 200 Hz; RM-3100 20 nT noise, 26 nT step) and its 8 kg box."""
    us, sd = tuning.usque_tuning(tuning.CONSISTENT, regime), tuning.usquesd_tuning(tuning.CONSISTENT, regime)
    assert us.sigma_v == pytest.approx(1.7453e-4, rel=1e-4)
    assert sd.sigma_gyro == pytest.approx(2.4682e-3, rel=1e-4)
    assert us.sigma_magn == sd.sigma_magn == pytest.approx(21.35e-9, rel=1e-3)
    assert sd.sigma_Q_omega == pytest.approx(1e-6 * 0.005 / (8.0 / 12.0 * (0.1**2 + 0.2**2)), rel=1e-12)
    paper_us, paper_sd = tuning.usque_tuning(tuning.PAPER, regime), tuning.usquesd_tuning(tuning.PAPER, regime)
    assert (us.sigma_u, sd.sigma_Q_dp) == (paper_us.sigma_u, paper_sd.sigma_Q_dp)  # kept from Table 2
    for a, b in ((us, paper_us), (sd, paper_sd)):  # the initial values are Table 2's in both tunings
        assert all(getattr(a, f) == getattr(b, f) for f in ("sigma_dp0", "sigma_reset_att"))
    assert (us.beta0, us.sigma_beta0, sd.omega0, sd.sigma_omega0) == (
        paper_us.beta0, paper_us.sigma_beta0, paper_sd.omega0, paper_sd.sigma_omega0)
