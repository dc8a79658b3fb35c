"""The study's numbers are unchanged: a 100 s study run of both regimes against a recording.

``tests/data/study_100s_reference.parquet`` holds, for both regimes, every column the study
records (the plant's true attitude and rate, every estimator instance's ``q_hat``, the
convergence instances' diagnostics) at t = 0.5, 1.5, ..., 99.5 s (half-way between two ADCS
updates, where the estimators differ most from each other), recorded with the code before the
study's data moved to ``data/paper/``. The test plans the study exactly as ``lctsim study
--duration 100`` does (``orchestrator.study.plan``, the study system's SSP archives, every
table), runs it, and requires every recorded value to be equal bit for bit.

Rewrite the recording only for a change meant to move the study's numbers:
``python tests/cosim/test_study_reference.py``.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

pytestmark = pytest.mark.fmu

REFERENCE = Path(__file__).resolve().parent.parent / "data" / "study_100s_reference.parquet"
DURATION_S = 100.0
ROWS = slice(100, None, 200)
"""The rows kept: t = 0.5 s, then every second (200 Hz rows)."""


def study_columns(out_dir: Path) -> dict[str, np.ndarray]:
    """Run the study's tasks for :data:`DURATION_S` and return ``{"<regime>/<column>": values}``."""
    from orchestrator import study
    from orchestrator.build import FMU_DIR
    from orchestrator.results import RunData

    tasks = study.plan(FMU_DIR, DURATION_S)
    results = study.run_study(tasks, out_dir, window_s=25.0, jobs=2)
    bad = {n: r.get("error") for n, r in results.items() if r["status"] != "ok"}
    assert not bad, bad
    out = {}
    for t in tasks:
        data = RunData.load(out_dir / "runs" / f"{t.name}.parquet")
        for c in data.columns:
            out[f"{t.name}/{c}"] = np.asarray(data.col(c))[ROWS]
    return out


def test_study_numbers_equal_the_recording(tmp_path, full_system):
    import pyarrow.parquet as pq

    ref = pq.read_table(REFERENCE).to_pydict()
    got = study_columns(tmp_path)
    assert sorted(got) == sorted(ref)
    differ = [c for c in ref if not np.array_equal(np.asarray(ref[c]), got[c])]
    assert not differ, f"{len(differ)} columns differ from the recording, e.g. {differ[:3]}: " + \
        f"max |diff| {max(np.max(np.abs(np.asarray(ref[c]) - got[c])) for c in differ):.3g}"


def _record() -> None:
    import tempfile

    import pyarrow as pa
    import pyarrow.parquet as pq

    with tempfile.TemporaryDirectory() as d:
        cols = study_columns(Path(d))
    REFERENCE.parent.mkdir(parents=True, exist_ok=True)
    pq.write_table(pa.table(cols), REFERENCE, compression="zstd")
    print(f"wrote {REFERENCE} ({len(cols)} columns, {REFERENCE.stat().st_size / 1e3:.0f} kB)")


if __name__ == "__main__":
    sys.exit(_record())
