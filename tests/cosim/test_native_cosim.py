"""The native (C) estimator FMUs inside the study system: every output of every instance equals its
Python twin's (to 1e-12: absolute for quaternion components, relative for rates, covariances and the
other diagnostics), in both regimes, for the instances fed with the truth and with the ADCS's
determined attitude, with and without reset, with both tunings; and libcosim runs the native study
archive with our master's results.

The default suite runs 100 s of each regime; the 800 s of the study are ``slow``. The largest
difference per FMU and output is printed (``pytest -s``).
"""

from __future__ import annotations

import numpy as np
import pytest

from orchestrator import native, ssp_gen, study
from orchestrator.master import RunConfig, run

pytestmark = pytest.mark.fmu

TOL = 1e-12


@pytest.fixture(scope="module")
def archives(fmus):
    """The study archives of ``fmus/`` (packed by the build the ``fmus`` fixture ran) and their native
    variants."""
    from orchestrator import ssp_pack
    from orchestrator.build import FMU_DIR

    if "_stub" in fmus:
        pytest.fail("the plant FMU is not built")
    ssp_pack.pack_all(FMU_DIR, echo=lambda *_: None)
    return FMU_DIR


def _run(task, ssp):
    return run(RunConfig(ssp, scenario=task.scenario, stop_time_s=task.stop_time_s, components=task.components,
                         overrides=task.overrides))


def _differences(py, nat) -> dict[str, float]:
    """Largest difference per estimator output column: absolute for quaternion components, else
    relative to the larger magnitude of the two (0 where both are 0)."""
    assert py.columns == nat.columns and py.rows.shape == nat.rows.shape
    out = {}
    for j, col in enumerate(py.columns):
        comp, _, var = col.partition(".")
        if not var or comp == "plant":
            continue
        a, b = py.rows[:, j], nat.rows[:, j]
        d = np.abs(a - b)
        if var.startswith("q_hat"):
            out[col] = float(d.max())
        else:
            scale = np.maximum(np.abs(a), np.abs(b))
            out[col] = float(np.max(np.where(d > 0, d / np.where(scale > 0, scale, 1.0), 0.0)))
    return out


def _check_regime(archives, regime, duration_s):
    (task,) = study.plan(archives, duration_s, regimes=(regime,), consistent_table=True)
    assert native.implementation(task.ssp).startswith("Python")
    nat_ssp = native.native_ssp(task.ssp)
    assert native.implementation(nat_ssp).startswith("native C")
    py, nat = _run(task, task.ssp), _run(task, nat_ssp)
    # the same plant, bit for bit (the estimators never feed it)
    plant = [j for j, c in enumerate(py.columns) if c.startswith("plant.") or c == "time"]
    assert np.array_equal(py.rows[:, plant], nat.rows[:, plant])
    diffs = _differences(py, nat)
    comps = {c.split(".")[0] for c in diffs}
    # every instance of the study system: five estimators fed with the truth and with the
    # determination, the filters without reset and with the consistent tuning
    assert comps == set(ssp_gen.study_component_names()) - {"plant"}, sorted(comps)
    print(f"\n{regime}, {duration_s:g} s: largest native - Python difference per FMU and output")
    for comp in sorted(comps):
        row = {c.split(".", 1)[1]: d for c, d in diffs.items() if c.startswith(comp + ".")}
        print(f"  {comp:24s} " + ", ".join(f"{k} {v:.3g}" for k, v in row.items()))
    worst = max(diffs, key=diffs.get)
    print(f"  largest: {worst} {diffs[worst]:.3g} ({sum(v == 0.0 for v in diffs.values())} of {len(diffs)} "
          "outputs bit for bit equal)")
    assert diffs[worst] <= TOL, f"{worst}: {diffs[worst]:.3g}"
    # a real comparison: the estimates move and differ between instances
    assert np.ptp(py.col("usque.q_hat[1]")) > 1e-3
    assert np.max(np.abs(py.block("usque_noreset.q_hat", 4) - py.block("usque.q_hat", 4))) > 1e-6


@pytest.mark.parametrize("regime", ["dynamic", "nominal"])
def test_native_fmus_equal_their_python_twins_in_the_study_system_100s(archives, regime):
    _check_regime(archives, regime, 100.0)


@pytest.mark.slow
@pytest.mark.parametrize("regime", ["dynamic", "nominal"])
def test_native_fmus_equal_their_python_twins_in_the_study_system_800s(archives, regime):
    _check_regime(archives, regime, 800.0)


def test_libcosim_runs_the_native_study_archive_with_our_masters_results(archives, tmp_path):
    """The native study archive (every estimator instance native, inline parameter sets) in libcosim,
    against our master on the same archive."""
    from test_libcosim import _libcosim_run

    from orchestrator import ssp_pack

    duration_s = 10.0
    ssp = ssp_pack.pack(tmp_path / "study_native.ssp", "dynamic", fmu_paths=native.native_fmu_paths(), study=True,
                        stop_time_s=duration_s)
    assert native.implementation(ssp).startswith("native C")
    ours = run(RunConfig(ssp))
    comps = sorted({c.split(".")[0] for c in ours.columns if "." in c and not c.startswith("plant.")})
    assert set(comps) == set(ssp_gen.study_component_names()) - {"plant"}
    names = {c: [v.split(".", 1)[1] for v in ours.columns if v.startswith(c + ".")] for c in comps}
    names["plant"] = [f"q_true[{i}]" for i in range(1, 5)]
    theirs = _libcosim_run(ssp, tmp_path / "unpacked", names, duration_s)
    worst = {}
    for comp, cols in names.items():
        mine = np.column_stack([ours.col(f"{comp}.{c}") for c in cols])[1:]
        assert mine.shape == theirs[comp].shape
        d = np.abs(mine - theirs[comp]).max(axis=0)
        worst[comp] = (cols[int(d.argmax())], float(d.max()))
    comp = max(worst, key=lambda k: worst[k][1])
    print(f"\nlibcosim vs our master, native study archive, {duration_s:g} s: largest difference "
          f"{worst[comp][1]:.3g} ({comp}.{worst[comp][0]})")
    # the tolerance of the Python FMUs' libcosim test (tests/cosim/test_libcosim.py)
    assert worst[comp][1] <= 1e-9
    assert np.ptp(ours.col("usque.q_hat[1]")) > 1e-4


def test_lctsim_study_native_runs_the_native_archives_and_says_so(archives, tmp_path):
    """``lctsim study --native``: its runs read the native archives, and the report names the
    implementation that ran (the Python archives' name is checked in the equality tests above)."""
    from orchestrator.cli import main
    from orchestrator.results import RunData

    out = tmp_path / "native"
    args = ["study", "--native", "--no-build", "--duration", "4", "--window", "1", "--no-determined", "--out", str(out)]
    assert main(args) == 0
    assert "**estimator implementation**: native C FMUs" in (out / "report.md").read_text()
    for view in ("dynamic", "nominal", "convergence_dynamic"):
        data = RunData.load(out / "runs" / f"{view}.json")
        assert data.summary["task"]["ssp"].endswith("_native.ssp")
        assert np.isfinite(data.rows).all()
