"""Checks that any user can run on any FMU before it goes into a tool (``lctsim check PATH``).

Eight checks, each on fresh instances loaded through fmpy's ``FMU2Slave``:

1. ``validate``: ``fmpy.validation.validate_fmu`` reports no problem;
2. ``lifecycle``: instantiate, set up, initialise, 1000 steps of the default step size,
   terminate and free, with every Real output finite;
3. ``independence``: two instances in one process, fed different inputs, give different
   outputs, and the first one's outputs equal a lone run's (no shared state);
4. ``reset``: after ``fmi2Reset`` and a new initialisation the outputs equal a new instance's,
   and stepping again gives the same trajectory;
5. ``bad_input``: NaN and infinite Real inputs, a non-unit and a zero ``q_adcs`` (where the FMU
   has it), and a zero and a negative step size each make ``fmi2DoStep`` fail (status discard
   or error; pythonfmu reports a rejected step as fmi2Discard) with a log message naming the
   variable, and the instance can still be freed;
6. ``sequential_load``: in a new process, the FMU, then another FMU beside it, then the
   FMU again, each extracted into a new folder that is deleted after its run (what
   ``fmpy.simulate_fmu`` does); the last run equals the first;
7. ``bad_references``: unknown value references, references of another type, String calls and
   setting an output each return fmi2Error with a log naming the call; after freeing, a new
   instance runs to the same outputs as a clean one (three times);
8. ``state``: the FMU-state functions behave as the model description declares (without
   ``canGetAndSetFMUstate``: fmi2Error with a log, and the instance steps on).

The process that runs the checks can be killed by a crashing FMU; :func:`check_isolated` runs
them in a child process with a time limit, so a crash or a hang becomes a failed check.
"""

from __future__ import annotations

import json
import math
import shutil
import subprocess
import sys
from dataclasses import asdict, dataclass, field
from pathlib import Path

N_STEPS = 1000


@dataclass
class CheckResult:
    name: str
    passed: bool
    detail: str = ""


@dataclass
class FmuReport:
    path: str
    model_identifier: str = ""
    results: list[CheckResult] = field(default_factory=list)

    @property
    def passed(self) -> bool:
        return bool(self.results) and all(r.passed for r in self.results)

    def format(self) -> str:
        lines = [f"{self.model_identifier or Path(self.path).name}: {'PASS' if self.passed else 'FAIL'}"]
        for r in self.results:
            lines.append(f"  [{'ok' if r.passed else 'FAIL'}] {r.name}: {r.detail}")
        return "\n".join(lines)


class _Instance:
    """An FMU2Slave with a logger that keeps the messages, and the variable lookup."""

    def __init__(self, path, md, unzipdir, name):
        from fmpy.fmi2 import FMU2Slave

        from orchestrator.fmi_callbacks import logging_callbacks

        self.messages: list[tuple[int, str]] = []
        self._cb = logging_callbacks(lambda status, text: self.messages.append((status, text)))
        self.fmu = FMU2Slave(guid=md.guid, unzipDirectory=unzipdir,
                             modelIdentifier=md.coSimulation.modelIdentifier, instanceName=name)
        self.fmu.instantiate(callbacks=self._cb, loggingOn=True)
        self.freed = False

    def init(self, start_values=None, vr=None):
        f = self.fmu
        f.setupExperiment(startTime=0.0)
        f.enterInitializationMode()
        for name, value in (start_values or {}).items():
            _set(f, vr[name], value)
        f.exitInitializationMode()

    def free(self):
        if not self.freed:
            try:
                self.fmu.terminate()
            except Exception:
                pass
            self.fmu.freeInstance()
            self.freed = True


def _set(fmu, var, value):
    if var.type == "Real":
        fmu.setReal([var.valueReference], [float(value)])
    elif var.type == "Integer":
        fmu.setInteger([var.valueReference], [int(value)])
    elif var.type == "Boolean":
        fmu.setBoolean([var.valueReference], [bool(value)])


class _Harness:
    def __init__(self, path):
        from fmpy import extract, read_model_description

        self.path = str(path)
        self.md = read_model_description(self.path)
        self.unzipdir = extract(self.path)
        self.vars = {v.name: v for v in self.md.modelVariables}
        self.real_out = [v.valueReference for v in self.md.modelVariables
                         if v.causality == "output" and v.type == "Real"]
        self.real_out_names = [v.name for v in self.md.modelVariables
                               if v.causality == "output" and v.type == "Real"]
        self.real_in = [v for v in self.md.modelVariables if v.causality == "input" and v.type == "Real"]
        de = self.md.defaultExperiment
        self.h = float(de.stepSize) if de is not None and de.stepSize else 0.005
        self._count = 0

    def new(self):
        self._count += 1
        return _Instance(self.path, self.md, self.unzipdir, f"check{self._count}")

    def has_quat_input(self, name):
        return all(f"{name}[{i}]" in self.vars and self.vars[f"{name}[{i}]"].causality == "input"
                   for i in range(1, 5))

    def steps(self, inst, seed=0):
        """Step ``inst`` forever with plausible, seed-dependent inputs, yielding the Real outputs.

        ``q_adcs`` follows a constant-rate rotation (unit norm), rates are small, fields are of
        geomagnetic size; ``adcs_count`` advances once per simulated second.
        """
        import numpy as np

        rng = np.random.default_rng(seed)
        f = inst.fmu
        in_vrs = [v.valueReference for v in self.real_in]
        names = [v.name for v in self.real_in]
        count = self.vars.get("adcs_count")
        count_vr = count.valueReference if count is not None and count.causality == "input" else None
        w = rng.normal(0.0, 0.05, 3)
        nw = float(np.linalg.norm(w))
        dq = np.array([*(np.sin(0.5 * self.h * nw) * w / nw), np.cos(0.5 * self.h * nw)])
        q = np.array([0.0, 0.0, 0.0, 1.0])
        k = 0
        while True:
            vals = []
            for name in names:
                base, _, idx = name.partition("[")
                i = int(idx[:-1]) - 1 if idx else 0
                if base == "q_adcs":
                    vals.append(float(q[i]))
                elif base in ("omega_gyro", "omega_adcs"):
                    vals.append(float(w[i] + rng.normal(0.0, 1e-4)))
                elif base in ("b_magn", "b_ref"):
                    vals.append(float(3e-5 * (0.5 + 0.1 * i) + rng.normal(0.0, 2e-8)))
                else:
                    vals.append(float(rng.normal(0.0, 1e-6)))
            t = k * self.h
            if in_vrs:
                f.setReal(in_vrs, vals)
            if count_vr is not None:
                f.setInteger([count_vr], [1 + int(t + 1e-9)])
            f.doStep(currentCommunicationPoint=t, communicationStepSize=self.h)
            k += 1
            yield f.getReal(self.real_out) if self.real_out else []
            # Shuster product dq (x) q, a constant-rate rotation
            v, s4 = q[:3], q[3]
            q = np.array([*(dq[3] * v + s4 * dq[:3] - np.cross(dq[:3], v)), dq[3] * s4 - dq[:3] @ v])
            q /= np.linalg.norm(q)

    def drive(self, inst, n, seed=0):
        gen = self.steps(inst, seed)
        return [next(gen) for _ in range(n)]


def _finite(rows):
    return all(math.isfinite(x) for row in rows for x in row)


def check_validate(hx: _Harness) -> CheckResult:
    from fmpy.validation import validate_fmu

    problems = validate_fmu(hx.path)
    if problems:
        return CheckResult("validate", False, "; ".join(problems))
    return CheckResult("validate", True, "fmpy validate_fmu: No problems found")


def check_lifecycle(hx: _Harness) -> CheckResult:
    inst = hx.new()
    try:
        inst.init()
        rows = hx.drive(inst, N_STEPS)
        inst.fmu.terminate()
        inst.fmu.freeInstance()
        inst.freed = True
    except Exception as exc:
        log = _last(inst)  # before free: its own messages would come last
        inst.free()
        return CheckResult("lifecycle", False, f"{exc}; log: {log}")
    if not _finite(rows):
        bad = [hx.real_out_names[j] for j in range(len(hx.real_out)) if not all(math.isfinite(r[j]) for r in rows)]
        return CheckResult("lifecycle", False, f"non-finite outputs: {bad[:5]}")
    return CheckResult("lifecycle", True, f"{N_STEPS} steps of {hx.h:g} s, {len(hx.real_out)} Real outputs "
                       "finite, terminate and free ok")


def check_independence(hx: _Harness) -> CheckResult:
    n = 200
    alone, a, b = hx.new(), hx.new(), hx.new()
    try:
        alone.init()
        ref = hx.drive(alone, n, seed=1)
        alone.free()
        a.init()
        # Without inputs, the second instance differs by its seed parameter, if it has one.
        vary_seed = not hx.real_in and "seed" in hx.vars
        b.init({"seed": 12345} if vary_seed else None, hx.vars)
        gen_a, gen_b = hx.steps(a, seed=1), hx.steps(b, seed=2)
        rows_a, rows_b = [], []
        for _ in range(n):  # interleaved, step by step, different inputs
            rows_a.append(next(gen_a))
            rows_b.append(next(gen_b))
    except Exception as exc:
        return CheckResult("independence", False, str(exc))
    finally:
        for i in (alone, a, b):
            i.free()
    if rows_a != ref:
        return CheckResult("independence", False, "instances share state: an interleaved run differs from a lone one")
    how = "other inputs" if hx.real_in else "another seed" if vary_seed else None
    if how and rows_a == rows_b:
        return CheckResult("independence", False, f"two instances with {how} gave identical outputs")
    second = f"the second ({how}) differs" if how else "the second (no inputs, no seed) equals it"
    return CheckResult("independence", True, f"two interleaved instances, {n} steps: the first equals a lone "
                       f"run exactly, {second}")


def check_reset(hx: _Harness) -> CheckResult:
    n = 200
    inst = hx.new()
    try:
        inst.init()
        fresh0 = inst.fmu.getReal(hx.real_out) if hx.real_out else []
        first = hx.drive(inst, n, seed=3)
        inst.fmu.reset()
        inst.init()
        after0 = inst.fmu.getReal(hx.real_out) if hx.real_out else []
        second = hx.drive(inst, n, seed=3)
    except Exception as exc:
        log = _last(inst)
        inst.free()
        return CheckResult("reset", False, f"{exc}; log: {log}")
    inst.free()
    if after0 != fresh0:
        return CheckResult("reset", False, "outputs after reset differ from a new instance's")
    if first != second:
        return CheckResult("reset", False, "the run after reset differs from the first run")
    return CheckResult("reset", True, f"outputs after fmi2Reset equal a new instance's; {n} steps repeat exactly")


def _bad_cases(hx: _Harness):
    cases = []
    if hx.real_in:
        v = hx.real_in[0]
        cases.append((f"{v.name} = NaN", {v.name: float("nan")}, hx.h, v.name))
        v = hx.real_in[-1]
        cases.append((f"{v.name} = +inf", {v.name: float("inf")}, hx.h, v.name))
    if hx.has_quat_input("q_adcs"):
        cases.append(("q_adcs non-unit", {"q_adcs[1]": 0.5, "q_adcs[2]": 0.5, "q_adcs[3]": 0.5,
                                          "q_adcs[4]": 1.0}, hx.h, "q_adcs"))
        cases.append(("q_adcs zero", {f"q_adcs[{i}]": 0.0 for i in range(1, 5)}, hx.h, "q_adcs"))
    cases.append(("step size 0", {}, 0.0, "step size"))
    cases.append(("step size -h", {}, -hx.h, "step size"))
    return cases


def check_bad_input(hx: _Harness) -> CheckResult:
    from fmpy.fmi1 import FMICallException

    details = []
    for label, values, h, expect in _bad_cases(hx):
        inst = hx.new()
        try:
            inst.init()
            hx.drive(inst, 3)
            for name, value in values.items():
                _set(inst.fmu, hx.vars[name], value)
            try:
                inst.fmu.doStep(currentCommunicationPoint=3 * hx.h, communicationStepSize=h)
            except FMICallException as exc:
                status = str(exc)
            else:
                inst.free()
                return CheckResult("bad_input", False, f"{label}: fmi2DoStep returned OK")
            errors = [m for s, m in inst.messages if s >= 3]
            if "fatal" in status:
                inst.free()
                return CheckResult("bad_input", False, f"{label}: fatal status ({status})")
            if not any(expect in m for m in errors):
                inst.free()
                return CheckResult("bad_input", False, f"{label}: no error log naming '{expect}' (log: {errors})")
            details.append(f"{label} -> {status.split('status')[-1].strip(' .')}")
        except Exception as exc:
            inst.free()
            return CheckResult("bad_input", False, f"{label}: {exc}")
        inst.free()
    return CheckResult("bad_input", True, "; ".join(details) + "; each logged with the variable named, "
                       "instance freed")


def _last(inst):
    return inst.messages[-1][1] if inst.messages else "(no log)"


SEQ_STEPS = 200


def run_alone(path, n=SEQ_STEPS, seed=0) -> list:
    """As fmpy's ``simulate_fmu`` does: extract ``path`` into a new folder, instantiate, initialise,
    step ``n`` times with the harness's inputs, terminate, free (the library is unloaded), delete
    the folder. Returns the Real outputs after each step; raises with the FMU's log on a failure."""
    hx = _Harness(path)
    try:
        inst = hx.new()
        try:
            inst.init()
            return hx.drive(inst, n, seed)
        except Exception as exc:
            raise RuntimeError(f"{hx.md.coSimulation.modelIdentifier}: {exc}; log: {_last(inst)}") from None
        finally:
            inst.free()
    finally:
        shutil.rmtree(hx.unzipdir, ignore_errors=True)


def _run_sequence(paths, n=SEQ_STEPS, timeout_s=300.0) -> list:
    """:func:`run_alone` of each path in turn, in one new process; the outputs of each run."""
    cmd = [sys.executable, "-m", "orchestrator.fmu_check", "--sequence", "--steps", str(n), *map(str, paths)]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout_s)
    last = proc.stdout.strip().splitlines()[-1] if proc.stdout.strip() else ""
    try:
        data = json.loads(last)
    except ValueError:
        tail = " | ".join((proc.stderr or "").strip().splitlines()[-3:])
        raise RuntimeError(f"the loading process died (exit code {proc.returncode}): {tail}") from None
    if "error" in data:
        raise RuntimeError(data["error"])
    return data["runs"]


def check_sequential_load(hx: _Harness) -> CheckResult:
    """In a new process: this FMU, then another FMU beside it (if there is one), then this FMU again,
    each loaded from a new folder that is deleted after its run (as ``fmpy.simulate_fmu`` does); the
    last run of this FMU must equal the first. (Every ordered pair of the project's FMUs is a test.)"""
    me = Path(hx.path).resolve()
    others = sorted(p for p in me.parent.glob("*.fmu") if p.resolve() != me)[:1]
    order = [me, *others, me]
    try:
        runs = _run_sequence(order)
    except Exception as exc:
        return CheckResult("sequential_load", False, str(exc))
    if runs[-1] != runs[0]:
        return CheckResult("sequential_load", False, "a second load after other FMUs gave other outputs")
    names = " -> ".join(p.stem for p in order)
    return CheckResult("sequential_load", True, f"{names} in one process, each folder deleted after its run: "
                       f"every load ran {SEQ_STEPS} steps, the last equals the first exactly")


def _status_of(call):
    """The FMI status of an fmpy call (0 when it returned normally)."""
    from fmpy.fmi1 import FMICallException

    try:
        call()
    except FMICallException as exc:
        return int(exc.status)
    return 0


def _bad_reference_calls(hx: _Harness):
    """``(label, call(fmu), name of the FMI function)`` for a set of bad value-reference calls."""
    nvars = len(hx.md.modelVariables)
    by_type = {}
    for v in hx.md.modelVariables:
        by_type.setdefault((v.type, v.causality), v)
    out_real = next((v for v in hx.md.modelVariables if v.type == "Real" and v.causality == "output"), None)
    a_real = hx.md.modelVariables[0] if hx.md.modelVariables[0].type == "Real" else out_real
    calls = [(f"fmi2GetReal of unknown vr {nvars + 7}", lambda f: f.getReal([nvars + 7]), "fmi2GetReal"),
             (f"fmi2SetReal of unknown vr {2**31}", lambda f: f.setReal([2**31], [0.0]), "fmi2SetReal"),
             ("fmi2GetString of vr 0", lambda f: f.getString([0]), "fmi2GetString"),
             ("fmi2SetString of vr 0", lambda f: f.setString([0], ["x"]), "fmi2SetString")]
    if a_real is not None:
        calls.append((f"fmi2GetInteger of Real vr {a_real.valueReference}",
                      lambda f: f.getInteger([a_real.valueReference]), "fmi2GetInteger"))
        calls.append((f"fmi2GetBoolean of Real vr {a_real.valueReference}",
                      lambda f: f.getBoolean([a_real.valueReference]), "fmi2GetBoolean"))
    if out_real is not None:
        calls.append((f"fmi2SetReal of output {out_real.name}",
                      lambda f: f.setReal([out_real.valueReference], [1.0]), "fmi2SetReal"))
    return calls


def _clean_run(hx: _Harness, n: int, seed: int = 0) -> list:
    """A new instance, initialised with its start values, ``n`` steps of the harness's inputs, freed."""
    inst = hx.new()
    try:
        inst.init()
        return hx.drive(inst, n, seed)
    finally:
        inst.free()


def check_bad_references(hx: _Harness, repeats: int = 3, n: int = 100) -> CheckResult:
    """Bad value references, wrong types and String calls each return fmi2Error with a log naming the
    call; then free, a new instance, and a run of ``n`` steps equal to a clean one; ``repeats`` times."""
    ref = _clean_run(hx, n)
    calls = _bad_reference_calls(hx)
    for rep in range(repeats):
        inst = hx.new()
        try:
            inst.init()
            hx.drive(inst, 3)
            for label, call, fname in calls:
                st = _status_of(lambda call=call, f=inst.fmu: call(f))
                if st != 3:
                    return CheckResult("bad_references", False, f"{label}: status {st}, expected 3 (fmi2Error)")
                if not any(s >= 3 and fname in m for s, m in inst.messages):
                    return CheckResult("bad_references", False, f"{label}: no error log naming {fname}")
        finally:
            inst.free()
        if _clean_run(hx, n) != ref:
            return CheckResult("bad_references", False, f"repetition {rep + 1}: the run after the bad calls "
                               "differs from a clean one")
    return CheckResult("bad_references", True, f"{len(calls)} bad calls -> fmi2Error, each logged with the call "
                       f"named; then free, new instance, {n} steps equal to a clean run; {repeats}/{repeats}")


def check_state_capability(hx: _Harness) -> CheckResult:
    """fmi2GetFMUstate & co. behave as the model description declares: without the capability,
    fmi2Error with a log and nothing changed; with it, a restored state steps on bit for bit."""
    import ctypes

    cs = hx.md.coSimulation
    n = 50
    inst = hx.new()
    try:
        inst.init()
        f = inst.fmu
        if cs.canGetAndSetFMUstate:
            gen = hx.steps(inst, seed=4)
            [next(gen) for _ in range(n)]
            state = f.getFMUstate()
            gen_a = hx.steps(inst, seed=5)
            a = [next(gen_a) for _ in range(n)]
            f.setFMUstate(state)
            gen_b = hx.steps(inst, seed=5)
            b = [next(gen_b) for _ in range(n)]
            f.freeFMUstate(state)
            if a != b:
                return CheckResult("state", False, "a restored FMU state does not step on to the same outputs")
            return CheckResult("state", True, f"canGetAndSetFMUstate: {n} steps from a restored state repeat exactly")
        st_get = _status_of(lambda: f.getFMUstate())
        st_set = _status_of(lambda: f.fmi2SetFMUstate(f.component, ctypes.c_void_p(None)))
        size = ctypes.c_size_t(0)
        st_size = _status_of(lambda: f.fmi2SerializedFMUstateSize(f.component, ctypes.c_void_p(None),
                                                                   ctypes.byref(size)))
        for call, st in (("fmi2GetFMUstate", st_get), ("fmi2SetFMUstate", st_set),
                         ("fmi2SerializedFMUstateSize", st_size)):
            if st != 3:
                return CheckResult("state", False, f"{call} returned status {st}, expected 3 (fmi2Error): the model "
                                   "description declares canGetAndSetFMUstate=false")
            if not any(s >= 3 and call in m for s, m in inst.messages):
                return CheckResult("state", False, f"{call}: no error log naming the call")
        rows = hx.drive(inst, 3)
        if not _finite(rows):
            return CheckResult("state", False, "the instance does not step on after the refused state calls")
    except Exception as exc:
        return CheckResult("state", False, f"{exc}; log: {_last(inst)}")
    finally:
        inst.free()
    return CheckResult("state", True, "canGetAndSetFMUstate=false: fmi2GetFMUstate, fmi2SetFMUstate(NULL), "
                       "fmi2SerializedFMUstateSize -> fmi2Error, logged; the instance steps on")


CHECKS = (check_validate, check_lifecycle, check_independence, check_reset, check_bad_input,
          check_sequential_load, check_bad_references, check_state_capability)


def check_fmu(path, on_result=None) -> FmuReport:
    """Run the checks in this process; ``on_result(model_identifier, result)`` after each one."""
    report = FmuReport(str(path))
    try:
        hx = _Harness(path)
        report.model_identifier = hx.md.coSimulation.modelIdentifier
    except Exception as exc:
        report.results.append(CheckResult("load", False, f"cannot read the FMU: {exc}"))
        return report
    for check in CHECKS:
        try:
            report.results.append(check(hx))
        except Exception as exc:  # a check's own failure is a failed check, never a crash of the caller
            report.results.append(CheckResult(check.__name__.removeprefix("check_"), False, repr(exc)))
        if on_result is not None:
            on_result(report.model_identifier, report.results[-1])
    return report


def check_isolated(path, timeout_s: float = 300.0) -> FmuReport:
    """Run :func:`check_fmu` in a child process: a crash or a hang of the FMU fails the check. The child
    reports each check as it ends, so the checks before a crash keep their results."""
    cmd = [sys.executable, "-m", "orchestrator.fmu_check", "--json", str(path)]
    try:
        proc = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout_s)
        out, died = proc.stdout, f"the checking process died (exit code {proc.returncode})"
        tail = " | ".join((proc.stderr or "").strip().splitlines()[-3:])
    except subprocess.TimeoutExpired as exc:
        out = exc.stdout.decode(errors="replace") if isinstance(exc.stdout, bytes) else (exc.stdout or "")
        died, tail = f"hung: no answer in {timeout_s:.0f} s", ""
    report = FmuReport(str(path))
    for line in out.strip().splitlines():
        try:
            data = json.loads(line)
        except ValueError:
            continue
        if "results" in data:  # the final report: complete
            return FmuReport(data["path"], data["model_identifier"], [CheckResult(**r) for r in data["results"]])
        if "result" in data:
            report.model_identifier = data["model_identifier"]
            report.results.append(CheckResult(**data["result"]))
    done = [r.name for r in report.results]
    after = f" after the '{done[-1]}' check" if done else ""
    report.results.append(CheckResult("isolation", False, f"{died}{after}: {tail}".rstrip(": ")))
    return report


def main(argv=None):
    import argparse

    ap = argparse.ArgumentParser(description="check one FMU in this process")
    ap.add_argument("path", nargs="+")
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--sequence", action="store_true",
                    help="instead: load the FMUs one after another (run_alone), print their outputs as JSON")
    ap.add_argument("--steps", type=int, default=SEQ_STEPS)
    args = ap.parse_args(argv)
    if args.sequence:
        runs = []
        try:
            for p in args.path:
                runs.append(run_alone(p, args.steps))
        except Exception as exc:
            print(json.dumps({"error": f"load {len(runs) + 1} ({Path(p).name}): {exc}"}))
            return 1
        print(json.dumps({"runs": runs}))
        return 0
    args.path = args.path[0]

    def progress(model_identifier, result):
        print(json.dumps({"model_identifier": model_identifier, "result": asdict(result)}), flush=True)

    rep = check_fmu(args.path, progress if args.json else None)
    if args.json:
        print(json.dumps(asdict(rep)))
    else:
        print(rep.format())
    return 0 if rep.passed else 1


if __name__ == "__main__":
    sys.exit(main())
