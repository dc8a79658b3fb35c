"""Acceptance: gravity-gradient torque closed form; IGRF-14 against an independent implementation."""

import datetime
import math

import numpy as np
import ppigrf
import pytest
from scipy.spatial.transform import Rotation

from lct_common.attitude import attitude_matrix
from plant_src.dynamics import derivative
from plant_src.environment import (
    IgrfGrid,
    decimal_year,
    density,
    gmst,
    igrf_interp,
    in_eclipse,
    rot_z,
    sun_position,
)
from plant_src.orbit import orbit_basis, orbit_rv
from plant_src.params import MU_EARTH, R_EARTH, PlantParams
from plant_src.torques import drag_torque, gravity_gradient, magnetic_torque, srp_torque


def test_gravity_gradient_closed_form_at_random_attitudes():
    p = PlantParams()
    inertia = p.inertia
    rng = np.random.default_rng(7)
    a = p.semi_major_axis
    n2 = MU_EARTH / a**3
    w_axes = p.wheel_axes()
    worst = 0.0
    for q in Rotation.random(200, random_state=3).as_quat():
        r_n = rng.normal(size=3)
        r_n *= a / np.linalg.norm(r_n)
        r_b = attitude_matrix(q) @ r_n
        rh = r_b / np.linalg.norm(r_b)
        expected = 3 * n2 * np.cross(rh, inertia @ rh)
        got = gravity_gradient(r_b, inertia, MU_EARTH)
        assert np.linalg.norm(got - expected) <= 1e-12 * np.linalg.norm(expected)
        worst = max(worst, np.linalg.norm(got - expected) / np.linalg.norm(expected))
        # the dynamics' gravity gradient (the same function): I domega/dt = tau_gg at rest, no wheels, no dipole
        x = np.r_[q, np.zeros(3), np.zeros(4)]
        dx = np.empty(11)
        derivative(
            x,
            inertia,
            np.linalg.inv(inertia),
            w_axes,
            np.zeros(4),
            np.zeros(3),
            np.zeros(3),
            r_n,
            np.zeros(3),
            MU_EARTH,
            True,
            dx,
        )
        assert np.linalg.norm(inertia @ dx[4:7] - expected) <= 1e-12 * np.linalg.norm(expected)
    print("gravity gradient: worst relative error over 200 attitudes", worst)


def test_magnetic_torque_is_m_cross_b_also_in_the_dynamics():
    """tau = m x b (numpy's cross product as the reference), alone and as the dynamics apply it: at rest,
    without gravity gradient and wheels, I domega/dt = m x b_B for the field b_B = A(q) b_N."""
    p = PlantParams()
    inertia = p.inertia
    rng = np.random.default_rng(11)
    for q in Rotation.random(50, random_state=4).as_quat():
        m = rng.normal(size=3) * 0.1
        b_n = rng.normal(size=3) * 3e-5
        b_b = attitude_matrix(q) @ b_n
        expected = np.cross(m, b_b)
        np.testing.assert_allclose(magnetic_torque(m, b_b), expected, rtol=1e-15, atol=1e-22)
        dx = np.empty(11)
        derivative(np.r_[q, np.zeros(7)], inertia, np.linalg.inv(inertia), p.wheel_axes(), np.zeros(4),
                   np.zeros(3), m, np.full(3, p.semi_major_axis), b_n, 0.0, True, dx)
        assert np.linalg.norm(inertia @ dx[4:7] - expected) <= 1e-12 * np.linalg.norm(expected)


def test_gravity_gradient_magnitude_for_this_cubesat():
    p = PlantParams()
    n2 = MU_EARTH / p.semi_major_axis**3
    r_b = np.array([1.0, 0.0, 1.0]) / math.sqrt(2) * p.semi_major_axis
    tau = gravity_gradient(r_b, p.inertia, MU_EARTH)
    # 45 deg between x and z: |tau| = 3 n^2 (I_z - I_x)/2 (NOTES: up to ~1e-7 N.m)
    assert abs(np.linalg.norm(tau) - 1.5 * n2 * abs(p.inertia[2, 2] - p.inertia[0, 0])) < 1e-18
    assert 1e-8 < np.linalg.norm(tau) < 2e-7


def test_srp_and_drag_of_a_single_plate_and_a_symmetric_box():
    plate = np.array([[0.0, 0.0, 1.0, 0.1, 0.0, 0.0, 0.02, 0.3, 0.2]])
    s = np.array([0.0, 0.0, 1.0])
    # facing the Sun: F = -P A [(1 - cs) + 2 (cs + cd/3)] n, applied at [0.1, 0, 0]
    f = -4.56e-6 * 0.02 * ((1 - 0.3) + 2 * (0.3 + 0.2 / 3)) * np.array([0, 0, 1.0])
    np.testing.assert_allclose(srp_torque(s, 4.56e-6, plate), np.cross([0.1, 0, 0], f), rtol=1e-12)
    # the uniform box with CoM at its centre feels no SRP or drag torque from any direction
    p = PlantParams(panel_cs=0.3, panel_cd=0.2)
    surf = p.surfaces()
    rng = np.random.default_rng(1)
    for _ in range(20):
        u = rng.normal(size=3)
        u /= np.linalg.norm(u)
        assert np.linalg.norm(srp_torque(u, 4.56e-6, surf)) < 1e-22
        assert np.linalg.norm(drag_torque(7600 * u, 5e-13, 2.2, surf)) < 1e-20
    # with the default panels (other optical properties on one end of the +-Y faces) SRP makes a torque
    tau = srp_torque(np.array([0.0, 1.0, 0.0]), 4.56e-6, PlantParams().surfaces())
    assert 1e-10 < np.linalg.norm(tau) < 1e-7


def test_density_and_sun_and_eclipse():
    # Vallado Table 8-4 at 500 km, scale height 63.822 km
    assert density(500e3) == pytest.approx(6.967e-13)
    assert density(522.17e3) == pytest.approx(6.967e-13 * math.exp(-22.17 / 63.822))
    # Sun near the March equinox 2025 (2025-03-20 09:01 UTC): along +X within ~0.05 deg, 1 AU
    s = sun_position(2460754.876)
    assert np.degrees(np.arccos(s[0] / np.linalg.norm(s))) < 0.05
    assert abs(np.linalg.norm(s) / 1.496e11 - 1) < 0.01
    r_behind = -s / np.linalg.norm(s) * (R_EARTH + 522e3)
    assert in_eclipse(r_behind, s) and not in_eclipse(-r_behind, s)


def _ppigrf_eci(r_n, jd, year):
    """Field from ppigrf (independent IGRF-14 code), rotated to N with the same Earth rotation."""
    r_e = rot_z(gmst(jd)) @ r_n
    r = np.linalg.norm(r_e)
    theta = math.degrees(math.acos(r_e[2] / r))
    phi = math.degrees(math.atan2(r_e[1], r_e[0]))
    date = datetime.datetime(int(year), 1, 1) + datetime.timedelta(days=(year - int(year)) * 365.0)
    br, bth, bph = (float(np.squeeze(v)) for v in ppigrf.igrf_gc(r / 1e3, theta, phi, date))
    th, ph = math.radians(theta), math.radians(phi)
    e_r = np.array([math.sin(th) * math.cos(ph), math.sin(th) * math.sin(ph), math.cos(th)])
    e_th = np.array([math.cos(th) * math.cos(ph), math.cos(th) * math.sin(ph), -math.sin(th)])
    e_ph = np.array([-math.sin(ph), math.cos(ph), 0.0])
    return rot_z(gmst(jd)).T @ (1e-9 * (br * e_r + bth * e_th + bph * e_ph)), date


def test_igrf_grid_against_ppigrf_within_1nT():
    p = PlantParams()
    a, n, pq = p.semi_major_axis, p.mean_motion, orbit_basis(p.raan, p.inclination)
    grid = IgrfGrid(p.epoch_jd, a, n, p.arg_lat0, pq, dt=p.igrf_dt)
    grid.ensure(3000.0)
    year = decimal_year(p.epoch_jd)
    for t in (3.7, 1234.5, 2777.7):  # between grid nodes: tests the interpolation too
        r, v = np.empty(3), np.empty(3)
        orbit_rv(t, a, n, p.arg_lat0, pq, r, v)
        ref, _ = _ppigrf_eci(r, p.epoch_jd + t / 86400.0, year)
        got = np.empty(3)
        igrf_interp(grid.values, grid.dt, t, got)
        print(f"IGRF grid vs ppigrf at t = {t} s: {np.linalg.norm(got - ref) * 1e9:.3f} nT")
        assert np.linalg.norm(got - ref) < 1e-9, (t, np.linalg.norm(got - ref))
        assert 15e-6 < np.linalg.norm(got) < 60e-6
