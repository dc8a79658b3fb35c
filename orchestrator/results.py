"""A run's results on disk (knows nothing of FMI).

Per run ``<name>`` in the output folder:

- ``<name>.parquet``: every recorded column at the full rate (``time``, ``plant.q_true[1]``,
  ``usque.q_hat[1]``, ...), float64, written in row groups as the run goes (memory stays flat
  however long the run), each column byte-stream-split and zstd-compressed (lossless);
- ``<name>.json``: the summary: what ran (system, parameters, periods), its status (``ok``,
  ``failed`` with the message, or ``interrupted``), the number of rows, the metrics the caller
  adds, and which data file and columns hold its rows (``data``);
- ``<name>.timing.json``: wall-clock figures (they differ from run to run, so they are kept out
  of the other files, which are byte-for-byte reproducible for a given seed);
- ``<name>.csv`` only on request: the columns thinned to one row every ``csv_period_s``.

Why Parquet (through pyarrow) and not HDF5: a column is read alone (the metrics and figures
read a few of a run's hundreds of columns), pandas, polars, DuckDB, Spark and Dask read it
without plugins, and the per-run metrics tables of Monte Carlo campaigns on Dask are naturally
Parquet datasets beside the runs, queried with the same tools. Byte-stream-split plus zstd is
part of the Parquet standard, whereas HDF5's standard filters stop at shuffle plus gzip
(zstd needs a plugin other tools would have to install). The file's footer is written when the
writer closes, which the supervisor does on every ending it sees (success, failure, Ctrl-C,
a crashed FMU process), since the FMUs never run in the writing process.

A *view* is a result that reads its columns from another result's data file under other names
(the study's results share one run's file): its summary's ``data`` names the file and lists
its columns, in order, each with the file's column it reads.
"""

from __future__ import annotations

import json
import queue
import threading
from pathlib import Path

import numpy as np

ROWS_PER_GROUP = 16384
"""Rows per Parquet row group (82 s of a 200 Hz recording); the unit a writer keeps in memory. The
writer also keeps each row group's metadata for the file's footer (about 60 kB for 75 columns):
with 8192 rows that grew the writer by 5 MiB per simulated hour, with 16384 by half that."""


def _jsonable(x):
    if isinstance(x, dict):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if isinstance(x, np.ndarray):
        return _jsonable(x.tolist())
    if isinstance(x, np.generic):
        return _jsonable(x.item())
    if isinstance(x, Path):
        return str(x)
    if isinstance(x, float) and not np.isfinite(x):
        return None
    return x


def write_json(path: Path, obj) -> Path:
    path = Path(path)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(_jsonable(obj), indent=1, sort_keys=True) + "\n")
    tmp.replace(path)
    return path


def _schema(columns):
    import pyarrow as pa

    return pa.schema([pa.field(c, pa.float64(), nullable=False) for c in columns])


class RunWriter:
    """Streams rows into ``path`` (Parquet): :meth:`append` blocks of rows, then :meth:`close`.
    Row groups are compressed and written by a thread of their own while rows keep coming; the
    file appears under its name only when closed (before, it is ``<path>.part``)."""

    def __init__(self, path: Path, columns: list[str], rows_per_group: int = ROWS_PER_GROUP):
        import pyarrow.parquet as pq

        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.columns = list(columns)
        self.rows = 0
        self._part = self.path.with_name(self.path.name + ".part")
        self._writer = pq.ParquetWriter(str(self._part), _schema(self.columns), compression="zstd",
                                        compression_level=3, use_dictionary=False, use_byte_stream_split=True,
                                        write_statistics=False, store_schema=False)
        self._group = rows_per_group
        self._buf = np.empty((rows_per_group, len(self.columns)))
        self._n = 0
        self._queue: queue.Queue = queue.Queue(maxsize=1)
        self._error: BaseException | None = None
        self._thread = threading.Thread(target=self._drain, daemon=True)
        self._thread.start()

    def _drain(self):
        import pyarrow as pa

        while True:
            rows = self._queue.get()
            if rows is None:
                return
            if self._error is None:
                try:
                    arrays = [pa.array(rows[:, j]) for j in range(rows.shape[1])]
                    self._writer.write_table(pa.Table.from_arrays(arrays, schema=self._writer.schema))
                except BaseException as exc:  # noqa: BLE001 - raised again in close()
                    self._error = exc

    def append(self, block: np.ndarray) -> None:
        at = 0
        while at < len(block):
            take = min(len(block) - at, self._group - self._n)
            self._buf[self._n:self._n + take] = block[at:at + take]
            self._n += take
            at += take
            if self._n == self._group:
                self._queue.put(self._buf)
                self._buf = np.empty_like(self._buf)
                self._n = 0
        self.rows += len(block)

    def close(self) -> Path:
        if self._n:
            self._queue.put(self._buf[:self._n].copy())
            self._n = 0
        self._queue.put(None)
        self._thread.join()
        self._writer.close()
        if self._error is not None:
            raise self._error
        self._part.replace(self.path)
        return self.path


def write_rows(path: Path, columns: list[str], rows: np.ndarray) -> Path:
    """All rows at once (tests, small runs)."""
    w = RunWriter(path, columns)
    w.append(np.asarray(rows, dtype=np.float64).reshape(-1, len(columns)))
    return w.close()


def write_csv(data_path: Path, csv_path: Path, period_s: float, columns: list[str] | None = None,
              names: list[str] | None = None) -> Path:
    """The data file's ``columns`` (default all) thinned to one row every ``period_s`` (by the
    ``time`` column), row group by row group; ``names``: their header (default the columns')."""
    import pyarrow.parquet as pq

    pf = pq.ParquetFile(str(data_path))
    columns = columns or pf.schema_arrow.names
    t_next = None
    with open(csv_path, "w") as f:
        f.write(",".join(names or columns) + "\n")
        for k in range(pf.num_row_groups):
            tab = pf.read_row_group(k, columns=columns)
            rows = np.column_stack([tab.column(c).to_numpy() for c in columns])
            t = tab.column("time").to_numpy() if "time" in columns else np.arange(len(rows)) * period_s
            keep = []
            for j, tj in enumerate(t):
                if t_next is None or tj >= t_next - 1e-9:
                    keep.append(j)
                    t_next = tj + period_s
            if keep:
                np.savetxt(f, rows[keep], delimiter=",", fmt="%.12g")
    return Path(csv_path)


class RunData:
    """A run's columns: ``columns``, ``col(name)``, ``block(prefix, n)``, ``summary``.

    In memory (``RunData(columns, rows)``) or read from a written result (:meth:`load`), whose
    columns are read from the file one at a time, when first asked for."""

    def __init__(self, columns: list[str], rows: np.ndarray | None = None, summary: dict | None = None,
                 source=None, mapping: dict | None = None):
        self.columns = list(columns)
        self._rows = rows
        self.summary = summary or {}
        self._index = {c: j for j, c in enumerate(self.columns)}
        self._file = source
        self._map = mapping or {}
        self._cache: dict[str, np.ndarray] = {}

    @classmethod
    def load(cls, path: Path) -> RunData:
        """A result by its summary (``<name>.json``) or its data file (``<name>.parquet``)."""
        import pyarrow.parquet as pq

        path = Path(path)
        js = path if path.suffix == ".json" else path.with_suffix(".json")
        summary = json.loads(js.read_text()) if js.is_file() else {}
        data = summary.get("data") or {}
        file = js.parent / data["file"] if data.get("file") else path.with_suffix(".parquet")
        pf = pq.ParquetFile(str(file))
        if data.get("columns"):   # [[this result's column, the file's column], ...] in order
            mapping = dict(data["columns"])
            columns = list(mapping)
        else:
            columns = list(pf.schema_arrow.names)
            mapping = {c: c for c in columns}
        return cls(columns, None, summary, pf, mapping)

    @classmethod
    def open(cls, file: Path, mapping: dict | None = None, summary: dict | None = None) -> RunData:
        """The columns of the data file ``file``; ``mapping``: this result's column -> the file's."""
        import pyarrow.parquet as pq

        pf = pq.ParquetFile(str(file))
        mapping = dict(mapping) if mapping else {c: c for c in pf.schema_arrow.names}
        return cls(list(mapping), None, summary, pf, mapping)

    @property
    def rows(self) -> np.ndarray:
        if self._rows is None:
            self._rows = np.column_stack([self.col(c) for c in self.columns]) if self.columns else np.zeros((0, 0))
        return self._rows

    def has(self, name: str) -> bool:
        return name in self._index

    def col(self, name: str) -> np.ndarray:
        if self._rows is not None:
            return self._rows[:, self._index[name]]
        if name not in self._index:
            raise KeyError(name)
        c = self._cache.get(name)
        if c is None:
            c = self._cache[name] = self._file.read(columns=[self._map[name]]).column(0).to_numpy()
        return c

    def block(self, prefix: str, n: int) -> np.ndarray:
        """Columns ``prefix[1..n]`` as an (rows, n) array, column-major (what ``rows[:, idx]`` gives:
        numpy's vectorised maths can round differently on another layout, and the metrics must
        come out the same to the bit whether a run is read from memory or from its file)."""
        cols = [self.col(f"{prefix}[{i}]") for i in range(1, n + 1)]
        out = np.empty((len(cols[0]), n), order="F")
        for j, c in enumerate(cols):
            out[:, j] = c
        return out

    def __len__(self) -> int:
        return len(self._rows) if self._rows is not None else self._file.metadata.num_rows

    def components(self) -> list[str]:
        seen = []
        for c in self.columns:
            if "." in c:
                comp = c.split(".", 1)[0]
                if comp not in seen:
                    seen.append(comp)
        return seen
