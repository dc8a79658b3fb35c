"""The study's numbers are unchanged: a 100 s study run of both regimes against a recording.

``tests/data/study_100s_reference.parquet`` holds, for both regimes, every column the study
records (the plant's true attitude and rate, every estimator instance's ``q_hat``, the
convergence instances' diagnostics) at t = 0.5, 1.5, ..., 99.5 s (half-way between two ADCS
updates, where the estimators differ most from each other), recorded with the code before the
study's data moved to ``data/paper/``. The test plans the study exactly as ``lctsim study
--duration 100`` does (``orchestrator.study.plan``, the study system's SSP archives, every
table), runs it, and requires every recorded value to be equal bit for bit on the platform the
recording was made on (its OpenBLAS kernel set and package versions, kept in the file's metadata), and
equal to ``platform_key.CROSS_PLATFORM_ATOL`` elsewhere (``platform_key`` says why the last bits
depend on the CPU).

Rewrite the recording only for a change meant to move the study's numbers:
``python tests/cosim/test_study_reference.py``.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pytest
from platform_key import compare, largest_difference, platform_key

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

    table = pq.read_table(REFERENCE)
    recorded_on = json.loads(table.schema.metadata[b"platform"])
    ref = table.to_pydict()
    got = study_columns(tmp_path)
    assert sorted(got) == sorted(ref)
    print(f"recorded on {recorded_on}; this platform {platform_key()}; "
          f"largest |diff| {largest_difference(ref, got):.3g}")
    problem = compare(ref, got, recorded_on)
    assert problem is None, problem


def _record() -> None:
    import tempfile

    import pyarrow as pa
    import pyarrow.parquet as pq

    with tempfile.TemporaryDirectory() as d:
        cols = study_columns(Path(d))
    REFERENCE.parent.mkdir(parents=True, exist_ok=True)
    table = pa.table(cols).replace_schema_metadata({"platform": json.dumps(platform_key())})
    pq.write_table(table, REFERENCE, compression="zstd")
    print(f"wrote {REFERENCE} ({len(cols)} columns, {REFERENCE.stat().st_size / 1e3:.0f} kB)")


if __name__ == "__main__":
    sys.exit(_record())
