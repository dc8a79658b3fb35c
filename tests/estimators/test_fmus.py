"""The estimator FMUs in isolation: the foundation's five checks, and the FMU equals its core.

Each FMU is loaded in fmpy's ``FMU2Slave``, fed synthetic truth's sensor samples, and compared
step by step with its core run in this process; with ``reset=false`` it must follow the core
without any reset (and so differ from the resetting run after the first update).
"""

import numpy as np
import pytest

from estimator_src.extrapolation import Extrapolation
from estimator_src.propagation import Propagation
from estimator_src.synthetic import piecewise_rate_truth, sensors

OURS = {
    "EstimatorExtrapolation": lambda reset, q0: Extrapolation(reset=reset, q0=q0),
    "EstimatorPropagation": lambda reset, q0: Propagation(reset=reset, q0=q0),
}
try:
    from estimator_src.usque import Usque

    OURS["EstimatorUsque"] = lambda reset, q0: Usque(reset=reset, q0=q0)
except ImportError:  # pragma: no cover - while the filter is not written yet
    pass
try:
    from estimator_src.usquesd import Usquesd

    OURS["EstimatorUsquesd"] = lambda reset, q0: Usquesd(reset=reset, q0=q0)
except ImportError:  # pragma: no cover
    pass

N_STEPS = 1000
DT = 0.005


@pytest.fixture(scope="module")
def inputs():
    t = np.arange(N_STEPS + 1) * DT
    w = np.stack([0.1 * np.sin(0.7 * t), 0.05 + 0.02 * t, -0.08 * np.cos(0.3 * t)], axis=1)
    truth = piecewise_rate_truth(N_STEPS * DT, DT, w, q0=[0.1, -0.2, 0.3, 0.927])
    return truth, sensors(truth, np.random.default_rng(3), sigma_gyro=2.5e-3, sigma_magn=2e-8)


def run_fmu(path, truth, s, start=None, n=N_STEPS):
    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave

    md = read_model_description(str(path))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    unzip = extract(str(path))
    fmu = FMU2Slave(guid=md.guid, unzipDirectory=unzip, modelIdentifier=md.coSimulation.modelIdentifier,
                    instanceName="t")
    fmu.instantiate()
    fmu.setupExperiment(startTime=0.0)
    fmu.enterInitializationMode()
    for name, value in (start or {}).items():
        if isinstance(value, bool):
            fmu.setBoolean([vr[name]], [value])
        elif isinstance(value, int):
            fmu.setInteger([vr[name]], [value])
        elif isinstance(value, float):
            fmu.setReal([vr[name]], [value])
        else:
            fmu.setReal([vr[f"{name}[{i + 1}]"] for i in range(len(value))], list(map(float, value)))
    fmu.exitInitializationMode()
    names_in = [f"omega_gyro[{i}]" for i in (1, 2, 3)] + [f"b_magn[{i}]" for i in (1, 2, 3)] + \
        [f"b_ref[{i}]" for i in (1, 2, 3)] + [f"q_adcs[{i}]" for i in (1, 2, 3, 4)] + \
        [f"omega_adcs[{i}]" for i in (1, 2, 3)]
    has_torque = "torque[1]" in vr
    if has_torque:
        names_in += [f"torque[{i}]" for i in (1, 2, 3)]
    vin = [vr[x] for x in names_in]
    outs = [v.name for v in md.modelVariables if v.causality == "output" and v.type == "Real"]
    vout = [vr[x] for x in outs]
    q_idx = [outs.index(f"q_hat[{i}]") for i in (1, 2, 3, 4)]
    rows = []
    for k in range(n):
        vals = np.concatenate([s.omega_gyro_L[k], s.b_magn_L[k], s.b_ref_N[k], s.q_adcs[k], s.omega_adcs[k]]
                              + ([s.torque_B[k]] if has_torque else []))
        fmu.setReal(vin, vals.tolist())
        fmu.setInteger([vr["adcs_count"]], [int(s.adcs_count[k])])
        status = fmu.doStep(currentCommunicationPoint=k * DT, communicationStepSize=DT)
        assert status is None or status == 0
        rows.append(fmu.getReal(vout))
    fmu.terminate()
    fmu.freeInstance()
    rows = np.array(rows)
    return rows, rows[:, q_idx], outs


def run_core_q(core, s, n=N_STEPS):
    out = np.empty((n, 4))
    for k in range(n):
        core.step(DT, s.omega_gyro_L[k], s.b_magn_L[k], s.b_ref_N[k], s.q_adcs[k], s.omega_adcs[k],
                  s.adcs_count[k], s.torque_B[k])
        out[k] = core.q_hat
    return out


@pytest.mark.fmu
@pytest.mark.parametrize("model_id", sorted(OURS))
def test_fmu_passes_the_isolation_checks(built_fmus, model_id):
    from orchestrator.fmu_check import check_isolated

    report = check_isolated(built_fmus[model_id])
    print(report.format())
    assert report.passed, report.format()


@pytest.mark.fmu
@pytest.mark.parametrize("model_id", sorted(OURS))
@pytest.mark.parametrize("reset", [True, False])
def test_fmu_equals_core_and_reset_false_never_resets(built_fmus, model_id, inputs, reset):
    truth, s = inputs
    q0 = np.array([0.0, 0.0, 0.0, 1.0]) if reset else truth.q[0]
    rows, q_fmu, _ = run_fmu(built_fmus[model_id], truth, s, start={"reset": reset, "q0": q0})
    assert np.isfinite(rows).all()
    assert np.allclose(np.linalg.norm(q_fmu, axis=1), 1.0, atol=1e-12)
    q_core = run_core_q(OURS[model_id](reset, q0), s)
    np.testing.assert_allclose(q_fmu, q_core, atol=1e-12)
    if not reset:
        # a resetting core jumps to q_adcs at the updates (t = 1, 2, 3, 4 s); this run must not
        q_reset = run_core_q(OURS[model_id](True, q0), s)
        assert np.abs(q_fmu - q_reset).max() > 1e-6


@pytest.mark.fmu
@pytest.mark.parametrize("model_id, params", [
    ("EstimatorUsque", {"tuning": 0, "regime": 1, "sigma_magn": 5e-8, "sigma_v": 1e-4, "sigma_reset_att": 1e-4}),
    ("EstimatorUsquesd", {"tuning": 0, "regime": 1, "sigma_gyro": 1e-3, "sigma_Q_omega": 1e-5,
                          "reset_rate": True, "hold_rate": True}),
])
def test_fmu_parameters_reach_the_core(built_fmus, inputs, model_id, params):
    """Presets and overrides set on the FMU give the same trajectory as the core built with them
    (and a different one from the defaults)."""
    if model_id not in OURS:
        pytest.skip("filter not built")
    truth, s = inputs
    _, q_fmu, _ = run_fmu(built_fmus[model_id], truth, s, start=params)
    core = (Usque if model_id == "EstimatorUsque" else Usquesd)(**params)
    q_core = run_core_q(core, s)
    np.testing.assert_allclose(q_fmu, q_core, atol=1e-12)
    q_default = run_core_q(OURS[model_id](True, np.array([0.0, 0.0, 0.0, 1.0])), s)
    assert np.abs(q_fmu - q_default).max() > 1e-9


@pytest.mark.fmu
def test_fmu_diagnostics_match_the_core(built_fmus, inputs):
    truth, s = inputs
    rows, _, outs = run_fmu(built_fmus["EstimatorUsque"], truth, s)
    core = Usque()
    run_core_q(core, s)
    last = dict(zip(outs, rows[-1]))
    # the diagnostics from the core's state: the bias estimate, sqrt of the traces of the covariance blocks
    np.testing.assert_allclose([last[f"bias_hat[{i}]"] for i in (1, 2, 3)], core.x[3:], atol=1e-15)
    assert last["sigma_att"] == pytest.approx(np.sqrt(np.trace(core.P[:3, :3])), rel=1e-12)
    assert last["sigma_bias"] == pytest.approx(np.sqrt(np.trace(core.P[3:, 3:])), rel=1e-12)
    assert last["dp_norm"] == pytest.approx(core.dp_norm, rel=1e-9, abs=1e-18)
    rows, _, outs = run_fmu(built_fmus["EstimatorUsquesd"], truth, s)
    core = Usquesd()
    run_core_q(core, s)
    last = dict(zip(outs, rows[-1]))
    assert last["sigma_att"] == pytest.approx(np.sqrt(np.trace(core.P[:3, :3])), rel=1e-12)
    assert last["sigma_omega"] == pytest.approx(np.sqrt(np.trace(core.P[3:, 3:])), rel=1e-12)
    np.testing.assert_allclose([last[f"omega_hat[{i}]"] for i in (1, 2, 3)], core.omega_hat, atol=1e-15)
