"""The variable tables of ``docs/interface.md``, written from the FMUs' model descriptions.

``python -m orchestrator.interface_doc`` rewrites the part of ``docs/interface.md`` between its
``BEGIN VARIABLES`` and ``END VARIABLES`` markers from the built FMUs in ``fmus/`` (run
``lctsim build`` first); a test regenerates it and requires it equal to the file, so the
document cannot drift from what the FMUs declare. The prose around the markers (conventions,
frames, step semantics) is written by hand.
"""

from __future__ import annotations

import re
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
DOC = ROOT / "docs" / "interface.md"
BEGIN = "<!-- BEGIN VARIABLES: written by `python -m orchestrator.interface_doc` from fmus/*.fmu -->"
END = "<!-- END VARIABLES -->"
MODEL_IDENTIFIERS = ("CubeSatPlant", "EstimatorDiscretization", "EstimatorExtrapolation", "EstimatorPropagation",
                     "EstimatorUsque", "EstimatorUsquesd")
CAUSALITY_ORDER = ("output", "input", "parameter")
_ELEMENT = re.compile(r"^(.*)\[(\d+)\]$")


def _start(v) -> str:
    return "" if v.start is None else str(v.start)


def variable_rows(fmu: Path) -> list[tuple[str, str, str, str, str]]:
    """(name, causality, type, start, description) per variable of ``fmu``'s model description,
    a vector ``x[1]..x[n]`` whose elements share causality, type and description as one row
    ``x[1..n]`` with its starts as a list."""
    from fmpy import read_model_description

    rows: list[list] = []
    for v in read_model_description(str(fmu)).modelVariables:
        m = _ELEMENT.match(v.name)
        base, index = (m.group(1), int(m.group(2))) if m else (v.name, None)
        last = rows[-1] if rows else None
        if (index is not None and last and last[0] == base and last[5] == index - 1
                and last[1:4] == [v.causality, v.type, v.description or ""]):
            last[4].append(_start(v))
            last[5] = index
            continue
        rows.append([base, v.causality, v.type, v.description or "", [_start(v)], index])
    out = []
    for base, causality, typ, desc, starts, index in rows:
        name = base if index is None else f"{base}[1..{index}]" if index > 1 else f"{base}[1]"
        start = starts[0] if index is None else "[" + ", ".join(starts) + "]" if any(starts) else ""
        out.append((name, causality, typ, start, desc))
    return out


def _cell(text: str) -> str:
    return text.replace("|", "\\|")


def variables_md(fmu_dir: Path) -> str:
    """The generated section: one table per FMU, outputs, inputs, then parameters."""
    parts = []
    for mi in MODEL_IDENTIFIERS:
        rows = sorted(variable_rows(Path(fmu_dir) / f"{mi}.fmu"), key=lambda r: CAUSALITY_ORDER.index(r[1])
                      if r[1] in CAUSALITY_ORDER else len(CAUSALITY_ORDER))
        parts += [f"### `{mi}`", "", "| Name | Causality | Type | Start | Description (unit, frame; valid range) |",
                  "| --- | --- | --- | --- | --- |"]
        parts += [f"| `{n}` | {c} | {t} | {_cell(s)} | {_cell(d)} |" for n, c, t, s, d in rows]
        parts.append("")
    return "\n".join(parts)


def generated_section(text: str) -> str:
    """The part of ``docs/interface.md``'s text between the markers."""
    try:
        return text.split(BEGIN, 1)[1].split(END, 1)[0].strip("\n")
    except IndexError:
        raise ValueError(f"{DOC} lacks the markers {BEGIN!r} ... {END!r}") from None


def write(fmu_dir: Path = ROOT / "fmus", doc: Path = DOC) -> bool:
    """Rewrite the generated section of ``doc``; True if it changed."""
    text = doc.read_text()
    old = generated_section(text)
    new = variables_md(fmu_dir).strip("\n")
    if old == new:
        return False
    head, rest = text.split(BEGIN, 1)
    doc.write_text(head + BEGIN + "\n\n" + new + "\n\n" + END + rest.split(END, 1)[1])
    return True


if __name__ == "__main__":
    missing = [mi for mi in MODEL_IDENTIFIERS if not (ROOT / "fmus" / f"{mi}.fmu").is_file()]
    if missing:
        sys.exit(f"error: no built FMU for {', '.join(missing)} in fmus/: run `lctsim build` first")
    print(f"{'rewrote' if write() else 'unchanged:'} {DOC}")
