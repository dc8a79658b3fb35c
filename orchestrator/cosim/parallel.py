"""The processes of a run: stepping processes, one per group of components, and the supervisor.

The supervisor (the calling process) never loads an FMU. It starts one stepping process per group
(:func:`orchestrator.cosim.plan._partition`; group 0 holds the sources) with ``subprocess`` in a
session of its own, so a Ctrl-C to the terminal reaches the supervisor alone. Everything between
the processes goes through pipes (``multiprocessing.connection`` framing on plain OS pipes):

- group 0 sends the source values of each read point to every other group, in blocks; a pipe
  holds at most about a megabyte, so group 0 runs at most a few blocks ahead of the slowest
  group (memory stays flat however long the run);
- every group sends its recorded rows, in blocks, to the supervisor, which puts the rows complete
  in every group side by side and hands them to the observers (in memory, a results file,
  progress);
- the supervisor asks group 0 to stop (Ctrl-C, a failure elsewhere) through a control pipe that
  group 0 polls about once per simulated second; the other groups stop where group 0's values
  end.

A failure in a group (a non-OK status) comes back as a message naming the FMU, the call and the
time. A process that dies (a crashing FMU) is named from its crumb: a 16-byte file in the run's
private folder where the loop keeps the call under way and the step index.
"""

from __future__ import annotations

import fcntl
import json
import mmap
import os
import pickle
import signal
import subprocess
import sys
import time
from collections import deque
from dataclasses import dataclass, field
from multiprocessing.connection import Connection, wait
from pathlib import Path

import numpy as np

from orchestrator.cosim.algorithm import read_crumb
from orchestrator.cosim.fmu_access import CosimError
from orchestrator.cosim.plan import TICK_S, Plan

PIPE_BYTES = 1 << 20
STOP_GRACE_S = 10.0
"""How long the processes may take to stop after being asked before they are killed."""


@dataclass
class Outcome:
    status: str                       # ok, failed, interrupted
    rows: int
    timing: dict
    error: CosimError | None = None
    last_time_s: float | None = None
    group_results: list = field(default_factory=list)


def _pipe():
    r, w = os.pipe()
    for fd in (r, w):
        try:
            fcntl.fcntl(fd, fcntl.F_SETPIPE_SZ, PIPE_BYTES)
        except (OSError, AttributeError):   # a smaller pipe only means more, shorter waits
            pass
    return r, w


class _Interrupt:
    """SIGINT (and SIGTERM) in the supervisor: remember it, let the loop below stop the run."""

    def __init__(self):
        self.hit = False
        self._old = {}

    def __enter__(self):
        import threading

        if threading.current_thread() is threading.main_thread():
            for sig in (signal.SIGINT, signal.SIGTERM):
                self._old[sig] = signal.signal(sig, self._handler)
        return self

    def _handler(self, signum, frame):
        self.hit = True

    def __exit__(self, *exc):
        for sig, old in self._old.items():
            signal.signal(sig, old)


def execute(plan: Plan, workdir: Path, observers: list, interrupt_ok: bool = True) -> Outcome:
    """Run ``plan`` in stepping processes; hand each block of complete rows to every observer's
    ``append(block)`` (columns ``plan.columns``). ``workdir``: the run's private folder."""
    workdir = Path(workdir)
    job = workdir / "plan.pickle"
    job.write_bytes(pickle.dumps(plan))
    n_groups = len(plan.groups)
    procs, rows_conns, ctl_conns, crumbs = [], [], [], []
    feed = [_pipe() for _ in range(n_groups - 1)]
    where = {c: j for j, c in enumerate(plan.columns)}
    # each group's sent columns that are recorded, and where they go
    sel = [np.array([j for j, c in enumerate(plan.group_columns(g)) if c in where], dtype=np.intp)
           for g in range(n_groups)]
    idx = [np.array([where[c] for c in plan.group_columns(g) if c in where], dtype=np.intp) for g in range(n_groups)]
    widths = [len(plan.group_columns(g)) for g in range(n_groups)]
    logs = []
    try:
        for g in range(n_groups):
            rr, rw = _pipe()
            cr, cw = _pipe()
            crumb = workdir / f"crumb{g}"
            crumb.write_bytes(bytes(16))
            crumbs.append(crumb)
            child_fds = [rw, cr] + ([w for _, w in feed] if g == 0 else [feed[g - 1][0]])
            log = open(workdir / f"stderr{g}.txt", "wb")
            logs.append(log)
            procs.append(subprocess.Popen(
                [sys.executable, "-m", "orchestrator.cosim.parallel", str(job), str(g), str(crumb),
                 *map(str, child_fds)],
                pass_fds=child_fds, start_new_session=True, stdin=subprocess.DEVNULL, stdout=log, stderr=log))
            os.close(rw)
            os.close(cr)
            rows_conns.append(Connection(rr, writable=False))
            ctl_conns.append(Connection(cw, readable=False))
        for r, w in feed:
            os.close(r)
            os.close(w)
        feed = []
        return _supervise(plan, procs, rows_conns, ctl_conns, crumbs, sel, idx, widths, observers, workdir)
    finally:
        for r, w in feed:
            os.close(r)
            os.close(w)
        for p in procs:
            if p.poll() is None:
                p.kill()
                p.wait()
        for c in rows_conns + ctl_conns:
            c.close()
        for log in logs:
            log.close()


def _supervise(plan, procs, rows_conns, ctl_conns, crumbs, sel, idx, widths, observers, workdir) -> Outcome:
    n_groups = len(procs)
    pending = [deque() for _ in range(n_groups)]
    have = [0] * n_groups
    final: list = [None] * n_groups
    open_conns = {c: g for g, c in enumerate(rows_conns)}
    error: CosimError | None = None
    total = 0
    last_t = None
    stop_sent_at = None
    ncols = len(plan.columns)
    t_col = plan.columns.index("time")

    def ask_stop():
        nonlocal stop_sent_at
        if stop_sent_at is None:
            stop_sent_at = time.monotonic()
            for c in ctl_conns:
                try:
                    c.send_bytes(b"stop")
                except OSError:
                    pass

    def merge():
        nonlocal total, last_t
        n = min(have)
        if n == 0:
            return
        out = np.empty((n, ncols))
        for g in range(n_groups):
            need, at = n, 0
            while need:
                blk = pending[g][0]
                take = min(need, len(blk))
                out[at:at + take, idx[g]] = blk[:take, sel[g]]
                if take == len(blk):
                    pending[g].popleft()
                else:
                    pending[g][0] = blk[take:]
                need -= take
                at += take
            have[g] -= n
        total += n
        last_t = float(out[-1, t_col])
        for o in observers:
            o.append(out)

    with _Interrupt() as intr:
        while open_conns:
            if intr.hit:
                ask_stop()
            if stop_sent_at is not None and time.monotonic() - stop_sent_at > STOP_GRACE_S:
                for p in procs:
                    if p.poll() is None:
                        p.kill()
            for conn in wait(list(open_conns), timeout=0.1):
                g = open_conns[conn]
                try:
                    msg = conn.recv_bytes()
                except (EOFError, OSError):
                    del open_conns[conn]
                    if final[g] is None:
                        err = _crash_error(plan, g, procs[g], crumbs[g], workdir)
                        final[g] = {"ok": False, "error": err.as_dict()}
                        error = error or err
                        ask_stop()
                    continue
                kind, body = msg[:1], msg[1:]
                if kind == b"R":
                    blk = np.frombuffer(body, dtype=np.float64).reshape(-1, widths[g]) if widths[g] else \
                        np.zeros((len(body) // 8, 0))
                    pending[g].append(blk)
                    have[g] += len(blk)
                    merge()
                elif kind == b"F":
                    final[g] = json.loads(body)
                    if not final[g].get("ok"):
                        e = final[g]["error"]
                        err = CosimError(e["message"], e.get("component"), e.get("call"), e.get("variable"),
                                         e.get("time_s"))
                        if error is None:
                            error = err
                        ask_stop()
        for p in procs:
            try:
                p.wait(timeout=STOP_GRACE_S)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()
        interrupted = intr.hit
    timing = _timing(plan, final)
    status = "failed" if error is not None else "interrupted" if interrupted else "ok"
    if status == "ok" and total != plan.n_rows:
        status = "failed"
        error = CosimError(f"the run ended after {total} of {plan.n_rows} rows without a reason given")
    return Outcome(status, total, timing, error, last_t, final)


def _crash_error(plan: Plan, g: int, proc, crumb: Path, workdir: Path) -> CosimError:
    try:
        code = proc.wait(timeout=STOP_GRACE_S)
    except subprocess.TimeoutExpired:
        proc.kill()
        code = proc.wait()
    raw = crumb.read_bytes()
    c, k = np.frombuffer(raw[:16], dtype=np.int64) if len(raw) >= 16 else (0, 0)
    comp, call, t = read_crumb(int(c), int(k), plan)
    how = f"signal {signal.Signals(-code).name}" if code < 0 else f"exit code {code}"
    log = (workdir / f"stderr{g}.txt")
    tail = ""
    if log.is_file():
        lines = [x for x in log.read_text(errors="replace").splitlines() if x.strip()]
        if lines:
            tail = f"; its last output: {lines[-1][:200]}"
    if comp is None:
        return CosimError(f"the process stepping {', '.join(plan.groups[g])} died ({how}) outside an FMU call{tail}",
                          plan.groups[g][0], "process", None, None)
    mi = plan.comp(comp).model_identifier
    when = plan.start_time_s if call in ("load", "initialise") else t
    return CosimError(f"{comp} ({mi}): the process stepping it died ({how}) in {call} at t = {when:.6f} s{tail}",
                      comp, call, None, when)


def _timing(plan: Plan, final: list) -> dict:
    comps, walls = {}, []
    for f in final:
        if f and f.get("timing"):
            comps.update(f["timing"]["components"])
            walls.append(f["timing"]["wall_s"])
    wall = max(walls) if walls else 0.0
    simulated = plan.n_ticks * TICK_S
    return {"wall_s": wall, "simulated_s": simulated,
            "real_time_factor": simulated / wall if wall > 0 else None,
            "components": {c.name: comps[c.name] for c in plan.components if c.name in comps},
            "workers": len(plan.groups), "partition": [list(g) for g in plan.groups]}


# -- a stepping process -----------------------------------------------------------------------------------
class _Link:
    def __init__(self, rows: Connection, ctl: Connection, feeds_out: list[Connection], feed_in: Connection | None,
                 width: int):
        self.rows, self.ctl, self.feeds, self.fin, self.width = rows, ctl, feeds_out, feed_in, width
        self.broken = False

    def rows_out(self, block):
        self.rows.send_bytes(b"R" + block.tobytes())

    def feed_out(self, block):
        for c in self.feeds:
            try:
                c.send_bytes(b"R" + block.tobytes())
            except OSError:    # that group has gone (its failure reaches the supervisor itself)
                self.broken = True

    def feed_in(self):
        try:
            msg = self.fin.recv_bytes()
        except (EOFError, OSError):
            return None
        if msg[:1] != b"R":
            return None
        return np.frombuffer(msg[1:], dtype=np.float64).reshape(-1, self.width)

    def stop_requested(self) -> bool:
        return self.broken or self.ctl.poll()

    def end_feeds(self):
        for c in self.feeds:
            try:
                c.send_bytes(b"E")
            except OSError:
                pass


def _child(job: str, g: int, crumb_path: str, fds: list[int]) -> None:  # pragma: no cover - a child process
    from orchestrator.cosim import algorithm

    signal.signal(signal.SIGINT, signal.SIG_IGN)
    plan: Plan = pickle.loads(Path(job).read_bytes())
    with open(crumb_path, "r+b") as f:
        mm = mmap.mmap(f.fileno(), 16)
    crumb = memoryview(mm).cast("q")   # (call under way, step index); a store is ~40 ns
    rows = Connection(fds[0], readable=False)
    ctl = Connection(fds[1], writable=False)
    if g == 0:
        feeds, fin = [Connection(fd, readable=False) for fd in fds[2:]], None
    else:
        feeds, fin = [], Connection(fds[2], writable=False)
    link = _Link(rows, ctl, feeds, fin, len(plan.src_real) + len(plan.src_int))
    instances = []
    result: dict = {"ok": False}
    try:
        instances, inst = algorithm.load(plan, g, crumb)
        timing = algorithm.run_group(plan, g, inst, link, crumb)
        result = {"ok": True, "timing": timing}
    except CosimError as err:
        result = {"ok": False, "error": err.as_dict()}
    except (BrokenPipeError, ConnectionError):   # the supervisor has gone: nothing to report to
        os._exit(1)
    except BaseException as err:  # noqa: BLE001 - reported to the supervisor, which names it
        comp, call, t = algorithm.read_crumb(int(crumb[0]), int(crumb[1]), plan)
        where = f"{comp or plan.groups[g][0]}: {type(err).__name__} in {call or 'the master'} at t = {t:.6f} s"
        result = {"ok": False, "error": {"message": f"{where}: {err}", "component": comp, "call": call or "master",
                                         "time_s": t}}
    finally:
        link.end_feeds()
        for i in instances:
            i.free()
    try:
        rows.send_bytes(b"F" + json.dumps(result).encode())
    except OSError:
        pass
    # pythonfmu's exit-time teardown may abort the interpreter after the work is done
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(0)


if __name__ == "__main__":  # pragma: no cover - the stepping process's entry point
    _child(sys.argv[1], int(sys.argv[2]), sys.argv[3], [int(x) for x in sys.argv[4:]])
