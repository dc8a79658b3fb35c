"""The run files: Parquet streamed in row groups, read back by pyarrow alone, views, CSV on request."""

from __future__ import annotations

import json

import numpy as np
import pyarrow.parquet as pq

from orchestrator import results


def _rows(n=3000, seed=3):
    rng = np.random.default_rng(seed)
    return np.column_stack([np.arange(n) * 0.005, rng.normal(size=(n, 3)), np.repeat(rng.normal(size=n // 100), 100)])


COLS = ["time", "plant.q_true[1]", "plant.q_true[2]", "usque.q_hat[1]", "plant.adcs_count"]


def test_rows_streamed_in_blocks_read_back_exactly_in_row_groups(tmp_path):
    rows = _rows()
    w = results.RunWriter(tmp_path / "r.parquet", COLS, rows_per_group=1000)
    for k in range(0, len(rows), 256):    # the supervisor's block size
        w.append(rows[k:k + 256])
    assert not (tmp_path / "r.parquet").exists() and (tmp_path / "r.parquet.part").exists()
    w.close()
    pf = pq.ParquetFile(tmp_path / "r.parquet")      # a plain pyarrow reader, as other tools would
    assert pf.metadata.num_row_groups == 3 and pf.metadata.num_rows == 3000
    assert pf.schema_arrow.names == COLS
    for j, c in enumerate(COLS):
        np.testing.assert_array_equal(pf.read(columns=[c]).column(0).to_numpy(), rows[:, j])
    col = pf.metadata.row_group(0).column(1)
    assert col.compression == "ZSTD" and "BYTE_STREAM_SPLIT" in col.encodings
    # a held column compresses to a fraction; white noise barely
    sizes = {pf.metadata.row_group(0).column(j).path_in_schema: pf.metadata.row_group(0).column(j).total_compressed_size
             for j in range(len(COLS))}
    assert sizes["plant.adcs_count"] < 0.1 * 8000 < 0.8 * 8000 < sizes["plant.q_true[1]"]


def test_the_same_rows_give_the_same_bytes(tmp_path):
    a = results.write_rows(tmp_path / "a.parquet", COLS, _rows())
    b = results.write_rows(tmp_path / "b.parquet", COLS, _rows())
    assert a.read_bytes() == b.read_bytes()


def test_a_view_reads_another_results_file_under_its_own_names(tmp_path):
    rows = _rows()
    results.write_rows(tmp_path / "run.parquet", COLS, rows)
    results.write_json(tmp_path / "view.json", {"data": {"file": "run.parquet", "columns": [
        ["time", "time"], ["usque.q_hat[1]", "plant.q_true[2]"]]}})
    v = results.RunData.load(tmp_path / "view.json")
    assert v.columns == ["time", "usque.q_hat[1]"] and len(v) == 3000
    np.testing.assert_array_equal(v.col("usque.q_hat[1]"), rows[:, 2])
    whole = results.RunData.load(tmp_path / "run.parquet")
    assert whole.columns == COLS
    blk = whole.block("plant.q_true", 2)
    # the layout of rows[:, idx], so that vectorised metrics round alike from memory and from file
    assert blk.flags.f_contiguous and np.array_equal(blk, rows[:, [1, 2]])
    assert np.array_equal(results.RunData(COLS, rows).block("plant.q_true", 2), blk)


def test_csv_export_thins_by_time(tmp_path):
    rows = _rows()
    results.write_rows(tmp_path / "run.parquet", COLS, rows)
    path = results.write_csv(tmp_path / "run.parquet", tmp_path / "run.csv", 0.05)
    lines = path.read_text().splitlines()
    assert lines[0] == ",".join(COLS) and len(lines) == 1 + 300
    back = np.loadtxt(path, delimiter=",", skiprows=1)
    np.testing.assert_allclose(back, rows[::10], rtol=1e-11)
    assert json.dumps(results._jsonable({"x": np.float64(np.inf)})) == '{"x": null}'
