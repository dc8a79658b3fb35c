"""Running an SSP system of FMI 2.0 co-simulation FMUs: the entry points of the co-simulation core.

:func:`run` keeps the rows in memory (tests, benchmarks, short runs); :func:`run_to_file` streams
them into a results file (:mod:`orchestrator.results`). Both go the same way: the ``.ssp`` is
unpacked into a private folder and read (:mod:`orchestrator.cosim.ssp_loader`), checked into a
plan against the FMUs' model descriptions before any FMU is loaded (:mod:`orchestrator.cosim.plan`),
and stepped by one or more processes running the one loop (:mod:`orchestrator.cosim.algorithm`,
:mod:`orchestrator.cosim.parallel`); the folder is removed at the end, whatever the ending.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from orchestrator.cosim.fmu_access import CosimError
from orchestrator.cosim.plan import Plan, make_plan
from orchestrator.cosim.ssp_loader import SspError, Workspace, load

__all__ = ["CosimError", "Interrupted", "Recording", "RunConfig", "SspError", "run", "run_to_file"]


class Interrupted(CosimError):
    """The run was stopped by Ctrl-C (SIGINT) or SIGTERM; ``time_s`` is its last complete row's."""


@dataclass
class RunConfig:
    ssp: Path
    """An ``.ssp`` archive, or an ``.ssd`` whose FMU sources lie beside it."""
    scenario: str | None = None
    """Parameter set name (default: each component's first binding)."""
    stop_time_s: float | None = None
    """Default: the ``.ssd`` default experiment's stop time."""
    start_time_s: float | None = None
    """Default: the ``.ssd`` default experiment's start time (0)."""
    components: list[str] | None = None
    """Components to run (default all); connections to a left-out component are dropped."""
    overrides: dict[str, dict[str, object]] = field(default_factory=dict)
    """Start values on top of the parameter set: component name (or ``"*"``: every component
    that has the variable) -> {variable: value (a string is parsed by the variable's type)}."""
    periods_s: dict[str, float] = field(default_factory=dict)
    """Step sizes replacing the ``.ssd`` hints, by component name."""
    outputs: list[str] | None = None
    """``component.variable`` columns to record (default every output; the source values the
    sinks receive are always recorded)."""
    progress: object = None
    """Called as ``progress(t_s)`` about once per simulated second."""
    workers: int = 1
    """Processes that step the components. n > 1: the sources (the plant) and the first sinks in
    one, the last ``len(sinks) // n`` sinks of the ``.ssd`` order in each of the n - 1 others,
    unless ``partition`` says otherwise. The results are identical."""
    partition: list[list[str]] | None = None
    """Names of the sinks of each worker process (one list per worker), instead of the default."""


@dataclass
class Recording:
    """An in-memory run: column names, rows, facts (``meta``) and wall-clock figures."""

    columns: list[str]
    data: np.ndarray
    nrows: int = 0
    meta: dict = field(default_factory=dict)
    timing: dict = field(default_factory=dict)
    error: str | None = None

    @property
    def rows(self) -> np.ndarray:
        return self.data[: self.nrows]

    def col(self, name: str) -> np.ndarray:
        return self.rows[:, self.columns.index(name)]

    def block(self, prefix: str, n: int) -> np.ndarray:
        """Columns ``prefix[1..n]`` as an (nrows, n) array."""
        idx = [self.columns.index(f"{prefix}[{i}]") for i in range(1, n + 1)]
        return self.rows[:, idx]


def plan_of(cfg: RunConfig, ws: Workspace) -> Plan:
    """Unpack and read ``cfg.ssp`` into ``ws`` and check it into a plan (no FMU is loaded)."""
    system = load(cfg.ssp, ws)
    return make_plan(system, parameter_set=cfg.scenario, stop_time_s=cfg.stop_time_s,
                     start_time_s=cfg.start_time_s, components=cfg.components, overrides=cfg.overrides,
                     periods_s=cfg.periods_s, outputs=cfg.outputs, workers=cfg.workers, partition=cfg.partition)


def _execute(cfg: RunConfig, make_observers):
    from orchestrator.cosim import parallel
    from orchestrator.cosim.observers import Progress

    with Workspace() as ws:
        plan = plan_of(cfg, ws)
        observers = make_observers(plan)
        if cfg.progress is not None:
            observers.append(Progress(cfg.progress, plan.columns.index("time")))
        outcome = parallel.execute(plan, ws.dir, observers)
    return plan, outcome


def _raise_for(outcome, attach=None):
    if outcome.status == "ok":
        return
    if outcome.status == "interrupted":
        t = outcome.last_time_s
        err = Interrupted(f"interrupted at t = {t:.6f} s" if t is not None else "interrupted before the first row",
                          None, "interrupt", None, t)
    else:
        err = outcome.error
    err.recording = attach
    raise err


def run(cfg: RunConfig) -> Recording:
    """Run one co-simulation, rows in memory. On failure or interrupt the :class:`CosimError`
    raised carries the rows recorded until then as ``err.recording``."""
    from orchestrator.cosim.observers import MemoryRecorder

    mem = []

    def observers(plan):
        mem.append(MemoryRecorder(len(plan.columns)))
        return [mem[0]]

    plan, outcome = _execute(cfg, observers)
    rows = mem[0].rows()
    rec = Recording(list(plan.columns), rows, len(rows), dict(plan.meta), outcome.timing,
                    None if outcome.error is None else str(outcome.error))
    _raise_for(outcome, rec)
    return rec


def run_to_file(cfg: RunConfig, path: Path):
    """Run one co-simulation streaming its rows into the results file ``path``
    (:class:`orchestrator.results.RunWriter`); the file is closed and readable whatever the
    ending. Returns ``(plan, outcome)``; the outcome's ``status`` is ``ok``, ``failed`` or
    ``interrupted`` (nothing is raised for those; a bad system raises :class:`SspError` before
    any FMU is loaded)."""
    from orchestrator.results import RunWriter

    writers = []

    def observers(plan):
        writers.append(RunWriter(path, plan.columns))
        return [writers[0]]

    try:
        plan, outcome = _execute(cfg, observers)
    finally:
        for w in writers:
            w.close()
    return plan, outcome
