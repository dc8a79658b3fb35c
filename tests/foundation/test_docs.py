"""The repository's own documents: the interface tables equal the FMUs' model descriptions, and
no file points outside the repository (to notes a clone lacks, or to tracker numbers)."""

from __future__ import annotations

import re
import subprocess
from pathlib import Path

from orchestrator import interface_doc, native

ROOT = Path(__file__).resolve().parents[2]
THIS = "tests/foundation/test_docs.py"
"""This file, whose pattern names what it looks for."""


def test_interface_tables_equal_the_built_fmus(built_fmus):
    text = interface_doc.DOC.read_text()
    written = interface_doc.generated_section(text)
    fmu_dir = built_fmus["CubeSatPlant"].parent
    assert written == interface_doc.variables_md(fmu_dir).strip("\n"), \
        "docs/interface.md differs from the FMUs: run `python -m orchestrator.interface_doc`"
    # every variable of every FMU has its row (name, causality, type, start, description)
    for mi in interface_doc.MODEL_IDENTIFIERS:
        section = text.split(f"### `{mi}`", 1)[1].split("###", 1)[0]
        for name, causality, typ, _, desc in interface_doc.variable_rows(built_fmus[mi]):
            assert f"| `{name}` | {causality} | {typ} |" in section, (mi, name)
            assert desc.replace("|", "\\|") in section, (mi, name)


def test_native_twins_declare_the_same_variables(built_fmus):
    native.build_native_all(echo=lambda *_: None)
    for mi in interface_doc.MODEL_IDENTIFIERS[1:]:
        assert interface_doc.variable_rows(native.fmu_path(mi)) == interface_doc.variable_rows(built_fmus[mi]), mi


def test_a_drifted_document_is_caught_and_rewritten(built_fmus, tmp_path):
    """The comparison can fail: a copy of the document with one description changed differs from
    the FMUs' tables, and ``write`` puts the FMUs' text back (the rest of the document kept)."""
    fmu_dir = built_fmus["CubeSatPlant"].parent
    doc = tmp_path / "interface.md"
    text = interface_doc.DOC.read_text()
    assert "| true body rate, B frame, rad/s |" in text
    doc.write_text(text.replace("| true body rate, B frame, rad/s |", "| true body rate, deg/s |", 1))
    assert interface_doc.generated_section(doc.read_text()) != interface_doc.variables_md(fmu_dir).strip("\n")
    assert interface_doc.write(fmu_dir, doc) is True
    assert doc.read_text() == text
    assert interface_doc.write(fmu_dir, doc) is False


OUTSIDE = re.compile(r"shared/|(?<!docs/)\b(?-i:ICD|NOTES)\.md\b|\bissues? #?\d+\b|\bissue-\d+", re.IGNORECASE)
def test_no_file_points_outside_the_repository():
    files = subprocess.run(["git", "ls-files"], cwd=ROOT, capture_output=True, text=True, check=True).stdout.split()
    hits = []
    for f in files:
        if f.endswith((".parquet", ".fmu", ".ssp", ".png")) or f == THIS:
            continue
        path = ROOT / f
        if not path.is_file():
            continue
        try:
            text = path.read_text()
        except UnicodeDecodeError:
            continue
        hits += [f"{f}:{n}: {line.strip()}" for n, line in enumerate(text.splitlines(), 1) if OUTSIDE.search(line)]
    assert not hits, "\n".join(hits)


def test_the_readme_types_no_result_and_names_the_reports_sections():
    """The README's "Where the results differ" section points at the report's computed sections
    instead of repeating results (which would go stale without notice): no degree, ratio or factor
    figure in it, and every section it names in quotes is a heading the report writes."""
    import re

    text = (ROOT / "README.md").read_text()
    section = text.split("### Where the results differ from the paper", 1)[1].split("\n## ", 1)[0]
    assert not re.search(r"\d\s*(°|×|x\b|%)", section.replace("2×", "")), section
    report = (ROOT / "orchestrator" / "report.py").read_text()
    named = [" ".join(n.split()) for n in re.findall(r'"([^"]+)"', section)]
    assert len(named) == 3
    for name in named:
        assert f"## {name}" in report, name
