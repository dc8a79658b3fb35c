"""The ADCS's determined attitude and rate as plant outputs, and what adcs_knowledge changes.

``q_det``/``omega_det`` carry the ADCS's own determination whatever ``adcs_knowledge``; the
switch only chooses what ``q_adcs``/``omega_adcs`` carry. The study system relies on both facts
(one plant run serves the estimators fed with the truth and those fed with the determination).
"""

import numpy as np
import pytest

from orchestrator.paper import scenario
from plant_src.plant import OUTPUTS, CubeSatPlant

DURATION_S = 12.0
H_S = 0.005
RECORD = ("q_true", "omega_true", "q_adcs", "omega_adcs", "q_det", "omega_det", "omega_gyro", "b_magn", "torque")


@pytest.fixture(scope="module", params=["dynamic", "nominal"])
def runs(request):
    out = {}
    for knowledge in (0, 1):
        p = CubeSatPlant(**{**scenario(request.param), "seed": 4, "adcs_knowledge": knowledge})
        out[knowledge] = p.run(DURATION_S, H_S, record=RECORD)
    return request.param, out


def test_with_knowledge_1_q_adcs_is_the_determined_output_at_every_step(runs):
    _, out = runs
    ts, rec = out[1]
    assert len(ts) == round(DURATION_S / H_S) + 1
    np.testing.assert_array_equal(rec["q_adcs"], rec["q_det"])
    np.testing.assert_array_equal(rec["omega_adcs"], rec["omega_det"])


def test_with_knowledge_0_q_adcs_is_the_truth_and_the_determination_stays_available(runs):
    _, out = runs
    ts, rec = out[0]
    update = np.isclose(ts % 1.0, 0.0)  # the ADCS updates at whole seconds
    np.testing.assert_array_equal(rec["q_adcs"][update], rec["q_true"][update])
    np.testing.assert_array_equal(rec["omega_adcs"][update], rec["omega_true"][update])
    # the determination is not the truth (sensor noise: ~0.05-0.2 deg, CubeSatPlant.md) ...
    ang = 2 * np.arcsin(np.minimum(1.0, np.linalg.norm(
        rec["q_det"][:, :3] * rec["q_true"][:, 3:] - rec["q_true"][:, :3] * rec["q_det"][:, 3:]
        - np.cross(rec["q_det"][:, :3], rec["q_true"][:, :3]), axis=1)))
    assert 1e-5 < np.degrees(np.median(ang[update])) < 2.0
    # ... and it is the same whatever adcs_knowledge
    np.testing.assert_array_equal(rec["q_det"], out[1][1]["q_det"])
    np.testing.assert_array_equal(rec["omega_det"], out[1][1]["omega_det"])


def test_the_determined_outputs_are_held_between_1Hz_updates(runs):
    _, out = runs
    ts, rec = out[0]
    for name in ("q_det", "omega_det"):
        changed = np.flatnonzero(np.any(np.diff(rec[name], axis=0) != 0.0, axis=1)) + 1
        assert len(changed) > 0.8 * DURATION_S  # one update a second (an unchanged one is possible)
        np.testing.assert_allclose(ts[changed] % 1.0, 0.0, atol=1e-9)


def test_knowledge_does_not_change_the_trajectory_bit_for_bit(runs):
    _, out = runs
    for name in RECORD:
        if name in ("q_adcs", "omega_adcs"):
            continue
        np.testing.assert_array_equal(out[0][1][name], out[1][1][name], err_msg=name)


def test_descriptions_carry_unit_and_frame():
    for name, frame in (("q_det", "q_BN"), ("omega_det", "B frame")):
        _, _, unit, desc = OUTPUTS[name]
        assert frame in desc and "1 Hz" in desc and "adcs_knowledge" in desc
    assert OUTPUTS["omega_det"][2] == "rad/s"
