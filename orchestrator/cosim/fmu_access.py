"""One FMU instance: fmpy's ``FMU2Slave`` for the life cycle, raw ctypes prototypes for the hot calls.

PYFUNCTYPE: the FMI functions are called with the GIL held. fmpy's prototypes (CFUNCTYPE)
release it around each call, and a pythonfmu FMU takes it straight back (PyGILState_Ensure) to
run its Python slave: two GIL hand-overs per call for nothing in a single-threaded loop. Holding
it is also right for native FMUs here (no other Python thread needs to run meanwhile); the FMU's
logger callback takes the GIL re-entrantly either way. The prototypes take raw addresses, so a
batched get or set costs one C call and no Python list.
"""

from __future__ import annotations

import ctypes

from orchestrator.cosim.plan import Comp

STATUS = {0: "fmi2OK", 1: "fmi2Warning", 2: "fmi2Discard", 3: "fmi2Error", 4: "fmi2Fatal", 5: "fmi2Pending"}

_IO = ctypes.PYFUNCTYPE(ctypes.c_int, ctypes.c_void_p, ctypes.c_void_p, ctypes.c_size_t, ctypes.c_void_p)
_STEP = ctypes.PYFUNCTYPE(ctypes.c_int, ctypes.c_void_p, ctypes.c_double, ctypes.c_double, ctypes.c_int)


class CosimError(RuntimeError):
    """A co-simulation stopped: ``component``, ``call``, ``variable`` (or None), ``time_s``; a
    partial in-memory recording may be attached as ``recording``."""

    def __init__(self, message, component=None, call=None, variable=None, time_s=None):
        super().__init__(message)
        self.component, self.call, self.variable, self.time_s = component, call, variable, time_s
        self.recording = None

    def as_dict(self) -> dict:
        return {"message": str(self), "component": self.component, "call": self.call, "variable": self.variable,
                "time_s": self.time_s}


class Instance:
    """An instantiated FMU whose log messages are kept (the last 20, for error reports)."""

    def __init__(self, comp: Comp):
        from fmpy.fmi2 import FMU2Slave

        from orchestrator.fmi_callbacks import logging_callbacks

        self.name = comp.name
        self.model_identifier = comp.model_identifier
        self.messages: list[str] = []

        def keep(status, text):
            self.messages.append(f"[{STATUS.get(status, status)}] {text}")
            del self.messages[:-20]

        self._cb = logging_callbacks(keep)
        self.alive = False
        self.fmu = FMU2Slave(guid=comp.guid, unzipDirectory=comp.unzip_dir, modelIdentifier=comp.model_identifier,
                             instanceName=comp.name)
        self.fmu.instantiate(callbacks=self._cb, loggingOn=True)
        self.alive = True
        self.component = self.fmu.component
        dll = self.fmu.dll

        def raw(proto, fname):
            return proto(ctypes.cast(getattr(dll, fname), ctypes.c_void_p).value)

        self.get_real = raw(_IO, "fmi2GetReal")
        self.set_real = raw(_IO, "fmi2SetReal")
        self.get_int = raw(_IO, "fmi2GetInteger")
        self.set_int = raw(_IO, "fmi2SetInteger")
        self.do_step = raw(_STEP, "fmi2DoStep")

    def label(self) -> str:
        return f"{self.name} ({self.model_identifier})"

    def log_tail(self, n=3) -> str:
        return " | ".join(self.messages[-n:]) if self.messages else "(no log message)"

    def set_start(self, var, value) -> None:
        """Set one parameter or input start value; raises :class:`CosimError` on a non-OK status."""
        from fmpy.fmi2 import fmi2Boolean, fmi2Integer, fmi2Real, fmi2ValueReference

        vr = (fmi2ValueReference * 1)(var.vr)
        if var.type == "Real":
            st = self.fmu.fmi2SetReal(self.component, vr, 1, (fmi2Real * 1)(float(value)))
        elif var.type == "Integer":
            st = self.fmu.fmi2SetInteger(self.component, vr, 1, (fmi2Integer * 1)(int(value)))
        else:
            st = self.fmu.fmi2SetBoolean(self.component, vr, 1, (fmi2Boolean * 1)(bool(value)))
        if st != 0:
            raise CosimError(f"{self.label()}: setting parameter {var.name} = {value!r} returned "
                             f"{STATUS.get(st, st)}; FMU log: {self.log_tail()}", self.name, "fmi2Set", var.name, 0.0)

    def initialise(self, start_s: float, stop_s: float) -> None:
        for call, fn in (("fmi2SetupExperiment", lambda f: f.setupExperiment(startTime=start_s, stopTime=stop_s)),
                         ("fmi2EnterInitializationMode", lambda f: f.enterInitializationMode()),
                         ("fmi2ExitInitializationMode", lambda f: f.exitInitializationMode())):
            try:
                fn(self.fmu)
            except Exception as exc:  # fmpy raises on a non-OK status
                raise CosimError(f"{self.label()}: {call} failed at t = {start_s:.6f} s ({exc}); FMU log: "
                                 f"{self.log_tail()}", self.name, call, None, start_s) from None

    def free(self) -> None:
        if self.alive:
            self.alive = False
            try:
                self.fmu.terminate()
            except Exception:  # an instance in an error state may refuse; free it anyway
                pass
            try:
                self.fmu.freeInstance()
            except Exception:
                pass
