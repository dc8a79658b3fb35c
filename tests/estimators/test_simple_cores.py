"""Extrapolation and propagation cores against synthetic truth (no FMI)."""

import math

import numpy as np
import pytest

from estimator_src.discretization import Discretization
from estimator_src.extrapolation import GEODESIC, LINEAR, Extrapolation
from estimator_src.propagation import Propagation
from estimator_src.synthetic import angle_errors, piecewise_rate_truth, run_core, sensors

DT = 0.005


def random_rates(n, w_max, seed):
    """Rates drawn afresh for every sample, uniform in the ball of radius ``w_max``."""
    rng = np.random.default_rng(seed)
    v = rng.standard_normal((n, 3))
    v /= np.linalg.norm(v, axis=1, keepdims=True)
    return v * w_max * rng.uniform(0.0, 1.0, (n, 1)) ** (1.0 / 3.0)


@pytest.mark.parametrize("kind", ["constant", "per-sample"])
def test_propagation_noise_free_follows_truth_1e9(kind):
    n = 201
    w = np.array([0.3, -0.25, 0.3]) if kind == "constant" else random_rates(n, 0.5, 1)
    if kind == "constant":
        assert np.linalg.norm(w) <= 0.5
    truth = piecewise_rate_truth(1.0, DT, w, q0=[0.2, -0.3, 0.1, 0.927])
    s = sensors(truth)
    core = Propagation(reset=False, q0=truth.q[0])
    q_hat = run_core(core, truth, s)
    err = angle_errors(truth.q, q_hat).max()
    print(f"\npropagation, noise-free, {kind} rate: max error over 1 s = {err:.2e} rad")
    assert err < 1e-9


def test_propagation_resets_to_adcs_and_drifts_with_bias_between():
    # A 0.01 rad/s gyro bias drifts the estimate by 0.01 rad per second; each update restores it.
    truth = piecewise_rate_truth(3.0, DT, np.array([0.1, 0.0, 0.05]))
    s = sensors(truth, bias_L=(0.01, 0.0, 0.0))
    q_hat = run_core(Propagation(reset=True), truth, s)
    err = angle_errors(truth.q, q_hat)
    # just before an update (t = 1 s, index 200) the error is bias * 1 s (body x = -LCT x, same size)
    assert err[200] == pytest.approx(0.01, rel=1e-3)
    # one step after the update the error is one step of bias
    assert err[201] == pytest.approx(0.01 * DT, rel=1e-3)
    # without reset it keeps growing
    err_nr = angle_errors(truth.q, run_core(Propagation(reset=False, q0=truth.q[0]), truth, s))
    assert err_nr[600] == pytest.approx(0.03, rel=1e-3)


def linear_extrapolation_error(theta, s):
    """Closed form: constant-rate rotation by ``theta`` per interval, extrapolated linearly in the
    quaternion components to the fraction ``s`` of the next interval. The two quaternions lie on a
    great circle of S^3 half an angle ``theta/2`` apart; the normalised point
    ``(1 + s) q_k - s q_{k-1}`` lies on it at the angle ``atan2(s sin a, 1 + s (1 - cos a))``."""
    a = theta / 2.0
    return s * theta - 2.0 * math.atan2(s * math.sin(a), 1.0 + s * (1.0 - math.cos(a)))


def test_extrapolation_linear_matches_closed_form_and_geodesic_is_exact():
    w = np.array([0.2, -0.4, 0.3])  # constant: |w| = 0.54 rad/s, 0.54 rad per 1 s interval
    truth = piecewise_rate_truth(3.0, DT, w, q0=[0.1, 0.2, -0.3, 0.927])
    s = sensors(truth)
    theta = float(np.linalg.norm(w))
    err_lin = angle_errors(truth.q, run_core(Extrapolation(method=LINEAR), truth, s))
    err_geo = angle_errors(truth.q, run_core(Extrapolation(method=GEODESIC), truth, s))
    # before the second update: held (discretization): error = |w| t
    assert err_lin[100] == pytest.approx(theta * 0.5, rel=1e-9)
    for k in (201, 250, 300, 399, 450):
        frac = ((k - 1) % 200 + 1) / 200.0
        assert err_lin[k] == pytest.approx(abs(linear_extrapolation_error(theta, frac)), rel=1e-6, abs=1e-12)
        assert err_geo[k] < 1e-9
    print(f"\nextrapolation (linear), 0.54 rad/s: error at the end of an interval "
          f"{np.degrees(err_lin[400]):.4f} deg, closed form "
          f"{np.degrees(abs(linear_extrapolation_error(theta, 1.0))):.4f} deg")


def test_extrapolation_rate_and_no_reset_holds_q0():
    w = np.array([0.2, -0.4, 0.3])
    truth = piecewise_rate_truth(2.5, DT, w)
    s = sensors(truth)
    core = Extrapolation()
    run_core(core, truth, s)
    np.testing.assert_allclose(core.omega_hat, w, atol=1e-12)
    q0 = np.array([0.0, 0.6, 0.0, 0.8])
    core = Extrapolation(reset=False, q0=q0)
    q_hat = run_core(core, truth, s)
    np.testing.assert_allclose(q_hat, np.broadcast_to(q0, q_hat.shape), atol=0)


def test_discretization_error_is_rotation_since_update():
    w = np.array([0.0, 0.0, 0.2])
    truth = piecewise_rate_truth(2.0, DT, w)
    err = angle_errors(truth.q, run_core(Discretization(), truth, sensors(truth)))
    assert err[150] == pytest.approx(0.2 * 0.75, rel=1e-9)
