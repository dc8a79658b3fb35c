"""Acceptance: torque-free conservation and step-halving; the torque output obeys Eq. 14."""

import numpy as np

from lct_common.attitude import error_angle
from plant_src.plant import CubeSatPlant

DYN_OMEGA0 = [0.22, 0.24, 0.24]


def _torque_free(n_substeps, t_end=800.0):
    p = CubeSatPlant(omega0=DYN_OMEGA0, control_mode=0, disturbances=False, n_substeps=n_substeps)
    p.run(t_end, 0.005, record=())
    return p


def _invariants(p, q, w):
    from lct_common.attitude import attitude_matrix

    inertia = p.p.inertia
    energy = 0.5 * w @ inertia @ w
    h_n = attitude_matrix(q).T @ (inertia @ w)  # inertial momentum vector
    return energy, h_n


def test_torque_free_conservation_and_step_halving():
    p1 = _torque_free(1)  # 5 ms RK4 steps (the default)
    p2 = _torque_free(2)  # halved
    e0, h0 = _invariants(p1, np.array([0, 0, 0, 1.0]), np.array(DYN_OMEGA0))
    for p in (p1, p2):
        e, h = _invariants(p, p.output("q_true"), p.output("omega_true"))
        dh = np.linalg.norm(h) / np.linalg.norm(h0) - 1
        print(f"torque-free 800 s: dE/E = {e / e0 - 1:.2e}, d|H|/|H| = {dh:.2e}")
        assert abs(e / e0 - 1) < 1e-9, e / e0 - 1
        assert abs(np.linalg.norm(h) / np.linalg.norm(h0) - 1) < 1e-9
        # the inertial momentum vector itself stays put (the kinematics are consistent with Euler)
        assert np.linalg.norm(h - h0) / np.linalg.norm(h0) < 1e-8
    d = error_angle(p1.output("q_true"), p2.output("q_true"))
    print(f"step halving (5 ms -> 2.5 ms) changes the final attitude by {d:.2e} rad")
    assert d < 1e-6, d
    assert p1.adcs_count == 801


def test_torque_output_is_M_of_eq14():
    """I dw/dt + w x I w = M, checked by central differences of omega_true (1 ms steps)."""
    p = CubeSatPlant(omega0=[0.05, -0.03, 0.04], control_mode=1, n_substeps=5)
    inertia = p.p.inertia
    p.run(30.3, 0.001, record=())  # away from a control update (they are at whole seconds)
    w = []
    m = []
    for _ in range(3):
        w.append(p.output("omega_true"))
        m.append(p.output("torque"))
        p.advance(0.001)
    wdot = (w[2] - w[0]) / 0.002
    lhs = inertia @ wdot + np.cross(w[1], inertia @ w[1])
    assert np.linalg.norm(m[1]) > 1e-6  # the wheels act
    assert np.linalg.norm(lhs - m[1]) < 1e-4 * np.linalg.norm(m[1])


def test_repeatable_and_independent_of_the_communication_step():
    a = CubeSatPlant(control_mode=1, seed=5)
    b = CubeSatPlant(control_mode=1, seed=5)
    c = CubeSatPlant(control_mode=1, seed=5)
    a.run(20.0, 0.005, record=())
    b.run(20.0, 0.005, record=())
    c.run(20.0, 0.001, record=())
    np.testing.assert_array_equal(a.out, b.out)
    assert a.adcs_count == c.adcs_count == 21
    assert error_angle(a.output("q_true"), c.output("q_true")) < 1e-7  # RK4 at 5 ms vs 1 ms
    np.testing.assert_allclose(a.output("omega_gyro"), c.output("omega_gyro"), atol=2 * np.radians(1 / 131))
    d = CubeSatPlant(control_mode=1, seed=6)
    d.run(20.0, 0.005, record=())
    assert not np.array_equal(a.output("omega_gyro"), d.output("omega_gyro"))


def test_initial_outputs_are_the_t0_values():
    p = CubeSatPlant(omega0=[0.01, 0.02, 0.03], q0=[0, 0, 0, 2.0])
    assert p.adcs_count == 1 and p.t == 0.0
    np.testing.assert_array_equal(p.output("q_true"), [0, 0, 0, 1])
    np.testing.assert_array_equal(p.output("q_adcs"), [0, 0, 0, 1])
    np.testing.assert_array_equal(p.output("omega_adcs"), [0.01, 0.02, 0.03])
    p.advance(0.5)
    assert p.adcs_count == 1
    p.advance(0.5)
    assert p.adcs_count == 2


def test_adcs_knowledge_selects_true_or_determined_telemetry():
    for know in (0, 1):
        p = CubeSatPlant(adcs_knowledge=know, seed=3)
        q_at_update = None
        for _ in range(400):  # 2 s at 5 ms; updates at t = 1 s and 2 s
            p.advance(0.005)
            if p.tick % 1_000_000 == 0:
                q_at_update = p.output("q_true" if know == 0 else "q_det")
                w_at_update = p.output("omega_true" if know == 0 else "omega_det")
                np.testing.assert_array_equal(p.output("q_adcs"), q_at_update)
                np.testing.assert_array_equal(p.output("omega_adcs"), w_at_update)
        assert p.adcs_count == 3
        # held between updates, while the truth moves on
        p.advance(0.5)
        np.testing.assert_array_equal(p.output("q_adcs"), q_at_update)
        assert not np.array_equal(p.output("q_true"), q_at_update)
    # the determined attitude differs from the truth by the knowledge error only (< 1 deg)
    assert 0 < error_angle(p.output("q_det"), p.output("q_true")) < np.radians(1.0)


def test_random_blocks_refill_without_overrun_and_independent_of_the_step(monkeypatch):
    """Tiny random blocks force many refills: results must equal those of a single big block."""
    import plant_src.plant as plant_mod

    ref = CubeSatPlant(seed=11, control_mode=1)
    ref.run(12.0, 0.005, record=())
    monkeypatch.setattr(plant_mod, "_BLOCK_LCT", 7)
    monkeypatch.setattr(plant_mod, "_BLOCK_ADCS", 2)
    for h in (0.005, 0.025, 1.0):
        p = CubeSatPlant(seed=11, control_mode=1)
        for _ in range(int(round(12.0 / h))):
            p.advance(h)
            st = p.st[0]
            assert 0 <= st["row_lct"] <= len(p.rnd_lct) and 0 <= st["row_adcs"] <= len(p.rnd_adcs)
        np.testing.assert_array_equal(p.out, ref.out)
