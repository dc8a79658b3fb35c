"""The study in one run per regime gives the numbers of the eight separate runs, bit for bit.

The plant's random numbers and control do not depend on ``adcs_knowledge`` and the FMUs are
deterministic and independent, so each view of a study-system run must equal the separate run
of the standard system it stands for: every metric of its summary, the parameters each
estimator got and every recorded column (the plant's ``q_adcs`` of a ``_determined`` view is
what its estimators received, the ADCS's ``q_det``).
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from orchestrator import ssp_gen, ssp_pack, study
from orchestrator.results import RunData

pytestmark = pytest.mark.fmu

DURATION_S = 6.0
WINDOW_S = 1.0


@pytest.fixture(scope="module")
def ssp_dir(full_system, tmp_path_factory):
    d = tmp_path_factory.mktemp("fold_ssp")
    for sc in ssp_gen.SCENARIO_ORDER:
        ssp_pack.pack(d / f"{sc}.ssp", sc, fmu_paths=full_system.fmus)
    for regime in ssp_gen.STUDY_REGIMES:
        ssp_pack.pack(d / f"study_{regime}.ssp", regime, fmu_paths=full_system.fmus, study=True)
    return d


def _compare(separate_dir, folded_dir, names):
    for n in names:
        js = json.loads((separate_dir / "runs" / f"{n}.json").read_text())
        jf = json.loads((folded_dir / "runs" / f"{n}.json").read_text())
        assert jf["view"]["name"] == n and "view" not in js
        keys = set(js) - {"task", "meta", "data"}
        assert keys == set(jf) - {"task", "meta", "view", "data"}, n
        for k in keys:
            assert js[k] == jf[k], (n, k)
        ps, pf = js["meta"]["parameters"], jf["meta"]["parameters"]
        if jf["view"]["feeds"]:
            # the separate run's plant sent its determination on q_adcs; the study run's sends the
            # truth there and its determination on q_det, to the _determined instances
            assert (ps["plant"]["adcs_knowledge"], pf["plant"]["adcs_knowledge"]) == (1, 0)
            pf = {**pf, "plant": {**pf["plant"], "adcs_knowledge": 1}}
        assert ps == pf, n
        ds, df = RunData.load(separate_dir / "runs" / f"{n}.json"), RunData.load(folded_dir / "runs" / f"{n}.json")
        assert sorted(ds.columns) == sorted(df.columns), n
        for c in ds.columns:
            assert np.array_equal(ds.col(c), df.col(c)), (n, c)


@pytest.mark.parametrize("options", [{}, {"estimators": ["propagation", "usque"], "tuning": "consistent",
                                          "knowledge": "determined", "regimes": ("nominal",)},
                                     {"parts": 2, "regimes": ("dynamic",)}],
                         ids=["default", "usque-consistent-determined", "two-parts"])
def test_folded_study_equals_the_separate_runs(ssp_dir, tmp_path, options):
    kw = {"duration_s": DURATION_S, **options}
    separate = study.plan(ssp_dir, separate=True, **kw)
    folded = study.plan(ssp_dir, **kw)
    assert len(folded) == len(kw.get("regimes", ("dynamic", "nominal"))) * kw.get("parts", 1)
    if kw.get("parts", 1) > 1:
        # each instance runs once; views that share instances (the consistent view reuses the main
        # view's discretization and propagation) stay in one run
        comps = [c for t in folded for c in t.components if c != "plant"]
        assert len(comps) == len(set(comps))
        (main,) = [t for t in folded if any(v["name"] == "dynamic" for v in t.views)]
        assert "dynamic_consistent" in [v["name"] for v in main.views]
    names = sorted(t.name for t in separate)
    assert sorted(v.name for t in folded for v in t.result_views()) == names
    rs = study.run_study(separate, tmp_path / "separate", WINDOW_S, show_progress=False)
    rf = study.run_study(folded, tmp_path / "folded", WINDOW_S, show_progress=False)
    assert sorted(rs) == sorted(rf) == names
    assert all(r["status"] == "ok" for r in (*rs.values(), *rf.values()))
    _compare(tmp_path / "separate", tmp_path / "folded", names)
    # the wall time per step of each estimator is measured per component inside the run
    for r in rf.values():
        w = r["timing"]["wall_per_step_us"]
        assert set(w) == set(r["view"]["components"].values()) and all(x["do_step_us"] > 0 for x in w.values())


def test_plan_runs_only_the_instances_the_results_need(ssp_dir):
    (t,) = study.plan(ssp_dir, estimators=["usque"], regimes=("dynamic",))
    assert t.components == ["plant", "usque", "usque_determined", "usque_noreset", "usque_consistent"]
    assert {v.name: v.components for v in t.result_views()} == {
        "dynamic": {"usque": "usque"}, "dynamic_determined": {"usque_determined": "usque"},
        "dynamic_consistent": {"usque_consistent": "usque"}, "convergence_dynamic": {"usque_noreset": "usque"}}
    # the study system's parameter sets bind the seed, the tunings and the determined instances'
    # reset uncertainty: the plan re-applies none of them
    assert t.overrides == {}
    own = {c.name: dict(c.own_parameters) for c in ssp_gen.study_components()}
    assert own["usque_determined"] == {"sigma_reset_att": study.ADCS_KNOWLEDGE_ERROR_RAD}
    assert own["usque_consistent"] == {"tuning": 1}
    (t,) = study.plan(ssp_dir, estimators=["usque"], regimes=("dynamic",), seed=ssp_gen.DEFAULT_SEED + 1)
    assert t.overrides == {"plant": {"seed": ssp_gen.DEFAULT_SEED + 1}}
    # the determined knowledge for the main table: the plant sends its determination, every filter
    # takes the knowledge error at a reset, and the _determined instances would repeat the main view
    (t,) = study.plan(ssp_dir, knowledge="determined", regimes=("nominal",))
    assert t.overrides["plant"]["adcs_knowledge"] == 1
    assert not any(c.endswith("_determined") for c in t.components)
    assert [v.name for v in t.result_views()] == ["nominal_determined", "nominal_consistent", "convergence_nominal"]
    assert all(ov.get("sigma_reset_att") == study.ADCS_KNOWLEDGE_ERROR_RAD
               for c, ov in t.overrides.items() if c != "plant")
    # the consistent tuning for every table: no separate consistent instances
    (t,) = study.plan(ssp_dir, tuning="consistent", regimes=("dynamic",))
    assert not any(c.endswith("_consistent") for c in t.components)
    assert all(ov["tuning"] == 1 for c, ov in t.overrides.items() if c != "plant")
