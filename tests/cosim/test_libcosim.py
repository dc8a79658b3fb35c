"""Another tool, same result: the same ``.ssp`` in libcosim (Open Simulation Platform, libcosimpy).

libcosim reads the components' ``osp:StepSizeHint`` annotations and the default experiment's
``osp:FixedStepAlgorithm`` base step, applies the first parameter binding of each component,
and steps multi-rate; its order at a communication point (outputs of the simulators that
finished their step transferred, then every due simulator stepped) is the orchestrator's.
Both runs must give the same estimator outputs at every 5 ms point to 1e-9.
"""

from __future__ import annotations

import zipfile

import libcosimpy  # noqa: E402,F401  (a declared dev dependency: missing means a broken set-up, not a skip)
import numpy as np
import pytest

from orchestrator.master import RunConfig, run

pytestmark = pytest.mark.fmu

DURATION_S = 20.0


def _libcosim_run(ssp, workdir, names_by_component, duration_s, est_period_s=0.005):
    from libcosimpy._internal import get_last_error_message
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    from libcosimpy.CosimObserver import CosimObserver

    log_output_level(CosimLogLevel.ERROR)
    with zipfile.ZipFile(ssp) as zf:
        zf.extractall(workdir)
    try:
        ex = CosimExecution.from_ssp_file(str(workdir))
    except AssertionError:
        pytest.fail(f"libcosim could not load the SSP: {get_last_error_message()}")
    obs = CosimObserver.create_last_value()
    ex.add_observer(obs)
    refs = {}
    for comp, names in names_by_component.items():
        idx = ex.slave_index_from_instance_name(comp)
        by_name = {v.name.decode() if isinstance(v.name, bytes) else v.name: v.reference
                   for v in ex.slave_variables(idx)}
        refs[comp] = (idx, [by_name[n] for n in names])
    n = round(duration_s / est_period_s)
    out = {comp: np.zeros((n, len(names))) for comp, names in names_by_component.items()}
    step_ns = round(est_period_s * 1e9)
    for k in range(n):
        if not ex.simulate_until((k + 1) * step_ns):
            pytest.fail(f"libcosim failed at step {k}: {get_last_error_message()}")
        for comp, (idx, vrs) in refs.items():
            out[comp][k] = obs.last_real_values(idx, vrs)
    return out


@pytest.mark.parametrize("plant_period_s", [0.005, 0.001], ids=["single-rate", "plant-1ms"])
def test_libcosim_gives_the_orchestrators_estimator_outputs(system, tmp_path, plant_period_s):
    ssp = system.pack(tmp_path / "sys.ssp", "dynamic", plant_period_s=plant_period_s, stop_time_s=DURATION_S)
    ours = run(RunConfig(ssp))
    assert ours.meta["stop_time_s"] == DURATION_S
    names = {e: [c.split(".", 1)[1] for c in ours.columns if c.startswith(e + ".")] for e in system.estimators}
    names["plant"] = [f"q_true[{i}]" for i in range(1, 5)]
    theirs = _libcosim_run(ssp, tmp_path / "unpacked", names, DURATION_S)
    for comp, cols in names.items():
        mine = np.column_stack([ours.col(f"{comp}.{c}") for c in cols])[1:]  # rows at 5 ms ... 20 s
        assert mine.shape == theirs[comp].shape
        diff = np.max(np.abs(mine - theirs[comp]))
        assert diff <= 1e-9, f"{comp}: max difference {diff:.3g}"
    # a real check: the outputs move
    assert np.ptp(ours.col("plant.q_true[1]")) > 1e-3


def test_libcosim_runs_the_study_system_with_its_inline_parameter_sets(full_system, tmp_path):
    """The study system (16 components, inline parameter sets per component, the _determined
    instances fed from q_det): libcosim applies each component's first set as the orchestrator does."""
    from orchestrator import ssp_pack

    duration_s = 5.0
    ssp = ssp_pack.pack(tmp_path / "study.ssp", "nominal", fmu_paths=full_system.fmus, study=True,
                        stop_time_s=duration_s)
    ours = run(RunConfig(ssp))
    assert ours.meta["parameter_sets"]["usque_noreset"] == "nominal"
    assert ours.meta["parameters"]["usque_noreset"]["reset"] is False
    assert ours.meta["parameters"]["usquesd_consistent"]["tuning"] == 1
    assert ours.meta["parameters"]["usque_determined"]["sigma_reset_att"] == pytest.approx(np.radians(0.1))
    comps = ["usque", "usque_determined", "usque_noreset", "usquesd_consistent", "propagation_determined"]
    names = {c: [f"q_hat[{i}]" for i in range(1, 5)] for c in comps}
    names["usque_noreset"].append("dp_norm")
    names["plant"] = [f"q_true[{i}]" for i in range(1, 5)] + [f"q_det[{i}]" for i in range(1, 5)]
    theirs = _libcosim_run(ssp, tmp_path / "unpacked", names, duration_s)
    for comp, cols in names.items():
        mine = np.column_stack([ours.col(f"{comp}.{c}") for c in cols])[1:]
        diff = np.max(np.abs(mine - theirs[comp]))
        assert diff <= 1e-9, f"{comp}: max difference {diff:.3g}"
    # the instances differ from each other: their parameters and inputs reached them
    for c in comps[1:]:
        assert np.max(np.abs(ours.block(f"{c}.q_hat", 4) - ours.block("usque.q_hat", 4))) > 1e-7, c
