"""Per-step cost of the estimators: cores, numba kernels, FMUs through fmpy, and filterpy's UKF.

Run: ``.venv/bin/python benchmarks/bench_estimators.py [--steps N]``. Prints the figures and
writes them to ``benchmarks/results/bench_estimators.json``.

What is measured, all in one run on the same inputs (a tumbling synthetic truth with the
simulated sensors' noise and 1 Hz ADCS updates):

- ``core``: ``EstimatorCore.step`` of each estimator (the Python wrapper plus, for the filters,
  one numba kernel call);
- ``kernel``: the filters' compiled step (``usque_step``/``usquesd_step``) called directly from Python;
- ``kernel_compiled``: the filters' compiled FMU step (input check, step, outputs) called from a
  compiled loop: the arithmetic alone, without the Python->numba dispatch;
- ``fmu_python``: each FMU slave class instantiated in this process and driven by calling its
  methods as pythonfmu does: ``set_real`` of all Real inputs, ``set_integer`` (``adcs_count``),
  ``do_step``, ``get_real`` of all outputs; per call and in total, and ``python_side`` = total
  minus the core's arithmetic (``kernel_compiled`` for the filters, the ``core`` step for the
  estimators without a compiled FMU step);
- ``fmu``: each FMU through fmpy's ``FMU2Slave``: one ``setReal`` of all Real inputs, one
  ``setInteger`` (``adcs_count``), ``doStep``, one ``getReal`` of all outputs;
- ``filterpy``: ``filterpy.kalman.UnscentedKalmanFilter`` (dim_x = 6, dim_z = 3, Julier sigma
  points with kappa = 1, i.e. the same 13 points and weights as USQUE's lambda = 1) doing USQUE's
  work: ``fx`` maps a sigma point's ``[dp; beta]`` to its quaternion about the reference,
  propagates it with its own bias and returns its local error about the propagated reference;
  ``hx`` is ``A(q) b_ref``; after the update ``dp`` is folded into the reference and reset. Its
  models are written in plain Python floats;
- ``versus``: with ``--versus DIR`` (a copy of another version of the repository, e.g. ``git archive main |
  tar -x -C DIR``), each filter's compiled step (``usque_step``/``usquesd_step``: ``kernel`` from Python,
  ``kernel_compiled`` from a compiled loop) and its FMU's compiled step on the slave's value array (what
  ``do_step`` runs: ``fmu_step`` from Python after the slave's ``set_real``, ``fmu_step_compiled`` from a
  compiled loop that writes the inputs) of this tree and of DIR, in fresh processes taken in turn (this
  tree, DIR, this tree, ...) so that both see the same machine load; the best of each and their ratio
  (this tree / DIR);
- ``numba``: time to import a filter module and make its first step in a fresh process with an
  empty numba cache (compilation) and again with the cache filled (cache load), and the first
  ``doStep`` of an FMU loaded in a fresh process (numba cache as earlier runs left it).
  The two filters share kernels (``unscented.py``, ``lct_common``): the second compiles less.

Targets: USQUE core step <= 50 us and <= 1/5 of filterpy's step; USQUESD <= 3 x USQUE.
Targets (speed): USQUE core <= 8 us, USQUESD core <= 12 us, Python side of an estimator FMU step
(set + do_step + get, without the core) <= 3 us. Each figure is the best of a few repeats; on a
shared machine they still vary by tens of per cent from run to run.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from estimator_src.discretization import Discretization  # noqa: E402
from estimator_src.extrapolation import Extrapolation  # noqa: E402
from estimator_src.propagation import Propagation  # noqa: E402
from estimator_src.synthetic import rigid_body_truth, sensors  # noqa: E402
from estimator_src.tuning import CONSISTENT, GYRO_SIGMA_SAMPLE, MAGN_SIGMA, NOMINAL, usque_tuning  # noqa: E402
from estimator_src.usque import Usque, usque_step  # noqa: E402
from estimator_src.usquesd import Usquesd, usquesd_step  # noqa: E402
from lct_common.jit import njit  # noqa: E402

DT = 0.005
RESULTS = ROOT / "benchmarks" / "results" / "bench_estimators.json"


def make_inputs(n):
    truth = rigid_body_truth(n * DT, DT, [0.22, 0.24, 0.24])
    return sensors(truth, np.random.default_rng(0), sigma_gyro=GYRO_SIGMA_SAMPLE, sigma_magn=MAGN_SIGMA)


def cores():
    return {
        "EstimatorDiscretization": lambda: Discretization(),
        "EstimatorExtrapolation": lambda: Extrapolation(),
        "EstimatorPropagation": lambda: Propagation(),
        "EstimatorUsque": lambda: Usque(tuning=CONSISTENT, regime=NOMINAL),
        "EstimatorUsquesd": lambda: Usquesd(tuning=CONSISTENT, regime=NOMINAL),
    }


def time_core(make, s, n, repeat=3):
    rows = [(s.omega_gyro_L[k], s.b_magn_L[k], s.b_ref_N[k], s.q_adcs[k], s.omega_adcs[k], int(s.adcs_count[k]),
             s.torque_B[k]) for k in range(n)]
    best = math.inf
    for _ in range(repeat):
        core = make()
        step = core.step
        t0 = time.perf_counter()
        for r in rows:
            step(DT, *r)
        best = min(best, (time.perf_counter() - t0) / n)
    return best


def time_kernels(s, n, repeat=3):
    """The filters' compiled core step (``EstimatorCore.step`` without the Python method) from Python."""
    out = {}
    rows = [(s.omega_gyro_L[k], s.b_magn_L[k], s.b_ref_N[k], s.q_adcs[k], s.omega_adcs[k], int(s.adcs_count[k]),
             s.torque_B[k]) for k in range(n)]
    best = math.inf
    for _ in range(repeat):
        st = Usque(tuning=CONSISTENT, regime=NOMINAL)._st
        t0 = time.perf_counter()
        for g, m, b, qa, wa, c, tq in rows:
            usque_step(st, DT, g, m, b, qa, wa, c, tq)
        best = min(best, (time.perf_counter() - t0) / n)
    out["EstimatorUsque"] = best
    best = math.inf
    for _ in range(repeat):
        st = Usquesd(tuning=CONSISTENT, regime=NOMINAL)._st
        t0 = time.perf_counter()
        for g, m, b, qa, wa, c, tq in rows:
            usquesd_step(st, DT, g, m, b, qa, wa, c, tq)
        best = min(best, (time.perf_counter() - t0) / n)
    out["EstimatorUsquesd"] = best
    return out


# -- the FMU slaves called as pythonfmu calls them ----------------------------------------------------------
_SLAVES = {"EstimatorDiscretization": "estimator_discretization_fmu", "EstimatorExtrapolation":
           "estimator_extrapolation_fmu", "EstimatorPropagation": "estimator_propagation_fmu",
           "EstimatorUsque": "estimator_usque_fmu", "EstimatorUsquesd": "estimator_usquesd_fmu"}


@njit(cache=False)
def _fmu_kernel_loop(kernel, r, st, lay, vals, vin, counts, h, tol):
    """The compiled FMU step over all samples, from compiled code (no dispatch): the inputs written into
    the value array as set_real would, then one step. Not cached: the cache key of a benchmark kernel
    does not cover the estimator code it inlines."""
    for k in range(vals.shape[0]):
        for j in range(vin.shape[0]):
            r[vin[j]] = vals[k, j]
        kernel(r, st, lay, counts[k], h, tol)


def _new_slave(cls):
    sl = cls(instance_name="bench")
    sl.enter_initialization_mode()
    sl.exit_initialization_mode()
    vr = {v.name: v.value_reference for v in sl.vars.values()}
    names = [f"{b}[{i}]" for b, m in (("omega_gyro", 3), ("b_magn", 3), ("b_ref", 3), ("q_adcs", 4),
                                      ("omega_adcs", 3), ("torque", 3)) for i in range(1, m + 1)]
    vin = [vr[x] for x in names if x in vr]
    vout = [v.value_reference for v in sl.vars.values() if v.causality.name == "output" and type(v).__name__ == "Real"]
    return sl, vin, vout, [vr["adcs_count"]]


def time_fmu_python(s, n, core_times, repeat=3):
    """Per-call cost of each FMU slave's set_real / set_integer / do_step / get_real (see the docstring)."""
    import importlib

    from lct_common.fmu_adapter import QUAT_NORM_TOL

    out = {}
    for name, mod in _SLAVES.items():
        cls = getattr(importlib.import_module(f"estimator_src.fmu.{mod}"), name)
        best = {}
        for _ in range(repeat):
            sl, vin, vout, vc = _new_slave(cls)
            cols = [s.omega_gyro_L, s.b_magn_L, s.b_ref_N, s.q_adcs, s.omega_adcs] + \
                ([s.torque_B] if len(vin) == 19 else [])
            vals_a = np.ascontiguousarray(np.concatenate(cols, axis=1)[:n])
            vals = vals_a.tolist()
            counts = [[int(c)] for c in s.adcs_count[:n]]
            sr, si, ds, gr = sl.set_real, sl.set_integer, sl.do_step, sl.get_real
            t0 = time.perf_counter()
            for k in range(n):
                sr(vin, vals[k])
                si(vc, counts[k])
                ds(k * DT, DT)
                gr(vout)
            t1 = time.perf_counter()
            for k in range(n):
                sr(vin, vals[k])
            t2 = time.perf_counter()
            for k in range(n):
                si(vc, counts[k])
            t3 = time.perf_counter()
            for _ in range(n):
                gr(vout)
            t4 = time.perf_counter()
            res = {"total": (t1 - t0) / n, "set_real": (t2 - t1) / n, "set_integer": (t3 - t2) / n,
                   "get_real": (t4 - t3) / n}
            res["do_step"] = res["total"] - res["set_real"] - res["set_integer"] - res["get_real"]
            if sl._fast is not None:
                rest = (vals_a, np.array(vin, dtype=np.int64), np.array([c[0] for c in counts], dtype=np.int64),
                        DT, QUAT_NORM_TOL)
                _fmu_kernel_loop(*_new_slave(cls)[0]._fast, vals_a[:2], rest[1], rest[2][:2], DT, QUAT_NORM_TOL)
                fast = _new_slave(cls)[0]._fast  # a fresh instance: the same work as the timed slave
                t0 = time.perf_counter()
                _fmu_kernel_loop(*fast, *rest)
                res["core"] = (time.perf_counter() - t0) / n
                res["core_is"] = "compiled FMU step from a compiled loop"
            else:
                res["core"] = core_times[name]
                res["core_is"] = "EstimatorCore.step from Python"
            res["python_side"] = res["total"] - res["core"]
            for key, v in res.items():
                if isinstance(v, float):
                    best[key] = min(best.get(key, math.inf), v)
                else:
                    best[key] = v
        out[name] = best
    return out


# -- filterpy reference: the same USQUE work with models in plain floats -----------------------------
def _qmul(q, p):
    q1, q2, q3, q4 = q
    p1, p2, p3, p4 = p
    return (q4 * p1 + p4 * q1 - (q2 * p3 - q3 * p2), q4 * p2 + p4 * q2 - (q3 * p1 - q1 * p3),
            q4 * p3 + p4 * q3 - (q1 * p2 - q2 * p1), q4 * p4 - (q1 * p1 + q2 * p2 + q3 * p3))


def _dq_of_dp(dp):
    n2 = dp[0] * dp[0] + dp[1] * dp[1] + dp[2] * dp[2]
    dq4 = (16.0 - n2) / (16.0 + n2)  # Eq. 9 with a = 1, f = 4
    k = (1.0 + dq4) / 4.0
    return (k * dp[0], k * dp[1], k * dp[2], dq4)


def _dp_of_dq(dq):
    s = 1.0 if dq[3] >= 0.0 else -1.0
    k = 4.0 / (1.0 + s * dq[3])
    return (k * s * dq[0], k * s * dq[1], k * s * dq[2])


def _prop(q, w, h):
    wn = math.sqrt(w[0] * w[0] + w[1] * w[1] + w[2] * w[2])
    half = 0.5 * wn * h
    sk = math.sin(half) / wn if wn > 1e-12 else 0.5 * h
    qw = (sk * w[0], sk * w[1], sk * w[2], math.cos(half))
    r = _qmul(qw, q)
    n = math.sqrt(sum(c * c for c in r))
    return tuple(c / n for c in r)


def _rot(q, v):
    q1, q2, q3, q4 = q
    a00 = q1 * q1 - q2 * q2 - q3 * q3 + q4 * q4
    a01 = 2 * (q1 * q2 + q3 * q4)
    a02 = 2 * (q1 * q3 - q2 * q4)
    a10 = 2 * (q1 * q2 - q3 * q4)
    a11 = -q1 * q1 + q2 * q2 - q3 * q3 + q4 * q4
    a12 = 2 * (q2 * q3 + q1 * q4)
    a20 = 2 * (q1 * q3 + q2 * q4)
    a21 = 2 * (q2 * q3 - q1 * q4)
    a22 = -q1 * q1 - q2 * q2 + q3 * q3 + q4 * q4
    return (a00 * v[0] + a01 * v[1] + a02 * v[2], a10 * v[0] + a11 * v[1] + a12 * v[2],
            a20 * v[0] + a21 * v[1] + a22 * v[2])


class FilterpyUsque:
    """USQUE's work done by filterpy's generic UKF (see the module docstring)."""

    def __init__(self):
        from filterpy.kalman import JulierSigmaPoints, UnscentedKalmanFilter

        tn = usque_tuning(CONSISTENT, NOMINAL)
        self.tn = tn
        self.q_ref = (0.0, 0.0, 0.0, 1.0)
        self.q_ref_next = self.q_ref
        self.omega = (0.0, 0.0, 0.0)
        self.b_N = (0.0, 0.0, 0.0)
        pts = JulierSigmaPoints(6, kappa=1.0)
        self.ukf = UnscentedKalmanFilter(dim_x=6, dim_z=3, dt=DT, hx=self.hx, fx=self.fx, points=pts)
        self.ukf.x = np.array([0.0, 0.0, 0.0, tn.beta0, tn.beta0, tn.beta0])
        self.ukf.P = np.diag([tn.sigma_dp0**2] * 3 + [tn.sigma_beta0**2] * 3)
        qa = DT * (tn.sigma_v**2 - tn.sigma_u**2 * DT**2 / 6.0)
        self.ukf.Q = np.diag([qa] * 3 + [DT * tn.sigma_u**2] * 3)
        self.ukf.R = np.eye(3) * tn.sigma_magn**2
        self.started = False

    def fx(self, x, dt):
        dp = (float(x[0]), float(x[1]), float(x[2]))
        beta = (float(x[3]), float(x[4]), float(x[5]))
        q = _qmul(_dq_of_dp(dp), self.q_ref)
        w = (-(self.omega[0] - beta[0]), -(self.omega[1] - beta[1]), self.omega[2] - beta[2])
        q_new = _prop(q, w, dt)
        rq = self.q_ref_next
        dq = _qmul(q_new, (-rq[0], -rq[1], -rq[2], rq[3]))
        d = _dp_of_dq(dq)
        return np.array([d[0], d[1], d[2], beta[0], beta[1], beta[2]])

    def hx(self, x):
        q = _qmul(_dq_of_dp((float(x[0]), float(x[1]), float(x[2]))), self.q_ref)
        return np.array(_rot(q, self.b_N))

    def step(self, h, omega_gyro_L, b_magn_L, b_ref_N, q_adcs, omega_adcs, adcs_count, torque_B):
        ukf = self.ukf
        if not self.started:
            self.q_ref = tuple(map(float, q_adcs))
            self.started = True
            ukf.predict(dt=h)  # filterpy needs its sigma points once before the first update
        self.b_N = (float(b_ref_N[0]), float(b_ref_N[1]), float(b_ref_N[2]))
        ukf.update(np.array([-b_magn_L[0], -b_magn_L[1], b_magn_L[2]]))
        dq = _dq_of_dp((float(ukf.x[0]), float(ukf.x[1]), float(ukf.x[2])))
        q = _qmul(dq, self.q_ref)
        n = math.sqrt(sum(c * c for c in q))
        self.q_ref = tuple(c / n for c in q)
        ukf.x[:3] = 0.0
        self.omega = (float(omega_gyro_L[0]), float(omega_gyro_L[1]), float(omega_gyro_L[2]))
        b = ukf.x[3:]
        w_c = (-(self.omega[0] - b[0]), -(self.omega[1] - b[1]), self.omega[2] - b[2])
        self.q_ref_next = _prop(self.q_ref, w_c, h)  # the propagated centre, reference of the errors
        ukf.predict(dt=h)
        self.q_ref = self.q_ref_next


# -- FMUs -------------------------------------------------------------------------------------------------
def time_fmu(path, s, n):
    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave

    md = read_model_description(str(path))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    unzip = extract(str(path))
    t_load = time.perf_counter()
    fmu = FMU2Slave(guid=md.guid, unzipDirectory=unzip, modelIdentifier=md.coSimulation.modelIdentifier,
                    instanceName="bench")
    fmu.instantiate()
    fmu.setupExperiment(startTime=0.0)
    fmu.enterInitializationMode()
    fmu.exitInitializationMode()
    names = [f"omega_gyro[{i}]" for i in (1, 2, 3)] + [f"b_magn[{i}]" for i in (1, 2, 3)] + \
        [f"b_ref[{i}]" for i in (1, 2, 3)] + [f"q_adcs[{i}]" for i in (1, 2, 3, 4)] + \
        [f"omega_adcs[{i}]" for i in (1, 2, 3)]
    has_torque = "torque[1]" in vr
    if has_torque:
        names += [f"torque[{i}]" for i in (1, 2, 3)]
    vin = [vr[x] for x in names]
    vout = [v.valueReference for v in md.modelVariables if v.causality == "output" and v.type == "Real"]
    vcount = [vr["adcs_count"]]
    cols = [s.omega_gyro_L, s.b_magn_L, s.b_ref_N, s.q_adcs, s.omega_adcs] + ([s.torque_B] if has_torque else [])
    vals = np.concatenate(cols, axis=1).tolist()
    counts = [int(c) for c in s.adcs_count]
    fmu.setReal(vin, vals[0])
    fmu.setInteger(vcount, [counts[0]])
    fmu.doStep(currentCommunicationPoint=0.0, communicationStepSize=DT)
    first = time.perf_counter() - t_load
    t0 = time.perf_counter()
    for k in range(1, n):
        fmu.setReal(vin, vals[k])
        fmu.setInteger(vcount, [counts[k]])
        fmu.doStep(currentCommunicationPoint=k * DT, communicationStepSize=DT)
        fmu.getReal(vout)
    per = (time.perf_counter() - t0) / (n - 1)
    fmu.terminate()
    fmu.freeInstance()
    return per, first


# -- numba compile and cache load --------------------------------------------------------------------------
_SNIPPET = """
import time, numpy as np
t0 = time.perf_counter()
from estimator_src.{mod} import {cls}
c = {cls}()
w = np.array([0.1, 0.2, -0.1]); b = np.array([1e-5, 2e-5, -1e-5])
c.step(0.005, w, b, b, np.array([0.0, 0.0, 0.0, 1.0]), w, 1, np.zeros(3))
print(time.perf_counter() - t0, flush=True)
import os
os._exit(0)  # no C destructors: pythonfmu's exit-time teardown can abort (PythonFMU issues/213, /228 on GitHub)
"""


def time_numba_first_call():
    out = {}
    with tempfile.TemporaryDirectory(prefix="lct_numba_bench_") as cache:
        env = dict(os.environ, LCT_NUMBA_CACHE_DIR=cache, PYTHONPATH=str(ROOT))
        for mod, cls in (("usque", "Usque"), ("usquesd", "Usquesd")):
            res = {}
            for label in ("compile (empty cache)", "cache load"):
                r = subprocess.run([sys.executable, "-c", _SNIPPET.format(mod=mod, cls=cls)], env=env,
                                   capture_output=True, text=True, check=True)
                res[label] = float(r.stdout.strip().splitlines()[-1])
            out[cls] = res
    return out


_FMU_SNIPPET = """
import time
t0 = time.perf_counter()
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave
md = read_model_description({path!r})
fmu = FMU2Slave(guid=md.guid, unzipDirectory=extract({path!r}), modelIdentifier=md.coSimulation.modelIdentifier,
                instanceName="first")
fmu.instantiate()
fmu.setupExperiment(startTime=0.0)
fmu.enterInitializationMode()
fmu.exitInitializationMode()
fmu.doStep(currentCommunicationPoint=0.0, communicationStepSize=0.005)
print(time.perf_counter() - t0, flush=True)
import os
os._exit(0)  # no C destructors: pythonfmu's exit-time teardown can abort (PythonFMU issues/213, /228 on GitHub)
"""


def time_fmu_first_step_fresh_process(path):
    """Load, extract, instantiate, initialise and make the first doStep in a fresh process (the numba
    cache as the FMU finds it: filled by earlier runs of the same code)."""
    r = subprocess.run([sys.executable, "-c", _FMU_SNIPPET.format(path=str(path))], capture_output=True, text=True,
                       check=True, cwd=tempfile.gettempdir())
    return float(r.stdout.strip().splitlines()[-1])


# -- this tree's filter steps beside another version's, in turns -------------------------------------------
_VERSUS_SNIPPET = """
import json, math, sys, time
import numpy as np
from estimator_src.synthetic import rigid_body_truth, sensors
from estimator_src.tuning import CONSISTENT, GYRO_SIGMA_SAMPLE, MAGN_SIGMA, NOMINAL
from estimator_src.usque import Usque, usque_step
from estimator_src.usquesd import Usquesd, usquesd_step
from lct_common.jit import njit

n, repeat, dt = {n}, {repeat}, 0.005
truth = rigid_body_truth(n * dt, dt, [0.22, 0.24, 0.24])
s = sensors(truth, np.random.default_rng(0), sigma_gyro=GYRO_SIGMA_SAMPLE, sigma_magn=MAGN_SIGMA)
g, m, b, qa, wa, tq = (np.ascontiguousarray(a[:n]) for a in (s.omega_gyro_L, s.b_magn_L, s.b_ref_N, s.q_adcs,
                                                             s.omega_adcs, s.torque_B))
c = s.adcs_count[:n].astype(np.int64)

full = usque_step.py_func.__code__.co_argcount == 9  # the interface's inputs (else without omega_adcs, torque)

@njit(cache=False)
def loop_usque(st, g, m, b, qa, wa, c, tq):
    for k in range(g.shape[0]):
        if full:
            usque_step(st, dt, g[k], m[k], b[k], qa[k], wa[k], c[k], tq[k])
        else:
            usque_step(st, dt, g[k], m[k], b[k], qa[k], c[k])

@njit(cache=False)
def loop_usquesd(st, g, m, b, qa, wa, c, tq):
    for k in range(g.shape[0]):
        usquesd_step(st, dt, g[k], m[k], b[k], qa[k], wa[k], c[k], tq[k])

def best_of(make, run):
    best = math.inf
    for _ in range(repeat):
        st = make()._st
        t0 = time.perf_counter()
        run(st)
        best = min(best, (time.perf_counter() - t0) / n)
    return best

def py_usque(st):
    if full:
        for k in range(n):
            usque_step(st, dt, g[k], m[k], b[k], qa[k], wa[k], int(c[k]), tq[k])
    else:
        for k in range(n):
            usque_step(st, dt, g[k], m[k], b[k], qa[k], int(c[k]))

def py_usquesd(st):
    for k in range(n):
        usquesd_step(st, dt, g[k], m[k], b[k], qa[k], wa[k], int(c[k]), tq[k])

# the FMU step (what an FMU's do_step runs): the slave's compiled step on its value array, the inputs put
# there by the slave's set_real, called from Python as do_step calls it, and from a compiled loop
import importlib
from lct_common.fmu_adapter import QUAT_NORM_TOL

def new_slave(name):
    mod = {{"EstimatorUsque": "estimator_usque_fmu", "EstimatorUsquesd": "estimator_usquesd_fmu"}}[name]
    sl = getattr(importlib.import_module("estimator_src.fmu." + mod), name)(instance_name="bench")
    sl.enter_initialization_mode()
    sl.exit_initialization_mode()
    vr = {{v.name: v.value_reference for v in sl.vars.values()}}
    names = [f"{{v}}[{{i}}]" for v, k in (("omega_gyro", 3), ("b_magn", 3), ("b_ref", 3), ("q_adcs", 4),
                                       ("omega_adcs", 3), ("torque", 3)) for i in range(1, k + 1)]
    vin = [vr[x] for x in names if x in vr]
    return sl, vin

def fmu_values(vin):
    cols = [g, m, b, qa, wa] + ([tq] if len(vin) == 19 else [])
    return np.ascontiguousarray(np.concatenate(cols, axis=1))

def fmu_py(name):
    best = math.inf
    for _ in range(repeat):
        sl, vin = new_slave(name)
        kernel, r, state, lay = sl._fast
        vals = fmu_values(vin).tolist()
        cl = c.tolist()
        sr = sl.set_real
        t0 = time.perf_counter()
        for k in range(n):
            sr(vin, vals[k])
            kernel(r, state, lay, cl[k], dt, QUAT_NORM_TOL)
        best = min(best, (time.perf_counter() - t0) / n)
    return best

@njit(cache=False)
def fmu_loop(kernel, r, state, lay, vals, vidx, counts, tol):
    for k in range(vals.shape[0]):
        for j in range(vidx.shape[0]):
            r[vidx[j]] = vals[k, j]
        kernel(r, state, lay, counts[k], dt, tol)

def fmu_compiled(name):
    best = math.inf
    for i in range(repeat + 1):
        sl, vin = new_slave(name)
        kernel, r, state, lay = sl._fast
        vals = fmu_values(vin)
        vidx = np.array(vin, dtype=np.int64)  # a value reference is its variable's slot in the value array
        if i == 0:  # compile
            fmu_loop(kernel, r, state, lay, vals[:2], vidx, c[:2], QUAT_NORM_TOL)
            continue
        t0 = time.perf_counter()
        fmu_loop(kernel, r, state, lay, vals, vidx, c, QUAT_NORM_TOL)
        best = min(best, (time.perf_counter() - t0) / n)
    return best

mk_us = lambda: Usque(tuning=CONSISTENT, regime=NOMINAL)
mk_sd = lambda: Usquesd(tuning=CONSISTENT, regime=NOMINAL)
loop_usque(mk_us()._st, g[:2], m[:2], b[:2], qa[:2], wa[:2], c[:2], tq[:2])
loop_usquesd(mk_sd()._st, g[:2], m[:2], b[:2], qa[:2], wa[:2], c[:2], tq[:2])
out = {{"EstimatorUsque": {{"kernel": best_of(mk_us, py_usque),
                            "kernel_compiled": best_of(mk_us, lambda st: loop_usque(st, g, m, b, qa, wa, c, tq))}},
       "EstimatorUsquesd": {{"kernel": best_of(mk_sd, py_usquesd),
                              "kernel_compiled": best_of(mk_sd, lambda st: loop_usquesd(st, g, m, b, qa, wa, c, tq))}}}}
for name in out:
    out[name]["fmu_step"] = fmu_py(name)
    out[name]["fmu_step_compiled"] = fmu_compiled(name)
print(json.dumps(out), flush=True)
"""


def time_versus(other: Path, n: int, rounds: int = 4, repeat: int = 5):
    """Each filter's compiled step of this tree and of ``other`` (see the module docstring), in fresh
    processes taken in turn; ``{"this": ..., "other": ..., "ratio": this / other}`` of the best figures."""
    best = {"this": {}, "other": {}}
    for _ in range(rounds):
        for label, root in (("this", ROOT), ("other", other)):
            env = dict(os.environ, PYTHONPATH=str(root))
            r = subprocess.run([sys.executable, "-c", _VERSUS_SNIPPET.format(n=n, repeat=repeat)], env=env,
                               cwd=str(root), capture_output=True, text=True)
            if r.returncode != 0:
                raise RuntimeError(f"the timing process in {root} failed:\n{r.stderr}")
            for name, figs in json.loads(r.stdout.strip().splitlines()[-1]).items():
                for key, v in figs.items():
                    d = best[label].setdefault(name, {})
                    d[key] = min(d.get(key, math.inf), v)
    best["ratio"] = {name: {key: v / best["other"][name][key] for key, v in figs.items()}
                     for name, figs in best["this"].items()}
    best["other_tree"] = str(other)
    best["rounds"] = rounds
    return best


def print_versus(v):
    print(f"  this tree beside {v['other_tree']} (best of {v['rounds']} alternating processes), us per step:")
    for name, figs in v["this"].items():
        for key, t in figs.items():
            o, q = v["other"][name][key], v["ratio"][name][key]
            print(f"    {name:18s} {key:16s} this {t * 1e6:7.3f}  other {o * 1e6:7.3f}  this/other {q:.3f}")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=4000)
    ap.add_argument("--no-fmu", action="store_true", help="skip the FMU measurements")
    ap.add_argument("--versus", type=Path, default=None,
                    help="a copy of another version of the repository: time the filter steps beside it")
    ap.add_argument("--versus-only", action="store_true", help="with --versus: only that comparison")
    args = ap.parse_args(argv)
    n = args.steps
    if args.versus is not None and args.versus_only:
        res = {"steps": n, "unit": "s per step", "versus": time_versus(args.versus.resolve(), n)}
        print_versus(res["versus"])
        out = RESULTS.with_name("bench_estimators_versus.json")
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_text(json.dumps(res, indent=1))
        print(f"written {out.relative_to(ROOT)}")
        return res
    s = make_inputs(n)
    # warm the kernels (compile or load the cache) before timing
    for make in cores().values():
        time_core(make, s, 10, repeat=1)
    res = {"machine": {"platform": platform.platform(), "python": platform.python_version(),
                       "cpus": os.cpu_count(), "numba": __import__("numba").__version__,
                       "filterpy": __import__("filterpy").__version__},
           "steps": n, "unit": "s per step"}
    res["core"] = {name: time_core(make, s, n) for name, make in cores().items()}
    res["kernel"] = time_kernels(s, n)
    res["fmu_python"] = time_fmu_python(s, n, res["core"])
    res["kernel_compiled"] = {k: v["core"] for k, v in res["fmu_python"].items() if v["core_is"].startswith("comp")}
    res["filterpy_ukf"] = time_core(FilterpyUsque, s, min(n, 2000), repeat=2)
    if not args.no_fmu:
        from orchestrator.build import build_all

        paths = {p.stem: p for p in build_all(echo=lambda *_: None)}
        res["fmu"], res["fmu_first_step_fresh_process"] = {}, {}
        for name in cores():
            if name in paths:
                res["fmu"][name], _ = time_fmu(paths[name], s, n)
                res["fmu_first_step_fresh_process"][name] = time_fmu_first_step_fresh_process(paths[name])
    res["numba_first_call"] = time_numba_first_call()
    if args.versus is not None:
        res["versus"] = time_versus(args.versus.resolve(), n)
    us, sd, fp = res["core"]["EstimatorUsque"], res["core"]["EstimatorUsquesd"], res["filterpy_ukf"]
    py_side = max(v["python_side"] for v in res["fmu_python"].values())
    res["targets"] = {
        "usque_core_le_8us": us <= 8e-6,
        "usquesd_core_le_12us": sd <= 12e-6,
        "fmu_python_side_le_3us": py_side <= 3e-6,
        "fmu_python_side_worst": py_side,
        "usque_core_le_50us": us <= 50e-6,
        "usque_core_le_filterpy_over_5": us <= fp / 5.0,
        "usquesd_le_3x_usque": sd <= 3.0 * us,
        "usque_over_filterpy": us / fp,
        "usquesd_over_usque": sd / us,
        "paper_matlab_usque_s_per_step": 20.0 / 160000,
    }
    print(f"per-step wall time on {res['machine']['platform']} ({res['machine']['cpus']} CPUs), {n} steps:")
    for name, v in res["core"].items():
        line = f"  {name:26s} core {v * 1e6:8.2f} us"
        if name in res["kernel"]:
            line += f"   kernel {res['kernel'][name] * 1e6:7.2f} us"
        if "fmu" in res and name in res["fmu"]:
            line += f"   FMU via fmpy {res['fmu'][name] * 1e6:8.2f} us"
        print(line)
    print(f"  {'filterpy UKF (USQUE work)':26s} core {fp * 1e6:8.2f} us")
    print("  FMU slave methods called directly (pythonfmu's calls), us per step:")
    for name, v in res["fmu_python"].items():
        print(f"    {name:26s} set_real {v['set_real'] * 1e6:5.2f}  set_integer {v['set_integer'] * 1e6:5.2f}  "
              f"do_step {v['do_step'] * 1e6:6.2f}  get_real {v['get_real'] * 1e6:5.2f}  total {v['total'] * 1e6:6.2f}"
              f"  - core {v['core'] * 1e6:6.2f} = Python side {v['python_side'] * 1e6:5.2f}")
    print(f"  USQUE core <= 8 us: {us <= 8e-6}; USQUESD core <= 12 us: {sd <= 12e-6}; "
          f"worst FMU Python side {py_side * 1e6:.2f} us <= 3 us: {py_side <= 3e-6}")
    print(f"  USQUE / filterpy = {us / fp:.3f} (target <= 0.2); USQUESD / USQUE = {sd / us:.2f} (target <= 3); "
          f"USQUE <= 50 us: {us <= 50e-6}; paper's MATLAB USQUE: 125 us")
    for cls, r in res["numba_first_call"].items():
        print(f"  numba {cls}: import + first step {r['compile (empty cache)']:.2f} s with an empty cache, "
              f"{r['cache load']:.2f} s from the cache")
    if "fmu_first_step_fresh_process" in res:
        for name, v in res["fmu_first_step_fresh_process"].items():
            print(f"  FMU {name}: fresh process, load + instantiate + initialise + first doStep {v:.2f} s")
    if "versus" in res:
        print_versus(res["versus"])
    RESULTS.parent.mkdir(parents=True, exist_ok=True)
    RESULTS.write_text(json.dumps(res, indent=1))
    print(f"written {RESULTS.relative_to(ROOT)}")
    return res


if __name__ == "__main__":
    code = main()
    # Leave without C destructors: pythonfmu's exit-time teardown can abort a Python host after
    # the work is done (pythonfmu, github.com/NTNU-IHB/PythonFMU/issues/213 and /228; see tests/conftest.py).
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(code if isinstance(code, int) else 0)
