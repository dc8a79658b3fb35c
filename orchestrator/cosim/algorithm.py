"""The master algorithm: one loop, run by every stepping process of a run on its group of components.

Time is an integer count of 1 µs ticks (docs/interface.md); every component's period is a whole number of
ticks and the loop advances by their greatest common divisor. At a communication point t
(deterministic; sample-and-hold between points):

1. read the outputs of the sources (the components no connection feeds: the plant), which hold
   their values at t;
2. if t is a recording point, record the sources' outputs at t and every sink's outputs (their
   estimates at t, from their last step);
3. set the inputs of every sink due at t from the sources' outputs at t;
4. step every component due at t from t by its period, in the ``.ssd`` order.

This matches the estimators' step semantics: the inputs of a step from t are the sensor samples
taken at t; an estimator corrects with them, then propagates to t + h.

The steps 1-4 run in C (``loop.c``, through :mod:`.native_loop`), the loop's only home: this
module builds the tables it walks (the FMUs' function pointers, value references, the buffers and
the schedule's phases) and handles what it returns for: a full block of rows or of source values,
the next fed block, the stop check, the end, a non-OK status.

Processes. Group 0 holds the sources (and the sinks not dealt elsewhere); it sends the source
values of every read point to the other groups, in blocks, through ``link``. Another group runs
this same loop with its sources replaced by those blocks: sinks never feed back, so its FMUs
receive the same values in the same order as in a one-process run and the results are identical.
Each group sends its recorded rows in blocks; :mod:`.parallel` puts them side by side.

Failures. A non-OK status raises :class:`CosimError` naming the component, the call (and the
variable of a rejected set), the time and the FMU's last log messages, after the rows recorded
up to then were sent. ``crumb`` (two int64 in a file shared with the supervisor) holds the call
under way and the step index, so that a crash of the process itself can be named too.
"""

from __future__ import annotations

import ctypes
import math
import time

import numpy as np

from orchestrator.cosim.fmu_access import STATUS, CosimError, Instance
from orchestrator.cosim.plan import TICK_S, Plan

CALLS = ("", "load", "initialise", "fmi2GetReal", "fmi2GetInteger", "fmi2SetReal", "fmi2SetInteger", "fmi2DoStep")
_GET_REAL, _GET_INT, _SET_REAL, _SET_INT, _DO_STEP = range(3, 8)
ROWS_PER_BLOCK = 256
"""Rows per block sent to the supervisor (1.28 s of a 200 Hz recording)."""
FEED_PER_BLOCK = 200


def crumb_code(comp_index: int, call: int) -> int:
    return (comp_index + 1) * 16 + call


def read_crumb(code: int, k: int, plan: Plan) -> tuple[str | None, str, float]:
    """(component, call, time) of a crumb."""
    comp = plan.components[code // 16 - 1].name if code >= 16 else None
    call = CALLS[code % 16] if code % 16 < len(CALLS) else "?"
    return comp, call, (plan.t0_ticks + k * plan.base) * TICK_S


def load(plan: Plan, g: int, crumb) -> tuple[list[Instance], dict]:
    """Instantiate, parameterise and initialise group ``g``'s FMUs (the caller frees them)."""
    instances = []
    index = {c.name: k for k, c in enumerate(plan.components)}
    try:
        for name in plan.groups[g]:
            comp = plan.comp(name)
            crumb[0] = crumb_code(index[name], 1)
            instances.append(Instance(comp))
        for inst in instances:
            crumb[0] = crumb_code(index[inst.name], 2)
            for var, value in plan.comp(inst.name).starts:
                inst.set_start(var, value)
            inst.initialise(plan.start_time_s, plan.stop_time_s)
        crumb[0] = 0
    except BaseException:
        for inst in instances:
            inst.free()
        raise
    return instances, {i.name: i for i in instances}


def run_group(plan: Plan, g: int, inst: dict[str, Instance], link, crumb) -> dict:
    """Step group ``g`` from start to stop (or until ``link.stop_requested()``); returns its timing.

    ``link``: ``rows_out(block)`` receives the recorded rows (``plan.group_columns(g)``), group 0's
    ``feed_out(block)`` the source values of each read point, another group's ``feed_in()``
    returns the next such block (None: group 0 stopped). The steps themselves run in
    ``loop.c`` (:mod:`.native_loop`) over the tables built here; it comes back at each event.
    """
    from orchestrator.cosim import native_loop as nl

    base, rec_period = plan.base, plan.rec_period
    src_real, src_int = plan.src_real, plan.src_int
    names = plan.groups[g]
    comps = [c for c in plan.components if c.name in names]
    slot = {c.name: j for j, c in enumerate(comps)}
    index = {c.name: k for k, c in enumerate(plan.components)}
    sources = [c for c in comps if c.is_source]
    sinks = [c for c in comps if not c.is_source]
    feeding = g == 0 and len(plan.groups) > 1
    fed = g != 0
    keep: list = []      # every array whose address the loop holds

    def addr(a):
        keep.append(a)
        return a.ctypes.data if a.size else 0

    def fptr(fn):
        return ctypes.cast(fn, ctypes.c_void_p).value

    n_real_src, n_int_src = len(src_real), len(src_int)
    scratch = np.zeros(max(n_real_src, 1))
    iscratch = np.zeros(max(n_int_src, 1), dtype=np.int32)
    srcs = (nl.SrcOp * max(len(sources), 1))()
    for j, src in enumerate(sources):
        i = inst[src.name]
        real_vr = {v.name: v.vr for v in src.real_outputs}
        int_vr = {v.name: v.vr for v in src.int_outputs}
        rk = [k for k, (c, _) in enumerate(src_real) if c == src.name]
        ik = [k for k, (c, _) in enumerate(src_int) if c == src.name]
        rvr = np.array([real_vr[src_real[k][1]] for k in rk], dtype=np.uint32)
        ivr = np.array([int_vr[src_int[k][1]] for k in ik], dtype=np.uint32)
        srcs[j] = nl.SrcOp(i.component, fptr(i.get_real), fptr(i.get_int), addr(rvr), len(rk),
                           addr(scratch[rk[0]:]) if rk else 0, addr(ivr), len(ik), addr(iscratch[ik[0]:]) if ik else 0,
                           crumb_code(index[src.name], 0), slot[src.name])

    columns = plan.group_columns(g)
    head = 1 + n_real_src + n_int_src if g == 0 else 0
    block = np.zeros((ROWS_PER_BLOCK, max(len(columns), 1)))
    recs = (nl.RecOp * max(len(sinks), 1))()
    col = head
    for j, s in enumerate(sinks):
        i = inst[s.name]
        recs[j] = nl.RecOp(i.component, fptr(i.get_real),
                           addr(np.array([v.vr for v in s.real_outputs], dtype=np.uint32)), len(s.real_outputs),
                           col, crumb_code(index[s.name], _GET_REAL), slot[s.name])
        col += len(s.real_outputs)
    feed = np.zeros((FEED_PER_BLOCK, n_real_src + n_int_src))

    # Sink inputs: index arrays into the scratch rows, value arrays per sink.
    real_key = {k: j for j, k in enumerate(src_real)}
    int_key = {k: j for j, k in enumerate(src_int)}
    sets = (nl.SetOp * max(len(sinks), 1))()
    set_index, set_arrays = {}, []
    for j, s in enumerate(sinks):
        i = inst[s.name]
        rin, iin = [], []
        for se, sc, ee, ec in plan.connections:
            if ee == s.name:
                var = s.inputs[ec]
                (rin if var.type == "Real" else iin).append(
                    (real_key[(se, sc)] if var.type == "Real" else int_key[(se, sc)], var.vr))
        rin.sort()  # by position in the scratch row (the set's value order follows it)
        ridx = np.array([a for a, _ in rin], dtype=np.int64)
        ivals = np.zeros(len(iin), dtype=np.int32)
        rvr = np.array([b for _, b in rin], dtype=np.uint32)
        ivr = np.array([b for _, b in iin], dtype=np.uint32)
        if len(rin) and bool((np.diff(ridx) == 1).all()):
            rvals = scratch[ridx[0]:ridx[-1] + 1]   # a slice: the set reads the row itself
            gather = 0
        else:
            rvals = np.zeros(len(rin))
            gather = addr(ridx)
        sets[j] = nl.SetOp(i.component, fptr(i.set_real), fptr(i.set_int), gather, len(rin), addr(rvr), addr(rvals),
                           addr(np.array([a for a, _ in iin], dtype=np.int64)), len(iin), addr(ivr), addr(ivals),
                           addr(np.zeros(max(n_int_src, 1), dtype=np.int32)), 0, crumb_code(index[s.name], 0),
                           slot[s.name])
        set_index[s.name] = j
        set_arrays.append((i, rvr, rvals, ivr, ivals))
    steps = (nl.StepOp * max(len(comps), 1))()
    for j, c in enumerate(comps):
        i = inst[c.name]
        steps[j] = nl.StepOp(i.component, fptr(i.do_step), c.period * TICK_S, crumb_code(index[c.name], _DO_STEP),
                             slot[c.name])

    # Schedule over one hyper-period of base steps. The read points are those of the whole
    # plan (a recording point or a point where any sink is due), so that every group reads the
    # same sequence of source values.
    hyper = 1
    for c in plan.components:
        hyper = math.lcm(hyper, c.period // base)
    all_sinks = [c for c in plan.components if not c.is_source]
    phases = (nl.Phase * hyper)()
    for k in range(hyper):
        tick = k * base
        record = tick % rec_period == 0
        read = record or any(tick % c.period == 0 for c in all_sinks)
        due = [c for c in comps if tick % c.period == 0]
        set_list = np.array([set_index[c.name] for c in due if not c.is_source], dtype=np.int64)
        step_list = np.array([slot[c.name] for c in due], dtype=np.int64)
        phases[k] = nl.Phase(read, record, len(set_list), len(step_list), addr(set_list), addr(step_list))

    n = len(comps)
    step_ns, io_ns, n_steps = (np.zeros(max(n, 1), dtype=np.int64) for _ in range(3))
    if isinstance(crumb, np.ndarray):
        crumb_addr = crumb.ctypes.data
    else:                                   # a writable buffer (the stepping process's mmap)
        crumb_c = (ctypes.c_int64 * 2).from_buffer(crumb)
        crumb_addr = ctypes.addressof(crumb_c)
    x = nl.Ctx(n_base=plan.n_ticks // base, hyper=hyper, base=base, t0_ticks=plan.t0_ticks,
               check_every=max(1, 1_000_000 // base),   # about once per simulated second
               fed=fed, feeding=feeding, head=head, tick_s=TICK_S, n_real_src=n_real_src, n_int_src=n_int_src,
               scratch=addr(scratch), iscratch=addr(iscratch), block=addr(block), row_len=block.shape[1],
               rows_per_block=ROWS_PER_BLOCK, feed=addr(feed), feed_rows=FEED_PER_BLOCK,
               feed_len=n_real_src + n_int_src, fin=0, fin_n=0, fin_pos=0, srcs=ctypes.addressof(srcs),
               nsrc=len(sources), recs=ctypes.addressof(recs), nrec=len(sinks), sets=ctypes.addressof(sets),
               steps=ctypes.addressof(steps), phases=ctypes.addressof(phases), crumb=crumb_addr,
               step_ns=addr(step_ns), io_ns=addr(io_ns), n_steps=addr(n_steps))
    run_steps = nl.run_function()
    px = ctypes.byref(x)
    rows_out, feed_out, feed_in, stop_requested = link.rows_out, link.feed_out, link.feed_in, link.stop_requested
    result = {"stopped_at_row": None}
    fin = None

    def fail(i, call, st, t_s, variable=None):
        var = f" of {variable}" if variable else ""
        if x.brow:
            rows_out(block[:x.brow])
        if feeding:
            feed_out(feed[:x.frow])
        return CosimError(f"{i.label()}: {call}{var} returned {STATUS.get(st, st)} at t = {t_s:.6f} s; FMU log: "
                          f"{i.log_tail()}", i.name, call, variable, t_s)

    def find_bad_set(i, fn, vrs, vals):
        # The batch failed: set one by one to name the variable the FMU rejected.
        for vr, v in zip(vrs, vals):
            one_vr = np.array([vr], dtype=np.uint32)
            one = np.array([v], dtype=vals.dtype)
            if fn(i.component, one_vr.ctypes.data, 1, one.ctypes.data) != 0:
                return next((n for n, var in plan.comp(i.name).inputs.items() if var.vr == vr), str(vr))
        return None

    def failure():
        call, op, st, t = x.fail_call, x.fail_op, x.fail_status, x.fail_t
        if call == _DO_STEP:
            return fail(inst[comps[op].name], "fmi2DoStep", st, t)
        if call in (_GET_REAL, _GET_INT) and op >= 0:
            return fail(inst[sources[op].name], CALLS[call], st, t)
        if call == _GET_REAL:
            return fail(inst[sinks[-1 - op].name], "fmi2GetReal", st, t)
        i, rvr, rvals, ivr, ivals = set_arrays[op]
        if call == _SET_REAL:
            return fail(i, "fmi2SetReal", st, t, find_bad_set(i, i.set_real, rvr, rvals))
        return fail(i, "fmi2SetInteger", st, t, find_bad_set(i, i.set_int, ivr, ivals))

    wall0 = time.perf_counter_ns()
    while True:
        ev = run_steps(px)
        if ev == nl.EV_BLOCK_FULL:
            rows_out(block)
        elif ev == nl.EV_FEED_FULL:
            feed_out(feed)
        elif ev == nl.EV_FEED_NEED:
            fin = feed_in()
            if fin is None:          # group 0 stopped before this point
                result["stopped_at_row"] = x.rows_done
                break
            fin = np.ascontiguousarray(fin, dtype=np.float64)
            x.fin, x.fin_n, x.fin_pos = fin.ctypes.data, len(fin), 0
        elif ev == nl.EV_CHECK:
            if stop_requested():
                result["stopped_at_row"] = x.rows_done
                break
        elif ev == nl.EV_FAIL:
            raise failure()
        else:
            break
    crumb[0] = 0
    wall = (time.perf_counter_ns() - wall0) * 1e-9
    if x.brow:
        rows_out(block[:x.brow])
    if feeding and x.frow:
        feed_out(feed[:x.frow])
    result.update({
        "rows": x.rows_done,
        "wall_s": wall,
        "components": {c.name: {"steps": int(n_steps[j]), "period_s": c.period * TICK_S,
                                "do_step_us": int(step_ns[j]) / 1e3 / max(int(n_steps[j]), 1),
                                "get_set_us": int(io_ns[j]) / 1e3 / max(int(n_steps[j]), 1)}
                       for j, c in enumerate(comps)},
    })
    return result
