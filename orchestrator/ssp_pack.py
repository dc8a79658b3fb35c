"""Pack the SSP description and the built FMUs into ``.ssp`` archives (``fmus/<scenario>.ssp``,
and ``fmus/study_<regime>.ssp`` for the study system).

An archive holds ``SystemStructure.ssd`` (written with the archive's scenario as the default,
i.e. first, parameter set: see ``orchestrator.ssp_gen``), every ``.ssv`` parameter set and the
FMUs under ``resources/``. Archives are byte-for-byte reproducible (fixed member order and
timestamps) and rewritten only when their content changes.
"""

from __future__ import annotations

import io
import zipfile
from pathlib import Path

from orchestrator import ssp_gen

ROOT = ssp_gen.ROOT
FMU_DIR = ROOT / "fmus"
_EPOCH = (1980, 1, 1, 0, 0, 0)


def archive_bytes(files: dict[str, bytes]) -> bytes:
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w") as zf:
        for name in sorted(files):
            info = zipfile.ZipInfo(name, date_time=_EPOCH)
            info.compress_type = zipfile.ZIP_STORED if name.endswith(".fmu") else zipfile.ZIP_DEFLATED
            info.external_attr = 0o644 << 16
            zf.writestr(info, files[name])
    return buf.getvalue()


def pack(out: Path, scenario: str = "dynamic", fmu_paths: dict[str, Path] | None = None,
         include: tuple[str, ...] | None = None, study: bool = False, **periods) -> Path:
    """Write one ``.ssp`` archive whose default parameter set is ``scenario``.

    ``fmu_paths`` maps model identifiers to FMU files (default ``fmus/<ModelIdentifier>.fmu``);
    ``periods`` (``plant_period_s``, ``estimator_period_s``, ``stop_time_s``) and ``include`` (a
    subset of the components, for tests) go to the generator. ``study``: the study system
    (``ssp_gen.study_ssd_tree``; ``scenario`` is then a regime).
    """
    out = Path(out)
    if study:
        files = ssp_gen.generate_study(scenario, include=include, **periods)
        comps = ssp_gen.study_components()
    else:
        files = ssp_gen.generate(default_scenario=scenario, include=include, **periods)
        comps = ssp_gen.components()
    missing = []
    for c in comps:
        if (include is not None and c.name not in include) or c.source in files:
            continue
        path = Path((fmu_paths or {}).get(c.model_identifier, FMU_DIR / f"{c.model_identifier}.fmu"))
        if not path.is_file():
            missing.append(str(path))
            continue
        files[c.source] = path.read_bytes()
    if missing:
        raise FileNotFoundError("cannot pack the SSP: missing FMU(s) " + ", ".join(missing)
                                + " (run `lctsim build`)")
    data = archive_bytes(files)
    if not (out.is_file() and out.read_bytes() == data):
        out.parent.mkdir(parents=True, exist_ok=True)
        tmp = out.with_suffix(".ssp.tmp")
        tmp.write_bytes(data)
        tmp.replace(out)
    return out


def pack_all(out_dir: Path = FMU_DIR, echo=print, **kw) -> list[Path]:
    """One archive per scenario of ``ssp_gen.SCENARIO_ORDER``, and ``study_<regime>.ssp`` per regime."""
    paths = []
    for sc in ssp_gen.SCENARIO_ORDER:
        p = pack(Path(out_dir) / f"{sc}.ssp", scenario=sc, **kw)
        echo(f"packed {p}")
        paths.append(p)
    for regime in ssp_gen.STUDY_REGIMES:
        p = pack(Path(out_dir) / f"study_{regime}.ssp", scenario=regime, study=True, **kw)
        echo(f"packed {p}")
        paths.append(p)
    from orchestrator.native import pack_native_all  # the same archives with the native estimator FMUs

    paths += pack_native_all(out_dir, echo=echo, **kw)
    return paths


if __name__ == "__main__":
    pack_all()
