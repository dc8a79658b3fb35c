"""The five estimator cores on the plant core's outputs (no FMI): the paper's two scenarios.

Slow (the dynamic case needs 400 s: the paper excludes the filters' first 200 s). Skipped where
the plant package is not present.
"""

import numpy as np
import pytest

import plant_src.plant as plant  # noqa: E402
from estimator_src.discretization import Discretization
from estimator_src.extrapolation import Extrapolation
from estimator_src.propagation import Propagation
from estimator_src.tuning import CONSISTENT, DYNAMIC, NOMINAL
from estimator_src.usque import Usque
from estimator_src.usquesd import Usquesd
from lct_common.attitude import error_angles
from orchestrator.paper import scenario  # noqa: E402

H = 0.005
INPUTS = ("omega_gyro", "b_magn", "b_ref", "q_adcs", "omega_adcs", "torque")


@pytest.mark.slow
@pytest.mark.parametrize("name, duration, skip", [("nominal", 120.0, 0.0), ("dynamic", 400.0, 200.0)])
def test_estimators_on_the_plant(name, duration, skip):
    p = plant.CubeSatPlant(**scenario(name))
    regime = DYNAMIC if name == "dynamic" else NOMINAL
    cores = {"discretization": Discretization(), "extrapolation": Extrapolation(), "propagation": Propagation(),
             "USQUE": Usque(tuning=CONSISTENT, regime=regime), "USQUESD": Usquesd(tuning=CONSISTENT, regime=regime)}
    n = int(round(duration / H))
    q_true = np.empty((n, 4))
    q_hat = {k: np.empty((n, 4)) for k in cores}
    for k in range(n):
        o = [p.output(x) for x in INPUTS]
        count = p.adcs_count
        for c in cores.values():
            c.step(H, o[0], o[1], o[2], o[3], o[4], count, o[5])
        p.advance(H)
        q_true[k] = p.output("q_true")
        for key, c in cores.items():
            q_hat[key][k] = c.q_hat
    k0 = int(round(skip / H))
    rmse = {key: float(np.degrees(np.sqrt(np.mean(error_angles(q_true[k0:], q[k0:]) ** 2))))
            for key, q in q_hat.items()}
    print(f"\n{name} scenario, plant core, RMSE of theta_vect after {skip:.0f} s (deg): "
          + ", ".join(f"{k} {v:.5f}" for k, v in rmse.items()))
    assert rmse["USQUE"] < rmse["propagation"]
    assert rmse["USQUESD"] < rmse["propagation"]
    assert rmse["propagation"] < min(rmse["extrapolation"], rmse["discretization"])
