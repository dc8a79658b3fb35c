"""The five estimator FMUs (slave classes in this process, the compiled path the co-simulation runs) over
100 s of sensor samples of a dynamic and of a nominal truth, for the recording that
``test_recording.py`` compares with bit for bit.

Run ``python -m tests.estimators.recording`` to write the recording anew, only from code whose results
are known to be right: the file is the reference that later changes of the estimators must reproduce.
"""

from __future__ import annotations

import hashlib
import sys
from pathlib import Path

import numpy as np

from estimator_src.synthetic import piecewise_rate_truth, sensors

from .test_fmu_fast_path import DT, MODS, inputs, new_slave

RECORDING = Path(__file__).resolve().parent.parent / "data" / "estimators_100s.npz"
DURATION = 100.0
"""Length of each run, s (20000 steps of 5 ms)."""
EVERY = 200
"""The recording keeps every EVERY-th output row (1 s) and a SHA-256 of all of them."""
REGIMES = {
    # name: regime parameter of the filters, body rate of the truth (rad/s) as a function of t (s)
    "dynamic": (0, lambda t: np.stack([0.2 * np.sin(0.05 * t), 0.15 + 0.001 * t, -0.2 * np.cos(0.03 * t)], axis=1)),
    "nominal": (1, lambda t: np.stack([1e-3 * np.sin(0.01 * t), -1.1e-3 + 0 * t, 2e-4 * np.cos(0.02 * t)], axis=1)),
}


def samples(regime):
    n = int(round(DURATION / DT))
    t = np.arange(n + 1) * DT
    truth = piecewise_rate_truth(n * DT, DT, REGIMES[regime][1](t), q0=[0.1, -0.2, 0.3, 0.927])
    return sensors(truth, np.random.default_rng(11), sigma_gyro=2.5e-3, bias_L=(1e-3, -2e-3, 5e-4),
                   sigma_magn=2e-8, adcs_period=1.0), n


def run(name, regime):
    """All Real outputs of the FMU ``name`` after each step (row 0: before the first), float64."""
    s, n = samples(regime)
    params = {"regime": REGIMES[regime][0]} if name in ("EstimatorUsque", "EstimatorUsquesd") else {}
    sl, vin, vout, vc = new_slave(name, **params)
    rows = [sl.get_real(vout)]
    for k in range(n):
        sl.set_integer(vc, [int(s.adcs_count[k])])
        sl.set_real(vin, inputs(s, k, len(vin)))
        assert sl.do_step(k * DT, DT) is True
        rows.append(sl.get_real(vout))
    return np.array(rows)


def digest(a):
    return hashlib.sha256(np.ascontiguousarray(a, dtype="<f8").tobytes()).hexdigest()


def main():
    out = {}
    for regime in REGIMES:
        for name in sorted(MODS):
            a = run(name, regime)
            out[f"{regime}/{name}"] = a[::EVERY]
            out[f"{regime}/{name}/sha256"] = np.array(digest(a))
            print(f"{regime:8s} {name:24s} {a.shape} {digest(a)[:16]}")
    np.savez_compressed(RECORDING, **out)
    print(f"wrote {RECORDING}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
