"""Checks that any user can run on any FMU before it goes into a tool (``lctsim check PATH``).

Five checks, each on fresh instances loaded through fmpy's ``FMU2Slave``:

1. ``validate``: ``fmpy.validation.validate_fmu`` reports no problem;
2. ``lifecycle``: instantiate, set up, initialise, 1000 steps of the default step size,
   terminate and free, with every Real output finite;
3. ``independence``: two instances in one process, fed different inputs, give different
   outputs, and the first one's outputs equal a lone run's (no shared state);
4. ``reset``: after ``fmi2Reset`` and a new initialisation the outputs equal a new instance's,
   and stepping again gives the same trajectory;
5. ``bad_input``: NaN and infinite Real inputs, a non-unit and a zero ``q_adcs`` (where the FMU
   has it), and a zero, a negative and a huge (1e308 s) step size each make ``fmi2DoStep`` fail
   (status discard or error; pythonfmu reports a rejected step as fmi2Discard) with a log message
   naming the variable; the next step with good inputs is accepted (a refused step leaves no error
   state), and the instance can still be freed.

The process that runs the checks can be killed by a crashing FMU; :func:`check_isolated` runs
them in a child process with a time limit, so a crash or a hang becomes a failed check.
"""

from __future__ import annotations

import json
import math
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
        count_vr = self.vars["adcs_count"].valueReference if "adcs_count" in self.vars else None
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
        inst.free()
        return CheckResult("lifecycle", False, f"{exc}; log: {_last(inst)}")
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
        inst.free()
        return CheckResult("reset", False, f"{exc}; log: {_last(inst)}")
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
    cases.append(("step size 1e308", {}, 1e308, "step size"))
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
            try:
                hx.drive(inst, 1)  # good inputs again: a refused step must not have left an error state
            except FMICallException as exc:
                inst.free()
                return CheckResult("bad_input", False, f"{label}: the next good step failed too ({exc})")
            details.append(f"{label} -> {status.split('status')[-1].strip(' .')}")
        except Exception as exc:
            inst.free()
            return CheckResult("bad_input", False, f"{label}: {exc}")
        inst.free()
    return CheckResult("bad_input", True, "; ".join(details) + "; each logged with the variable named, "
                       "the next good step accepted, instance freed")


def _last(inst):
    return inst.messages[-1][1] if inst.messages else "(no log)"


CHECKS = (check_validate, check_lifecycle, check_independence, check_reset, check_bad_input)


def check_fmu(path) -> FmuReport:
    """Run the five checks in this process."""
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
    return report


def check_isolated(path, timeout_s: float = 300.0) -> FmuReport:
    """Run :func:`check_fmu` in a child process: a crash or a hang of the FMU fails the check."""
    cmd = [sys.executable, "-m", "orchestrator.fmu_check", "--json", str(path)]
    try:
        proc = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout_s)
    except subprocess.TimeoutExpired:
        return FmuReport(str(path), results=[CheckResult("isolation", False, f"hung: no answer in {timeout_s:.0f} s")])
    last = proc.stdout.strip().splitlines()[-1] if proc.stdout.strip() else ""
    try:
        data = json.loads(last)
    except ValueError:
        tail = (proc.stderr or "").strip().splitlines()[-3:]
        return FmuReport(str(path), results=[CheckResult(
            "isolation", False, f"the checking process died (exit code {proc.returncode}): {' | '.join(tail)}")])
    return FmuReport(data["path"], data["model_identifier"], [CheckResult(**r) for r in data["results"]])


def main(argv=None):
    import argparse

    ap = argparse.ArgumentParser(description="check one FMU in this process")
    ap.add_argument("path")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    rep = check_fmu(args.path)
    if args.json:
        print(json.dumps(asdict(rep)))
    else:
        print(rep.format())
    return 0 if rep.passed else 1


if __name__ == "__main__":
    sys.exit(main())
