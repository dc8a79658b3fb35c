"""Build every FMU of the project from its pythonfmu script into ``fmus/``.

An FMU script is a file ``<package>/fmu/<name>_fmu.py`` holding one ``Fmi2Slave`` subclass whose
class name is the FMU's model identifier (docs/interface.md). Beside it, ``<ModelIdentifier>.md`` is its readme
(packed as the FMU's documentation). Each FMU bundles:

- its script (a module name unique in the project: ``<name>_fmu``),
- the shared package ``lct_common`` (attitude maths, numba helper, FMI adapter),
- the package the script belongs to (``plant_src`` or ``estimator_src``) without its ``fmu/``
  folder and caches,
- what that package reads besides (:data:`READS`): the estimator FMUs carry ``plant_src`` and
  ``data/paper/``, since the filters' tunings (``estimator_src.tuning``) are read from Table 2 and
  the plant's parameter defaults.

pythonfmu's builder packs the FMU (model description, resources, its Python runtime); then
:func:`install_python_wrapper` puts the project's own FMI 2.0 binary (``orchestrator/wrapper/
fmi2_python.c``, compiled here with the system ``cc`` against this Python's libpython) in place of
pythonfmu's generic one, and the FMU's ``documentation/host.md`` says what a tool needs
(:mod:`orchestrator.runtime`). Why a binary of our own: pythonfmu 0.7.0's C++ wrapper turns any
Python exception into fmi2Fatal and releases the instance's Python objects twice (a later crash of
the host), cannot return fmi2Error from a refused initialisation, needs ``LD_PRELOAD`` of libpython
in non-Python hosts, and releases the slave module's namespace (a borrowed reference) once more at
every instantiation, which corrupts the heap when the interpreter is finalised: the abort at exit of
C hosts (``free(): corrupted unsorted chunks``). None of that can be mended from the Python side.
Only Linux x86-64 is built.

A build is skipped when a digest of all these inputs (the pythonfmu version, the wrapper's source,
the Python and the run-time packages included) equals the one recorded for the existing ``.fmu``
in ``fmus/.build-state.json``.
"""

from __future__ import annotations

import hashlib
import json
import shutil
import subprocess
import sys
import tempfile
import zipfile
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
FMU_DIR = ROOT / "fmus"
PACKAGES = ("plant_src", "estimator_src")
SHARED = ("lct_common",)
_IGNORE = shutil.ignore_patterns("__pycache__", "*.pyc", "fmu", "native", "*.egg-info")
"""Left out of the bundled packages: the FMU scripts, caches, and the C sources of the native FMUs."""
WRAPPER_SOURCE = ROOT / "orchestrator" / "wrapper" / "fmi2_python.c"
READS = {"estimator_src": ("plant_src", "data/paper")}
"""The packages and data folders a package reads at run time besides itself and ``lct_common``
(bundled with its FMUs at the same place relative to the package as in the repository)."""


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
    """All FMU scripts of the project, sorted by model identifier; checks uniqueness (docs/interface.md)."""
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
    for name in (*SHARED, src.package, *READS.get(src.package, ())):
        shutil.copytree(ROOT / name, stage / name, ignore=_IGNORE)
        top = stage / Path(name).parts[0]  # a project file keeps its name in the FMU's resources
        if top not in files:
            files.append(top)
    return files


def _digest(src: FmuSource, staged: list[Path]) -> str:
    import pythonfmu

    from orchestrator.runtime import host_documentation

    h = hashlib.sha256(pythonfmu.__version__.encode())
    h.update(host_documentation(src.model_identifier).encode())  # the Python and package versions
    paths = [src.script, WRAPPER_SOURCE] + ([src.readme] if src.readme else [])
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
    FMU_DIR.mkdir(exist_ok=True)
    state = _load_state()
    with tempfile.TemporaryDirectory(prefix="lct_build_") as tmp:
        tmp = Path(tmp)
        staged = _stage(src, tmp / "stage")
        digest = _digest(src, staged)
        if not force and src.fmu_path.exists() and state.get(src.model_identifier) == digest:
            return src.fmu_path, False
        doc = tmp / "doc"
        doc.mkdir()
        if src.readme:
            shutil.copy2(src.readme, doc / "README.md")
        from orchestrator.runtime import host_documentation

        (doc / "host.md").write_text(host_documentation(src.model_identifier))
        # The builder imports the script to write the model description: let it find the
        # staged packages first, exactly as the FMU will.
        sys.path.insert(0, str(tmp / "stage"))
        try:
            built = package_python_fmu(src.script, tmp / "out", project_files=staged, documentation_folder=doc)
        finally:
            sys.path.remove(str(tmp / "stage"))
            sys.modules.pop(src.script.stem, None)
            # Forget every module imported from the stage: it is deleted below, and a cached
            # package pointing there would hide the next FMU's modules of the same package.
            stage_dir = str(tmp / "stage")
            for name, mod in list(sys.modules.items()):
                if (getattr(mod, "__file__", None) or "").startswith(stage_dir):
                    del sys.modules[name]
        if built.name != src.fmu_path.name:
            raise RuntimeError(f"pythonfmu named the FMU {built.name}, expected {src.fmu_path.name}")
        shutil.move(built, src.fmu_path)  # whole file or nothing: no half-written FMU in fmus/
    state = _load_state()
    state[src.model_identifier] = digest
    (FMU_DIR / ".build-state.json").write_text(json.dumps(state, indent=1, sort_keys=True))
    return src.fmu_path, True


def package_python_fmu(script: Path, dest: Path, project_files=(), documentation_folder=None) -> Path:
    """Any pythonfmu script to an FMU in ``dest`` with the project's binary; returns the ``.fmu`` path
    (named by pythonfmu after the slave class, which is also the model identifier)."""
    from pythonfmu.builder import FmuBuilder

    dest = Path(dest)
    wrapper = compile_python_wrapper(dest / "wrapper")
    built = Path(FmuBuilder.build_FMU(script, dest=dest, project_files=list(project_files),
                                      documentation_folder=documentation_folder))
    install_python_wrapper(built, built.stem, wrapper)
    shutil.rmtree(dest / "wrapper")
    return built


def compile_python_wrapper(out_dir: Path) -> Path:
    """Compile the FMI 2.0 binary of the Python FMUs (``WRAPPER_SOURCE``) with ``cc`` into ``out_dir``.

    Linked against this Python's shared libpython with an rpath (no preload needed), marked
    nodelete (a host's dlclose leaves the embedded interpreter in place), every symbol hidden but
    the fmi2 functions; ``PYTHONHOME`` defaults to this Python's ``sys.base_prefix``."""
    import fmpy

    from orchestrator.runtime import python_build

    py = python_build()
    if not py["shared"]:
        raise RuntimeError(f"{sys.executable} has no shared libpython (configure --enable-shared): "
                           "the FMUs' binary links against it")
    cc = shutil.which("cc")
    if cc is None:
        raise RuntimeError("no C compiler (cc) on PATH: it builds the FMUs' binary")
    out_dir.mkdir(parents=True, exist_ok=True)
    lib = out_dir / "fmi2_python.so"
    home = py["base_prefix"].replace("\\", "\\\\").replace('"', '\\"')
    cmd = [cc, "-std=c11", "-O2", "-Wall", "-Wextra", "-Werror", "-shared", "-fPIC", "-fvisibility=hidden",
           f"-I{py['include']}", f"-I{Path(fmpy.__file__).parent / 'c-code'}", f'-DLCT_PYTHON_HOME="{home}"',
           str(WRAPPER_SOURCE), f"-L{py['libdir']}", f"-lpython{py['ldversion']}", f"-Wl,-rpath,{py['libdir']}",
           "-Wl,-z,nodelete", "-ldl", "-o", str(lib)]
    proc = subprocess.run(cmd, capture_output=True, text=True)
    if proc.returncode != 0:
        raise RuntimeError(f"compiling {WRAPPER_SOURCE.name} failed:\n{proc.stderr}")
    return lib


def install_python_wrapper(fmu: Path, model_identifier: str, wrapper: Path) -> None:
    """Rewrite ``fmu`` with ``wrapper`` as its only binary (``binaries/linux64/<id>.so``)."""
    tmp = fmu.with_suffix(".tmp")
    with zipfile.ZipFile(fmu) as zin, zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as zout:
        for info in zin.infolist():
            if not info.filename.startswith("binaries/"):
                zout.writestr(info, zin.read(info))
        info = zipfile.ZipInfo(f"binaries/linux64/{model_identifier}.so")
        info.external_attr = 0o755 << 16
        info.compress_type = zipfile.ZIP_DEFLATED
        zout.writestr(info, wrapper.read_bytes())
    tmp.replace(fmu)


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
    from orchestrator.cosim import native_loop  # the master's compiled inner loop

    lib, rebuilt = native_loop.build(force=force)
    echo(f"{'built  ' if rebuilt else 'up to date'} {lib.relative_to(ROOT)}")
    return paths
