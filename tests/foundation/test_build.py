"""The FMU build: discovery, unique names (docs/interface.md), what goes into an FMU, skipping unchanged builds."""

import zipfile

import pytest

from orchestrator import build


def test_discovery_finds_every_script_with_unique_names():
    sources = build.discover()
    idents = [s.model_identifier for s in sources]
    assert "EstimatorDiscretization" in idents
    assert len(set(idents)) == len(idents)
    assert len({s.script.stem for s in sources}) == len(sources)
    for s in sources:
        assert s.script.stem.endswith("_fmu") and s.readme is not None, f"{s.script}: readme missing"


def test_duplicate_model_identifiers_are_refused(tmp_path):
    for pkg in build.PACKAGES:
        (tmp_path / pkg / "fmu").mkdir(parents=True)
    body = "class Same:\n    pass\n"
    (tmp_path / "plant_src" / "fmu" / "a_fmu.py").write_text(body)
    (tmp_path / "estimator_src" / "fmu" / "b_fmu.py").write_text(body)
    with pytest.raises(ValueError, match="duplicate FMU model identifiers"):
        build.discover(tmp_path)


@pytest.mark.fmu
def test_fmu_bundles_its_core_and_the_shared_package(built_fmus):
    with zipfile.ZipFile(built_fmus["EstimatorDiscretization"]) as z:
        names = set(z.namelist())
    assert "resources/estimator_discretization_fmu.py" in names
    assert "resources/estimator_src/discretization.py" in names
    assert "resources/lct_common/attitude.py" in names
    assert "documentation/README.md" in names
    assert not any("__pycache__" in n or "/fmu/" in n for n in names)


@pytest.mark.fmu
def test_unchanged_build_is_skipped_and_a_change_is_seen(built_fmus, tmp_path):
    src = next(s for s in build.discover() if s.model_identifier == "EstimatorDiscretization")
    path, rebuilt = build.build_one(src)
    assert path == built_fmus["EstimatorDiscretization"] and not rebuilt
    staged = build._stage(src, tmp_path / "stage")
    before = build._digest(src, staged)
    (tmp_path / "stage" / "estimator_src" / "discretization.py").write_text("# changed\n")
    assert build._digest(src, staged) != before
