"""Every Python name the estimator FMUs' readmes and the native twins' comments cite exists: a
``module.function``, ``Class.method`` or ``package/module.py`` they name is found in the code, so a
restructure that moves a function cannot leave them pointing at nothing."""

from __future__ import annotations

import importlib
import inspect
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
DOCS = sorted((ROOT / "estimator_src" / "fmu").glob("*.md")) + [ROOT / "estimator_src" / "native" / "README.md"]
SOURCES = sorted((ROOT / "estimator_src" / "native").glob("*.[ch]"))
PACKAGES = ("estimator_src", "lct_common", "plant_src", "orchestrator")
FILE_ENDINGS = {"c", "h", "py", "md", "xml", "fmu", "ssp", "csv", "toml", "json", "m", "so"}
DOTTED = re.compile(r"\b[A-Za-z_]\w*(?:\.[A-Za-z_]\w*)+")
PATH = re.compile(r"\b(?:estimator_src|lct_common|plant_src|orchestrator)/[\w/]+\.\w+")


def _modules() -> dict[str, object]:
    """The estimator packages' and ``lct_common``'s modules, by full and by short name."""
    out = {}
    for pkg in ("estimator_src", "lct_common"):
        for f in sorted((ROOT / pkg).glob("*.py")):
            if f.stem == "__init__" or f.stem == "fmu_adapter" and pkg != "lct_common":
                continue
            mod = importlib.import_module(f"{pkg}.{f.stem}")
            out[f"{pkg}.{f.stem}"] = mod
            out.setdefault(f.stem, mod)
    return out


MODULES = _modules()
CLASSES = {name: obj for mod in MODULES.values() for name, obj in vars(mod).items() if inspect.isclass(obj)}


def _comments(path: Path) -> str:
    text = path.read_text()
    return "\n".join(re.findall(r"/\*.*?\*/|//[^\n]*", text, re.S)) if path.suffix in (".c", ".h") else text


def _resolve(name: str) -> bool | None:
    """True when ``name`` exists, False when it is a stale Python name, None when it names no Python."""
    parts = name.split(".")
    if parts[-1] in FILE_ENDINGS and len(parts) == 2:
        return None  # a file name such as usque.c
    if parts[0] in PACKAGES:
        for k in range(len(parts), 0, -1):
            try:
                obj = importlib.import_module(".".join(parts[:k]))
            except ImportError:
                continue
            return _getattrs(obj, parts[k:])
        return False
    if parts[0] in MODULES:
        return _getattrs(MODULES[parts[0]], parts[1:])
    if parts[0] in CLASSES:
        return _getattrs(CLASSES[parts[0]], parts[1:])
    return None


def _getattrs(obj, rest) -> bool:
    for p in rest:
        if not hasattr(obj, p):
            return False
        obj = getattr(obj, p)
    return True


SNAKE = re.compile(r"\b[a-z][a-z0-9]*(?:_[a-z0-9]+)*_[a-z0-9]{2,}\b(?!\.\w)")
"""A snake_case name (not a file name such as ``fmi2_wrapper.c``, nor a subscript such as ``dp_k``)."""


def _known_identifiers() -> set[str]:
    """Every identifier of the code a readme or comment may name bare: the estimator and shared Python
    (FMU scripts and their variables included), the plant's (whose parameters, such as
    ``torque_knowledge``, decide what an estimator receives) and the native C code outside its comments."""
    words = set()
    for f in [*(ROOT / "estimator_src").rglob("*.py"), *(ROOT / "lct_common").glob("*.py"),
              *(ROOT / "plant_src").rglob("*.py")]:
        words |= set(re.findall(r"\w+", f.read_text()))
    for f in SOURCES:
        words |= set(re.findall(r"\w+", re.sub(r"/\*.*?\*/|//[^\n]*", "", f.read_text(), flags=re.S)))
    return words


KNOWN = _known_identifiers()


@pytest.mark.parametrize("path", DOCS + SOURCES, ids=lambda p: p.name)
def test_every_cited_python_name_exists(path):
    text = _comments(path)
    stale = sorted({n for n in DOTTED.findall(text) if _resolve(n) is False})
    stale += sorted({p for p in PATH.findall(text) if not (ROOT / p).exists()})
    # a bare snake_case name (a function, variable or field) must be one the code has
    stale += sorted({w for w in SNAKE.findall(text) if w not in KNOWN})
    assert not stale, f"{path.relative_to(ROOT)} cites names that do not exist: {stale}"


def test_the_check_sees_a_stale_name():
    assert _resolve("estimator_src.unscented.measurement_update") is True
    assert _resolve("unscented.no_such_stage") is False
    assert _resolve("Usque.no_such_method") is False
    assert _resolve("estimator_src.usque.usque_advance") is False
    assert _resolve("usque.c") is None
