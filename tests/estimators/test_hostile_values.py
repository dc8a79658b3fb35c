"""The estimator FMUs against hostile values: absurd sensor samples are rejected and the filters recover,
a step that would give a non-finite output is refused and undone, every parameter is range-checked when
initialisation ends, and too long a step is refused without harm. Slave classes in this process, as
pythonfmu runs them (helpers of test_fmu_fast_path)."""

import importlib
import math

import numpy as np
import pytest

from lct_common.attitude import error_angle

from .test_fmu_fast_path import DT, MODS, N, inputs, new_slave


def drive(name, s, params=None, bad=None, steps=N):
    """Outputs after every step; ``bad = (k, column, value)`` replaces one input of step ``k``."""
    sl, vin, vout, vc = new_slave(name, **(params or {}))
    rows = []
    for k in range(steps):
        vals = inputs(s, k, len(vin))
        if bad is not None and k == bad[0]:
            vals[bad[1]] = bad[2]
        sl.set_integer(vc, [int(s.adcs_count[k])])
        sl.set_real(vin, vals)
        assert sl.do_step(k * DT, DT) is True, sl.logged[-3:]
        rows.append(sl.get_real(vout))
    return np.array(rows), sl


@pytest.mark.parametrize("name, col, value", [
    ("EstimatorUsquesd", 0, 1e4),  # one 5 ms gyro sample of 1e4 rad/s: NaN forever before the gate
    ("EstimatorUsquesd", 4, 1.0),  # a magnetometer sample of 1 T
    ("EstimatorUsque", 1, -1e4),
    ("EstimatorUsque", 5, 1e-2),
    ("EstimatorPropagation", 2, 1e308),
])
def test_an_absurd_sample_is_rejected_and_the_filter_recovers_by_the_next_update(samples, name, col, value):
    ref, _ = drive(name, samples)
    got, sl = drive(name, samples, bad=(150, col, value))
    assert np.isfinite(got).all()
    assert any("was rejected" in m for m in sl.logged), sl.logged
    np.testing.assert_array_equal(got[:150], ref[:150])
    # the next ADCS update (every 0.5 s = 100 steps) after the sample: from there the attitude equals the
    # run without the sample to far below the filters' own error
    k = int(np.flatnonzero(np.diff(samples.adcs_count[:N]) != 0)[np.flatnonzero(
        np.diff(samples.adcs_count[:N]) != 0) >= 150][0]) + 1
    for j in range(k, N):
        assert error_angle(got[j, :4], ref[j, :4]) < 1e-4, (j, error_angle(got[j, :4], ref[j, :4]))


@pytest.mark.parametrize("name", ["EstimatorUsque", "EstimatorUsquesd", "EstimatorPropagation"])
def test_a_step_that_would_give_a_non_finite_output_is_refused_and_undone(samples, name):
    sl, vin, vout, vc = new_slave(name)
    for k in range(20):
        sl.set_integer(vc, [int(samples.adcs_count[k])])
        sl.set_real(vin, inputs(samples, k, len(vin)))
        assert sl.do_step(k * DT, DT)
    # a state no valid input leads to (values at the largest float): the step is refused and undone
    st = sl.core._st
    st.flat[_absurd_slots(sl)] = np.finfo(float).max
    sl._write_outputs()  # the outputs show the state, as after any step
    before, outs = _carried(sl).copy(), sl.get_real(vout)
    sl.set_real(vin, inputs(samples, 20, len(vin)))
    assert sl.do_step(20 * DT, 1e-3) is False
    assert any("non-finite" in m and "nothing changed" in m for m in sl.logged), sl.logged
    np.testing.assert_array_equal(_carried(sl), before)
    assert sl.get_real(vout) == outs


def _carried(sl):
    """What a step carries to the next: a simple core's whole state, a filter's saved rows (the others are
    work space or constants)."""
    st = sl.core._st
    if st.ndim == 1:
        return st
    from estimator_src.unscented import SAVED_ROWS

    return np.concatenate([st[a:b] for a, b in SAVED_ROWS])


def _absurd_slots(sl):
    """Flat indices in the core's state buffer to fill with the largest float: the filters' x[3] (bias or rate), the
    propagation's q_hat."""
    if hasattr(sl.core, "_v"):
        from estimator_src.unscented import R_X, ST_COLS

        return [R_X * ST_COLS + 3]
    from estimator_src.base import SQ_HAT

    return list(range(SQ_HAT, SQ_HAT + 4))


@pytest.mark.parametrize("name", sorted(MODS))
@pytest.mark.parametrize("q0", [[0.0, 0.0, 0.0, 0.0], [math.nan, 0.0, 0.0, 1.0], [1e300, 0.0, 0.0, 0.0]])
def test_a_bad_q0_is_refused_when_initialisation_ends(samples, name, q0):
    cls = getattr(importlib.import_module(f"estimator_src.fmu.{MODS[name]}"), name)
    sl = cls(instance_name="t")
    sl.logged = []
    sl.log = lambda msg, status=None, category=None, debug=None: sl.logged.append(msg)
    sl.reset = False
    sl._r[sl.v_q0] = q0
    assert sl.exit_initialization_mode() is False
    assert any("parameter q0" in m and "valid: a quaternion of norm in [0.001, 1000]" in m for m in sl.logged)
    assert sl.do_step(0.0, DT) is False
    assert "parameter q0" in sl.logged[-1]


def test_a_non_unit_q0_is_normalised():
    sl2, *_ = new_slave("EstimatorPropagation")
    sl2.reset = False
    sl2._r[sl2.v_q0] = [0.0, 0.0, 0.0, 2.0]
    assert sl2.exit_initialization_mode() is True
    np.testing.assert_array_equal(sl2.core.q_hat, [0.0, 0.0, 0.0, 1.0])


def _params(sl):
    return [v for v in sl.vars.values() if v.causality.name == "parameter"]


@pytest.mark.parametrize("name", sorted(MODS))
def test_every_parameter_is_range_checked_with_its_name_and_range(name):
    sl, *_ = new_slave(name)
    for v in _params(sl):
        kind = type(v).__name__
        if kind == "Boolean":
            continue
        assert "; valid: " in v.description, v.name
        rng_text = v.description.split("; valid: ")[1]
        bad = math.nan if kind == "Real" else 99
        fresh, *_ = new_slave(name)
        fresh.logged.clear()
        base = v.name.split("[")[0]
        if kind == "Real":
            fresh._r[v.value_reference] = bad
        else:
            setattr(fresh, base, bad)
        assert fresh.exit_initialization_mode() is False, v.name
        msg = f"parameter {base} = "
        assert any(msg in m and rng_text in m for m in fresh.logged), (v.name, fresh.logged)
        assert fresh.do_step(0.0, DT) is False


@pytest.mark.parametrize("name", sorted(MODS))
def test_a_step_longer_than_the_longest_is_refused_and_changes_nothing(samples, name):
    ref, _ = drive(name, samples, steps=30)
    sl, vin, vout, vc = new_slave(name)
    for k in range(30):
        sl.set_integer(vc, [int(samples.adcs_count[k])])
        sl.set_real(vin, inputs(samples, k, len(vin)))
        if k == 10:
            before = sl.get_real(vout)
            for h in (0.1000001, 1e308, 3600.0):
                assert sl.do_step(k * DT, h) is False
                assert sl.get_real(vout) == before
            assert "exceeds the longest this FMU takes, 0.1 s" in sl.logged[-1]
        assert sl.do_step(k * DT, DT) is True
        np.testing.assert_array_equal(sl.get_real(vout), ref[k])


def test_the_gates_pass_every_sample_the_plants_sensors_can_give_and_no_more():
    """The estimators' gates sit 10 % beyond what the plant's sensor models can output: a saturated gyro
    word and a saturated magnetometer sample pass them, a sample 20 % beyond either range does not."""
    from estimator_src.base import GATE_MARGIN, GYRO_GATE, MAGN_GATE, in_range
    from plant_src.params import PlantParams
    from plant_src.sensors import gyro_output, magn_sample
    from plant_src.state import pack_params

    pr = pack_params(PlantParams(), np.zeros(3))[0]
    xg = np.zeros((3, 4))
    xg[:, 2] = [1e9, -1e9, 1e9]  # the filter states far beyond the output word
    w = np.empty(3)
    gyro_output(xg, pr["gyro_count_max"], pr["gyro_counts_per_rads"], w)
    b = np.empty(3)
    magn_sample(np.array([1.0, -1.0, 1.0]), np.zeros(3), 0.0, PlantParams().magn_resolution, pr["magn_range"], b)
    assert in_range(w, GYRO_GATE) and in_range(b, MAGN_GATE)
    assert max(abs(w)) * GATE_MARGIN == pytest.approx(GYRO_GATE, rel=1e-4)
    assert max(abs(b)) * GATE_MARGIN == pytest.approx(MAGN_GATE, rel=1e-12)
    assert not in_range(1.2 * w, GYRO_GATE) and not in_range(1.2 * b, MAGN_GATE)
