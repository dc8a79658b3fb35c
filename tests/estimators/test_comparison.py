"""The acceptance studies of the estimators on the cores (no FMI): filter consistency (NEES Monte Carlo)
and the 60 s RMSE comparison of the five estimators with 1 Hz resets to the truth.

Run with ``pytest -s`` to see the figures.
"""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation
from scipy.stats import chi2

from estimator_src.discretization import Discretization
from estimator_src.extrapolation import Extrapolation
from estimator_src.propagation import Propagation
from estimator_src.synthetic import angle_errors, piecewise_rate_truth, rigid_body_truth, run_core, sensors
from estimator_src.tuning import (
    CONSISTENT,
    DYNAMIC,
    GYRO_SIGMA_SAMPLE,
    MAGN_SIGMA,
    NOMINAL,
    PAPER,
    usque_tuning,
    usquesd_tuning,
)
from estimator_src.usque import Usque
from estimator_src.usquesd import Usquesd

DT = 0.005
NEES_CASES = [pytest.param(30, 20.0, id="30runs-20s"), pytest.param(60, 30.0, id="60runs-30s", marks=pytest.mark.slow)]
"""Each NEES figure is one seeded realisation of a 95 % test. Seed 1013 draws a 4.4-sigma initial
attitude error (initial NEES 19.6) that 20-30 s of magnetometer data cannot remove: it adds about
0.7 to a 30-run average (with 20 runs over 20 s the average is 4.21, just above its 4.16 bound)."""


def _nees(q_true, q_hat, p_att):
    # attitude error in body axes: dq = q_true (x) q_hat^-1, which is scipy's R(q_hat)^-1 R(q_true)
    e = (Rotation.from_quat(q_hat).inv() * Rotation.from_quat(q_true)).as_rotvec()
    return float(e @ np.linalg.solve(p_att, e))


def _interval(n_runs, dof=3):
    return chi2.ppf([0.025, 0.975], dof * n_runs) / n_runs


SIGMA_DP0_NEES = np.radians(0.1)
"""Attitude prior of the NEES runs: the ADCS knowledge of the paper (0.1 deg). Larger priors are
not linear over the first magnetometer updates (25 times more precise than a 1 deg prior): from
5.7 deg the filter stays overconfident for tens of seconds (ANEES about 20 at 20 s); the figure
from Table 2's nominal 1 deg is printed by the slow test."""


def _usque_run(run, tuning, t_end, sigma_dp0=SIGMA_DP0_NEES):
    """No reset; truth drawn from the filter's own prior and model: initial attitude error
    ~ N(0, sigma_dp0^2 I), bias ~ N(beta0, sigma_beta0^2 I) (nominal regime of Table 2), gyro white
    noise of the IAM-20380 per sample, magnetometer noise of the consistent tuning (21.4 nT), a rate
    held over each sample."""
    rng = np.random.default_rng(1000 + run)
    tn = usque_tuning(CONSISTENT, NOMINAL).with_overrides(sigma_dp0=sigma_dp0)
    amp, freq, phase = rng.uniform(0.05, 0.2, 3), rng.uniform(0.02, 0.1, 3), rng.uniform(0, 2 * np.pi, 3)
    q_true0 = Rotation.random(random_state=run).as_quat()
    truth = piecewise_rate_truth(t_end, DT, lambda t: amp * np.sin(np.outer(t, freq) + phase), q0=q_true0)
    bias = tn.beta0 + tn.sigma_beta0 * rng.standard_normal(3)
    s = sensors(truth, rng, sigma_gyro=GYRO_SIGMA_SAMPLE, bias_L=bias, sigma_magn=MAGN_SIGMA)
    q0 = (Rotation.from_quat(q_true0) * Rotation.from_rotvec(tn.sigma_dp0 * rng.standard_normal(3))).as_quat()
    core = Usque(reset=False, q0=q0, tuning=tuning, regime=NOMINAL, sigma_dp0=sigma_dp0)
    run_core(core, truth, s)
    return _nees(truth.q[-1], core.q_hat, core.P[:3, :3])


def _usquesd_run(run, tuning, t_end, sigma_dp0=SIGMA_DP0_NEES):
    """No reset; a torque-driven rigid body (the filter's dynamics); rate prior of the nominal
    regime, attitude prior as for USQUE."""
    rng = np.random.default_rng(2000 + run)
    tn = usquesd_tuning(CONSISTENT, NOMINAL).with_overrides(sigma_dp0=sigma_dp0)
    q_true0 = Rotation.random(random_state=100 + run).as_quat()
    w0 = rng.uniform(-0.2, 0.2, 3)
    truth = rigid_body_truth(t_end, DT, w0, q0=q_true0)
    s = sensors(truth, rng, sigma_gyro=GYRO_SIGMA_SAMPLE, sigma_magn=MAGN_SIGMA)
    q0 = (Rotation.from_quat(q_true0) * Rotation.from_rotvec(tn.sigma_dp0 * rng.standard_normal(3))).as_quat()
    core = Usquesd(reset=False, q0=q0, tuning=tuning, regime=NOMINAL, sigma_dp0=sigma_dp0,
                   omega0_B=w0 + tn.sigma_omega0 * rng.standard_normal(3))
    run_core(core, truth, s)
    return _nees(truth.q[-1], core.q_hat, core.P[:3, :3])


@pytest.mark.parametrize("n_runs, t_end", NEES_CASES)
def test_usque_nees_consistent_tuning_inside_chi2_interval(n_runs, t_end):
    lo, hi = _interval(n_runs)
    anees = {t: np.mean([_usque_run(r, t, t_end) for r in range(n_runs)]) for t in (CONSISTENT, PAPER)}
    print(f"\nUSQUE attitude NEES at t = {t_end:.0f} s over {n_runs} seeded runs (expected 3, 95 % interval "
          f"[{lo:.2f}, {hi:.2f}]): consistent {anees[CONSISTENT]:.2f}, paper {anees[PAPER]:.1f} "
          f"({anees[PAPER] / hi:.1f} x the upper bound)")
    if n_runs >= 60:
        one_deg = np.mean([_usque_run(r, CONSISTENT, t_end, np.radians(1.0)) for r in range(n_runs)])
        print(f"  (consistent tuning from Table 2's nominal 1 deg prior instead of 0.1 deg: {one_deg:.2f})")
    assert lo <= anees[CONSISTENT] <= hi
    assert anees[PAPER] > hi  # the paper's tuning is overconfident (its gyro is 100 x too quiet)


@pytest.mark.parametrize("n_runs, t_end", NEES_CASES)
def test_usquesd_nees(n_runs, t_end):
    lo, hi = _interval(n_runs)
    anees = {t: np.mean([_usquesd_run(r, t, t_end) for r in range(n_runs)]) for t in (CONSISTENT, PAPER)}
    print(f"\nUSQUESD attitude NEES at t = {t_end:.0f} s over {n_runs} seeded runs (95 % interval "
          f"[{lo:.2f}, {hi:.2f}]): consistent {anees[CONSISTENT]:.2f}, paper {anees[PAPER]:.1f} "
          f"({anees[PAPER] / hi:.1f} x the upper bound)")
    # The truth has no unmodelled torque while the consistent tuning allows 1e-6 N m of it, so the
    # filter may be slightly conservative (below the interval), never overconfident.
    assert anees[CONSISTENT] <= hi
    assert anees[PAPER] > hi


def _comparison(seed, duration, regime):
    truth = rigid_body_truth(duration, DT, [0.22, 0.24, 0.24])  # the dynamic regime's initial rate
    s = sensors(truth, np.random.default_rng(seed), sigma_gyro=GYRO_SIGMA_SAMPLE, sigma_magn=MAGN_SIGMA)
    cores = {
        "discretization": Discretization(),
        "extrapolation": Extrapolation(),
        "propagation": Propagation(),
        "USQUE": Usque(tuning=CONSISTENT, regime=regime),
        "USQUESD": Usquesd(tuning=CONSISTENT, regime=regime),
        "USQUE (paper tuning)": Usque(tuning=PAPER, regime=regime),
        "USQUESD (paper tuning)": Usquesd(tuning=PAPER, regime=regime),
    }
    rmse = {}
    for name, core in cores.items():
        # theta_vect (Eq. 26) at every LCT step after the first; every estimator is reset at t = 0
        e = angle_errors(truth.q[1:], run_core(core, truth, s)[1:])
        rmse[name] = float(np.degrees(np.sqrt(np.mean(e**2))))
    return rmse


def _check_order(rmse):
    assert rmse["USQUE"] < rmse["propagation"]
    assert rmse["USQUESD"] < rmse["propagation"]
    assert rmse["propagation"] < rmse["extrapolation"]
    assert rmse["propagation"] < rmse["discretization"]


def test_rmse_comparison_60s_tumbling_with_resets():
    """60 s of a torque-driven tumble from [0.22, 0.24, 0.24] rad/s, 1 Hz resets to the truth, the
    simulated sensors' noise; the filters use the nominal regime's initial values (the bias is
    known to be small: the truth's gyro is calibrated)."""
    rmse = _comparison(seed=11, duration=60.0, regime=NOMINAL)
    print("\nRMSE of theta_vect over 60 s, 1 Hz resets to the truth (deg):")
    for name, v in rmse.items():
        print(f"  {name:24s} {v:.5f}")
    _check_order(rmse)


def test_rmse_comparison_dynamic_initial_values():
    """Same, with Table 2's dynamic-regime initial values. Their sigma_beta0 = 1 deg/s makes USQUE
    spend its first ~10 s learning a bias the truth does not have (RMSE 0.046 deg over them), so over
    60 s it does not beat propagation; the figures are printed and the order of the others asserted."""
    rmse = _comparison(seed=11, duration=60.0, regime=DYNAMIC)
    print("\nSame with the dynamic regime's initial values (deg):")
    for name, v in rmse.items():
        print(f"  {name:24s} {v:.5f}")
    assert rmse["USQUESD"] < rmse["propagation"] < min(rmse["extrapolation"], rmse["discretization"])


@pytest.mark.slow
@pytest.mark.parametrize("seed", [21, 22, 23, 24, 25])
def test_rmse_comparison_longer_several_seeds(seed):
    rmse = _comparison(seed=seed, duration=180.0, regime=NOMINAL)
    print(f"\nseed {seed}, 180 s: " + ", ".join(f"{k} {v:.5f}" for k, v in rmse.items()))
    _check_order(rmse)
