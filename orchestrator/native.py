"""The native (C) estimator FMUs: build them into ``fmus/native/``, pack their SSP variants, and say
which implementation an archive runs.

Each native FMU is the C twin of a Python estimator FMU (``estimator_src/native/``, one model file per
estimator on a shared FMI 2.0 wrapper and shared maths). Its model description is the built Python
twin's, with only what differs changed: a new ``guid``, the ``generationTool``,
``needsExecutionTool="false"`` (no Python needed), no ``generationDateAndTime`` (the archive is
reproducible), and the ``<SourceFiles>`` of an FMI 2.0 source FMU. Every variable (name, value
reference, causality, variability, type, start value, description) is the twin's, so an SSP or a
tool can swap one for the other. The archive carries:

- ``modelDescription.xml``;
- ``sources/``: the C files, the FMI 2.0 headers (from fmpy's ``c-code``), ``variables.h`` (the
  variable table, generated from the model description), ``presets.h`` (the filters' Table 2
  presets, generated from ``estimator_src/tuning.py``, the one home of those numbers), ``ranges.h``
  (the longest step and the sensor gates of ``estimator_src/base.py``) and ``param_rules.h`` (the
  parameters' valid ranges, read from the Python FMU's declarations), and
  ``buildDescription.xml`` (FMI 3.0 format, which fmpy reads for 2.0 too);
- ``binaries/linux64/<ModelIdentifier>.so``, compiled here with the system's C compiler (``cc``),
  linked against libm only;
- the twin's ``documentation/`` and ``documentation/native.md`` (``estimator_src/native/README.md``).

A build is skipped when a digest of its inputs equals the one in ``fmus/native/.build-state.json``.
"""

from __future__ import annotations

import hashlib
import io
import json
import shutil
import subprocess
import tempfile
import uuid
import zipfile
from dataclasses import fields
from pathlib import Path

from lxml import etree

ROOT = Path(__file__).resolve().parent.parent
SRC_DIR = ROOT / "estimator_src" / "native"
NATIVE_DIR = ROOT / "fmus" / "native"
GENERATION_TOOL = "cubesat-lct native C (estimator_src/native)"
COMMON_SOURCES = ("fmi2_wrapper.c", "attitude.c", "estimator.c")
HEADERS = ("model.h", "attitude.h", "estimator.h", "unscented.h", "filter_params.h")
GENERATED = ("variables.h", "presets.h", "ranges.h", "param_rules.h")
"""The headers ``lctsim build`` writes into ``sources/`` from the Python twin (never a second copy)."""
MODELS = {
    "EstimatorDiscretization": ("discretization.c",),
    "EstimatorExtrapolation": ("extrapolation.c",),
    "EstimatorPropagation": ("propagation.c",),
    "EstimatorUsque": ("unscented.c", "usque.c"),
    "EstimatorUsquesd": ("unscented.c", "usquesd.c"),
}
"""Model identifier -> its own C files (besides :data:`COMMON_SOURCES`)."""
FMI_HEADERS = ("fmi2Functions.h", "fmi2FunctionTypes.h", "fmi2TypesPlatform.h")
CFLAGS = ("-std=c99", "-O3", "-flto", "-fPIC", "-shared", "-fvisibility=hidden", "-ffp-contract=off", "-Wall",
          "-Wextra", "-Werror", "-Wl,-Bsymbolic")
"""``-ffp-contract=off``: no fused multiply-add, so the C rounds as the Python cores' compiled kernels
do (numba without fastmath; no flag here reorders floating-point operations); ``-flto``: the small
maths functions are inlined across files (about 20 % of a USQUE step); hidden symbols and
``-Bsymbolic``: several native FMUs in one process never bind to each other's functions."""
_EPOCH = (1980, 1, 1, 0, 0, 0)
_TYPES = {"Real": "VT_REAL", "Integer": "VT_INTEGER", "Boolean": "VT_BOOLEAN"}
_CAUSALITIES = {"input": "VC_INPUT", "output": "VC_OUTPUT", "parameter": "VC_PARAMETER", "local": "VC_LOCAL"}
NATIVE_SUFFIX = "_native"
"""``fmus/<scenario>_native.ssp``, ``fmus/study_<regime>_native.ssp``: the SSP variants with the native FMUs."""


class NativeBuildError(RuntimeError):
    pass


def fmu_path(model_identifier: str) -> Path:
    return NATIVE_DIR / f"{model_identifier}.fmu"


def _fmi_header_dir() -> Path:
    import fmpy

    return Path(fmpy.__file__).parent / "c-code"


# -- generated headers ----------------------------------------------------------------------------------
def _c_double(x: float) -> str:
    return float(x).hex() if x == x and abs(x) != float("inf") else ("NAN" if x != x else "INFINITY")


def variables_header(md_root) -> str:
    """``variables.h``: the variable table indexed by value reference (which must run 0..n-1) and a
    ``VR_<name>`` per variable (the first element of a vector ``name[1..n]``)."""
    co = md_root.find("CoSimulation")
    rows, defines = [], []
    cats = [c.get("name") for c in md_root.iterfind("LogCategories/Category")] or ["logAll"]
    svs = md_root.find("ModelVariables").findall("ScalarVariable")
    for k, sv in enumerate(svs):
        vr = int(sv.get("valueReference"))
        if vr != k:
            raise NativeBuildError(f"value references must run 0..{len(svs) - 1} in order; {sv.get('name')} has {vr}")
        (typed,) = [c for c in sv if c.tag in _TYPES]
        start = typed.get("start", "0")
        value = {"true": 1.0, "false": 0.0}.get(start, None)
        value = float(start) if value is None else value
        name = sv.get("name")
        initial_set = int(sv.get("initial") in ("exact", "approx"))
        rows.append(f'    {{"{name}", {_TYPES[typed.tag]}, {_CAUSALITIES[sv.get("causality", "local")]}, '
                    f"{_c_double(value)}, {initial_set}}},")
        base, bracket, index = name.partition("[")
        if not bracket or index == "1]":
            defines.append(f"#define VR_{base} {vr}")
    return "\n".join([
        "/* generated by orchestrator/native.py from the Python twin's model description: do not edit */",
        "#ifndef LCT_VARIABLES_H", "#define LCT_VARIABLES_H", '#include "model.h"',
        f'#define MODEL_IDENTIFIER "{co.get("modelIdentifier")}"',
        f'#define MODEL_GUID "{md_root.get("guid")}"',
        f"#define N_VARS {len(svs)}", *defines,
        f"#define N_LOG_CATEGORIES {len(cats)}",
        "static const char *const LOG_CATEGORIES[N_LOG_CATEGORIES] = {" + ", ".join(f'"{c}"' for c in cats) + "};",
        "static const VariableInfo VARIABLES[N_VARS] = {", *rows, "};", "#endif", ""])


def presets_header() -> str:
    """``presets.h``: the two filters' presets ``[tuning][regime]`` from ``estimator_src.tuning``, and
    an X-macro over each tuning's fields (the FMU parameters of the same names override them)."""
    from estimator_src import tuning as tn

    out = ["/* generated by orchestrator/native.py from estimator_src/tuning.py: do not edit */",
           "#ifndef LCT_PRESETS_H", "#define LCT_PRESETS_H"]
    for cls, fn, name in ((tn.UsqueTuning, tn.usque_tuning, "Usque"), (tn.UsquesdTuning, tn.usquesd_tuning, "Usquesd")):
        names = [f.name for f in fields(cls)]
        out.append("typedef struct { double " + ", ".join(names) + f"; }} {name}Tuning;")
        out.append(f"#define {name.upper()}_TUNING_FIELDS(tun, v, X) " + " ".join(f"X(tun, v, {n})" for n in names))
        out.append(f"static const {name}Tuning {name.upper()}_PRESETS[2][2] = {{")
        for t in (tn.PAPER, tn.CONSISTENT):
            cells = []
            for r in (tn.DYNAMIC, tn.NOMINAL):
                p = fn(t, r)
                cells.append("{" + ", ".join(f".{n} = {_c_double(getattr(p, n))}" for n in names) + "}")
            out.append("    {" + ", ".join(cells) + "},")
        out.append("};")
    out += ["#endif", ""]
    return "\n".join(out)


def ranges_header() -> str:
    """``ranges.h``: the longest step and the sensor gates of ``estimator_src.base`` (and the warning the
    Python FMU logs when a sample is rejected), so the C gates what the Python cores gate."""
    from estimator_src import base
    from lct_common.estimator_fmu import gated_warning

    gated = gated_warning()
    return "\n".join([
        "/* generated by orchestrator/native.py from estimator_src/base.py: do not edit */",
        "#ifndef LCT_RANGES_H", "#define LCT_RANGES_H",
        f"#define MAX_STEP {_c_double(base.MAX_STEP)} /* s: a longer step is refused */",
        f"#define GYRO_GATE {_c_double(base.GYRO_GATE)} /* rad/s, per axis */",
        f"#define MAGN_GATE {_c_double(base.MAGN_GATE)} /* T, per axis (b_magn and b_ref) */",
        f"#define TORQUE_GATE {_c_double(base.TORQUE_GATE)} /* N.m, per axis */",
        f"#define GATED_MESSAGE {_c_string(gated)}",
        "#endif", ""])


def _c_string(text: str) -> str:
    return '"' + text.replace("\\", "\\\\").replace('"', '\\"') + '"'


def _twin_slave(model_identifier: str):
    """An instance of the Python twin's FMU class (its declarations, not a running FMU)."""
    import importlib
    import re

    snake = re.sub(r"(?<!^)(?=[A-Z])", "_", model_identifier).lower()
    module = importlib.import_module(f"estimator_src.fmu.{snake}_fmu")
    return getattr(module, model_identifier)(instance_name="build")


def param_rules_header(model_identifier: str) -> str:
    """``param_rules.h``: the valid range of every parameter the Python twin declares with one
    (``lct_common.ranges``), as a table the wrapper checks at fmi2ExitInitializationMode, with the
    range worded as the twin words it."""
    from lct_common.ranges import Choice, Interval, OrPreset, Quaternion

    rows = []
    for name, rule, view in _twin_slave(model_identifier)._valid:
        n = 1 if view is None or isinstance(view, int) else view.stop - view.start
        or_preset = isinstance(rule, OrPreset)
        inner = rule.rule if or_preset else rule
        lo = hi = 0.0
        lo_open = hi_open = integer = 0
        choices: tuple = ()
        if isinstance(inner, Interval):
            kind, lo, hi = "RULE_INTERVAL", inner.lo, inner.hi
            lo_open, hi_open, integer = int(inner.lo_open), int(inner.hi_open), int(inner.integer)
        elif isinstance(inner, Choice):
            kind, choices = "RULE_CHOICE", tuple(float(c) for c in inner.values)
        elif isinstance(inner, Quaternion):
            kind, lo, hi = "RULE_QUATERNION", inner.min_norm, inner.max_norm
        else:
            raise NativeBuildError(f"{model_identifier}: no C check for the rule {rule!r} of {name}")
        if len(choices) > 4:
            raise NativeBuildError(f"{model_identifier}: {name} has more than 4 choices")
        cells = ", ".join(_c_double(c) for c in choices) or "0"
        rows.append(f'    {{"{name}", VR_{name}, {n}, {kind}, {int(or_preset)}, {_c_double(lo)}, {_c_double(hi)}, '
                    f"{lo_open}, {hi_open}, {integer}, {len(choices)}, {{{cells}}}, {_c_string(str(rule))}}},")
    return "\n".join([
        f"/* generated by orchestrator/native.py from the parameters of {model_identifier}'s Python FMU: do not"
        " edit */", "#ifndef LCT_PARAM_RULES_H", "#define LCT_PARAM_RULES_H", '#include "model.h"',
        '#include "variables.h"', f"#define N_PARAM_RULES {len(rows)}",
        "static const ParamRule PARAM_RULES[N_PARAM_RULES] = {", *rows, "};", "#endif", ""])


# -- model description ----------------------------------------------------------------------------------
def twin_model_description(model_identifier: str, fmu_dir: Path | None = None) -> bytes:
    """The built Python twin's ``modelDescription.xml``."""
    from orchestrator.build import FMU_DIR

    path = Path(fmu_dir or FMU_DIR) / f"{model_identifier}.fmu"
    if not path.is_file():
        raise NativeBuildError(f"the Python twin {path} is not built (run `lctsim build`)")
    with zipfile.ZipFile(path) as zf:
        return zf.read("modelDescription.xml")


def native_model_description(twin_md: bytes, guid: str, sources: list[str]) -> bytes:
    """The twin's model description with what the native implementation declares differently."""
    root = etree.fromstring(twin_md)
    root.set("guid", guid)
    root.set("generationTool", GENERATION_TOOL)
    root.attrib.pop("generationDateAndTime", None)
    co = root.find("CoSimulation")
    co.set("needsExecutionTool", "false")
    co.set("canGetAndSetFMUstate", "false")
    co.set("canSerializeFMUstate", "false")
    for old in co.findall("SourceFiles"):
        co.remove(old)
    sf = etree.SubElement(co, "SourceFiles")
    for name in sources:
        etree.SubElement(sf, "File", name=name)
    return etree.tostring(root, xml_declaration=True, encoding="UTF-8", pretty_print=True)


def build_description(model_identifier: str, sources: list[str]) -> bytes:
    root = etree.Element("fmiBuildDescription", fmiVersion="3.0")
    bc = etree.SubElement(root, "BuildConfiguration", modelIdentifier=model_identifier,
                          description="C99, libm only: cc -std=c99 -O3 -ffp-contract=off -shared -fPIC *.c -lm")
    sfs = etree.SubElement(bc, "SourceFileSet", language="C99")
    for name in sources:
        etree.SubElement(sfs, "SourceFile", name=name)
    etree.SubElement(bc, "Library", name="m", description="the C maths library")
    return etree.tostring(root, xml_declaration=True, encoding="UTF-8", pretty_print=True)


# -- build ----------------------------------------------------------------------------------------------
def _sources_of(model_identifier: str) -> dict[str, bytes]:
    """The C files and headers of the model's ``sources/`` except the generated ones."""
    files = {}
    for name in (*COMMON_SOURCES, *MODELS[model_identifier], *HEADERS):
        files[name] = (SRC_DIR / name).read_bytes()
    hdr = _fmi_header_dir()
    for name in FMI_HEADERS:
        files[name] = (hdr / name).read_bytes()
    return files


def _cc_version(cc: str) -> bytes:
    return subprocess.run([cc, "--version"], capture_output=True).stdout


def compile_sources(src_dir: Path, c_files: list[str], out: Path, cc: str = "cc") -> None:
    """``cc`` the sources of ``src_dir`` into the shared library ``out`` (libm only)."""
    exe = shutil.which(cc)
    if exe is None:
        raise NativeBuildError(f"no C compiler ({cc}) on PATH: the native FMUs need one")
    cmd = [exe, *CFLAGS, f"-I{src_dir}", *[str(src_dir / c) for c in c_files], "-lm", "-o", str(out)]
    proc = subprocess.run(cmd, capture_output=True, text=True)
    if proc.returncode != 0:
        raise NativeBuildError(f"{' '.join(cmd)} failed:\n{proc.stderr.strip()}")


def _zip(files: dict[str, bytes]) -> bytes:
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w") as zf:
        for name in sorted(files):
            info = zipfile.ZipInfo(name, date_time=_EPOCH)
            info.compress_type = zipfile.ZIP_DEFLATED
            info.external_attr = (0o755 if name.endswith(".so") else 0o644) << 16
            zf.writestr(info, files[name])
    return buf.getvalue()


def _state_file() -> Path:
    return NATIVE_DIR / ".build-state.json"


def _load_state() -> dict:
    try:
        return json.loads(_state_file().read_text())
    except (OSError, ValueError):
        return {}


def build_native(model_identifier: str, force: bool = False, twin_dir: Path | None = None) -> tuple[Path, bool]:
    """Build one native FMU from the built Python twin; return its path and whether it was (re)built."""
    twin_md = twin_model_description(model_identifier, twin_dir)
    sources = _sources_of(model_identifier)
    sources["presets.h"] = presets_header().encode()
    sources["ranges.h"] = ranges_header().encode()
    sources["param_rules.h"] = param_rules_header(model_identifier).encode()
    c_files = [*COMMON_SOURCES, *MODELS[model_identifier]]
    h = hashlib.sha256(twin_md)
    for name in sorted(sources):
        h.update(name.encode())
        h.update(sources[name])
    readme = (SRC_DIR / "README.md").read_bytes()
    h.update(readme)
    h.update(" ".join(CFLAGS).encode())
    h.update(_cc_version("cc"))
    digest = h.hexdigest()
    out = fmu_path(model_identifier)
    if not force and out.is_file() and _load_state().get(model_identifier) == digest:
        return out, False
    guid = "{" + str(uuid.uuid5(uuid.NAMESPACE_URL, f"cubesat-lct/native/{model_identifier}/{digest}")) + "}"
    md = native_model_description(twin_md, guid, c_files)
    sources["variables.h"] = variables_header(etree.fromstring(md)).encode()
    files = {"modelDescription.xml": md, "sources/buildDescription.xml": build_description(model_identifier, c_files)}
    files.update({f"sources/{k}": v for k, v in sources.items()})
    with tempfile.TemporaryDirectory(prefix="lct_native_") as tmp:
        src = Path(tmp) / "sources"
        src.mkdir()
        for name, data in sources.items():
            (src / name).write_bytes(data)
        lib = Path(tmp) / f"{model_identifier}.so"
        compile_sources(src, c_files, lib)
        files[f"binaries/linux64/{model_identifier}.so"] = lib.read_bytes()
    from orchestrator.build import FMU_DIR

    with zipfile.ZipFile(Path(twin_dir or FMU_DIR) / f"{model_identifier}.fmu") as zf:
        for name in zf.namelist():
            if name.startswith("documentation/"):
                files[name] = zf.read(name)
    files["documentation/native.md"] = readme
    NATIVE_DIR.mkdir(parents=True, exist_ok=True)
    tmp_out = out.with_suffix(".fmu.tmp")
    tmp_out.write_bytes(_zip(files))
    tmp_out.replace(out)  # whole file or nothing
    state = _load_state()
    state[model_identifier] = digest
    _state_file().write_text(json.dumps(state, indent=1, sort_keys=True))
    return out, True


def build_native_all(force: bool = False, only: list[str] | None = None, echo=print) -> list[Path]:
    paths = []
    for ident in MODELS:
        if only and ident not in only:
            continue
        path, rebuilt = build_native(ident, force=force)
        echo(f"{'built  ' if rebuilt else 'up to date'} {path.relative_to(ROOT)}")
        paths.append(path)
    return paths


# -- SSP variants and what ran ----------------------------------------------------------------------------
def native_fmu_paths() -> dict[str, Path]:
    """Model identifier -> native FMU, for ``ssp_pack.pack(fmu_paths=...)``."""
    return {ident: fmu_path(ident) for ident in MODELS}


def native_ssp(path: str | Path) -> Path:
    """The native variant of an archive of ``fmus/``: ``<stem>_native.ssp`` beside it."""
    path = Path(path)
    return path.with_name(f"{path.stem}{NATIVE_SUFFIX}{path.suffix}")


def pack_native_all(out_dir: Path, echo=print, **kw) -> list[Path]:
    """The native variant of every archive ``ssp_pack.pack_all`` writes, if the native FMUs are built."""
    from orchestrator import ssp_gen, ssp_pack

    fmus = native_fmu_paths()
    if not all(p.is_file() for p in fmus.values()):
        return []
    paths = []
    for sc in ssp_gen.SCENARIO_ORDER:
        paths.append(ssp_pack.pack(native_ssp(Path(out_dir) / f"{sc}.ssp"), scenario=sc, fmu_paths=fmus, **kw))
    for regime in ssp_gen.STUDY_REGIMES:
        paths.append(ssp_pack.pack(native_ssp(Path(out_dir) / f"study_{regime}.ssp"), scenario=regime, study=True,
                                   fmu_paths=fmus, **kw))
    for p in paths:
        echo(f"packed {p}")
    return paths


def use_native(tasks) -> None:
    """Point every task of ``orchestrator.study`` at the native variant of its archive."""
    for t in tasks:
        t.ssp = str(native_ssp(t.ssp))


def implementation(ssp: str | Path) -> str:
    """Which implementation of the estimators an archive carries, read from their FMUs' model
    descriptions (their ``generationTool``): the native C FMUs, or Python FMUs (PythonFMU 0.7.0)."""
    tools = set()
    with zipfile.ZipFile(ssp) as zf:
        for name in zf.namelist():
            if Path(name).stem in MODELS and name.endswith(".fmu"):
                with zipfile.ZipFile(io.BytesIO(zf.read(name))) as fmu:
                    tools.add(etree.fromstring(fmu.read("modelDescription.xml")).get("generationTool"))
    kinds = sorted("native C FMUs (`estimator_src/native/`, built into `fmus/native/`)" if t == GENERATION_TOOL
                   else f"Python FMUs ({t})" for t in tools)
    return ", ".join(kinds) or "(no estimator FMU)"
