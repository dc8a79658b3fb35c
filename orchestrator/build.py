"""Build every FMU of the project from its pythonfmu script into ``fmus/``.

An FMU script is a file ``<package>/fmu/<name>_fmu.py`` holding one ``Fmi2Slave`` subclass whose
class name is the FMU's model identifier (ICD). Beside it, ``<ModelIdentifier>.md`` is its readme
(packed as the FMU's documentation). Each FMU bundles:

- its script (a module name unique in the project: ``<name>_fmu``),
- the shared package ``lct_common`` (attitude maths, numba helper, FMI adapter),
- the package the script belongs to (``plant_src`` or ``estimator_src``) without its ``fmu/``
  folder and caches.

A build is skipped when a digest of all these inputs (and the pythonfmu version) equals the one
recorded for the existing ``.fmu`` in ``fmus/.build-state.json``.
"""

from __future__ import annotations

import hashlib
import json
import shutil
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
FMU_DIR = ROOT / "fmus"
PACKAGES = ("plant_src", "estimator_src")
SHARED = ("lct_common",)
_IGNORE = shutil.ignore_patterns("__pycache__", "*.pyc", "fmu", "native", "*.egg-info")
"""Left out of the bundled packages: the FMU scripts, caches, and the C sources of the native FMUs."""


@dataclass(frozen=True)
class FmuSource:
    model_identifier: str
    script: Path
    package: str
    readme: Path | None

    @property
    def fmu_path(self) -> Path:
        return FMU_DIR / f"{self.model_identifier}.fmu"


def _class_name(script: Path) -> str:
    """The Fmi2Slave subclass defined in ``script`` (found textually: no import needed)."""
    import ast

    tree = ast.parse(script.read_text())
    names = [n.name for n in tree.body if isinstance(n, ast.ClassDef)]
    if len(names) != 1:
        raise ValueError(f"{script}: an FMU script defines exactly one class, found {names}")
    return names[0]


def discover(root: Path = ROOT) -> list[FmuSource]:
    """All FMU scripts of the project, sorted by model identifier; checks uniqueness (ICD)."""
    found = []
    for pkg in PACKAGES:
        for script in sorted((root / pkg / "fmu").glob("*_fmu.py")):
            ident = _class_name(script)
            readme = script.parent / f"{ident}.md"
            found.append(FmuSource(ident, script, pkg, readme if readme.exists() else None))
    idents = [s.model_identifier for s in found]
    modules = [s.script.stem for s in found]
    for kind, names in (("model identifier", idents), ("module name", modules)):
        dup = {n for n in names if names.count(n) > 1}
        if dup:
            raise ValueError(f"duplicate FMU {kind}s: {sorted(dup)}")
    return sorted(found, key=lambda s: s.model_identifier)


def _stage(src: FmuSource, stage: Path) -> list[Path]:
    files = []
    for name in (*SHARED, src.package):
        dst = stage / name
        shutil.copytree(ROOT / name, dst, ignore=_IGNORE)
        files.append(dst)
    return files


def _digest(src: FmuSource, staged: list[Path]) -> str:
    import pythonfmu

    h = hashlib.sha256(pythonfmu.__version__.encode())
    paths = [src.script] + ([src.readme] if src.readme else [])
    for d in staged:
        paths += sorted(p for p in d.rglob("*") if p.is_file())
    for p in paths:
        h.update(p.name.encode())
        h.update(p.read_bytes())
    return h.hexdigest()


def _load_state() -> dict:
    try:
        return json.loads((FMU_DIR / ".build-state.json").read_text())
    except (OSError, ValueError):
        return {}


def build_one(src: FmuSource, force: bool = False) -> tuple[Path, bool]:
    """Build one FMU; return its path and whether it was (re)built."""
    from pythonfmu.builder import FmuBuilder

    FMU_DIR.mkdir(exist_ok=True)
    state = _load_state()
    with tempfile.TemporaryDirectory(prefix="lct_build_") as tmp:
        tmp = Path(tmp)
        staged = _stage(src, tmp / "stage")
        digest = _digest(src, staged)
        if not force and src.fmu_path.exists() and state.get(src.model_identifier) == digest:
            return src.fmu_path, False
        doc = None
        if src.readme:
            doc = tmp / "doc"
            doc.mkdir()
            shutil.copy2(src.readme, doc / "README.md")
        out = tmp / "out"
        # The builder imports the script to write the model description: let it find the
        # staged packages first, exactly as the FMU will.
        sys.path.insert(0, str(tmp / "stage"))
        try:
            built = FmuBuilder.build_FMU(src.script, dest=out, project_files=staged, documentation_folder=doc)
        finally:
            sys.path.remove(str(tmp / "stage"))
            sys.modules.pop(src.script.stem, None)
            # Forget every module imported from the stage: it is deleted below, and a cached
            # package pointing there would hide the next FMU's modules of the same package.
            stage_dir = str(tmp / "stage")
            for name, mod in list(sys.modules.items()):
                if (getattr(mod, "__file__", None) or "").startswith(stage_dir):
                    del sys.modules[name]
        if Path(built).name != src.fmu_path.name:
            raise RuntimeError(f"pythonfmu named the FMU {Path(built).name}, expected {src.fmu_path.name}")
        shutil.move(built, src.fmu_path)  # whole file or nothing: no half-written FMU in fmus/
    state = _load_state()
    state[src.model_identifier] = digest
    (FMU_DIR / ".build-state.json").write_text(json.dumps(state, indent=1, sort_keys=True))
    return src.fmu_path, True


def build_all(force: bool = False, only: list[str] | None = None, echo=print) -> list[Path]:
    paths = []
    for src in discover():
        if only and src.model_identifier not in only:
            continue
        path, rebuilt = build_one(src, force=force)
        echo(f"{'built  ' if rebuilt else 'up to date'} {path.relative_to(ROOT)}")
        paths.append(path)
    from orchestrator.native import build_native_all  # the C twins of the estimators, from the twins just built

    paths += build_native_all(force=force, only=only, echo=echo)
    return paths
