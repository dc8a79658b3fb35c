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
import zipfile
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


def write_npz(path: Path, columns: list[str], rows: np.ndarray, level: int = 1) -> Path:
    """A ``numpy.load``-able archive, reproducible byte for byte (fixed member timestamps)."""
    path = Path(path)
    tmp = path.with_suffix(".npz.tmp")
    with zipfile.ZipFile(tmp, "w", compression=zipfile.ZIP_DEFLATED, compresslevel=level) as zf:
        for j, name in enumerate(columns):
            buf = io.BytesIO()
            np.lib.format.write_array(buf, np.ascontiguousarray(rows[:, j]), allow_pickle=False)
            info = zipfile.ZipInfo(f"{name}.npy", date_time=_EPOCH)
            info.compress_type = zipfile.ZIP_DEFLATED
            info.external_attr = 0o644 << 16
            zf.writestr(info, buf.getvalue(), compresslevel=level)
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
              csv_period_s: float = 0.05) -> dict[str, Path]:
    """Write the four files of one run; return their paths by kind."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    stride = 1
    if record_period_s:
        stride = max(1, round(csv_period_s / record_period_s))
    paths = {
        "npz": write_npz(out_dir / f"{name}.npz", columns, rows),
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
