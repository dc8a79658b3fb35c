"""USQUE core against synthetic truth (no FMI): exactness, bias convergence, robustness, reset."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from estimator_src.synthetic import angle_errors, piecewise_rate_truth, run_core, sensors
from estimator_src.tuning import (
    CONSISTENT,
    DYNAMIC,
    GYRO_SIGMA_SAMPLE,
    MAGN_SIGMA,
    NOMINAL,
    PAPER,
    usque_tuning,
)
from estimator_src.usque import Usque, usque_on_update

DT = 0.005


def random_rates(n, w_max, seed):
    rng = np.random.default_rng(seed)
    v = rng.standard_normal((n, 3))
    v /= np.linalg.norm(v, axis=1, keepdims=True)
    return v * w_max * rng.uniform(0.0, 1.0, (n, 1)) ** (1.0 / 3.0)


def tumbling_rate(t):
    """A smooth tumble of 0.1-0.25 rad/s: the field direction sweeps the body axes."""
    return np.stack([0.15 * np.sin(0.05 * t) + 0.1, 0.12 * np.cos(0.031 * t + 0.5),
                     0.1 * np.sin(0.023 * t + 1.0) - 0.05], axis=1)


@pytest.mark.parametrize("kind", ["constant", "per-sample"])
def test_noise_free_usque_follows_truth_1e9(kind):
    """Noise-free gyro and magnetometer, no bias, no reset, started at the truth with an initial
    uncertainty that says so (sigma_dp0 = 1e-6 rad, sigma_beta0 = 1e-9 rad/s) and the consistent
    noise figures: the unscented machinery (sigma points, per-sigma propagation, fold, dp reset)
    must reproduce the exact rotation."""
    n = 201
    w = np.array([0.3, -0.25, 0.3]) if kind == "constant" else random_rates(n, 0.5, 2)
    truth = piecewise_rate_truth(1.0, DT, w, q0=[0.2, -0.3, 0.1, 0.927])
    s = sensors(truth)
    core = Usque(reset=False, q0=truth.q[0], tuning=CONSISTENT, regime=NOMINAL, beta0_L=np.zeros(3),
                 sigma_dp0=1e-6, sigma_beta0=1e-9)
    err = angle_errors(truth.q, run_core(core, truth, s)).max()
    # For the record: with the nominal initial uncertainty (1 deg) the filter's Bayesian update moves
    # an exact estimate by the second-order terms of the unscented transform.
    core_nom = Usque(reset=False, q0=truth.q[0], tuning=CONSISTENT, regime=NOMINAL, beta0_L=np.zeros(3))
    err_nom = angle_errors(truth.q, run_core(core_nom, truth, s)).max()
    print(f"\nUSQUE noise-free, {kind} rate (|w| <= 0.5 rad/s): max error over 1 s = {err:.2e} rad "
          f"(with the nominal P0 of 1 deg: {err_nom:.2e} rad)")
    assert err < 1e-9
    assert core.n_repairs == 0


def _bias_run(tuning, T=400.0, seed=5):
    truth = piecewise_rate_truth(T, DT, tumbling_rate)
    bias = np.radians([0.05, -0.05, 0.05])  # 0.05 deg/s on every LCT axis
    s = sensors(truth, np.random.default_rng(seed), sigma_gyro=GYRO_SIGMA_SAMPLE, bias_L=bias,
                sigma_magn=MAGN_SIGMA)
    q0 = (Rotation.from_rotvec(np.radians(50.0) * np.array([1.0, 1.0, 0.0]) / np.sqrt(2.0))
          * Rotation.from_quat(truth.q[0])).as_quat()
    core = Usque(reset=False, q0=q0, tuning=tuning, regime=DYNAMIC)
    n = truth.t.size
    every = 200
    err, rel, min_eig = [], [], np.inf
    for k in range(n - 1):
        core.step(DT, s.omega_gyro_L[k], s.b_magn_L[k], s.b_ref_N[k], s.q_adcs[k], s.omega_adcs[k],
                  s.adcs_count[k], s.torque_B[k])
        assert np.isfinite(core.q_hat).all() and np.isfinite(core.P).all()
        if (k + 1) % every == 0:
            err.append(angle_errors(truth.q[k + 1:k + 2], core.q_hat[None])[0])
            rel.append(np.linalg.norm(core.x[3:] - bias) / np.linalg.norm(bias))
            min_eig = min(min_eig, np.linalg.eigvalsh(core.P).min())
    return np.degrees(err), np.array(rel), min_eig, core


@pytest.mark.parametrize("tuning", [CONSISTENT, PAPER])
def test_bias_converges_and_attitude_from_50_deg(tuning):
    """Constant 0.05 deg/s bias, field turning with the orbit and the tumble, no reset, 50 deg
    initial error, dynamic tuning: after 300 s (of a 5700 s orbit) the bias is within 10 % and the
    attitude error under 1 deg, and stays so to 400 s; P stays positive definite, never repaired."""
    err, rel, min_eig, core = _bias_run(tuning)
    t = np.arange(1, err.size + 1) * 1.0
    first_bias = t[np.argmax(np.maximum.accumulate(rel[::-1])[::-1] < 0.1)]
    first_att = t[np.argmax(np.maximum.accumulate(err[::-1])[::-1] < 1.0)]
    name = "consistent" if tuning == CONSISTENT else "paper"
    print(f"\nUSQUE {name}: bias within 10 % from t = {first_bias:.0f} s on (final {100 * rel[-1]:.2f} %),"
          f" attitude under 1 deg from t = {first_att:.0f} s on (final {err[-1]:.3f} deg, start 50 deg);"
          f" min eigenvalue of P {min_eig:.2e}, repairs {core.n_repairs}")
    assert (rel[300:] < 0.1).all()
    assert (err[300:] < 1.0).all()
    assert min_eig > 0.0 and core.n_repairs == 0


def test_reset_sets_attitude_block_and_keeps_bias():
    tn = usque_tuning(CONSISTENT, DYNAMIC)
    core = Usque(tuning=CONSISTENT, regime=DYNAMIC, sigma_reset_att=1e-3)
    core.P[:] = np.arange(36.0).reshape(6, 6) * 1e-8 + np.eye(6) * 1e-4
    core.P = 0.5 * (core.P + core.P.T)
    bias_block = core.P[3:, 3:].copy()
    core.x[3:] = [1e-3, 2e-3, 3e-3]
    q = np.array([0.0, 0.6, 0.0, 0.8])
    usque_on_update(core._st, q, np.zeros(3))  # the reset usque_step takes at an ADCS update
    np.testing.assert_array_equal(core.q_hat, q)
    np.testing.assert_array_equal(core.P[:3, :3], np.eye(3) * 1e-6)
    np.testing.assert_array_equal(core.P[:3, 3:], 0.0)
    np.testing.assert_array_equal(core.P[3:, :3], 0.0)
    np.testing.assert_array_equal(core.P[3:, 3:], bias_block)
    np.testing.assert_array_equal(core.x, [0, 0, 0, 1e-3, 2e-3, 3e-3])
    assert tn.sigma_reset_att == 1e-6  # the preset default (truth from the ADCS)


def test_resets_follow_adcs_count_only_when_enabled():
    truth = piecewise_rate_truth(3.0, DT, tumbling_rate)
    s = sensors(truth, np.random.default_rng(1), sigma_gyro=GYRO_SIGMA_SAMPLE, sigma_magn=MAGN_SIGMA)
    q_wrong = np.array([0.0, 0.0, np.sin(0.5), np.cos(0.5)])
    on = Usque(reset=True, q0=q_wrong, regime=NOMINAL)
    off = Usque(reset=False, q0=q_wrong, regime=NOMINAL)
    err_on = angle_errors(truth.q, run_core(on, truth, s))
    err_off = angle_errors(truth.q, run_core(off, truth, s))
    assert on.n_updates == off.n_updates == 2
    assert err_on[1:].max() < 1e-3  # reset at t = 0 to the truth, then follows it
    assert err_off[1:].min() > 1e-2  # never reset: still far from the truth after 3 s


def test_non_positive_definite_covariance_is_repaired_and_logged(caplog):
    truth = piecewise_rate_truth(0.1, DT, np.array([0.1, 0.0, 0.0]))
    s = sensors(truth)
    core = Usque(reset=False, q0=truth.q[0], regime=NOMINAL)
    core.P[0, 0] = -1e-4  # indefinite
    with caplog.at_level("WARNING"):
        q_hat = run_core(core, truth, s)
    assert core.n_repairs >= 1
    assert "repaired" in caplog.text
    assert np.isfinite(q_hat).all()
    assert np.linalg.eigvalsh(core.P).min() > 0.0
