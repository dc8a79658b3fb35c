"""The CubeSat plant core: construct from :class:`PlantParams`, read ``outputs``, call ``advance(h)``.

Everything numerical of one communication step runs in one numba kernel
(:func:`plant_src.kernel.advance`) on arrays allocated here once. Random numbers come from
one ``numpy.random.SeedSequence(seed)``, split into independent streams (LCT sensors, ADCS,
start-up draws) that are pre-drawn in blocks and consumed in a fixed order, so a run repeats
exactly and does not depend on the communication step.

Time: an integer count of 1 us ticks. The ADCS runs at t = 0, adcs_period, 2 adcs_period, ...;
its first cycle (and the first LCT sample) happen at construction, so ``outputs`` hold the
t = 0 values with ``adcs_count = 1`` before the first step. After ``advance(h)`` from t the
outputs are the values at t + h; the 200 Hz sensor outputs are sampled at multiples of
``lct_period`` and held in between (the plant works with any communication step on the tick
grid, e.g. 1 ms, while the sensors stay at 200 Hz).

Steps of any size: a step that is not a whole number of ticks (1/300 s, 1e-12 s) ends at the nearest
tick, and the rounding is carried to the next step, so it never accumulates (the plant's clock has a
resolution of 1 us; a step shorter than half a tick may leave the outputs as they were). A long step
is made in pieces of at most :data:`CHUNK_TICKS`, so its memory stays bounded; a step longer than
:data:`MAX_STEP` is refused (one call would block its host for seconds: split it). A step either
completes or raises and leaves the plant exactly as before it, outputs included.
"""

from __future__ import annotations

import math

import numpy as np

from plant_src import kernel as K
from plant_src.environment import IgrfGrid
from plant_src.params import PlantParams
from plant_src.state import (
    N_OUT,
    N_RND_ADCS,
    N_RND_LCT,
    OUTPUT_FIELDS,
    OUTPUTS_DTYPE,
    new_state,
    pack_params,
)

TICKS_PER_S = 1_000_000
MAX_STEP = 3600.0
"""Longest communication step, s (one hour of simulated time takes about 2 s to compute)."""
CHUNK_TICKS = 10 * TICKS_PER_S
"""A step longer than this many ticks (10 s) is made in pieces of at most this length."""
_BLOCK_LCT = 20_000
_BLOCK_ADCS = 1_000

OUTPUTS = {}
"""name: (offset, size, unit, description) of every output, in the layout of ``CubeSatPlant.out``."""
for _name, _size, _unit, _doc in OUTPUT_FIELDS:
    OUTPUTS[_name] = (OUTPUTS_DTYPE.fields[_name][1] // 8, _size, _unit, _doc)


class CubeSatPlant:
    """6U CubeSat in a circular LEO with its 1 Hz ADCS and the LCT's 200 Hz sensors.

    ``outputs`` (float64 array, layout :data:`OUTPUTS`) and ``adcs_count`` hold the values at
    ``t`` (s); ``advance(h)`` moves to ``t + h``.
    """

    max_step = MAX_STEP
    """Longest communication step, s."""

    def __init__(self, params: PlantParams | None = None, **overrides):
        p = params if params is not None else PlantParams()
        if overrides:
            p = PlantParams(**{**p.__dict__, **overrides})
        self.p = p
        self._check(p)
        self.surfaces = p.surfaces()
        ss = np.random.SeedSequence(int(p.seed))
        gens = [np.random.Generator(np.random.PCG64(s)) for s in ss.spawn(3)]
        self._gen_lct, self._gen_adcs, gen_init = gens
        self.pr = pack_params(p, p.adcs_gyro_bias_sigma * gen_init.standard_normal(3))
        self.igrf = IgrfGrid(p.epoch_jd, p.semi_major_axis, p.mean_motion, p.arg_lat0, self.pr[0]["pq"],
                             dt=p.igrf_dt)
        self.rnd_lct = self._gen_lct.standard_normal((_BLOCK_LCT, N_RND_LCT))
        self.rnd_adcs = self._gen_adcs.standard_normal((_BLOCK_ADCS, N_RND_ADCS))
        self.st = new_state(p)
        self._count = self.st["adcs_count"]  # views of single fields, for the Python side
        self._row_lct = self.st["row_lct"]
        self._row_adcs = self.st["row_adcs"]
        self.out = np.zeros(N_OUT)
        self._tick = 0
        self._lim = 0
        self._igrf_values = self.igrf.values
        self._prepare(0)  # the blocks hold the rows of t = 0 (row 0 of each)
        self.advance_ticks(0)  # the samples at t = 0 and the outputs there
        self._prepare(0)

    @property
    def out(self) -> np.ndarray:
        """The outputs (float64, layout :data:`OUTPUTS`); may be set to another float64 vector of the same
        length (an FMU's value array), which the plant then writes."""
        return self._out

    @out.setter
    def out(self, vec: np.ndarray):
        if vec.dtype != np.float64 or vec.shape != (N_OUT,) or not vec.flags.c_contiguous:
            raise ValueError(f"the outputs must be a contiguous float64 vector of {N_OUT} values")
        vec[:] = getattr(self, "_out", vec)
        self._out = vec
        self._out_rec = vec.view(OUTPUTS_DTYPE)

    @property
    def x(self) -> np.ndarray:
        """The integrated state ``[q, omega, h_w]`` (plant_src.dynamics), a view."""
        return self.st[0]["x"]

    @staticmethod
    def _check(p: PlantParams):
        """Every parameter in its valid range (``PlantParams.problems``), else ValueError naming them."""
        problems = p.problems()
        if problems:
            raise ValueError("; ".join(problems))

    # -- stepping ----------------------------------------------------------------------------------
    @property
    def tick(self) -> int:
        return self._tick

    @property
    def t(self) -> float:
        return self.tick / TICKS_PER_S

    @property
    def adcs_count(self) -> int:
        return int(self._count[0])

    def advance(self, h: float) -> int | None:
        """One communication step of ``h`` seconds, any positive size up to :data:`MAX_STEP` (module
        docstring). Returns the number of ticks when ``h`` is a whole number of them (such a step does
        not touch the carried rounding), else None."""
        if not (0.0 < h <= MAX_STEP):
            raise ValueError(f"communication step {h!r} s is outside (0, {MAX_STEP:g}] s")
        exact = h * TICKS_PER_S
        n = round(exact)
        if abs(n - exact) <= 1e-3:
            self.advance_ticks(n)
            return n
        carry = self._carry + exact
        n = math.floor(carry + 0.5)
        self.advance_ticks(n)
        self._carry = carry - n
        return None

    _carry = 0.0
    """Ticks by which the plant's clock leads the sum of the steps (|carry| <= 1/2), from rounding."""

    def advance_ticks(self, n: int):
        """One communication step of ``n`` ticks (the hot path: Python ints only, then the kernel)."""
        t1 = self._tick + n
        if t1 >= self._lim or n > CHUNK_TICKS:
            self._advance_long(t1)
            return
        bad = K.advance(t1, self.st, self.pr, self.surfaces, self._igrf_values, self.rnd_lct, self.rnd_adcs,
                        self._out, self._out_rec)
        if bad:
            raise FloatingPointError(self._nonfinite(bad))
        self._tick = t1

    def _nonfinite(self, code: int) -> str:
        k = code - 1
        what = "the state"
        for name, (off, size, _, _) in OUTPUTS.items():
            if off <= k < off + size:
                what = f"output {name}" if size == 1 else f"output {name}[{k - off + 1}]"
        return f"the step would make {what} non-finite; the plant is as it was before the step"

    def _advance_long(self, t1: int):
        """The step to ``t1`` when it needs new random numbers or IGRF points, or is longer than
        :data:`CHUNK_TICKS`: in pieces ending on the LCT sample grid, each after :meth:`_prepare`; on
        failure everything, the random generators included, is put back."""
        saved = (self.st.copy(), self._out.copy(), self._tick, self._lim, self.rnd_lct,
                 self.rnd_adcs, self._gen_lct.bit_generator.state, self._gen_adcs.bit_generator.state)
        lct = int(self.pr[0]["lct_ticks"])
        try:
            while self._tick < t1:
                t = t1
                if t - self._tick > CHUNK_TICKS:
                    t = (self._tick + CHUNK_TICKS) // lct * lct
                if t >= self._lim:
                    self._prepare(t)
                bad = K.advance(t, self.st, self.pr, self.surfaces, self._igrf_values, self.rnd_lct,
                                self.rnd_adcs, self._out, self._out_rec)
                if bad:
                    raise FloatingPointError(self._nonfinite(bad))
                self._tick = t
        except BaseException:
            st, out, self._tick, self._lim, self.rnd_lct, self.rnd_adcs, g_lct, g_adcs = saved
            self.st[:], self._out[:] = st, out
            self._gen_lct.bit_generator.state = g_lct
            self._gen_adcs.bit_generator.state = g_adcs
            self._igrf_values = self.igrf.values
            raise

    def _prepare(self, t1: int):
        """Refill the random blocks and grow the IGRF grid so that the step to ``t1`` has what it needs."""
        t0 = self._tick
        lct, adcs = int(self.pr[0]["lct_ticks"]), int(self.pr[0]["adcs_ticks"])
        if t1 // lct - t0 // lct > len(self.rnd_lct) - int(self._row_lct[0]):
            self.rnd_lct = self._refill(self.rnd_lct, self._row_lct, self._gen_lct, t1 // lct - t0 // lct)
        if t1 // adcs - t0 // adcs > len(self.rnd_adcs) - int(self._row_adcs[0]):
            self.rnd_adcs = self._refill(self.rnd_adcs, self._row_adcs, self._gen_adcs, t1 // adcs - t0 // adcs)
        if t1 / TICKS_PER_S > self.igrf.t_end - self.igrf.dt:
            self.igrf.ensure(t1 / TICKS_PER_S + self.igrf.dt)
        self._igrf_values = self.igrf.values
        # the first tick T that the rows left now do not cover: the samples in (t0, T] must fit them
        lim_l = (t0 // lct + len(self.rnd_lct) - int(self._row_lct[0]) + 1) * lct
        lim_a = (t0 // adcs + len(self.rnd_adcs) - int(self._row_adcs[0]) + 1) * adcs
        lim_g = int((self.igrf.t_end - self.igrf.dt) * TICKS_PER_S)
        self._lim = min(lim_l, lim_a, lim_g)

    @staticmethod
    def _refill(block, row, gen, need):
        """``block``'s rows from ``row[0]`` on, then at least ``need + 1`` new ones; ``row[0]`` set to 0."""
        rest = block[int(row[0]):]
        new = gen.standard_normal((max(len(block), need + 1), block.shape[1]))
        row[0] = 0
        return np.vstack([rest, new])

    def output(self, name: str) -> np.ndarray:
        off, size = OUTPUTS[name][:2]
        return self._out[off : off + size].copy()

    def run(self, t_end: float, h: float, record=("q_true", "omega_true", "eps_adcs")):
        """Step to ``t_end`` with step ``h``; return the time vector and a dict of recorded outputs."""
        n = int(round(t_end / h))
        ts = np.empty(n + 1)
        rec = {k: np.empty((n + 1, OUTPUTS[k][1])) for k in record}
        ts[0] = self.t
        for k in record:
            rec[k][0] = self.output(k)
        hn = round(h * TICKS_PER_S)
        for i in range(1, n + 1):
            self.advance_ticks(hn)
            ts[i] = self.t
            for k in record:
                off, size = OUTPUTS[k][:2]
                rec[k][i] = self._out[off : off + size]
        return ts, rec
