"""API-misuse fuzzing of one FMU through its raw FMI 2.0 C functions (ctypes), in this process.

``python tests/hosts/misuse.py FMU CASES SEED [REPEATS STEPS]`` runs ``CASES`` seeded cases (then,
if asked, ``REPEATS`` times "bad value references, free, new instance, ``STEPS`` steps equal to a
clean run": ``orchestrator.fmu_check.check_bad_references``) and prints one JSON line.
A case is a new instance (or a bad ``fmi2Instantiate`` that must return NULL), then a random
sequence of calls: legal and illegal state changes, value access with good, unknown and wrong-type
value references, NULL arrays, String calls, variables that cannot be set in the current state,
the unsupported functions (FMU state, serialisation, derivatives, cancel), status queries, debug
logging with bad categories. Each call's status is checked against the FMI 2.0 co-simulation
state machine, as the FMUs' binary implements it (``documentation/host.md``):

- a call not allowed in the current state, a bad argument or an unsupported function: fmi2Error,
  a log message naming the call, and nothing changes;
- a bad ``fmi2Instantiate`` returns NULL with a log message (a resources folder elsewhere is a bad
  argument only for an FMU that has resources: the native FMUs read none);
- a legal ``fmi2DoStep``: fmi2OK or fmi2Discard (a refused step leaves the instance as it was);
- ``fmi2GetStatus`` (and the Integer/String kinds): fmi2Discard, the status is never available;
  ``fmi2GetRealStatus(fmi2LastSuccessfulTime)`` and ``fmi2GetBooleanStatus(fmi2Terminated)``: fmi2OK.

After the cases, a clean run (a new instance, the harness's inputs) must equal one made before
them. The parent process (``test_misuse.py``) runs this in a child with a time limit, so a crash or
a hang is a failure of its own.
"""

from __future__ import annotations

import ctypes as C
import json
import random
import sys
from pathlib import Path

from orchestrator.fmu_check import _Harness, check_bad_references

OK, WARNING, DISCARD, ERROR, FATAL = 0, 1, 2, 3, 4
INSTANTIATED, INIT, STEP, TERMINATED = "instantiated", "init", "step", "terminated"
GET_STATES = {INIT, STEP, TERMINATED}
SET_STATES = {INSTANTIATED, INIT, STEP}
STATUS_STATES = {STEP, TERMINATED}

LOGGER = C.CFUNCTYPE(None, C.c_void_p, C.c_char_p, C.c_int, C.c_char_p, C.c_char_p)
ALLOC = C.CFUNCTYPE(C.c_void_p, C.c_size_t, C.c_size_t)
FREE = C.CFUNCTYPE(None, C.c_void_p)


class Callbacks(C.Structure):
    _fields_ = [("logger", LOGGER), ("allocateMemory", ALLOC), ("freeMemory", FREE),
                ("stepFinished", C.c_void_p), ("componentEnvironment", C.c_void_p)]


_libc = C.CDLL(None)
_libc.calloc.restype = C.c_void_p
_libc.calloc.argtypes = [C.c_size_t, C.c_size_t]
_libc.free.argtypes = [C.c_void_p]


class Raw:
    """The FMU's C functions with prototypes that allow NULL and bogus arguments."""

    def __init__(self, hx: _Harness):
        mid = hx.md.coSimulation.modelIdentifier
        self.lib = C.CDLL(str(Path(hx.unzipdir) / "binaries" / "linux64" / f"{mid}.so"))
        self.messages: list[tuple[int, str]] = []
        self._logger = LOGGER(lambda env, inst, st, cat, msg: self.messages.append((st, (msg or b"").decode())))
        self.cb = Callbacks(self._logger, ALLOC(lambda n, s: _libc.calloc(n, s)), FREE(lambda p: _libc.free(p)),
                            None, None)
        vp, sz, p = C.c_void_p, C.c_size_t, C.c_void_p
        protos = {
            "fmi2Instantiate": (vp, [C.c_char_p, C.c_int, C.c_char_p, C.c_char_p, p, C.c_int, C.c_int]),
            "fmi2FreeInstance": (None, [vp]),
            "fmi2SetDebugLogging": (C.c_int, [vp, C.c_int, sz, p]),
            "fmi2SetupExperiment": (C.c_int, [vp, C.c_int, C.c_double, C.c_double, C.c_int, C.c_double]),
            "fmi2EnterInitializationMode": (C.c_int, [vp]),
            "fmi2ExitInitializationMode": (C.c_int, [vp]),
            "fmi2Terminate": (C.c_int, [vp]),
            "fmi2Reset": (C.c_int, [vp]),
            "fmi2DoStep": (C.c_int, [vp, C.c_double, C.c_double, C.c_int]),
            "fmi2CancelStep": (C.c_int, [vp]),
            "fmi2GetFMUstate": (C.c_int, [vp, p]),
            "fmi2SetFMUstate": (C.c_int, [vp, p]),
            "fmi2FreeFMUstate": (C.c_int, [vp, p]),
            "fmi2SerializedFMUstateSize": (C.c_int, [vp, p, p]),
            "fmi2SerializeFMUstate": (C.c_int, [vp, p, p, sz]),
            "fmi2DeSerializeFMUstate": (C.c_int, [vp, p, sz, p]),
            "fmi2GetDirectionalDerivative": (C.c_int, [vp, p, sz, p, sz, p, p]),
            "fmi2SetRealInputDerivatives": (C.c_int, [vp, p, sz, p, p]),
            "fmi2GetRealOutputDerivatives": (C.c_int, [vp, p, sz, p, p]),
            "fmi2GetStatus": (C.c_int, [vp, C.c_int, p]),
            "fmi2GetRealStatus": (C.c_int, [vp, C.c_int, p]),
            "fmi2GetIntegerStatus": (C.c_int, [vp, C.c_int, p]),
            "fmi2GetBooleanStatus": (C.c_int, [vp, C.c_int, p]),
            "fmi2GetStringStatus": (C.c_int, [vp, C.c_int, p]),
        }
        for t in ("Real", "Integer", "Boolean", "String"):
            protos[f"fmi2Get{t}"] = (C.c_int, [vp, p, sz, p])
            protos[f"fmi2Set{t}"] = (C.c_int, [vp, p, sz, p])
        for name, (res, args) in protos.items():
            f = getattr(self.lib, name)
            f.restype, f.argtypes = res, args
            setattr(self, name, f)


def _vrs(vals):
    return (C.c_uint * max(1, len(vals)))(*vals)


class Case:
    """One instance under fuzzing, with the state the standard says it is in."""

    def __init__(self, raw: Raw, hx: _Harness, rng: random.Random):
        self.raw, self.hx, self.rng = raw, hx, rng
        mv = hx.md.modelVariables
        self.nvars = len(mv)
        self.by = {}
        for v in mv:
            self.by.setdefault(v.type, []).append(v)
        self.c = None
        self.state = None
        self.failures: list[str] = []
        self.calls = 0

    # -- expectations ---------------------------------------------------------------------------
    def expect(self, label, status, allowed, fname):
        self.calls += 1
        if status not in allowed:
            self.failures.append(f"{label} in state {self.state}: status {status}, expected {sorted(allowed)}")
        elif status == ERROR and not any(s >= ERROR and fname in m for s, m in self.raw.messages[-3:]):
            self.failures.append(f"{label}: fmi2Error without a log message naming {fname}")

    def in_state(self, states):
        return self.state in states

    # -- instantiation ----------------------------------------------------------------------------
    def instantiate(self):
        r, hx = self.raw, self.hx
        uri = (Path(hx.unzipdir) / "resources").as_uri().encode()
        bad = self.rng.random() < 0.15
        args = [b"fuzz", 1, hx.md.guid.encode(), uri, C.byref(r.cb), 0, self.rng.random() < 0.5]
        if bad:
            k = self.rng.randrange(8)
            label = ["NULL instanceName", "empty instanceName", "model exchange", "NULL resources", "http: resources",
                     "resources of another folder", "another guid", "NULL guid"][k]
            if k == 0:
                args[0] = None
            elif k == 1:
                args[0] = b""
            elif k == 2:
                args[1] = 0
            elif k == 3:
                args[3] = None
            elif k == 4:
                args[3] = b"http://example.com/resources"
            elif k == 5:
                args[3] = Path(hx.unzipdir).as_uri().encode()
            elif k == 6:
                args[2] = b"{00000000-0000-0000-0000-000000000000}"
            else:
                args[2] = None
            c = r.fmi2Instantiate(*args)
            self.calls += 1
            if k == 5 and not (Path(hx.unzipdir) / "resources").is_dir():
                # an FMU with no resources (the native ones) reads nothing there: any local folder will do
                if not c:
                    self.failures.append(f"fmi2Instantiate with {label} (an FMU without resources) returned NULL")
                else:
                    r.fmi2FreeInstance(c)
                return False
            if c:
                self.failures.append(f"fmi2Instantiate with {label} returned an instance")
                r.fmi2FreeInstance(c)
            elif not any("fmi2Instantiate" in m for _, m in r.messages[-2:]):
                self.failures.append(f"fmi2Instantiate with {label}: NULL without a log message")
            return False
        self.c = r.fmi2Instantiate(*args)
        self.calls += 1
        if not self.c:
            self.failures.append(f"fmi2Instantiate returned NULL: {r.messages[-1:]}")
            return False
        self.state = INSTANTIATED
        return True

    # -- the calls ----------------------------------------------------------------------------------
    def random_vr(self, type_):
        """(value reference, is it a variable of type ``type_``, its variable or None)."""
        rng = self.rng
        k = rng.random()
        if k < 0.5 and self.by.get(type_):
            v = rng.choice(self.by[type_])
            return v.valueReference, True, v
        if k < 0.75:
            other = [t for t in self.by if t != type_]
            if other:
                v = rng.choice(self.by[rng.choice(other)])
                return v.valueReference, False, v
        return rng.choice([self.nvars, self.nvars + 1, 2**31, 2**32 - 1, 10**6]), False, None

    def settable(self, v):
        if v is None:
            return False
        if self.state == STEP:
            return v.causality == "input" or (v.causality == "parameter" and v.variability == "tunable")
        initial = v.initial or ("exact" if v.causality == "parameter" else None)
        return v.variability != "constant" and (initial in ("exact", "approx") or v.causality == "input")

    def value_call(self):
        r, rng = self.raw, self.rng
        type_ = rng.choice(["Real", "Integer", "Boolean", "String"])
        setting = rng.random() < 0.5
        fname = f"fmi2{'Set' if setting else 'Get'}{type_}"
        n = rng.choice([0, 1, 1, 2, 3])
        picks = [self.random_vr(type_) for _ in range(n)]
        vrs = [p[0] for p in picks]
        null_array = n > 0 and rng.random() < 0.1
        ctype = {"Real": C.c_double, "Integer": C.c_int, "Boolean": C.c_int, "String": C.c_char_p}[type_]
        buf = (ctype * max(1, n))()
        if setting:
            for i in range(n):
                buf[i] = {"Real": 0.0, "Integer": 1, "Boolean": 1, "String": b"x"}[type_]
                v = picks[i][2] if picks[i][1] else None
                # a valid value (each variable's start value): the call is judged on its references and state
                # alone, and a parameter set so never makes initialisation fail
                if v is not None and v.start is not None and type_ == "Real":
                    buf[i] = float(v.start)
                elif v is not None and v.start is not None and type_ == "Integer":
                    buf[i] = int(float(v.start))
                elif v is not None and v.start is not None and type_ == "Boolean":
                    buf[i] = int(str(v.start).lower() in ("true", "1"))
        null_values = n > 0 and rng.random() < 0.1
        st = getattr(r, fname)(self.c, None if null_array else _vrs(vrs), n, None if null_values else buf)
        good_state = self.in_state(SET_STATES if setting else GET_STATES)
        good_refs = all(ok for _, ok, _ in picks) and type_ != "String" and not (null_array or null_values)
        if setting:
            good_refs = good_refs and all(self.settable(v) for _, _, v in picks)
        if not good_state:
            allowed = {ERROR}
        elif n == 0:
            allowed = {OK}
        else:
            allowed = {OK} if good_refs else {ERROR}
        self.expect(f"{fname}({vrs})", st, allowed, fname)

    def call(self):
        r, rng, c = self.raw, self.rng, self.c
        k = rng.randrange(20)
        if k < 6:
            self.value_call()
        elif k == 6:
            st = r.fmi2SetupExperiment(c, rng.random() < 0.5, 1e-6, 0.0, rng.random() < 0.5, 800.0)
            self.expect("fmi2SetupExperiment", st, {OK} if self.state == INSTANTIATED else {ERROR},
                        "fmi2SetupExperiment")
        elif k == 7:
            st = r.fmi2EnterInitializationMode(c)
            self.expect("fmi2EnterInitializationMode", st, {OK} if self.state == INSTANTIATED else {ERROR},
                        "fmi2EnterInitializationMode")
            if self.state == INSTANTIATED:
                self.state = INIT
        elif k == 8:
            st = r.fmi2ExitInitializationMode(c)
            self.expect("fmi2ExitInitializationMode", st, {OK} if self.state == INIT else {ERROR},
                        "fmi2ExitInitializationMode")
            if self.state == INIT:
                self.state, self.t = STEP, 0.0
        elif k in (9, 10, 11):
            h = self.hx.h
            st = r.fmi2DoStep(c, getattr(self, "t", 0.0), h, 1)
            self.expect("fmi2DoStep", st, {OK, DISCARD} if self.state == STEP else {ERROR}, "fmi2DoStep")
            if self.state == STEP and st == OK:
                self.t += h
        elif k == 12:
            st = r.fmi2Terminate(c)
            self.expect("fmi2Terminate", st, {OK} if self.state == STEP else {ERROR}, "fmi2Terminate")
            if self.state == STEP:
                self.state = TERMINATED
        elif k == 13:
            st = r.fmi2Reset(c)
            self.expect("fmi2Reset", st, {OK}, "fmi2Reset")
            self.state = INSTANTIATED
        elif k == 14:
            name = rng.choice(["fmi2GetFMUstate", "fmi2SetFMUstate", "fmi2FreeFMUstate", "fmi2CancelStep",
                               "fmi2SerializedFMUstateSize", "fmi2SerializeFMUstate", "fmi2DeSerializeFMUstate",
                               "fmi2GetDirectionalDerivative", "fmi2SetRealInputDerivatives",
                               "fmi2GetRealOutputDerivatives"])
            f = getattr(r, name)
            bogus = C.c_void_p(rng.choice([0, 1, 0xDEADBEEF]))
            args = {"fmi2GetFMUstate": (bogus,), "fmi2SetFMUstate": (bogus,), "fmi2FreeFMUstate": (bogus,),
                    "fmi2CancelStep": (), "fmi2SerializedFMUstateSize": (bogus, bogus),
                    "fmi2SerializeFMUstate": (bogus, bogus, 16), "fmi2DeSerializeFMUstate": (bogus, 16, bogus),
                    "fmi2GetDirectionalDerivative": (bogus, 1, bogus, 1, bogus, bogus),
                    "fmi2SetRealInputDerivatives": (bogus, 1, bogus, bogus),
                    "fmi2GetRealOutputDerivatives": (bogus, 1, bogus, bogus)}[name]
            self.expect(name, f(c, *args), {ERROR}, name)
        elif k == 15:
            kind = rng.randrange(4)
            name = rng.choice(["fmi2GetStatus", "fmi2GetRealStatus", "fmi2GetIntegerStatus", "fmi2GetBooleanStatus",
                               "fmi2GetStringStatus"])
            out = (C.c_double * 1)()
            st = getattr(r, name)(c, kind, out)
            if not self.in_state(STATUS_STATES):
                allowed = {ERROR}
            elif (name, kind) in (("fmi2GetRealStatus", 2), ("fmi2GetBooleanStatus", 3)):
                allowed = {OK}
            else:
                allowed = {DISCARD}
            self.expect(f"{name}({kind})", st, allowed, name)
        elif k == 16:
            good = rng.random() < 0.5
            cats = (C.c_char_p * 1)(b"logAll" if good else b"noSuchCategory")
            n = rng.choice([0, 1])
            null = n and rng.random() < 0.1
            st = r.fmi2SetDebugLogging(c, rng.random() < 0.5, n, None if null else cats)
            allowed = {OK} if n == 0 or (good and not null) else {ERROR}
            self.expect("fmi2SetDebugLogging", st, allowed, "fmi2SetDebugLogging")
        else:
            self.value_call()

    def free(self):
        if self.c:
            if self.state == STEP and self.rng.random() < 0.5:
                self.raw.fmi2Terminate(self.c)
            self.raw.fmi2FreeInstance(self.c)
            self.c = None


def fuzz(path, cases: int, seed: int) -> dict:
    hx = _Harness(path)
    n_clean = 100
    clean = hx.new()
    clean.init()
    before = hx.drive(clean, n_clean)
    clean.free()
    raw = Raw(hx)
    rng = random.Random(seed)
    failures, calls = [], 0
    for i in range(cases):
        case = Case(raw, hx, rng)
        if case.instantiate():
            for _ in range(rng.randint(1, 14)):
                case.call()
            case.free()
        calls += case.calls
        failures += [f"case {i}: {f}" for f in case.failures]
        del raw.messages[:-10]
    after_inst = hx.new()
    after_inst.init()
    after = hx.drive(after_inst, n_clean)
    after_inst.free()
    return {"model": hx.md.coSimulation.modelIdentifier, "cases": cases, "calls": calls, "failures": failures[:20],
            "n_failures": len(failures), "healthy_after": after == before}


if __name__ == "__main__":
    out = fuzz(sys.argv[1], int(sys.argv[2]), int(sys.argv[3]))
    if len(sys.argv) > 5:
        r = check_bad_references(_Harness(sys.argv[1]), repeats=int(sys.argv[4]), n=int(sys.argv[5]))
        out["repeat"] = {"passed": r.passed, "detail": r.detail}
    print(json.dumps(out))
