"""The estimator FMUs' compiled do_step (lct_common.estimator_fmu.EstimatorSlave fast path) against the
Python path it replaces, with the slave classes instantiated in this process (as pythonfmu does).

The expected values are the Python path's: the core stepped through its ``step`` method and the
outputs copied by ``_write_outputs`` (``VectorSlave.do_step``). Both paths run the core's one compiled
step, so this tests the adapter's compiled FMU step (layout, input check, output writes, undo), not the
filter arithmetic: that is held by the recording (``test_recording.py``) and the filters' own tests.
"""

import importlib
import math

import numpy as np
import pytest

from estimator_src.unscented import R_L, R_X, filter_save

DT = 0.005
N = 600
"""Step and number of steps of the ``samples`` fixture (conftest.py)."""
MODS = {"EstimatorDiscretization": "estimator_discretization_fmu", "EstimatorPropagation": "estimator_propagation_fmu",
        "EstimatorExtrapolation": "estimator_extrapolation_fmu",
        "EstimatorUsque": "estimator_usque_fmu", "EstimatorUsquesd": "estimator_usquesd_fmu"}


def new_slave(name, **params):
    cls = getattr(importlib.import_module(f"estimator_src.fmu.{MODS[name]}"), name)
    sl = cls(instance_name="t")
    sl.logged = []
    sl.log = lambda msg, status=None, category=None, debug=None: sl.logged.append(msg)
    vr = {v.name: v.value_reference for v in sl.vars.values()}
    sl.enter_initialization_mode()
    for k, v in params.items():
        setattr(sl, k, v)
    sl.exit_initialization_mode()
    names = [f"{b}[{i}]" for b, m in (("omega_gyro", 3), ("b_magn", 3), ("b_ref", 3), ("q_adcs", 4),
                                      ("omega_adcs", 3), ("torque", 3)) for i in range(1, m + 1)]
    vin = [vr[x] for x in names if x in vr]
    vout = [v.value_reference for v in sl.vars.values() if v.causality.name == "output" and type(v).__name__ == "Real"]
    return sl, vin, vout, [vr["adcs_count"]]


def inputs(s, k, n_in):
    row = np.concatenate([s.omega_gyro_L[k], s.b_magn_L[k], s.b_ref_N[k], s.q_adcs[k], s.omega_adcs[k],
                          s.torque_B[k]])
    return row[:n_in].tolist()


def run(name, s, python_path, params, bad=None):
    sl, vin, vout, vc = new_slave(name, **params)
    if python_path:
        sl._fast = None
    rows = [sl.get_real(vout)]
    for k in range(N):
        vals = inputs(s, k, len(vin))
        sl.set_integer(vc, [int(s.adcs_count[k])])
        if bad is not None and k == bad[0]:
            wrong = list(vals)
            wrong[bad[1]] = bad[2]
            sl.set_real(vin, wrong)
            assert sl.do_step(k * DT, DT) is False
            rows.append(sl.get_real(vout))
        sl.set_real(vin, vals)
        assert sl.do_step(k * DT, DT) is True
        rows.append(sl.get_real(vout))
    return np.array(rows), sl


@pytest.mark.parametrize("name", sorted(MODS))
@pytest.mark.parametrize("params", [{}, {"reset": False}])
def test_compiled_do_step_equals_the_python_path(samples, name, params):
    fast, sl = run(name, samples, False, params)
    assert sl._fast is not None  # the compiled path was taken
    slow, sl2 = run(name, samples, True, params)
    assert sl2._fast is None
    np.testing.assert_array_equal(fast, slow)
    assert np.isfinite(fast).all()


@pytest.mark.parametrize("name", sorted(MODS))
@pytest.mark.parametrize("what, col, value", [("omega_gyro[2]", 1, math.nan), ("b_ref[3]", 8, math.inf),
                                              ("q_adcs", 9, 0.5)])
def test_refused_step_names_the_variable_and_changes_nothing(samples, name, what, col, value):
    """A bad input refuses the step (False = fmi2Discard) with the variable named in the log; the
    outputs and the state stay as they were: the run then continues exactly as one without it."""
    ref, _ = run(name, samples, False, {})
    got, sl = run(name, samples, False, {}, bad=(200, col, value))
    assert any(what in m for m in sl.logged), sl.logged
    np.testing.assert_array_equal(got[201], got[200])  # the refused step left the outputs
    np.testing.assert_array_equal(np.delete(got, 201, axis=0), ref)
    assert sl._fast is not None  # and the instance is not in an error state


def test_bad_step_sizes_repairs_and_exceptions_leave_no_error_state(samples):
    sl, vin, vout, vc = new_slave("EstimatorUsque")
    sl.set_real(vin, inputs(samples, 0, len(vin)))
    assert sl.do_step(0.0, 0.0) is False
    assert sl.do_step(0.0, math.nan) is False
    assert any("step size" in m for m in sl.logged)
    assert sl.do_step(0.0, DT) is True
    # a covariance that is not positive definite is repaired in the compiled step and logged (status 1)
    sl.core.P[:] = math.nan
    assert sl.do_step(DT, DT) is True
    assert sl.core.n_repairs == 1 and np.isfinite(sl.get_real(vout)).all()

    # an exception inside the compiled step is logged, never raised, and refuses that step only: the
    # state is put back from the kernel's backup and the next step goes on as if it had not been tried
    kernel = sl._fast[0]
    before = (sl.core._st.copy(), sl.get_real(vout))

    def broken(r, state, *args):
        st, bk = state[:state.shape[0] // 2], state[state.shape[0] // 2:]  # the halves fmu_split gives the step
        filter_save(st, bk)  # the backup, as the compiled step makes it
        st[R_X:R_L] = math.nan  # a half-made step
        raise ValueError("covariance not positive definite after repair")

    sl._fast = (broken, *sl._fast[1:])
    assert sl.do_step(2 * DT, DT) is False
    assert not sl._failed and any("ValueError in step" in m for m in sl.logged)
    np.testing.assert_array_equal(sl.core._st, before[0])
    assert sl.get_real(vout) == before[1]
    sl._fast = (kernel, *sl._fast[1:])
    assert sl.do_step(2 * DT, DT) is True


def test_set_and_get_real_batched_and_scattered():
    sl, vin, vout, vc = new_slave("EstimatorUsquesd")
    vals = [0.1 * (i + 1) for i in range(len(vin))]
    sl.set_real(vin, vals)
    assert sl.get_real(vin) == vals
    # the inputs skip adcs_count's reference (an Integer between omega_adcs and torque): written in
    # one pass over the gap, which leaves the Integer alone
    assert vin[16] - vin[15] == 2 and sl._selection(vin)[3] is not None
    sl.set_integer(vc, [3])
    sl.set_real(vin, vals)
    assert sl.adcs_count == 3 and sl.get_real(vin) == vals
    # scattered references with Real variables in the gaps: those are left alone; ints accepted
    sel = vin[::3]
    sl.set_real(sel, [7] * len(sel))
    assert sl.get_real(sel) == [7.0] * len(sel)
    assert sl.get_real(vin) == [7.0 if i % 3 == 0 else v for i, v in enumerate(vals)]
    outs = sl.get_real(vout)  # the outputs skip the parameters declared between them
    assert outs == [float(sl._r[v]) for v in vout]
    # a wrong number of values raises as numpy does (pythonfmu reports it), the values are unchanged
    before = sl.get_real(vin)
    with pytest.raises(ValueError):
        sl.set_real(vin, vals[:-1])
    assert sl.get_real(vin) == before
    with pytest.raises(TypeError):
        sl.set_real([vc[0]], [1.0])  # an Integer's reference
    sl.set_integer(vc, [5])
    assert sl.adcs_count == 5
