"""``torque_knowledge``: what the plant's ``torque`` output carries for USQUESD.

0 (default) the true total torque M of Eq. 14; 1 the actuators as commanded (no environmental
torque, no wheel torque error); 2 zero. The motion itself must not depend on it.
"""

import numpy as np
import pytest

from orchestrator.paper import scenario
from plant_src.plant import CubeSatPlant

DURATION_S = 6.0
H_S = 0.005
RECORD = ("q_true", "omega_true", "torque", "tau_ext")


def _run(regime, knowledge, **kw):
    p = CubeSatPlant(**{**scenario(regime), "seed": 3, "torque_knowledge": knowledge, **kw})
    return p.run(DURATION_S, H_S, record=RECORD)[1]


@pytest.mark.parametrize("regime", ["nominal", "dynamic"])
def test_torque_knowledge_changes_the_torque_output_only(regime):
    runs = {k: _run(regime, k) for k in (0, 1, 2)}
    for k in (1, 2):
        np.testing.assert_array_equal(runs[k]["q_true"], runs[0]["q_true"])
        np.testing.assert_array_equal(runs[k]["omega_true"], runs[0]["omega_true"])
    assert not np.any(runs[2]["torque"])
    # the disturbances are missing from the commanded torque (~1e-7 N m, never zero)
    diff = runs[0]["torque"] - runs[1]["torque"]
    assert np.all(np.linalg.norm(diff, axis=1) > 1e-10)


def test_commanded_torque_is_the_total_minus_the_environment_without_wheel_error():
    # pointing (no torquers): with the wheels' torque error off, the total torque minus the
    # commanded one is exactly the environmental torque the plant reports
    r0, r1 = (_run("nominal", k, rw_tau_noise=0.0) for k in (0, 1))
    np.testing.assert_allclose(r0["torque"] - r1["torque"], r0["tau_ext"], rtol=0, atol=1e-15)
    # with the wheel error on, the difference holds it as well (a few µN m)
    e0, e1 = (_run("nominal", k) for k in (0, 1))
    wheel_error = (e0["torque"] - e1["torque"]) - e0["tau_ext"]
    assert 1e-7 < np.abs(wheel_error).max() < 1e-4


def test_torque_knowledge_out_of_range_is_refused():
    with pytest.raises(ValueError, match="torque_knowledge"):
        CubeSatPlant(**{**scenario("nominal"), "torque_knowledge": 3})
