"""USQUESD core against synthetic truth (no FMI): exactness, dynamics, reset, robustness."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from estimator_src.synthetic import angle_errors, piecewise_rate_truth, rigid_body_truth, run_core, sensors
from estimator_src.tuning import CONSISTENT, DYNAMIC, GYRO_SIGMA_SAMPLE, INERTIA_DEFAULT, MAGN_SIGMA, NOMINAL, PAPER
from estimator_src.usquesd import Usquesd, euler_rate_dot_t, rk4_rate_t, usquesd_on_update

DT = 0.005
INERTIA = np.array(INERTIA_DEFAULT)


def test_inertia_default_is_the_uniform_box():
    m, a, b, c = 8.0, 0.1, 0.2, 0.3
    np.testing.assert_allclose(INERTIA, [m * (b * b + c * c) / 12, m * (a * a + c * c) / 12, m * (a * a + b * b) / 12])
    np.testing.assert_allclose(INERTIA, [0.0867, 0.0667, 0.0333], atol=5e-5)


def test_euler_equations_match_the_vector_form():
    rng = np.random.default_rng(0)
    for _ in range(5):
        w, m = rng.normal(0, 0.3, 3), rng.normal(0, 1e-3, 3)
        out = euler_rate_dot_t(*w, *INERTIA, *m)
        # I w_dot + w x (I w) = M  (Eq. 14 in vector form)
        np.testing.assert_allclose(out, np.linalg.solve(np.diag(INERTIA), m - np.cross(w, INERTIA * w)), rtol=1e-12)


def test_rk4_step_matches_an_accurate_integration():
    from scipy.integrate import solve_ivp

    w0, m, h = np.array([0.22, 0.24, 0.24]), np.array([1e-4, -2e-4, 5e-5]), 0.005
    sol = solve_ivp(lambda t, w: (m - np.cross(w, INERTIA * w)) / INERTIA, (0, h), w0, rtol=1e-13, atol=1e-15)
    r = rk4_rate_t(*w0, *INERTIA, *m, h)
    w_a = (m - np.cross(w0, INERTIA * w0)) / INERTIA
    np.testing.assert_allclose(r[:3], w0 + 0.5 * h * w_a, rtol=1e-15)  # the midpoint estimate w + h/2 w_dot(w)
    np.testing.assert_allclose(r[3:], sol.y[:, -1], atol=1e-13)


def random_rates(n, w_max, seed):
    rng = np.random.default_rng(seed)
    v = rng.standard_normal((n, 3))
    v /= np.linalg.norm(v, axis=1, keepdims=True)
    return v * w_max * rng.uniform(0.0, 1.0, (n, 1)) ** (1.0 / 3.0)


@pytest.mark.parametrize("kind", ["constant", "per-sample"])
def test_noise_free_usquesd_follows_truth_1e9(kind):
    """Noise-free sensors, no reset, started at the truth (sigma_dp0 = 1e-6 rad), gyro noise set to
    1e-6 rad/s (noise-free). The torque handed to the filter is the one that keeps each sample's
    rate constant over its interval, M = w x (I w) (Eq. 14 with w_dot = 0).
    - constant rate: default settings (midpoint rate) and the consistent tuning;
    - a rate drawn afresh every sample (|w| <= 0.5 rad/s): the rate jumps at the samples, which is
      the held-rate model (``hold_rate=True``) with a rate process noise that admits such jumps
      (sigma_Q,omega = 0.3 rad/s)."""
    n = 201
    if kind == "constant":
        w, kw = np.array([0.3, -0.25, 0.3]), {}
    else:
        w, kw = random_rates(n, 0.5, 2), dict(hold_rate=True, sigma_Q_omega=0.3)
    truth = piecewise_rate_truth(1.0, DT, w, q0=[0.2, -0.3, 0.1, 0.927])
    truth.torque_B = np.cross(truth.omega_B, INERTIA * truth.omega_B)
    s = sensors(truth)
    core = Usquesd(reset=False, q0=truth.q[0], tuning=CONSISTENT, regime=NOMINAL, sigma_gyro=1e-6, sigma_dp0=1e-6,
                   **kw)
    err = angle_errors(truth.q, run_core(core, truth, s)).max()
    print(f"\nUSQUESD noise-free, {kind} rate: max error over 1 s = {err:.2e} rad")
    assert err < 1e-9
    assert core.n_repairs == 0


def test_torque_input_is_used():
    """A rigid body under a strong torque: with the torque the rate estimate is far better than
    with the torque input left at zero (the dynamics of Eq. 14 would then be wrong)."""
    torque = lambda t: 3e-4 * np.array([np.sin(0.5 * t), np.cos(0.3 * t), 1.0])  # noqa: E731
    truth = rigid_body_truth(20.0, DT, [0.1, -0.05, 0.08], torque=torque)
    s = sensors(truth, np.random.default_rng(4), sigma_gyro=GYRO_SIGMA_SAMPLE, sigma_magn=MAGN_SIGMA)
    err = {}
    for name, tq in (("with", s.torque_B), ("without", np.zeros_like(s.torque_B))):
        core = Usquesd(reset=True, tuning=CONSISTENT, regime=NOMINAL, omega0_B=truth.omega_B[0])
        w_err = []
        for k in range(truth.t.size - 1):
            core.step(DT, s.omega_gyro_L[k], s.b_magn_L[k], s.b_ref_N[k], s.q_adcs[k], s.omega_adcs[k],
                      s.adcs_count[k], tq[k])
            w_err.append(np.linalg.norm(core.omega_hat - truth.omega_B[k + 1]))
        err[name] = np.sqrt(np.mean(np.square(w_err[2000:])))
    print(f"\nUSQUESD rate RMSE with the torque {err['with']:.2e} rad/s, without {err['without']:.2e} rad/s")
    assert err["with"] < 0.2 * err["without"]


def test_reset_keeps_rate_or_takes_omega_adcs():
    q = np.array([0.0, 0.6, 0.0, 0.8])
    for reset_rate in (False, True):
        core = Usquesd(tuning=CONSISTENT, regime=DYNAMIC, reset_rate=reset_rate, sigma_reset_att=1e-3,
                       sigma_reset_omega=2e-3)
        core.P[:] = np.eye(6) * 1e-4 + 1e-6
        core.x[3:] = [0.1, 0.2, 0.3]
        rate_block = core.P[3:, 3:].copy()
        usquesd_on_update(core._st, q, np.array([0.01, 0.02, 0.03]))  # the reset usquesd_step takes
        np.testing.assert_array_equal(core.q_hat, q)
        np.testing.assert_array_equal(core.P[:3, :3], np.eye(3) * 1e-6)
        np.testing.assert_array_equal(core.P[:3, 3:], 0.0)
        np.testing.assert_array_equal(core.P[3:, :3], 0.0)
        if reset_rate:
            np.testing.assert_array_equal(core.x[3:], [0.01, 0.02, 0.03])
            np.testing.assert_allclose(core.P[3:, 3:], np.eye(3) * 4e-6)
        else:
            np.testing.assert_array_equal(core.x[3:], [0.1, 0.2, 0.3])
            np.testing.assert_array_equal(core.P[3:, 3:], rate_block)


@pytest.mark.parametrize("tuning", [CONSISTENT, PAPER])
def test_from_50_deg_dynamic_no_nan_and_converges(tuning):
    truth = rigid_body_truth(120.0, DT, [0.22, 0.24, 0.24])
    s = sensors(truth, np.random.default_rng(8), sigma_gyro=GYRO_SIGMA_SAMPLE, sigma_magn=MAGN_SIGMA)
    q0 = (Rotation.from_rotvec(np.radians(50.0) * np.array([0.0, 0.6, 0.8])) * Rotation.from_quat(truth.q[0])).as_quat()
    core = Usquesd(reset=False, q0=q0, tuning=tuning, regime=DYNAMIC)
    err = []
    for k in range(truth.t.size - 1):
        core.step(DT, s.omega_gyro_L[k], s.b_magn_L[k], s.b_ref_N[k], s.q_adcs[k], s.omega_adcs[k],
                  s.adcs_count[k], s.torque_B[k])
        assert np.isfinite(core.q_hat).all() and np.isfinite(core.P).all()
        if k % 50 == 0:
            np.linalg.cholesky(core.P)  # raises if P lost positive definiteness
        err.append(angle_errors(truth.q[k + 1:k + 2], core.q_hat[None])[0])
    err = np.degrees(err)
    print(f"\nUSQUESD {'consistent' if tuning == CONSISTENT else 'paper'} from 50 deg: error at 10 s "
          f"{err[1999]:.3f} deg, at 60 s {err[11999]:.4f} deg, at 120 s {err[-1]:.4f} deg; repairs {core.n_repairs}")
    assert (err[-2000:] < 1.0).all()
    assert core.n_repairs == 0
