"""Fixtures of the estimator FMU tests run on slave classes in this process."""

import numpy as np
import pytest

from estimator_src.synthetic import piecewise_rate_truth, sensors

from .test_fmu_fast_path import DT, N


@pytest.fixture(scope="module")
def samples():
    """Sensor samples of a tumbling truth, N steps of DT, with ADCS updates every 0.5 s (several in N steps)."""
    t = np.arange(N + 1) * DT
    w = np.stack([0.1 * np.sin(0.7 * t), 0.05 + 0.02 * t, -0.08 * np.cos(0.3 * t)], axis=1)
    truth = piecewise_rate_truth(N * DT, DT, w, q0=[0.1, -0.2, 0.3, 0.927])
    return sensors(truth, np.random.default_rng(5), sigma_gyro=2.5e-3, sigma_magn=2e-8, adcs_period=0.5)
