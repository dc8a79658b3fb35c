"""The master algorithm end to end: determinism, multi-rate, failures, and each FMU alone."""

from __future__ import annotations

import numpy as np
import pytest

from orchestrator import results
from orchestrator.cosim.ssp_loader import SspError, Workspace
from orchestrator.master import CosimError, RunConfig, plan_of, run, run_to_file

pytestmark = pytest.mark.fmu


def _write(rec, out, name="run"):
    out.mkdir(parents=True, exist_ok=True)
    return {"parquet": results.write_rows(out / f"{name}.parquet", rec.columns, rec.rows),
            "json": results.write_json(out / f"{name}.json", {"meta": rec.meta})}


def test_two_runs_with_the_same_seed_write_identical_files(system, tmp_path):
    files = []
    for k in range(2):
        rec = run(RunConfig(system.ssp("dynamic"), stop_time_s=4.0, overrides={"plant": {"seed": 7}}))
        files.append(_write(rec, tmp_path / f"r{k}"))
    for kind in ("parquet", "json"):
        assert files[0][kind].read_bytes() == files[1][kind].read_bytes(), kind
    other = run(RunConfig(system.ssp("dynamic"), stop_time_s=4.0, overrides={"plant": {"seed": 8}}))
    same = results.RunData.load(files[0]["parquet"])
    assert not np.array_equal(other.col("plant.omega_gyro[1]"), same.col("plant.omega_gyro[1]"))


def test_recorded_rows_follow_the_stated_exchange_order(system):
    """Row t holds the plant's outputs at t and each estimator's estimate at t (docs/interface.md)."""
    rec = run(RunConfig(system.ssp("dynamic"), stop_time_s=3.0, components=["plant", "discretization"]))
    t = rec.col("time")
    assert np.allclose(np.diff(t), 0.005) and t[0] == 0.0 and t[-1] == pytest.approx(3.0)
    count = rec.col("plant.adcs_count")
    assert count[0] == 1  # the plant's outputs at initialisation hold t = 0 (docs/interface.md)
    # ADCS updates at t = 0, 1, 2, 3 s: the count steps exactly there
    assert np.array_equal(np.flatnonzero(np.diff(count)) + 1, [200, 400, 600])
    # discretization after its step from t holds the q_adcs it received at t: the estimate at
    # row k is q_adcs at row k-1
    q_adcs = rec.block("plant.q_adcs", 4)
    q_hat = rec.block("discretization.q_hat", 4)
    assert np.array_equal(q_hat[1:], q_adcs[:-1])


def test_plant_at_1ms_with_estimators_at_5ms(system, tmp_path):
    ssp = system.pack(tmp_path / "fast.ssp", "dynamic", plant_period_s=0.001)
    with Workspace() as ws:
        assert plan_of(RunConfig(ssp), ws).comp("plant").period == 1000  # ticks of 1 µs
    rec = run(RunConfig(ssp, stop_time_s=2.0))
    timing = rec.timing["components"]
    assert timing["plant"]["steps"] == 2000
    assert all(timing[e]["steps"] == 400 for e in system.estimators)
    assert rec.nrows == 401
    ref = run(RunConfig(system.ssp("dynamic"), stop_time_s=2.0))
    # the plant's 200 Hz sensor samples and the ADCS updates fall at the same times, so the
    # estimators see the same inputs; the truth differs only by the plant's integration step
    for name in system.estimators:
        q_fast, q_ref = rec.block(f"{name}.q_hat", 4), ref.block(f"{name}.q_hat", 4)
        assert np.isfinite(q_fast).all()
        assert np.max(np.abs(q_fast - q_ref)) < 1e-3, name


def test_periods_that_do_not_divide_are_refused(system):
    with pytest.raises(ValueError, match="not a multiple"):
        run(RunConfig(system.ssp("dynamic"), stop_time_s=1.0, periods_s={"plant": 0.002}))
    with pytest.raises(ValueError, match="whole number"):
        run(RunConfig(system.ssp("dynamic"), stop_time_s=1.0, periods_s={"plant": 1.5e-7}))


def test_parameter_sets_and_overrides_are_applied(system):
    rec = run(RunConfig(system.ssp("dynamic"), scenario="nominal", stop_time_s=0.01,
                        overrides={"plant": {"seed": 3}, "*": {"tuning": 1}}))
    assert rec.meta["parameter_sets"]["plant"] == "nominal"
    assert rec.meta["parameters"]["plant"]["seed"] == 3
    assert rec.meta["parameters"]["plant"]["omega0[1]"] == 0.01
    w0 = rec.block("plant.omega_true", 3)[0]
    assert np.allclose(w0, 0.01, atol=1e-6)
    with pytest.raises(SspError, match="no_such_parameter"):
        run(RunConfig(system.ssp("dynamic"), stop_time_s=0.01, overrides={"plant": {"no_such_parameter": 1}}))


def test_a_failing_plant_stops_the_run_and_what_was_recorded_is_on_disk(system, stub_plant, tmp_path):
    ssp = system.pack(tmp_path / "failing.ssp", "dynamic", fmus={"CubeSatPlant": stub_plant})
    cfg = RunConfig(ssp, stop_time_s=5.0, overrides={"plant": {"fail_at": 1.5, "fail_mode": 1}})
    plan, outcome = run_to_file(cfg, tmp_path / "out" / "failed.parquet")
    err = outcome.error
    msg = str(err)
    assert outcome.status == "failed"
    assert err.component == "plant" and err.call == "fmi2DoStep" and err.time_s == pytest.approx(1.5)
    assert "plant (CubeSatPlant)" in msg and "fmi2DoStep" in msg and "t = 1.500000 s" in msg
    assert "injected failure" in msg  # the FMU's own log message is passed on
    back = results.RunData.load(tmp_path / "out" / "failed.parquet")
    assert back.rows.shape[0] == 301  # rows t = 0 ... 1.5 s were recorded before the step from 1.5 s
    assert back.col("time")[-1] == pytest.approx(1.5)
    assert back.columns == plan.columns


def test_a_bad_input_names_the_estimator_the_variable_and_the_time(system, stub_plant, tmp_path):
    ssp = system.pack(tmp_path / "nan.ssp", "dynamic", fmus={"CubeSatPlant": stub_plant})
    cfg = RunConfig(ssp, stop_time_s=5.0, overrides={"plant": {"fail_at": 0.5, "fail_mode": 2}})
    with pytest.raises(CosimError) as info:
        run(cfg)
    err = info.value
    first_estimator = system.estimators[0]
    assert err.component == first_estimator and err.call == "fmi2DoStep"
    assert err.time_s == pytest.approx(0.5)
    assert "omega_gyro[2]" in str(err) and "not finite" in str(err)


def test_each_fmu_alone_with_fmpy_simulate_fmu(system, tmp_path):
    from fmpy import extract, simulate_fmu

    for model_id, path in sorted(system.fmus.items()):
        # unpacked into folders that outlive the call: pythonfmu FMUs share this interpreter, whose
        # bundled packages must stay importable from where the first FMU put them
        unzipped = extract(str(path), str(tmp_path / model_id))
        res = simulate_fmu(unzipped, stop_time=1.0, step_size=0.005, output_interval=0.005)
        names = res.dtype.names
        assert len(res) == 201, model_id
        for n in names:
            assert np.isfinite(res[n].astype(float)).all(), (model_id, n)
        if "q_hat[4]" in names:  # an estimator fed the FMU's start values holds a unit quaternion
            q = np.column_stack([res[f"q_hat[{i}]"] for i in range(1, 5)])
            assert np.allclose(np.linalg.norm(q, axis=1), 1.0)
        if "q_true[4]" in names:
            q = np.column_stack([res[f"q_true[{i}]"] for i in range(1, 5)])
            assert np.allclose(np.linalg.norm(q, axis=1), 1.0)
            assert res["adcs_count"][-1] == 2  # updates at t = 0 and 1 s


# -- worker processes ----------------------------------------------------------------------------------
def test_worker_processes_record_exactly_what_one_process_records(system):
    kw = {"stop_time_s": 3.0, "overrides": {"plant": {"seed": 5}}}
    one = run(RunConfig(system.ssp("dynamic"), **kw))
    two = run(RunConfig(system.ssp("dynamic"), workers=2, **kw))
    n = len(system.estimators) // 2
    assert two.timing["workers"] == 2
    assert two.timing["partition"][1] == system.estimators[len(system.estimators) - n:]
    assert one.columns == two.columns and one.nrows == two.nrows
    assert np.array_equal(one.rows, two.rows)
    assert two.meta["parameters"] == one.meta["parameters"]
    assert two.meta["unresolved_parameters"] == one.meta["unresolved_parameters"] == []
    assert set(two.timing["components"]) == set(one.timing["components"])
    assert all(two.timing["components"][e]["steps"] == 600 for e in system.estimators)


def test_a_failure_in_a_worker_process_names_the_fmu_the_variable_and_the_time(system, stub_plant, tmp_path):
    ssp = system.pack(tmp_path / "nan_w.ssp", "dynamic", fmus={"CubeSatPlant": stub_plant})
    cfg = RunConfig(ssp, stop_time_s=5.0, overrides={"plant": {"fail_at": 0.5, "fail_mode": 2}},
                    partition=[system.estimators])
    with pytest.raises(CosimError) as info:
        run(cfg)
    err = info.value
    assert err.component == system.estimators[0] and err.call == "fmi2DoStep"
    assert err.time_s == pytest.approx(0.5)
    assert "omega_gyro[2]" in str(err) and "not finite" in str(err)
    rec = err.recording
    assert rec.nrows == 101 and rec.col("time")[-1] == pytest.approx(0.5)  # rows t = 0 ... 0.5 s


def test_a_failing_plant_with_worker_processes_keeps_the_rows_of_every_process(system, stub_plant, tmp_path):
    ssp = system.pack(tmp_path / "failing_w.ssp", "dynamic", fmus={"CubeSatPlant": stub_plant})
    cfg = RunConfig(ssp, stop_time_s=5.0, overrides={"plant": {"fail_at": 1.5, "fail_mode": 1}}, workers=2)
    with pytest.raises(CosimError) as info:
        run(cfg)
    err = info.value
    assert err.component == "plant" and err.time_s == pytest.approx(1.5)
    rec = err.recording
    assert rec.nrows == 301
    last = system.estimators[-1]
    assert np.isfinite(rec.block(f"{last}.q_hat", 4)).all()
    assert np.allclose(np.linalg.norm(rec.block(f"{last}.q_hat", 4), axis=1), 1.0)


def test_a_bad_partition_is_refused(system):
    with pytest.raises(ValueError, match="not sinks"):
        run(RunConfig(system.ssp("dynamic"), stop_time_s=0.1, partition=[["plant"]]))
    with pytest.raises(ValueError, match="at least 1"):
        run(RunConfig(system.ssp("dynamic"), stop_time_s=0.1, workers=0))
