"""The plant against hostile parameters and step sizes: every parameter range-checked with its name and
range; steps of any size; a refused step leaves the plant exactly as it was."""

import math
import tracemalloc
from dataclasses import fields

import numpy as np
import pytest

from plant_src.fmu.cubesat_plant_fmu import CubeSatPlant as PlantSlave
from plant_src.params import PlantParams
from plant_src.plant import CubeSatPlant
from plant_src.state import WORK_FIELDS

H = 0.005


def real_elements():
    """(field, element index or None) of every Real parameter value of the plant."""
    out = []
    for f in fields(PlantParams):
        if f.metadata["kind"] != "real":
            continue
        default = getattr(PlantParams(), f.name)
        out += [(f.name, i) for i in range(len(default))] if isinstance(default, list) else [(f.name, None)]
    return out


def with_value(name, i, value):
    p = PlantParams()
    if i is None:
        setattr(p, name, value)
    else:
        getattr(p, name)[i] = value
    return p


def test_every_real_parameter_refuses_nan_and_inf_naming_itself_and_its_range():
    elements = real_elements()
    assert len(elements) == 64
    for name, i in elements:
        for bad in (math.nan, math.inf, -1e308):
            problems = with_value(name, i, bad).problems()
            rule = PlantParams.meta()[name]["valid"]
            assert any(p.startswith(f"parameter {name} = ") and p.endswith(f"valid: {rule}") for p in problems), \
                (name, i, bad, problems)


@pytest.mark.parametrize("name, value", [
    ("epoch_jd", 1e9), ("epoch_jd", -1.0), ("igrf_dt", 1e-3), ("lct_period", -0.005), ("adcs_period", 0.0),
    ("control_mode", 3), ("adcs_knowledge", -1), ("gain_form", 2), ("seed", -5), ("n_substeps", 0),
    ("mass", 0.0), ("size_z", -0.3), ("magn_resolution", 0.0), ("gyro_bits", 64), ("altitude", -7e6),
])
def test_a_bad_value_is_named_with_its_range(name, value):
    p = with_value(name, None, value)
    (msg,) = p.problems()
    assert msg.startswith(f"parameter {name} = ") and "; valid: " in msg
    with pytest.raises(ValueError, match=f"parameter {name} = "):
        CubeSatPlant(p)


def test_the_defaults_and_the_ends_of_every_range_are_accepted():
    assert PlantParams().problems() == []
    for name, i in real_elements():
        rule = PlantParams.meta()[name]["valid"]
        for end in (getattr(rule, "lo", None), getattr(rule, "hi", None)):
            if end is None or not math.isfinite(end) or getattr(rule, "lo_open", False) and end == rule.lo:
                continue
            if name == "q0":
                continue
            p = with_value(name, i, end)
            # (a period at an end of its range may still break a constraint between periods)
            assert [m for m in p.problems() if m.endswith(f"valid: {rule}")] == [], (name, end)


def new_plant(**params):
    sl = PlantSlave(instance_name="p")
    sl.logged = []
    sl.log = lambda msg, status=None, category=None, debug=None: sl.logged.append(msg)
    for k, v in params.items():
        setattr(sl, k, v)
    assert sl.exit_initialization_mode() is True
    return sl


def outputs(sl):
    return sl._r[sl._out].tolist() + [sl.adcs_count]


def test_refused_steps_leave_the_plant_as_it_was_and_the_run_goes_on_unchanged():
    ref = new_plant()
    ref_rows = []
    for _ in range(30):
        assert ref.do_step(0.0, H)
        ref_rows.append(outputs(ref))
    sl = new_plant()
    for k in range(30):
        if k in (3, 17):
            before = outputs(sl)
            for h in (0.0, -H, math.nan, math.inf, 3600.5, 1e308, 1e6):
                assert sl.do_step(k * H, h) is False, h
                assert outputs(sl) == before
        assert sl.do_step(k * H, H) is True
        assert outputs(sl) == ref_rows[k]
    assert any("outside (0, 3600] s" in m or "exceeds the longest" in m for m in sl.logged), sl.logged


def test_a_step_before_initialisation_is_refused_without_harm():
    sl = PlantSlave(instance_name="p")
    sl.logged = []
    sl.log = lambda msg, status=None, category=None, debug=None: sl.logged.append(msg)
    assert sl.do_step(0.0, H) is False
    assert "before initialisation ended" in sl.logged[-1]
    assert sl.exit_initialization_mode() is True
    ref = new_plant()
    assert sl.do_step(0.0, H) and ref.do_step(0.0, H)
    assert outputs(sl) == outputs(ref)


def test_steps_that_are_not_whole_microseconds_end_on_the_nearest_tick_without_drift():
    sl = new_plant()
    for h in (1e-12, 0.3e-6):
        assert sl.do_step(0.0, h) is True  # shorter than half a tick: the clock stays
    assert sl.core.tick == 0
    for _ in range(300):
        assert sl.do_step(0.0, 1.0 / 300.0) is True
    assert sl.core.tick == 1_000_000  # 300 steps of 1/300 s: exactly one second, the rounding carried
    ref = new_plant()
    assert ref.do_step(0.0, 1.0) is True
    # the same state as one step of 1 s, but for the RK4 steps cut at the odd communication points
    np.testing.assert_allclose(sl.core.x, ref.core.x, rtol=0.0, atol=1e-10)
    assert np.isfinite(sl._r[sl._out]).all()


def test_a_long_step_is_made_in_bounded_memory_and_equals_short_ones():
    long, short = CubeSatPlant(), CubeSatPlant()
    tracemalloc.start()
    long.advance(120.0)
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    for _ in range(24):
        short.advance(5.0)
    np.testing.assert_array_equal(long.out, short.out)
    assert peak < 8e6, peak  # 120 s in 10 s pieces (the random blocks of one piece, about 0.1 MB)


def test_a_step_that_would_give_a_non_finite_output_is_refused_and_undone():
    sl = new_plant()
    assert sl.do_step(0.0, H)
    core = sl.core
    core.x[4] = np.finfo(float).max  # a rate no valid parameter leads to
    # every field of the state a step carries to the next (integrated state, sensors, ADCS, environment
    # cache, counters); not the work space, which a step writes before it reads it
    carried = [n for n in core.st.dtype.names if n not in WORK_FIELDS]
    st, before = core.st[0].copy(), outputs(sl)
    assert sl.do_step(H, H) is False
    assert "non-finite" in sl.logged[-1] and "as it was before the step" in sl.logged[-1]
    assert all(np.asarray(core.st[0][n]).tobytes() == np.asarray(st[n]).tobytes() for n in carried)
    assert outputs(sl) == before


def test_no_bad_value_fails_later_or_unnamed():
    """Hundreds of hostile values, one parameter at a time: each is either refused with a message naming
    that parameter and its range, or accepted, and then the plant builds and steps a second with finite
    outputs (no later LinAlgError, math domain error or date error naming no parameter)."""
    cases = [(name, i, v) for name, i in real_elements() for v in (math.nan, -math.inf, -1.0, 0.0, 1e308)]
    cases += [(f.name, None, v) for f in fields(PlantParams) if f.metadata["kind"] == "int"
              for v in (-1, 3, 99, 2**40)]
    assert len(cases) >= 300
    named = accepted = 0
    for name, i, value in cases:
        p = with_value(name, i, value)
        problems = p.problems()
        if problems:
            assert any(m.startswith(f"parameter {name} = ") and "; valid: " in m for m in problems), (name, problems)
            named += 1
            continue
        plant = CubeSatPlant(p)  # must not raise: the value was valid
        plant.advance(1.0)
        assert np.isfinite(plant.out).all(), (name, i, value)
        accepted += 1
    print(f"{len(cases)} hostile values: {named} refused naming the parameter, {accepted} valid and run")
