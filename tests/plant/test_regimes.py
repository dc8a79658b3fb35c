"""Acceptance: the paper's two regimes, 800 s each (about 2 s of wall time per run)."""

import numpy as np
from scipy.spatial.transform import Rotation

from lct_common.attitude import attitude_matrix, error_angles
from orchestrator.paper import scenario, stop_time_s
from plant_src.adcs import pointing_error, wahba_svd
from plant_src.params import PlantParams
from plant_src.plant import CubeSatPlant


def test_wahba_svd_recovers_the_attitude():
    rng = np.random.default_rng(2)
    for q in Rotation.random(50, random_state=5).as_quat():
        a = attitude_matrix(q)
        r = rng.normal(size=(4, 3))
        r /= np.linalg.norm(r, axis=1)[:, None]
        b = r @ a.T
        a_est, ok = wahba_svd(b, r, np.ones(4), 4)
        assert ok
        np.testing.assert_allclose(a_est, a, atol=1e-12)
    _, ok = wahba_svd(b[:1], r[:1], np.ones(1), 1)
    assert not ok


def test_pointing_error_is_eq16_for_small_rotations():
    # body rotated from the desired frame by a small rotation phi: A = (I - [phi x]) A_d
    phi = np.array([1e-4, -2e-4, 3e-4])
    a_d = attitude_matrix(Rotation.random(random_state=1).as_quat())
    sk = np.array([[0, -phi[2], phi[1]], [phi[2], 0, -phi[0]], [-phi[1], phi[0], 0]])
    np.testing.assert_allclose(pointing_error((np.eye(3) - sk) @ a_d, a_d), phi, atol=1e-12)


def test_nominal_regime_pointing_and_knowledge():
    p = CubeSatPlant(**scenario("nominal"))
    ts, rec = p.run(stop_time_s(), 0.005, record=("eps_adcs", "q_true", "q_det"))
    after = ts >= 200.0
    rmse_deg = np.degrees(np.sqrt(np.mean(rec["eps_adcs"][after] ** 2, axis=0)))
    print("nominal eps_adcs RMSE after 200 s [deg]:", rmse_deg)
    assert np.all((rmse_deg > 0.03) & (rmse_deg < 0.3)), rmse_deg
    k = np.arange(0, len(ts), 200)  # the ADCS updates (1 Hz)
    k = k[ts[k] >= 200.0]
    know = np.degrees(error_angles(rec["q_true"][k], rec["q_det"][k]))
    print("nominal knowledge RMSE [deg]:", np.sqrt(np.mean(know**2)))
    assert np.sqrt(np.mean(know**2)) < 0.2
    # from inertial axes to LVLH: the start error is large, the law brings it to LVLH
    assert np.degrees(np.abs(rec["eps_adcs"][0])).max() > 10


def test_dynamic_regime_detumbles_within_actuator_limits():
    pp = PlantParams(**scenario("dynamic"))
    p = CubeSatPlant(pp)
    ts, rec = p.run(stop_time_s(), 0.005, record=("omega_true", "h_wheel", "tau_wheel", "m_mtq"))
    w = np.linalg.norm(rec["omega_true"], axis=1)
    assert w[0] > 0.4
    assert np.any(w < 0.01)
    t_below = ts[np.argmax(w < 0.01)]
    print("dynamic: |omega| < 0.01 rad/s from t =", t_below, "s; final", w[-1])
    assert np.all(w[ts >= t_below + 100] < 0.01)  # and stays there
    assert np.abs(rec["h_wheel"]).max() <= pp.rw_h_max * (1 + 1e-9)
    assert np.abs(rec["tau_wheel"]).max() <= pp.rw_tau_max * (1 + 1e-12)
    assert np.abs(rec["m_mtq"]).max() <= pp.mtq_m_max * (1 + 1e-12)
    assert np.abs(rec["m_mtq"]).max() > 0.01  # the torquers did work
    print(
        "max |h_w|",
        np.abs(rec["h_wheel"]).max(),
        "max |tau_w|",
        np.abs(rec["tau_wheel"]).max(),
        "max |m|",
        np.abs(rec["m_mtq"]).max(),
    )


def test_eclipse_turns_the_sun_sensor_off_and_determination_goes_on():
    import math

    # arg_lat0 = 194 deg: the default orbit enters the Earth's shadow after about a minute
    p = CubeSatPlant(**scenario("nominal"), arg_lat0=math.radians(194.0))
    ts, rec = p.run(300.0, 0.005, record=("eclipse", "adcs_vectors", "q_true", "q_det"))
    k = np.arange(0, len(ts), 200)
    ecl = rec["eclipse"][k, 0] > 0
    assert ecl.mean() > 0.5 and not ecl.all()
    nv = rec["adcs_vectors"][k, 0]
    # in shadow: no sun vector (magnetometer + horizon + 2 stars at most); always >= 2 vectors
    assert nv[ecl].max() <= 4 and nv[ecl].min() >= 2
    know = np.degrees(error_angles(rec["q_true"][k], rec["q_det"][k]))
    assert np.sqrt(np.mean(know[ecl & (ts[k] > 100)] ** 2)) < 0.2


def test_literal_eq4_gains_are_unstable_at_1Hz_and_the_inertia_scaled_ones_are_not():
    """Why gain_form = 1 is the default: with k1 in N.m.s the Z rate loop (I_z = 0.033) at 1 Hz
    has the discrete pole 1 - k1 T / I_z = -1.4; the wheels then limit-cycle at their torque limit."""
    pp = PlantParams()
    assert 1 - pp.k1 * 1.0 / pp.inertia[2, 2] < -1
    res = {}
    for form in (0, 1):
        p = CubeSatPlant(**scenario("nominal"), gain_form=form)
        ts, rec = p.run(400.0, 0.005, record=("eps_adcs",))
        res[form] = np.degrees(np.sqrt(np.mean(rec["eps_adcs"][ts >= 200] ** 2, axis=0)))
    print("eps RMSE 200-400 s [deg]: literal gains", res[0], "inertia-scaled", res[1])
    assert res[0][2] > 1.0 and res[1].max() < 0.3


def test_eps_adcs_is_eq16_of_the_true_attitude_against_lvlh():
    """The output eps_adcs against an independent Eq. 16: A_BN from scipy's rotation of q_true, A_LN from r_N
    and the orbit normal of the orbit's elements (a circular orbit's is fixed), 1/2 (A_e^T - A_e)^v."""
    pp = PlantParams()
    si, ci = np.sin(pp.inclination), np.cos(pp.inclination)
    h_hat = np.array([si * np.sin(pp.raan), -si * np.cos(pp.raan), ci])  # P x Q, the orbit normal
    p = CubeSatPlant(**scenario("nominal"))
    ts, rec = p.run(5.0, 0.05, record=("eps_adcs", "q_true", "r_N"))
    for q, r, eps in zip(rec["q_true"], rec["r_N"], rec["eps_adcs"]):
        a_bn = Rotation.from_quat(q).as_matrix().T  # the passive (frame) rotation of q_BN
        z_l = -r / np.linalg.norm(r)
        y_l = -h_hat
        a_ln = np.array([np.cross(y_l, z_l), y_l, z_l])
        a_e = a_bn @ a_ln.T
        m = a_e.T - a_e
        np.testing.assert_allclose(eps, 0.5 * np.array([m[2, 1], m[0, 2], m[1, 0]]), rtol=0, atol=1e-12)
