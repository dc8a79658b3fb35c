"""Value fuzzing of the project's FMUs: hostile inputs, parameters and step sizes, in child processes.

``run(fmu_path, n_cases)`` deals the cases ``0 .. n_cases - 1`` of one FMU to child processes (this file
run as a script with ``--child``), each of which makes every case on a fresh instance (fmpy's
``FMU2Slave`` on one extraction folder) and prints one JSON line when it starts a case and one when it
has finished it. A child that dies (a crash) or goes silent for ``HANG_S`` seconds (a hang) is reported
with the case it was running, and a new child goes on from the next case.

A case (all drawn from ``numpy.random.default_rng([SEED, case, crc32(model identifier)])``):

- ``input``: at one step, one to three Real inputs (or ``adcs_count``) get a hostile value;
- ``step``: one step gets a hostile step size (zero, negative, NaN, inf, 1e-12, 1/300, 1e308, ...);
- ``param``: before initialisation ends, one parameter gets a hostile value (NaN, inf, huge, zero,
  negative, out-of-range integers) or one at the ends of the valid range its description states.

Every case steps ``N_STEPS`` times through a fixed good history (a constant-rate rotation with
plausible sensor values; ``adcs_count`` advancing every 10 steps). What is asserted:

- no fmi2Fatal, no crash, no hang;
- no non-finite Real output after a step that returned fmi2OK (or after initialisation);
- a refused step (fmi2Discard/fmi2Error) leaves every Real output as it was, and after it the same
  step with the good inputs goes on exactly as a control instance fed only the good history (bit for
  bit; for input and step cases with the default parameters);
- an instance whose initialisation reported a bad parameter (an error-level message) refuses every step.
"""

from __future__ import annotations

import json
import math
import os
import queue
import re
import subprocess
import sys
import tempfile
import threading
import time
import zlib
from dataclasses import dataclass, field

SEED = 20261215
N_STEPS = 24
H = 0.005
HANG_S = 60.0
CASES_PER_CHILD = 400

NAN, INF = math.nan, math.inf
HOSTILE_REALS = (NAN, INF, -INF, 0.0, -0.0, -1.0, 1.0, 2.0, 1e308, -1e308, 5e-324, 1e-300, 1e4, -1e4, 1e30, 7.0)
HOSTILE_STEPS = (0.0, -0.0, -H, NAN, INF, -INF, 1e-12, 1.0 / 300.0, 1e308, 1e6, 3600.5, 5e-324, 0.0050000001,
                 2.5, 1e-6, 0.5e-6, 3 * H, 12.5)
HOSTILE_INTS = (-1, 0, 1, 2, 3, 7, -(2**31), 2**31 - 1, 100)
STATUS = ("ok", "warning", "discard", "error", "fatal", "pending")


# -- the child: runs cases, one JSON line each -----------------------------------------------------------
class _Fmu:
    """The model description, the variables and the good history of one FMU."""

    def __init__(self, path, unzipdir):
        import numpy as np
        from fmpy import read_model_description

        self.md = read_model_description(path)
        self.unzipdir = unzipdir
        mv = self.md.modelVariables
        self.vars = {v.name: v for v in mv}
        self.out = [v.valueReference for v in mv if v.causality == "output" and v.type == "Real"]
        self.inputs = [v for v in mv if v.causality == "input" and v.type == "Real"]
        self.in_vr = [v.valueReference for v in self.inputs]
        count = self.vars.get("adcs_count")
        self.count = count if count is not None and count.causality == "input" else None
        self.params = [v for v in mv if v.causality == "parameter" and v.type in ("Real", "Integer")]
        # the good history: a rotation at a constant rate, sensors of plausible size
        w = np.array([0.012, -0.021, 0.017])
        self.good = []
        for k in range(N_STEPS):
            t = k * H
            ang = w * t
            n = float(np.linalg.norm(ang))
            q = np.array([*(math.sin(n / 2) * ang / n), math.cos(n / 2)]) if n > 0 else np.array([0, 0, 0, 1.0])
            vals = []
            for v in self.inputs:
                base, _, idx = v.name.partition("[")
                i = int(idx[:-1]) - 1 if idx else 0
                if base == "q_adcs":
                    vals.append(float(q[i]))
                elif base in ("omega_gyro", "omega_adcs"):
                    sign = -1.0 if base == "omega_gyro" and i < 2 else 1.0  # R_LCT<-B = diag(-1, -1, 1)
                    vals.append(float(sign * w[i] + 1e-4 * math.sin(k + i)))
                elif base in ("b_magn", "b_ref"):
                    vals.append(float(3e-5 * (0.5 + 0.1 * i) + 2e-8 * math.cos(3 * k + i)))
                else:
                    vals.append(float(1e-6 * math.sin(k + 2 * i)))
            self.good.append((vals, 1 + k // 10))

    def ranges(self, var):
        """``(lo, hi)`` of the valid range a parameter's description states (``valid: [lo, hi]``), or None."""
        m = re.search(r"valid: (?:negative \(the preset's value\) or )?(?:integer in )?[\[(]([^,\]]+), ([^\])]+)[\])]",
                      var.description or "")
        if m is None:
            return None
        return float(m.group(1)), float(m.group(2))


class _Run:
    """One instance driven through a case; records what the checks need."""

    def __init__(self, fz: _Fmu, name: str):
        from fmpy.fmi2 import FMU2Slave

        from orchestrator.fmi_callbacks import logging_callbacks

        self.fz = fz
        self.messages = []
        self._cb = logging_callbacks(lambda status, text: self.messages.append((status, text)))
        self.f = FMU2Slave(guid=fz.md.guid, unzipDirectory=fz.unzipdir,
                           modelIdentifier=fz.md.coSimulation.modelIdentifier, instanceName=name)
        self.f.instantiate(callbacks=self._cb, loggingOn=True)

    def call(self, fn, *args, **kw):
        from fmpy.fmi1 import FMICallException

        try:
            fn(*args, **kw)
            return "ok"
        except FMICallException as exc:
            return STATUS[exc.status] if 0 <= exc.status < len(STATUS) else f"status {exc.status}"

    def set_param(self, var, value):
        if var.type == "Real":
            self.f.setReal([var.valueReference], [float(value)])
        else:
            self.f.setInteger([var.valueReference], [int(value)])

    def set_good(self, k):
        vals, count = self.fz.good[k]
        if self.fz.in_vr:
            self.f.setReal(self.fz.in_vr, vals)
        if self.fz.count is not None:
            self.f.setInteger([self.fz.count.valueReference], [count])

    def outputs(self):
        return list(self.f.getReal(self.fz.out)) if self.fz.out else []

    def free(self):
        self.call(self.f.terminate)
        self.f.fmi2FreeInstance(self.f.component)  # the library stays loaded: the child unloads it once


def _control(fz: _Fmu):
    """The outputs after initialisation and after each step of the good history (default parameters)."""
    run = _Run(fz, "control")
    run.f.setupExperiment(startTime=0.0)
    run.f.enterInitializationMode()
    run.f.exitInitializationMode()
    rows = [run.outputs()]
    for k in range(N_STEPS):
        run.set_good(k)
        run.f.doStep(currentCommunicationPoint=k * H, communicationStepSize=H)
        rows.append(run.outputs())
    run.free()
    return rows


def _finite(row):
    return all(math.isfinite(x) for x in row)


def _same(a, b):
    """Equal bit for bit, NaN equal to NaN."""
    return len(a) == len(b) and all(x == y or (math.isnan(x) and math.isnan(y)) for x, y in zip(a, b))


def _case(fz: _Fmu, ctrl, i: int, trace: bool = False) -> dict:
    """Case ``i``; with ``trace``, ``res["trace"]`` lists every call's status and the Real outputs after it
    (initialisation first, then each fmi2DoStep), to compare two implementations of one FMU."""
    import numpy as np

    rng = np.random.default_rng([SEED, i, zlib.crc32(fz.md.coSimulation.modelIdentifier.encode())])
    kinds = tuple(k for k, present in (("input", fz.inputs), ("step", True), ("param", fz.params)) if present)
    kind = kinds[i % len(kinds)]
    res = {"case": i, "kind": kind, "what": "", "problems": [], "statuses": {}}
    prob = res["problems"]
    run = _Run(fz, f"fuzz{i}")
    f = run.f
    k_bad = int(rng.integers(0, N_STEPS))
    bad_inputs, bad_h = [], None
    st = run.call(f.setupExperiment, startTime=0.0)
    st = run.call(f.enterInitializationMode)
    init_rejected = False
    if kind == "param":
        var = fz.params[int(rng.integers(len(fz.params)))]
        rg = fz.ranges(var)
        if var.type == "Integer":
            value = int(rng.choice(HOSTILE_INTS))
        elif rg is not None and rng.random() < 0.4:
            value = float(rng.choice(rg))  # an end of the valid range: must be accepted and stay finite
        else:
            value = float(rng.choice(HOSTILE_REALS))
        res["what"] = f"{var.name} = {value!r}"
        run.set_param(var, value)
    elif kind == "input":
        names = []
        for _ in range(int(rng.integers(1, 4))):
            if fz.count is not None and rng.random() < 0.15:
                names.append((fz.count, int(rng.choice(HOSTILE_INTS))))
            else:
                names.append((fz.inputs[int(rng.integers(len(fz.inputs)))], float(rng.choice(HOSTILE_REALS))))
        bad_inputs = names
        res["what"] = f"at step {k_bad}: " + ", ".join(f"{v.name} = {x!r}" for v, x in names)
    else:
        bad_h = float(rng.choice(HOSTILE_STEPS))
        res["what"] = f"at step {k_bad}: h = {bad_h!r}"
    st = run.call(f.exitInitializationMode)
    n_err = sum(1 for s, _ in run.messages if s >= 3)
    init_rejected = st != "ok" or n_err > 0
    res["init"] = "rejected" if init_rejected else "ok"
    if st == "fatal":
        prob.append("fmi2ExitInitializationMode returned fmi2Fatal")
    prev = run.outputs()
    calls = res["trace"] = [] if trace else None
    if trace:
        calls.append(["init", st, prev])
    if not init_rejected and not _finite(prev):
        prob.append("non-finite output after initialisation")
    comparable = kind != "param"
    t = 0.0
    if init_rejected:
        # After a refused initialisation the instance only answers fmi2Get*, the status queries,
        # fmi2Reset and fmi2FreeInstance: a step must be refused and change nothing.
        s = run.call(f.doStep, currentCommunicationPoint=0.0, communicationStepSize=H)
        res["statuses"][s] = res["statuses"].get(s, 0) + 1
        if trace:
            calls.append([0, s, run.outputs()])
        if s in ("ok", "warning"):
            prob.append(f"step 0: {s} after a rejected initialisation")
        elif s == "fatal":
            prob.append("step 0: fmi2Fatal after a rejected initialisation")
        elif not _same(run.outputs(), prev):
            prob.append("step 0: a refused step changed the outputs")
        res["messages"] = sum(1 for s, _ in run.messages if s >= 3)
        if trace:
            res["repaired"] = False
        run.free()
        return res
    for k in range(N_STEPS):
        run.set_good(k)
        h = H
        hostile = k == k_bad
        if hostile:
            for var, x in bad_inputs:
                if var.type == "Real":
                    f.setReal([var.valueReference], [x])
                else:
                    f.setInteger([var.valueReference], [x])
            if bad_h is not None:
                h = bad_h
        s = run.call(f.doStep, currentCommunicationPoint=t, communicationStepSize=h)
        res["statuses"][s] = res["statuses"].get(s, 0) + 1
        outs = run.outputs()
        if trace:
            calls.append([k, s, outs])
        if s == "fatal":
            prob.append(f"step {k}: fmi2Fatal")
            break
        if s in ("ok", "warning"):
            if not _finite(outs):
                prob.append(f"step {k}: non-finite output behind fmi2OK")
                break
            if hostile:
                comparable = False  # accepted (a rejected sample, an odd step size): the run goes its own way
            t += h
        else:
            if not _same(outs, prev):
                prob.append(f"step {k}: a refused step changed the outputs")
                break
            if not hostile:
                prob.append(f"step {k}: a good step was refused ({s}): {run.messages[-1:]}")
                break
            # the same step again with the good history
            run.set_good(k)
            s = run.call(f.doStep, currentCommunicationPoint=t, communicationStepSize=H)
            outs = run.outputs()
            if trace:
                calls.append([k, s, outs])
            if s != "ok":
                prob.append(f"step {k}: the good step after a refused one was refused too ({s})")
                break
            t += H
        if comparable and outs != ctrl[k + 1]:
            prob.append(f"step {k}: outputs differ from the control run after a refused step")
            break
        prev = outs
    res["messages"] = sum(1 for s, _ in run.messages if s >= 3)
    if trace:  # a repaired covariance (an eigen-decomposition) agrees between implementations to rounding only
        res["repaired"] = any("repaired" in m for _, m in run.messages)
    run.free()
    return res


def _child(fmu_path: str, unzipdir: str, first: int, last: int) -> None:
    fz = _Fmu(fmu_path, unzipdir)
    ctrl = _control(fz)
    anchor = _Run(fz, "anchor")  # keeps the FMU's library loaded for the whole child
    crash_at, hang_at = (int(os.environ.get(v, "-1")) for v in ("LCT_FUZZ_CRASH_AT", "LCT_FUZZ_HANG_AT"))
    for i in range(first, last):
        print(json.dumps({"start": i}), flush=True)
        if i == crash_at:  # the fuzzer's own test: a child that dies in a case
            os.abort()
        if i == hang_at:  # ... or hangs
            time.sleep(3600)
        print(json.dumps(_case(fz, ctrl, i)), flush=True)
    anchor.free()
    sys.stdout.flush()
    os._exit(0)  # pythonfmu's teardown at exit can abort a Python host after all work is done


def _trace_child(fmu_path: str, first: int, last: int) -> None:
    """Cases ``first .. last - 1`` of one FMU with their traces (``_case(trace=True)``), one JSON line each."""
    from fmpy import extract

    fz = _Fmu(fmu_path, extract(fmu_path))
    ctrl = _control(fz)
    anchor = _Run(fz, "anchor")
    for i in range(first, last):
        print(json.dumps(_case(fz, ctrl, i, trace=True)), flush=True)
    anchor.free()
    sys.stdout.flush()
    os._exit(0)


def traces(fmu_path, first: int, last: int, timeout: float = 600.0) -> list[dict]:
    """The cases ``first .. last - 1`` of an FMU with every call's status and outputs, run in a child
    process. Two FMUs with one model identifier (a native FMU and its Python twin) get the same cases."""
    proc = subprocess.run([sys.executable, __file__, "--trace", str(fmu_path), str(first), str(last)],
                          capture_output=True, text=True, timeout=timeout)
    if proc.returncode != 0:
        raise RuntimeError(f"the trace child of {fmu_path} died (exit {proc.returncode}): {proc.stderr[-2000:]}")
    return [json.loads(line) for line in proc.stdout.splitlines() if line.startswith("{")]


# -- the parent ------------------------------------------------------------------------------------------
@dataclass
class Report:
    model_identifier: str
    cases: int = 0
    crashes: list = field(default_factory=list)
    hangs: list = field(default_factory=list)
    failures: list = field(default_factory=list)  # (case, what, problems)
    by_kind: dict = field(default_factory=dict)
    refused_steps: int = 0
    seconds: float = 0.0

    @property
    def nan_with_ok(self) -> int:
        return sum(1 for _, _, p in self.failures if any("fmi2OK" in x or "initialisation" in x for x in p))

    def line(self) -> str:
        kinds = ", ".join(f"{k} {n}" for k, n in sorted(self.by_kind.items()))
        return (f"{self.model_identifier}: {self.cases} cases ({kinds}) in {self.seconds:.1f} s: "
                f"{len(self.crashes)} crashes, {len(self.hangs)} hangs, {self.nan_with_ok} NaN-with-OK, "
                f"{len(self.failures)} failed cases, {self.refused_steps} refused steps")


def _reader(proc, q):
    for line in proc.stdout:
        q.put(line)
    q.put(None)


def run(fmu_path, n_cases: int, unzipdir=None, workers: int = 2, per_child: int = CASES_PER_CHILD) -> Report:
    """Fuzz one FMU with cases ``0 .. n_cases - 1`` in up to ``workers`` child processes at a time."""
    from fmpy import extract, read_model_description

    t0 = time.perf_counter()
    md = read_model_description(str(fmu_path))
    unzipdir = unzipdir or extract(str(fmu_path))
    rep = Report(md.coSimulation.modelIdentifier)
    todo = [(a, min(a + per_child, n_cases)) for a in range(0, n_cases, per_child)]
    active = []

    def launch(a, b):
        err = tempfile.TemporaryFile("w+")  # a file, not a pipe: a child that writes much never blocks
        proc = subprocess.Popen([sys.executable, __file__, "--child", str(fmu_path), unzipdir, str(a), str(b)],
                                stdout=subprocess.PIPE, stderr=err, text=True)
        q = queue.Queue()
        threading.Thread(target=_reader, args=(proc, q), daemon=True).start()
        return {"proc": proc, "q": q, "err": err, "range": (a, b), "current": None, "done": a - 1,
                "last": time.monotonic()}

    while todo or active:
        while todo and len(active) < workers:
            active.append(launch(*todo.pop(0)))
        for ch in list(active):
            try:
                line = ch["q"].get(timeout=0.05)
            except queue.Empty:
                if time.monotonic() - ch["last"] > HANG_S:
                    ch["proc"].kill()
                    ch["proc"].wait()
                    rep.hangs.append(ch["current"])
                    rep.cases += 1
                    active.remove(ch)
                    nxt = (ch["current"] if ch["current"] is not None else ch["done"]) + 1
                    if nxt < ch["range"][1]:
                        todo.insert(0, (nxt, ch["range"][1]))
                continue
            ch["last"] = time.monotonic()
            if line is None:  # the child ended
                code = ch["proc"].wait()
                active.remove(ch)
                if ch["done"] + 1 < ch["range"][1]:  # it died before the end of its cases
                    ch["err"].seek(0)
                    rep.crashes.append((ch["current"], code, ch["err"].read()[-2000:]))
                    rep.cases += 1
                    nxt = (ch["current"] if ch["current"] is not None else ch["done"]) + 1
                    if nxt < ch["range"][1]:
                        todo.insert(0, (nxt, ch["range"][1]))
                continue
            msg = json.loads(line)
            if "start" in msg:
                ch["current"] = msg["start"]
                continue
            ch["done"] = msg["case"]
            ch["current"] = None
            rep.cases += 1
            rep.by_kind[msg["kind"]] = rep.by_kind.get(msg["kind"], 0) + 1
            rep.refused_steps += sum(n for s, n in msg["statuses"].items() if s not in ("ok", "warning"))
            if msg["problems"]:
                rep.failures.append((msg["case"], msg["what"], msg["problems"]))
    rep.seconds = time.perf_counter() - t0
    return rep


def main(argv=None):
    import argparse

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("fmus", nargs="+", help="FMU files")
    ap.add_argument("--cases", type=int, default=1000, help="cases per FMU (default 1000)")
    args = ap.parse_args(argv)
    bad = 0
    for path in args.fmus:
        rep = run(path, args.cases)
        print(rep.line(), flush=True)
        for case, what, problems in rep.failures[:10]:
            print(f"  case {case} ({what}): {'; '.join(problems)}")
        for c in rep.crashes[:5]:
            print(f"  crash in case {c[0]} (exit {c[1]}): {c[2][-300:]}")
        for c in rep.hangs[:5]:
            print(f"  hang in case {c}")
        bad += len(rep.failures) + len(rep.crashes) + len(rep.hangs)
    return 1 if bad else 0


if __name__ == "__main__":
    if len(sys.argv) > 1 and sys.argv[1] == "--child":
        _child(sys.argv[2], sys.argv[3], int(sys.argv[4]), int(sys.argv[5]))
    elif len(sys.argv) > 1 and sys.argv[1] == "--trace":
        _trace_child(sys.argv[2], int(sys.argv[3]), int(sys.argv[4]))
    else:
        sys.exit(main())
