"""Acceptance: LCT gyro chain (IAM-20380) and magnetometer (RM-3100), paper Table 1."""

import math

import numpy as np

from lct_common.attitude import R_LCT_B, attitude_matrix  # R_LCT_B: paper Eq. 1 (tests/foundation pins it)
from plant_src.plant import CubeSatPlant

DPS = math.pi / 180.0


def _record(t_end, **kw):
    p = CubeSatPlant(control_mode=0, disturbances=False, **kw)
    ts, rec = p.run(t_end, 0.005, record=("omega_gyro", "b_magn", "b_ref", "q_true", "omega_true"))
    return p, ts, rec


def _allan(x, dt, m):
    """Overlapping Allan deviation of rate samples x at tau = m dt."""
    theta = np.concatenate([[0.0], np.cumsum(x) * dt])
    d = theta[2 * m :] - 2 * theta[m:-m] + theta[: -2 * m]
    return math.sqrt(np.mean(d * d) / (2 * (m * dt) ** 2))


def test_gyro_at_rest_noise_arw_quantisation():
    p, ts, rec = _record(1000.0, omega0=[0.0, 0.0, 0.0])
    g = rec["omega_gyro"][1:] / DPS  # deg/s, 200 000 samples per axis
    std = g.std(axis=0)
    expected = 0.01 * math.sqrt(200.0)  # 0.141 deg/s: ND sqrt(1/T)
    print("gyro per-sample std [deg/s]:", std, "expected", expected)
    assert np.all(np.abs(std / expected - 1) < 0.05), std
    for c in range(3):
        arw = _allan(g[:, c], 0.005, 200) * math.sqrt(1.0)  # N = sigma(tau) sqrt(tau), tau = 1 s
        print("gyro ARW from Allan deviation at 1 s [deg/s/sqrt(Hz)]:", arw)
        assert abs(arw / 0.01 - 1) < 0.10, arw
    counts = g * 131.0
    np.testing.assert_allclose(counts, np.round(counts), atol=1e-9)  # 1/131 deg/s steps
    assert abs(g.mean()) < 0.01


def test_gyro_saturates_at_250_dps_and_passes_a_constant_rate_in_the_lct_frame():
    # a pure spin about a principal axis stays constant (no torque): Z of B is Z of LCT
    _, _, rec = _record(5.0, omega0=[0.0, 0.0, 6.0])  # 344 deg/s
    g = rec["omega_gyro"][10:, 2] / DPS
    assert np.all(g <= 32767 / 131 + 1e-9) and np.all(g >= 32767 / 131 - 1.0)
    _, _, rec = _record(5.0, omega0=[0.0, 0.0, -6.0])
    assert np.all(rec["omega_gyro"][10:, 2] / DPS >= -32768 / 131 - 1e-9)
    # unit gain: mean over 5 s of the gyro equals R_LCT<-B omega within noise (0.141/sqrt(1000) deg/s)
    for axis, sign in ((0, -1.0), (1, -1.0), (2, 1.0)):
        w0 = [0.0, 0.0, 0.0]
        w0[axis] = 0.3
        _, _, rec = _record(5.0, omega0=w0)
        mean = rec["omega_gyro"][1:, axis].mean()
        print("gyro gain, LCT axis", axis, ":", mean / (sign * 0.3))
        assert abs(mean - sign * 0.3) < 4 * 0.141 * DPS / math.sqrt(1000) + 1e-4, (axis, mean)


def test_magnetometer_noise_quantisation_range():
    p, ts, rec = _record(400.0, omega0=[0.0, 0.0, 0.0])
    # the true field in LCT axes at each sample, from b_ref and the attitude (Eq. 5)
    true_l = np.array([R_LCT_B @ attitude_matrix(q) @ b for q, b in zip(rec["q_true"], rec["b_ref"])])
    res = rec["b_magn"][1:] - true_l[1:]
    sigma = math.sqrt(20e-9**2 + 26e-9**2 / 12)  # white noise plus uniform quantisation error
    print("magnetometer residual std [nT]:", res.std(axis=0) * 1e9, "expected", sigma * 1e9)
    assert np.all(np.abs(res.std(axis=0) / sigma - 1) < 0.05), res.std(axis=0)
    q = rec["b_magn"] / 26e-9
    np.testing.assert_allclose(q, np.round(q), atol=1e-6)
    mag = np.linalg.norm(rec["b_ref"], axis=1)
    assert 18e-6 < mag.min() and mag.max() < 55e-6
    # saturation: a 10 uT range clips the components
    _, _, rec = _record(2.0, omega0=[0.0, 0.0, 0.0], magn_range=10e-6)
    assert np.abs(rec["b_magn"]).max() <= 10e-6 + 1e-15
    assert np.isclose(np.abs(rec["b_magn"]).max(), 10e-6)


def test_field_magnitude_along_a_whole_orbit():
    from plant_src.environment import IgrfGrid
    from plant_src.orbit import orbit_basis
    from plant_src.params import PlantParams

    pp = PlantParams()
    g = IgrfGrid(
        pp.epoch_jd, pp.semi_major_axis, pp.mean_motion, pp.arg_lat0, orbit_basis(pp.raan, pp.inclination)
    )
    g.ensure(5800.0)
    mag = np.linalg.norm(g.values, axis=1)
    # dipole-like field at 522 km: ~ 24 uT at the equator to ~ 48 uT over the poles
    print("|B| along one orbit [uT]: min", mag.min() * 1e6, "max", mag.max() * 1e6)
    assert 18e-6 < mag.min() < 28e-6 and 40e-6 < mag.max() < 55e-6


def test_gyro_discretisation_matches_a_fine_continuous_simulation():
    """The exact (matrix-exponential) cascade equals scipy's lsim of H2(131 (H1 w + n)) on a fine grid."""
    from scipy import signal

    from plant_src.sensors import gyro_discretisation, gyro_sample

    T = 0.005
    k = 131.0 * 180.0 / math.pi
    wn1, wn2, z = 2 * math.pi * 1000.0, 2 * math.pi * 177.0, math.sqrt(0.5)
    phi, g0, g1, gn = gyro_discretisation(T, wn1, z, wn2, z, k)
    rng = np.random.default_rng(4)
    n_s = 40
    w_samples = np.cumsum(rng.normal(0, 0.05, n_s + 1))  # rad/s at the sample times, linear in between
    noise = rng.normal(0, 0.002, n_s + 1)  # rad/s, held over each sample interval
    # continuous reference on a 5 us grid
    sub = 1000
    t = np.arange(n_s * sub + 1) * (T / sub)
    w_t = np.interp(t, np.arange(n_s + 1) * T, w_samples)
    n_t = noise[np.minimum((t / T + 1e-9).astype(int), n_s)]
    h1 = signal.lti([wn1**2], [1, 2 * z * wn1, wn1**2])
    _, y1, _ = signal.lsim(h1, w_t, t)
    h2 = signal.lti([wn2**2], [1, 2 * z * wn2, wn2**2])
    _, y2, _ = signal.lsim(h2, k * (y1 + n_t), t)
    # discrete recursion from rest, without the rounding: use a huge count range and read the state
    xg = np.zeros((3, 4))
    out = np.empty(3)
    ref = y2[::sub]
    worst = 0.0
    for i in range(n_s):
        gyro_sample(
            xg,
            np.full(3, w_samples[i]),
            np.full(3, w_samples[i + 1]),
            np.full(3, noise[i]),
            phi,
            g0,
            g1,
            gn,
            1e12,
            k,
            out,
        )
        worst = max(worst, abs(xg[0, 2] - ref[i + 1]))
    print(f"gyro cascade: exact discretisation vs 5 us lsim, worst difference {worst:.2e} counts")
    assert worst < 0.05  # counts; an output count step is 1
