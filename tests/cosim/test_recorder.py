"""The run files' ``.npz`` archives: what numpy and zipfile read back, and the shared-column cache."""

from __future__ import annotations

import zipfile

import numpy as np

from orchestrator import recorder


def test_npz_reads_back_and_is_reproducible(tmp_path):
    rng = np.random.default_rng(3)
    rows = np.column_stack([np.arange(1000) * 0.005, rng.normal(size=(1000, 3)), np.repeat(rng.normal(size=10), 100)])
    cols = ["time", "plant.q_true[1]", "plant.q_true[2]", "usque.q_hat[1]", "adcs.held"]
    a = recorder.write_npz(tmp_path / "a.npz", cols, rows)
    b = recorder.write_npz(tmp_path / "b.npz", cols, rows)
    assert a.read_bytes() == b.read_bytes()
    with zipfile.ZipFile(a) as zf:
        assert zf.testzip() is None
        assert [i.filename for i in zf.infolist()] == [f"{c}.npy" for c in cols]
        assert all(i.date_time == (1980, 1, 1, 0, 0, 0) and i.compress_type == zipfile.ZIP_DEFLATED
                   for i in zf.infolist())
    with np.load(a) as z:
        for j, c in enumerate(cols):
            np.testing.assert_array_equal(z[c], rows[:, j])
    data = recorder.RunData.load(a)
    assert data.columns == cols and np.array_equal(data.rows, rows)


def test_views_share_compressed_columns(tmp_path):
    rows = np.column_stack([np.arange(500.0), np.sin(np.arange(500.0)), np.cos(np.arange(500.0))])
    cache = {}
    recorder.write_npz(tmp_path / "main.npz", ["time", "plant.x", "usque.q"], rows, keys=[0, 1, 2], cache=cache)
    assert len(cache) == 3
    # a view with another name for column 2 and without column 1 reuses the members
    view = recorder.write_npz(tmp_path / "view.npz", ["time", "usque.q"], rows[:, [0, 2]], keys=[0, 2], cache=cache)
    assert len(cache) == 3
    with np.load(view) as z:
        np.testing.assert_array_equal(z["usque.q"], rows[:, 2])
        np.testing.assert_array_equal(z["time"], rows[:, 0])
    plain = recorder.write_npz(tmp_path / "plain.npz", ["time", "usque.q"], rows[:, [0, 2]])
    assert plain.read_bytes() == view.read_bytes()


def test_noise_columns_are_stored_and_smooth_ones_deflated(tmp_path):
    n = 200_000  # 1.6 MB per column: above the size from which a column may be stored
    rng = np.random.default_rng(5)
    rows = np.column_stack([np.arange(n) * 0.005, rng.normal(size=n), np.repeat(np.arange(n // 200.0), 200)])
    cols = ["time", "plant.omega_gyro[1]", "plant.adcs_count"]
    path = recorder.write_npz(tmp_path / "mixed.npz", cols, rows)
    with zipfile.ZipFile(path) as zf:
        assert zf.testzip() is None
        kind = {i.filename: i.compress_type for i in zf.infolist()}
        # white noise in float64 does not deflate; a time axis and a held counter do
        assert kind["plant.omega_gyro[1].npy"] == zipfile.ZIP_STORED
        assert kind["time.npy"] == kind["plant.adcs_count.npy"] == zipfile.ZIP_DEFLATED
        assert zf.getinfo("plant.adcs_count.npy").compress_size < 0.1 * n * 8
    with np.load(path) as z:
        for j, c in enumerate(cols):
            np.testing.assert_array_equal(z[c], rows[:, j])
