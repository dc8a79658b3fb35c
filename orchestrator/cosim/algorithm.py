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
    returns the next such block (None: group 0 stopped).
    """
    base, t0_ticks, n_ticks, rec_period = plan.base, plan.t0_ticks, plan.n_ticks, plan.rec_period
    src_real, src_int = plan.src_real, plan.src_int
    names = plan.groups[g]
    comps = [c for c in plan.components if c.name in names]
    index = {c.name: k for k, c in enumerate(plan.components)}
    sources = [c for c in comps if c.is_source]
    sinks = [c for c in comps if not c.is_source]
    feeding = g == 0 and len(plan.groups) > 1
    fed = g != 0

    # Every array handed to C below is allocated once; its address is taken once
    # (``.ctypes.data`` costs ~1 µs a call).
    keep: list = []

    def addr(a):
        keep.append(a)
        return a.ctypes.data

    n_real_src, n_int_src = len(src_real), len(src_int)
    scratch = np.zeros(max(n_real_src, 1))
    iscratch = np.zeros(max(n_int_src, 1), dtype=np.int32)
    src_reads = []   # (instance, component, vr addr, n, value addr, int vr addr, n int, int value addr, crumb)
    for src in sources:
        i = inst[src.name]
        real_vr = {v.name: v.vr for v in src.real_outputs}
        int_vr = {v.name: v.vr for v in src.int_outputs}
        rk = [k for k, (c, _) in enumerate(src_real) if c == src.name]
        ik = [k for k, (c, _) in enumerate(src_int) if c == src.name]
        rvr = np.array([real_vr[src_real[k][1]] for k in rk], dtype=np.uint32)
        ivr = np.array([int_vr[src_int[k][1]] for k in ik], dtype=np.uint32)
        src_reads.append((i, i.component, addr(rvr), len(rk), addr(scratch[rk[0]:]) if rk else 0,
                          addr(ivr), len(ik), addr(iscratch[ik[0]:]) if ik else 0, crumb_code(index[src.name], 0)))

    columns = plan.group_columns(g)
    head = 1 + n_real_src + n_int_src if g == 0 else 0
    block = np.zeros((ROWS_PER_BLOCK, max(len(columns), 1)))
    row_bytes = block.strides[0]
    block_addr = addr(block)
    sink_reads = []
    col = head
    for s in sinks:
        i = inst[s.name]
        sink_reads.append((i, i.component, addr(np.array([v.vr for v in s.real_outputs], dtype=np.uint32)),
                           block_addr + col * 8, len(s.real_outputs), crumb_code(index[s.name], _GET_REAL)))
        col += len(s.real_outputs)
    feed = np.zeros((FEED_PER_BLOCK, n_real_src + n_int_src))

    # Sink inputs: index arrays into the scratch rows, value arrays per sink.
    real_key = {k: j for j, k in enumerate(src_real)}
    int_key = {k: j for j, k in enumerate(src_int)}
    sink_sets = {}
    for s in sinks:
        i = inst[s.name]
        rin, iin = [], []
        for se, sc, ee, ec in plan.connections:
            if ee == s.name:
                var = s.inputs[ec]
                (rin if var.type == "Real" else iin).append(
                    (real_key[(se, sc)] if var.type == "Real" else int_key[(se, sc)], var.vr))
        rin.sort()  # by position in the scratch row (the set's value order follows it)
        ridx = np.array([a for a, _ in rin], dtype=np.intp)
        ivals = np.zeros(len(iin), dtype=np.int32)
        rvr = np.array([b for _, b in rin], dtype=np.uint32)
        ivr = np.array([b for _, b in iin], dtype=np.uint32)
        if len(rin) and bool((np.diff(ridx) == 1).all()):
            rvals = scratch[ridx[0]:ridx[-1] + 1]   # a view: the set reads the row itself
            gather = None
        else:
            rvals = np.zeros(len(rin))
            gather = ridx
        code = crumb_code(index[s.name], 0)
        sink_sets[s.name] = (i, i.component, gather, rvals, addr(rvr), len(rin), addr(rvals) if len(rin) else 0,
                             np.array([a for a, _ in iin], dtype=np.intp), ivals, addr(ivr), len(iin), addr(ivals),
                             rvr, ivr, code)

    # Schedule over one hyper-period of base steps. The read points are those of the whole
    # plan (a recording point or a point where any sink is due), so that every group reads the
    # same sequence of source values.
    hyper = 1
    for c in plan.components:
        hyper = math.lcm(hyper, c.period // base)
    all_sinks = [c for c in plan.components if not c.is_source]
    phases = []
    for k in range(hyper):
        tick = k * base
        record = tick % rec_period == 0
        read = record or any(tick % c.period == 0 for c in all_sinks)
        due = [c for c in comps if tick % c.period == 0]
        phases.append((read, record, [sink_sets[c.name] for c in due if not c.is_source],
                       [(inst[c.name], inst[c.name].component, c.period * TICK_S, crumb_code(index[c.name], _DO_STEP))
                        for c in due]))

    step_ns = {c.name: 0 for c in comps}
    io_ns = {c.name: 0 for c in comps}
    n_steps = {c.name: 0 for c in comps}
    perf = time.perf_counter_ns
    check_every = max(1, 1_000_000 // base)   # about once per simulated second
    n_base = n_ticks // base
    rows_out, feed_out, feed_in, stop_requested = link.rows_out, link.feed_out, link.feed_in, link.stop_requested
    brow = 0          # row within the block
    frow = 0          # row within the feed block
    fin, fin_n, fin_pos = None, 0, 0
    # Integer inputs are sent only when they change (sample-and-hold: an FMU input keeps the
    # value last set); ``adcs_count`` changes once per ADCS period.
    int_sent = {c.name: None for c in sinks}
    result = {"stopped_at_row": None}
    rows_done = 0
    int_now = b""

    def flush():
        nonlocal brow
        if brow:
            rows_out(block[:brow])
            brow = 0

    def fail(i, call, st, t_s, variable=None):
        var = f" of {variable}" if variable else ""
        flush()
        if feeding:
            feed_out(feed[:frow])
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

    take = np.take
    wall0 = perf()
    for k in range(n_base + 1):
        read, record, setters, steppers = phases[k % hyper]
        t = (t0_ticks + k * base) * TICK_S
        last = k == n_base
        crumb[1] = k
        if read or last:
            if fed:
                if fin_pos == fin_n:
                    fin = feed_in()
                    if fin is None:          # group 0 stopped before this point
                        result["stopped_at_row"] = rows_done
                        break
                    fin_n, fin_pos = len(fin), 0
                f = fin[fin_pos]
                scratch[:n_real_src] = f[:n_real_src]
                iscratch[:n_int_src] = f[n_real_src:]
                fin_pos += 1
            else:
                for i, comp, rvr, nr, rbuf, ivr, ni, ibuf, code in src_reads:
                    a = perf()
                    if nr:
                        crumb[0] = code + _GET_REAL
                        st = i.get_real(comp, rvr, nr, rbuf)
                        if st:
                            raise fail(i, "fmi2GetReal", st, t)
                    if ni:
                        crumb[0] = code + _GET_INT
                        st = i.get_int(comp, ivr, ni, ibuf)
                        if st:
                            raise fail(i, "fmi2GetInteger", st, t)
                    io_ns[i.name] += perf() - a
                if feeding:
                    fr = feed[frow]
                    fr[:n_real_src] = scratch[:n_real_src]
                    fr[n_real_src:] = iscratch[:n_int_src]
                    frow += 1
                    if frow == FEED_PER_BLOCK:
                        feed_out(feed)
                        frow = 0
            int_now = iscratch.tobytes()
        if record or last:
            r = block[brow]
            if head:
                r[0] = t
                r[1:1 + n_real_src] = scratch[:n_real_src]
                r[1 + n_real_src:head] = iscratch[:n_int_src]
            off = brow * row_bytes
            for i, comp, vra, a0, n, code in sink_reads:
                a = perf()
                crumb[0] = code
                st = i.get_real(comp, vra, n, a0 + off)
                io_ns[i.name] += perf() - a
                if st:
                    raise fail(i, "fmi2GetReal", st, t)
            brow += 1
            rows_done += 1
            if brow == ROWS_PER_BLOCK:
                rows_out(block)
                brow = 0
            if last:
                break
        for (i, comp, ridx, rvals, rvr, nr, rva, iidx, ivals, ivr, ni, iva, rvr_a, ivr_a,
             code) in setters:
            a = perf()
            if ridx is not None:
                take(scratch, ridx, out=rvals)
            crumb[0] = code + _SET_REAL
            st = i.set_real(comp, rvr, nr, rva)
            if st:
                raise fail(i, "fmi2SetReal", st, t, find_bad_set(i, i.set_real, rvr_a, rvals))
            if ni and int_sent[i.name] != int_now:
                take(iscratch, iidx, out=ivals)
                crumb[0] = code + _SET_INT
                st = i.set_int(comp, ivr, ni, iva)
                if st:
                    raise fail(i, "fmi2SetInteger", st, t, find_bad_set(i, i.set_int, ivr_a, ivals))
                int_sent[i.name] = int_now
            io_ns[i.name] += perf() - a
        for i, comp, h, code in steppers:
            a = perf()
            crumb[0] = code
            st = i.do_step(comp, t, h, 1)
            step_ns[i.name] += perf() - a
            n_steps[i.name] += 1
            if st:
                raise fail(i, "fmi2DoStep", st, t)
        if k % check_every == 0 and not fed and stop_requested():
            result["stopped_at_row"] = rows_done
            break
    crumb[0] = 0
    wall = (perf() - wall0) * 1e-9
    flush()
    if feeding and frow:
        feed_out(feed[:frow])
    result.update({
        "rows": rows_done,
        "wall_s": wall,
        "components": {c.name: {"steps": n_steps[c.name], "period_s": c.period * TICK_S,
                                "do_step_us": step_ns[c.name] / 1e3 / max(n_steps[c.name], 1),
                                "get_set_us": io_ns[c.name] / 1e3 / max(n_steps[c.name], 1)} for c in comps},
    })
    return result
