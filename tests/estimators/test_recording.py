"""The estimators' outputs are those of the recording made before the estimators were restructured
(``recording.py``): the same inputs give the same outputs, bit for bit, in both regimes."""

import numpy as np
import pytest

from .recording import EVERY, RECORDING, REGIMES, digest, run
from .test_fmu_fast_path import MODS


@pytest.fixture(scope="module")
def recording():
    with np.load(RECORDING) as f:
        return dict(f)


@pytest.mark.parametrize("regime", sorted(REGIMES))
@pytest.mark.parametrize("name", sorted(MODS))
def test_outputs_equal_the_recording_bit_for_bit(recording, name, regime):
    a = run(name, regime)
    np.testing.assert_array_equal(a[::EVERY], recording[f"{regime}/{name}"])
    assert digest(a) == str(recording[f"{regime}/{name}/sha256"])
