"""Writing one run's results to disk (knows nothing of FMI).

Per run ``<name>``:

- ``<name>.npz``: every recorded column at the full recording rate, one float64 array per column
  named as the column (``time``, ``plant.q_true[1]``, ``usque.q_hat[1]``, ...); compressed;
- ``<name>.csv``: the same columns, thinned to one row every ``csv_period_s`` (default 0.05 s), for
  spreadsheets and other tools (the full-rate file is the ``.npz``);
- ``<name>.json``: the summary: what ran (scenario, parameters, periods), its status (``ok`` or
  ``failed`` with the message), the number of rows and any metrics the caller adds;
- ``<name>.timing.json``: wall-clock figures (they differ from run to run, so they are kept
  out of the other three files, which are byte-for-byte reproducible for a given seed).

A failed run writes the rows recorded until the failure, so they stay readable.
"""

from __future__ import annotations

import io
import json
import struct
import zlib
from pathlib import Path

import numpy as np

_EPOCH = (1980, 1, 1, 0, 0, 0)


def _jsonable(x):
    if isinstance(x, dict):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if isinstance(x, np.ndarray):
        return _jsonable(x.tolist())
    if isinstance(x, np.generic):
        return x.item()
    if isinstance(x, Path):
        return str(x)
    if isinstance(x, float) and not np.isfinite(x):
        return None
    return x


def write_json(path: Path, obj) -> Path:
    path = Path(path)
    path.write_text(json.dumps(_jsonable(obj), indent=1, sort_keys=True) + "\n")
    return path


_PROBE_BYTES = 1 << 17
_STORE_ABOVE = 0.9
"""A column whose first 128 KiB deflate to more than this fraction is stored uncompressed: the
noise-like columns (gyro, magnetometer, the filters' rates) gain under 10 % from deflate and
took half of the compression time."""


def _npy_member(column: np.ndarray, level: int) -> tuple[int, int, bytes, int]:
    """One column as a ``.npy`` member: (CRC-32, size, data, zip method: 8 deflate, 0 stored)."""
    buf = io.BytesIO()
    np.lib.format.write_array(buf, np.ascontiguousarray(column), allow_pickle=False)
    raw = buf.getvalue()
    if len(raw) > 4 * _PROBE_BYTES:
        probe = zlib.compressobj(level, zlib.DEFLATED, -15)
        head = probe.compress(raw[:_PROBE_BYTES]) + probe.flush()
        if len(head) > _STORE_ABOVE * _PROBE_BYTES:
            return zlib.crc32(raw), len(raw), raw, 0
    co = zlib.compressobj(level, zlib.DEFLATED, -15)
    return zlib.crc32(raw), len(raw), co.compress(raw) + co.flush(), 8


def _write_zip(path: Path, members: list[tuple[str, int, int, bytes, int]]) -> None:
    """A zip archive of ``(name, crc, size, data, method)`` members (method 8 deflate, 0 stored),
    every timestamp at 1980-01-01 00:00 (what ``zipfile`` writes for ``_EPOCH``), no zip64
    (members < 4 GiB)."""
    dos_time, dos_date = 0, (1 << 5) | 1
    with open(path, "wb") as f:
        central = []
        for name, crc, size, data, method in members:
            if size >= 0xFFFFFFFF or len(data) >= 0xFFFFFFFF:
                raise ValueError(f"{name}: member too large for a zip without zip64")
            bname = name.encode()
            offset = f.tell()
            f.write(struct.pack("<IHHHHHIIIHH", 0x04034B50, 20, 0, method, dos_time, dos_date, crc, len(data), size,
                                len(bname), 0))
            f.write(bname)
            f.write(data)
            central.append(struct.pack("<IHHHHHHIIIHHHHHII", 0x02014B50, (3 << 8) | 20, 20, 0, method, dos_time,
                                       dos_date, crc, len(data), size, len(bname), 0, 0, 0, 0, 0o644 << 16, offset)
                           + bname)
        cd_offset = f.tell()
        for c in central:
            f.write(c)
        f.write(struct.pack("<IHHHHIIH", 0x06054B50, 0, 0, len(members), len(members), f.tell() - cd_offset,
                            cd_offset, 0))


def write_npz(path: Path, columns: list[str], rows: np.ndarray, level: int = 1, keys=None,
              cache: dict | None = None) -> Path:
    """A ``numpy.load``-able archive, reproducible byte for byte (fixed member timestamps).

    ``keys``/``cache``: several archives of the same rows (a run's views) compress each column
    once: ``keys[j]`` names column ``j``'s data (e.g. its index in the run), and ``cache`` keeps
    the compressed members by key between calls (the member name may differ).
    """
    path = Path(path)
    tmp = path.with_suffix(".npz.tmp")
    members = []
    for j, name in enumerate(columns):
        key = None if keys is None or cache is None else (keys[j], len(rows), level)
        m = cache.get(key) if key is not None else None
        if m is None:
            m = _npy_member(rows[:, j], level)
            if key is not None:
                cache[key] = m
        members.append((f"{name}.npy", *m))
    _write_zip(tmp, members)
    tmp.replace(path)
    return path


def write_csv(path: Path, columns: list[str], rows: np.ndarray, stride: int = 1) -> Path:
    path = Path(path)
    sel = rows[::max(1, stride)]
    with open(path, "w") as f:
        f.write(",".join(columns) + "\n")
        if len(sel):
            np.savetxt(f, sel, delimiter=",", fmt="%.12g")
    return path


def write_run(out_dir: Path, name: str, columns: list[str], rows: np.ndarray, summary: dict,
              timing: dict | None = None, record_period_s: float | None = None,
              csv_period_s: float = 0.05, keys=None, cache: dict | None = None) -> dict[str, Path]:
    """Write the four files of one run; return their paths by kind (``keys``, ``cache``: see
    :func:`write_npz`)."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    stride = 1
    if record_period_s:
        stride = max(1, round(csv_period_s / record_period_s))
    paths = {
        "npz": write_npz(out_dir / f"{name}.npz", columns, rows, keys=keys, cache=cache),
        "csv": write_csv(out_dir / f"{name}.csv", columns, rows, stride),
    }
    summary = dict(summary)
    summary.setdefault("rows", int(len(rows)))
    summary.setdefault("csv_period_s", csv_period_s if stride > 1 else record_period_s)
    paths["json"] = write_json(out_dir / f"{name}.json", summary)
    if timing is not None:
        paths["timing"] = write_json(out_dir / f"{name}.timing.json", timing)
    return paths


class RunData:
    """A written run read back: ``columns``, ``col(name)``, ``block(prefix, n)``, ``summary``."""

    def __init__(self, columns: list[str], rows: np.ndarray, summary: dict | None = None):
        self.columns = list(columns)
        self.rows = rows
        self.summary = summary or {}
        self._index = {c: j for j, c in enumerate(self.columns)}

    @classmethod
    def load(cls, npz_path: Path) -> RunData:
        npz_path = Path(npz_path)
        with np.load(npz_path) as z:
            columns = list(z.files)
            rows = np.column_stack([z[c] for c in columns]) if columns else np.zeros((0, 0))
        js = npz_path.with_suffix(".json")
        summary = json.loads(js.read_text()) if js.exists() else {}
        return cls(columns, rows, summary)

    def has(self, name: str) -> bool:
        return name in self._index

    def col(self, name: str) -> np.ndarray:
        return self.rows[:, self._index[name]]

    def block(self, prefix: str, n: int) -> np.ndarray:
        return self.rows[:, [self._index[f"{prefix}[{i}]"] for i in range(1, n + 1)]]

    def components(self) -> list[str]:
        seen = []
        for c in self.columns:
            if "." in c:
                comp = c.split(".", 1)[0]
                if comp not in seen:
                    seen.append(comp)
        return seen
