"""Reading an SSP 1.0 system: unpacking with limits, the ``.ssd`` and its ``.ssv`` parameter sets.

Nothing here trusts the files. An ``.ssp`` (a zip) and each FMU in it (a zip) are unpacked into a
fresh private folder per run (:class:`Workspace`, mode 0700, removed afterwards), after checking
the archive's member count, the declared uncompressed size of its members (``zipfile`` never
inflates a member past its declared size) and every member's name (no absolute paths, no
``..``, no links). An ``.ssd`` given directly is read in place and its FMUs unpacked the same way.

The XML is parsed without entity expansion or network access and checked against the SSP 1.0
schemas that fmpy ships (``fmpy.ssp``'s own reader takes only zip archives and leaves out the
``osp:StepSizeHint`` annotations, so the elements are read here). Every problem is an
:class:`SspError` whose message names the file, the element and the value.
"""

from __future__ import annotations

import shutil
import stat
import tempfile
import zipfile
from dataclasses import dataclass, field
from pathlib import Path, PurePosixPath

from lxml import etree

from orchestrator.ssp_gen import NS, OSP_ANNOTATION_TYPE

MAX_MEMBERS = 10_000
"""Members allowed in one archive (an ``.ssp`` or an FMU)."""
MAX_UNPACKED_BYTES = 2 << 30
"""Declared uncompressed bytes allowed in one run's archives together (2 GiB; the project's
study archive unpacks to about 20 MB)."""

_PARSER = etree.XMLParser(resolve_entities=False, no_network=True, huge_tree=False, load_dtd=False)
_TYPES = ("Real", "Integer", "Boolean", "String", "Enumeration")


class SspError(ValueError):
    """A system that cannot be run as given: the message names the file, element and value."""


@dataclass
class Parameter:
    name: str
    type: str          # the ssv element: Real, Integer, Boolean, String, Enumeration
    value: str         # the value attribute as written
    where: str         # "file: element" for messages


@dataclass
class ParameterSet:
    name: str
    parameters: list[Parameter]
    where: str


@dataclass
class Connector:
    name: str
    kind: str          # input, output, parameter, calculatedParameter, inout
    type: str          # Real, Integer, Boolean, String, Enumeration (Real if the ssd gives none)


@dataclass
class ComponentXml:
    name: str
    source: str
    fmu_path: Path     # the FMU file, inside the system's folder
    step_size_hint_s: float | None
    connectors: list[Connector]
    parameter_sets: list[ParameterSet]


@dataclass
class SystemXml:
    """What the ``.ssd`` says, read but not yet checked against the FMUs."""

    path: str                                   # for messages: the .ssp or .ssd as given
    components: list[ComponentXml]
    connections: list[tuple[str, str, str, str]]
    start_time_s: float
    stop_time_s: float | None
    unpacked: dict[str, Path] = field(default_factory=dict)
    """FMU source -> folder it was unpacked into."""


def _check_members(zf: zipfile.ZipFile, what: str, budget: list[int]) -> None:
    infos = zf.infolist()
    if len(infos) > MAX_MEMBERS:
        raise SspError(f"{what}: {len(infos)} archive members, more than the {MAX_MEMBERS} allowed")
    for info in infos:
        name = info.filename
        p = PurePosixPath(name)
        if name.startswith(("/", "\\")) or ".." in p.parts or ":" in name.split("/")[0] or "\\" in name:
            raise SspError(f"{what}: archive member {name!r}: a path outside the archive's folder")
        mode = info.external_attr >> 16
        if stat.S_ISLNK(mode):
            raise SspError(f"{what}: archive member {name!r} is a symbolic link")
        budget[0] -= info.file_size
        if budget[0] < 0:
            raise SspError(f"{what}: archive members unpack to more than {MAX_UNPACKED_BYTES >> 20} MiB "
                           f"(member {name!r} declares {info.file_size} bytes)")


def _extract(archive: Path, dest: Path, what: str, budget: list[int]) -> None:
    try:
        with zipfile.ZipFile(archive) as zf:
            _check_members(zf, what, budget)
            for info in zf.infolist():
                target = dest / info.filename
                if info.is_dir():
                    target.mkdir(parents=True, exist_ok=True)
                    continue
                target.parent.mkdir(parents=True, exist_ok=True)
                with zf.open(info) as src, open(target, "wb") as out:
                    shutil.copyfileobj(src, out, 1 << 20)
    except SspError:
        raise
    except (zipfile.BadZipFile, zipfile.LargeZipFile, OSError, EOFError, ValueError, NotImplementedError) as exc:
        raise SspError(f"{what}: not a readable zip archive ({exc})") from None


class Workspace:
    """A private folder for one run's unpacked files, removed by :meth:`close` (or ``with``)."""

    def __init__(self):
        self.dir = Path(tempfile.mkdtemp(prefix="lctsim_run_"))   # mode 0700, a fresh name
        self._budget = [MAX_UNPACKED_BYTES]

    def extract(self, archive: Path, sub: str, what: str) -> Path:
        dest = self.dir / sub
        dest.mkdir(parents=True)
        _extract(archive, dest, what, self._budget)
        return dest

    def close(self) -> None:
        shutil.rmtree(self.dir, ignore_errors=True)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def _parse(path: Path, what: str, schema: str):
    from fmpy.ssp.ssd import validate_tree

    try:
        root = etree.parse(str(path), _PARSER).getroot()
    except (etree.XMLSyntaxError, OSError) as exc:
        raise SspError(f"{what}: not well-formed XML ({exc})") from None
    try:
        validate_tree(root, schema)
    except Exception as exc:  # fmpy raises a plain Exception with the schema's messages
        text = " ".join(str(exc).split())
        raise SspError(f"{what}: does not follow the SSP 1.0 schema ({text[:300]})") from None
    return root


def _float(text, what: str) -> float:
    try:
        return float(text)
    except (TypeError, ValueError):
        raise SspError(f"{what}: {text!r} is not a number") from None


def _inside(base: Path, rel: str, what: str) -> Path:
    p = PurePosixPath(rel)
    if rel.startswith(("/", "\\")) or ".." in p.parts or "\\" in rel or ":" in rel:
        raise SspError(f"{what}: {rel!r} points outside the system's folder")
    return base / rel


def _parameter_set(root, where: str) -> ParameterSet:
    params = []
    for p in root.iterfind("ssv:Parameters/ssv:Parameter", NS):
        name = p.get("name")
        typed = [c for c in p if isinstance(c.tag, str) and etree.QName(c).localname in _TYPES]
        if not typed:
            raise SspError(f"{where}: parameter {name!r} has no Real, Integer, Boolean, String or Enumeration value")
        el = typed[0]
        params.append(Parameter(name, etree.QName(el).localname, el.get("value", ""), f"{where}, parameter {name!r}"))
    return ParameterSet(root.get("name", ""), params, where)


def read_ssd(ssd: Path, base: Path, label: str) -> SystemXml:
    """Read ``ssd`` (files it names are relative to ``base``); ``label`` names it in messages."""
    root = _parse(ssd, label, "SystemStructureDescription.xsd")
    system = root.find("ssd:System", NS)
    comps = []
    for el in system.iterfind("ssd:Elements/*", NS):
        tag = etree.QName(el).localname
        name = el.get("name")
        if tag != "Component":
            raise SspError(f"{label}: element {tag} {name!r}: only FMU components are supported")
        ctype = el.get("type", "application/x-fmu-sharedlibrary")
        if ctype != "application/x-fmu-sharedlibrary":
            raise SspError(f"{label}: component {name!r}: type {ctype!r} is not an FMU")
        where = f"{label}: component {name!r}"
        source = el.get("source")
        fmu_path = _inside(base, source, f"{where} source")
        hint = None
        for ann in el.iterfind("ssd:Annotations/ssc:Annotation", NS):
            if ann.get("type") == OSP_ANNOTATION_TYPE:
                h = ann.find("osp:StepSizeHint", NS)
                if h is not None:
                    hint = _float(h.get("value"), f"{where}, osp:StepSizeHint")
        connectors = []
        for c in el.iterfind("ssd:Connectors/ssd:Connector", NS):
            typed = [t for t in c if isinstance(t.tag, str) and etree.QName(t).localname in _TYPES]
            connectors.append(Connector(c.get("name"), c.get("kind"),
                                        etree.QName(typed[0]).localname if typed else "Real"))
        sets = []
        for b in el.iterfind("ssd:ParameterBindings/ssd:ParameterBinding", NS):
            if b.get("prefix"):
                raise SspError(f"{where}: parameter binding prefix {b.get('prefix')!r} is not supported")
            if b.find("ssd:ParameterMapping", NS) is not None:
                raise SspError(f"{where}: parameter mappings are not supported")
            src = b.get("source")
            if src is not None:
                if src.startswith("#"):
                    raise SspError(f"{where}: parameter binding source {src!r}: references into the .ssd "
                                   "are not supported")
                ssv = _inside(base, src, f"{where}, parameter binding source")
                if not ssv.is_file():
                    raise SspError(f"{where}: parameter binding source {src!r}: no such file")
                sets.append(_parameter_set(_parse(ssv, f"{label}: {src}", "SystemStructureParameterValues.xsd"),
                                           f"{label}: {src}"))
            else:
                ps = b.find("ssd:ParameterValues/ssv:ParameterSet", NS)
                if ps is not None:
                    sets.append(_parameter_set(ps, f"{where}, inline parameter set {ps.get('name')!r}"))
        comps.append(ComponentXml(name, source, fmu_path, hint, connectors, sets))
    conns = []
    for c in system.iterfind("ssd:Connections/ssd:Connection", NS):
        ends = (c.get("startElement"), c.get("startConnector"), c.get("endElement"), c.get("endConnector"))
        if ends[0] is None or ends[2] is None:
            raise SspError(f"{label}: connection {ends[1]!r} -> {ends[3]!r}: connections to the system's own "
                           "connectors are not supported")
        if c.find("ssc:LinearTransformation", NS) is not None or c.find("ssc:BooleanMappingTransformation",
                                                                        NS) is not None:
            raise SspError(f"{label}: connection {ends[0]}.{ends[1]} -> {ends[2]}.{ends[3]}: transformations are "
                           "not supported")
        conns.append(ends)
    de = root.find("ssd:DefaultExperiment", NS)
    start = _float(de.get("startTime", "0"), f"{label}: DefaultExperiment startTime") if de is not None else 0.0
    stop = None
    if de is not None and de.get("stopTime") is not None:
        stop = _float(de.get("stopTime"), f"{label}: DefaultExperiment stopTime")
    return SystemXml(label, comps, conns, start, stop)


def load(path: Path, ws: Workspace) -> SystemXml:
    """Unpack ``path`` (an ``.ssp``, or an ``.ssd`` whose FMU sources lie beside it) into ``ws`` and
    read it; every FMU it names is unpacked too (``SystemXml.unpacked``)."""
    path = Path(path)
    label = str(path)
    if not path.is_file():
        raise SspError(f"{label}: no such file")
    if path.suffix.lower() == ".ssd":
        base, ssd = path.parent, path
    else:
        if not zipfile.is_zipfile(path):
            raise SspError(f"{label}: not an .ssp (zip) archive")
        base = ws.extract(path, "ssp", label)
        ssd = base / "SystemStructure.ssd"
        if not ssd.is_file():
            raise SspError(f"{label}: the archive has no SystemStructure.ssd")
    system = read_ssd(ssd, base, label)
    for k, c in enumerate(system.components):
        if c.source in system.unpacked:
            continue
        if not c.fmu_path.is_file():
            raise SspError(f"{label}: component {c.name!r}: source {c.source!r}: no such file")
        system.unpacked[c.source] = ws.extract(c.fmu_path, f"fmu{k}", f"{label}: {c.source}")
    return system
