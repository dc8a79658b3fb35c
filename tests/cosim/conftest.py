"""Fixtures of the co-simulation tests: the FMUs, and ``.ssp`` archives packed from them.

The real FMUs come from ``fmus/`` (built incrementally first). Until the plant FMU exists the
stub of ``stub_plant/`` stands in for it; estimators whose FMU does not exist yet are left out
of the packed system (the tests that need them skip).
"""

from __future__ import annotations

import sys
from dataclasses import dataclass
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).parent))

from fmu_fixtures import build_project_fmus, build_stub_plant  # noqa: E402

from orchestrator import ssp_gen, ssp_pack  # noqa: E402


@dataclass
class System:
    dir: Path
    fmus: dict[str, Path]
    components: tuple[str, ...]
    stub_plant: bool

    def ssp(self, scenario="dynamic"):
        return self.dir / f"{scenario}.ssp"

    @property
    def estimators(self):
        return [c for c in self.components if c != "plant"]

    def pack(self, path, scenario="dynamic", fmus=None, **kw):
        return ssp_pack.pack(path, scenario, fmu_paths={**self.fmus, **(fmus or {})},
                             include=self.components, **kw)


@pytest.fixture(scope="session")
def fmus(tmp_path_factory) -> dict[str, Path]:
    found = build_project_fmus()
    if "CubeSatPlant" not in found:
        found["CubeSatPlant"] = build_stub_plant(tmp_path_factory.mktemp("stub_plant"))
        found["_stub"] = found["CubeSatPlant"]
    return found


@pytest.fixture(scope="session")
def stub_plant(fmus, tmp_path_factory) -> Path:
    return fmus.get("_stub") or build_stub_plant(tmp_path_factory.mktemp("stub_plant"))


@pytest.fixture(scope="session")
def system(fmus, tmp_path_factory) -> System:
    comps = tuple(c.name for c in ssp_gen.components() if c.model_identifier in fmus)
    d = tmp_path_factory.mktemp("ssp")
    sys_ = System(d, {k: v for k, v in fmus.items() if not k.startswith("_")}, comps, "_stub" in fmus)
    for sc in ssp_gen.SCENARIO_ORDER:
        sys_.pack(d / f"{sc}.ssp", sc)
    return sys_


@pytest.fixture(scope="session")
def full_system(system) -> System:
    missing = {c.name for c in ssp_gen.components()} - set(system.components)
    if missing or system.stub_plant:
        pytest.fail(f"needs every real FMU (missing: {sorted(missing) or 'the real plant'}): the build is broken")
    return system
