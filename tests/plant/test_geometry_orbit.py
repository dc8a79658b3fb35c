"""Acceptance: inertia of the uniform box, circular-orbit period, LVLH axes."""

import math

import numpy as np
from scipy.integrate import solve_ivp

from plant_src.orbit import lvlh_matrix, orbit_basis, orbit_rv, period
from plant_src.params import MU_EARTH, R_EARTH, PlantParams


def test_inertia_is_the_uniform_box():
    p = PlantParams()
    # I_xx = m (b^2 + c^2) / 12 for a 0.1 x 0.2 x 0.3 m, 8 kg box (NOTES: 0.0867, 0.0667, 0.0333)
    expected = np.diag([8 * (0.2**2 + 0.3**2) / 12, 8 * (0.1**2 + 0.3**2) / 12, 8 * (0.1**2 + 0.2**2) / 12])
    np.testing.assert_allclose(p.inertia, expected, rtol=1e-15)
    np.testing.assert_allclose(np.diag(p.inertia), [0.0867, 0.0667, 0.0333], atol=5e-5)


def _rv(p, t):
    r, v = np.empty(3), np.empty(3)
    orbit_rv(t, p.semi_major_axis, p.mean_motion, p.arg_lat0, orbit_basis(p.raan, p.inclination), r, v)
    return r, v


def test_orbit_period_and_two_body_motion():
    p = PlantParams()
    a = R_EARTH + 522.17e3
    t_kepler = 2 * math.pi * math.sqrt(a**3 / MU_EARTH)
    assert abs(period(a, MU_EARTH) / t_kepler - 1) < 1e-12
    r0, v0 = _rv(p, 0.0)
    # the semi-major axis from vis-viva of the propagated state gives the same period
    a_vv = 1.0 / (2.0 / np.linalg.norm(r0) - v0 @ v0 / MU_EARTH)
    assert abs(2 * math.pi * math.sqrt(a_vv**3 / MU_EARTH) / t_kepler - 1) < 1e-6
    # after one Kepler period the orbit closes
    r1, v1 = _rv(p, t_kepler)
    assert np.linalg.norm(r1 - r0) / a < 1e-6
    # an independent numerical two-body integration from (r0, v0) agrees along the orbit
    sol = solve_ivp(
        lambda t, y: np.r_[y[3:], -MU_EARTH * y[:3] / np.linalg.norm(y[:3]) ** 3],
        (0, t_kepler),
        np.r_[r0, v0],
        rtol=1e-12,
        atol=1e-6,
        dense_output=True,
        method="DOP853",
    )
    for t in np.linspace(0, t_kepler, 7):
        r, _ = _rv(p, t)
        assert np.linalg.norm(sol.sol(t)[:3] - r) / a < 1e-6
    # the time at which the argument of latitude returns (the period) to 1e-6 relative
    ts = np.linspace(0.999 * t_kepler, 1.001 * t_kepler, 20001)
    d = [np.linalg.norm(_rv(p, t)[0] - r0) for t in ts]
    print("orbit period: closest return at", ts[int(np.argmin(d))], "s; Kepler", t_kepler, "s")
    assert abs(ts[int(np.argmin(d))] / t_kepler - 1) < 1e-6


def test_lvlh_axes():
    p = PlantParams()
    for t in (0.0, 123.4, 2000.0):
        r, v = _rv(p, t)
        a = lvlh_matrix(r, v)
        np.testing.assert_allclose(a @ a.T, np.eye(3), atol=1e-14)
        assert abs(np.linalg.det(a) - 1) < 1e-14
        np.testing.assert_allclose(a[0], v / np.linalg.norm(v), atol=1e-12)  # x_L along the velocity
        np.testing.assert_allclose(a[2], -r / np.linalg.norm(r), atol=1e-14)  # z_L to nadir
        h = np.cross(r, v)
        np.testing.assert_allclose(a[1], -h / np.linalg.norm(h), atol=1e-14)  # y_L = -orbit normal
