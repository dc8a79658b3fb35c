"""What receives a run's rows: each observer has ``append(block)`` (rows x ``plan.columns``) and
knows nothing of the others or of FMI. The results file is :class:`orchestrator.results.RunWriter`."""

from __future__ import annotations

import numpy as np


class MemoryRecorder:
    """Keeps every row in memory (tests, benchmarks and short runs)."""

    def __init__(self, n_columns: int):
        self._blocks: list[np.ndarray] = []
        self._n = n_columns

    def append(self, block: np.ndarray) -> None:
        self._blocks.append(block)

    def rows(self) -> np.ndarray:
        return np.concatenate(self._blocks) if self._blocks else np.zeros((0, self._n))


class Progress:
    """Calls ``callback(t_s)`` with the time of the last complete row, at most once per ``every_s``
    of simulated time."""

    def __init__(self, callback, time_column: int = 0, every_s: float = 1.0):
        self.callback, self.col, self.every, self.last = callback, time_column, every_s, None

    def append(self, block: np.ndarray) -> None:
        t = float(block[-1, self.col])
        if self.last is None or t - self.last >= self.every:
            self.last = t
            self.callback(t)
