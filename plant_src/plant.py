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

from lct_common.attitude import quat_normalize
from plant_src import kernel as K
from plant_src.environment import IgrfGrid, density, gmst
from plant_src.orbit import orbit_basis
from plant_src.params import MU_EARTH, OMEGA_EARTH, P_SUN_1AU, PlantParams
from plant_src.sensors import gyro_discretisation, gyro_steady_state, magn_sample

TICKS_PER_S = 1_000_000
MAX_STEP = 3600.0
"""Longest communication step, s (one hour of simulated time takes about 2 s to compute)."""
CHUNK_TICKS = 10 * TICKS_PER_S
"""A step longer than this many ticks (10 s) is made in pieces of at most this length."""
_BLOCK_LCT = 20_000
_BLOCK_ADCS = 1_000

OUTPUTS = {
    # name: (offset, size, unit, description)
    "q_true": (K.O_Q, 4, "-", "true attitude q_BN, scalar-last"),
    "omega_true": (K.O_W, 3, "rad/s", "true body rate, B frame"),
    "q_adcs": (K.O_QADCS, 4, "-", "attitude sent by the ADCS (held between 1 Hz updates), q_BN"),
    "omega_adcs": (K.O_WADCS, 3, "rad/s", "body rate sent by the ADCS (held), B frame"),
    "omega_gyro": (K.O_GYRO, 3, "rad/s", "LCT gyroscope measurement (200 Hz, held), LCT frame"),
    "b_magn": (K.O_MAGN, 3, "T", "LCT magnetometer measurement (200 Hz, held), LCT frame"),
    "b_ref": (K.O_BREF, 3, "T", "IGRF-14 geomagnetic field at the spacecraft, N frame"),
    "torque": (
        K.O_TORQUE,
        3,
        "N.m",
        "torque sent to USQUESD, B frame: with torque_knowledge 0 the total torque M of Eq. 14 "
        "(I dw/dt + w x Iw = M), wheels included; 1 the actuators as commanded (no disturbances, no wheel "
        "torque error); 2 zero",
    ),
    "eps_adcs": (K.O_EPS, 3, "rad", "ADCS pointing error [alpha_x, alpha_y, alpha_z] of Eq. 16, B frame"),
    # the ADCS's own determination, whatever adcs_knowledge: what q_adcs/omega_adcs carry with
    # adcs_knowledge = 1 (the study feeds it to its estimators fed with a determined attitude)
    "q_det": (
        K.O_QDET,
        4,
        "-",
        "ADCS determined attitude q_BN (Wahba SVD), scalar-last, held between 1 Hz updates, "
        "whatever adcs_knowledge (= q_adcs when adcs_knowledge = 1)",
    ),
    "omega_det": (
        K.O_WDET,
        3,
        "rad/s",
        "ADCS determined body rate (ADCS gyro), B frame, held between 1 Hz updates, "
        "whatever adcs_knowledge (= omega_adcs when adcs_knowledge = 1)",
    ),
    "h_wheel": (K.O_HW, 4, "N.m.s", "reaction wheel axial angular momentum, per wheel"),
    "tau_wheel": (
        K.O_TAUW,
        4,
        "N.m",
        "reaction wheel motor torque (held over the control period), per wheel",
    ),
    "m_mtq": (K.O_MTQ, 3, "A.m^2", "magnetorquer dipole (held), B frame"),
    "r_N": (K.O_RN, 3, "m", "spacecraft position, N frame"),
    "eclipse": (K.O_ECL, 1, "-", "1 in the Earth's shadow, else 0"),
    "wheel_speed": (K.O_WSPD, 4, "rad/s", "reaction wheel speed relative to the body, per wheel"),
    "tau_ext": (
        K.O_TEXT,
        3,
        "N.m",
        "environmental torque (GG + SRP + drag + magnetic incl. torquers), B frame",
    ),
    "adcs_vectors": (
        K.O_NVEC,
        1,
        "-",
        "vector observations (sun, magnetometer, horizon, 2 stars) in the last Wahba solution, 0 if none",
    ),
}


def _ticks(seconds: float, what: str) -> int:
    n = round(seconds * TICKS_PER_S)
    if n <= 0 or abs(n - seconds * TICKS_PER_S) > 1e-6 * max(1.0, n):
        raise ValueError(f"{what} = {seconds!r} s is not a positive whole number of 1 us ticks")
    return int(n)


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
        lct = _ticks(p.lct_period, "lct_period")
        adcs = _ticks(p.adcs_period, "adcs_period")
        if adcs % lct:
            raise ValueError("adcs_period must be a whole multiple of lct_period")
        if lct % int(p.n_substeps):
            raise ValueError("lct_period must be a whole number of ticks per substep")
        sub = lct // int(p.n_substeps)
        self.inertia = p.inertia
        self.inertia_inv = np.linalg.inv(self.inertia)
        self.w_axes = p.wheel_axes()
        self.w_pinv = np.linalg.pinv(self.w_axes)
        a, n = p.semi_major_axis, p.mean_motion
        self.pq = orbit_basis(p.raan, p.inclination)
        self.surfaces = p.surfaces()
        self.m_res = np.asarray(p.m_residual, dtype=float)
        counts_per_rads = p.gyro_lsb_per_dps * 180.0 / math.pi
        self.gyro_mats = gyro_discretisation(
            p.lct_period,
            p.gyro_wn,
            p.gyro_zeta,
            2 * math.pi * p.gyro_lpf_hz,
            p.gyro_lpf_zeta,
            counts_per_rads,
        )
        self.igrf = IgrfGrid(p.epoch_jd, a, n, p.arg_lat0, self.pq, dt=p.igrf_dt)

        pf = np.zeros(K.N_PF)
        pf[K.F_A], pf[K.F_N], pf[K.F_U0], pf[K.F_MU] = a, n, p.arg_lat0, MU_EARTH
        pf[K.F_JD0], pf[K.F_GMST0], pf[K.F_WE] = p.epoch_jd, gmst(p.epoch_jd), OMEGA_EARTH
        pf[K.F_RHO], pf[K.F_CD], pf[K.F_PSUN] = density(p.altitude), p.drag_cd, P_SUN_1AU
        pf[K.F_MMAX], pf[K.F_KBDOT], pf[K.F_K1], pf[K.F_K2], pf[K.F_KRD] = (
            p.mtq_m_max,
            p.k_bdot,
            p.k1,
            p.k2,
            p.k_rate_damp,
        )
        pf[K.F_TAUMAX], pf[K.F_HMAX], pf[K.F_TAUNOISE] = p.rw_tau_max, p.rw_h_max, p.rw_tau_noise
        pf[K.F_SUNSIG], pf[K.F_MAGASIG], pf[K.F_HORSIG], pf[K.F_HORFOV] = (
            p.sun_sigma,
            p.adcs_mag_sigma,
            p.horizon_sigma,
            p.horizon_fov,
        )
        pf[K.F_STARSIG], pf[K.F_STARSEP], pf[K.F_STARRATE] = p.star_sigma, p.star_sep, p.star_rate_max
        pf[K.F_STARSUN], pf[K.F_STAREARTH], pf[K.F_GYRASIG] = (
            p.star_sun_excl,
            p.star_earth_excl,
            p.adcs_gyro_sigma,
        )
        pf[K.F_MAGNSIG], pf[K.F_MAGNRES], pf[K.F_MAGNRANGE] = p.magn_sigma, p.magn_resolution, p.magn_range
        pf[K.F_GCNT], pf[K.F_GMAX] = counts_per_rads, float(2 ** (int(p.gyro_bits) - 1))
        pf[K.F_GSIG] = p.gyro_noise_density / math.sqrt(p.lct_period)  # white noise of power ND^2, sample T
        pf[K.F_IGRFDT], pf[K.F_JW] = p.igrf_dt, p.rw_inertia
        self.pf = pf
        pi = np.zeros(K.N_PI, dtype=np.int64)
        pi[K.I_MODE], pi[K.I_GAINFORM], pi[K.I_KNOW] = (
            int(p.control_mode),
            int(p.gain_form),
            int(p.adcs_knowledge),
        )
        pi[K.I_DIST], pi[K.I_LCT], pi[K.I_ADCS], pi[K.I_SUB] = int(bool(p.disturbances)), lct, adcs, sub
        pi[K.I_NSURF] = len(self.surfaces)
        pi[K.I_TORQK] = int(p.torque_knowledge)
        self.pi = pi

        ss = np.random.SeedSequence(int(p.seed))
        gens = [np.random.Generator(np.random.PCG64(s)) for s in ss.spawn(3)]
        self._gen_lct, self._gen_adcs, gen_init = gens
        self.gyro_bias_adcs = p.adcs_gyro_bias_sigma * gen_init.standard_normal(3)
        self.gyro_bias_l = np.asarray(p.gyro_bias, dtype=float)
        self.rnd_lct = self._gen_lct.standard_normal((_BLOCK_LCT, K.N_RND_LCT))
        self.rnd_adcs = self._gen_adcs.standard_normal((_BLOCK_ADCS, K.N_RND_ADCS))

        self.fs = np.zeros(K.N_FS + K.N_BACKUP)  # the state, then the kernel's backup of it
        self.x = self.fs[K.FS_X : K.FS_X + 11]
        self.aux = self.fs[K.FS_AUX : K.FS_AUX + K.N_AUX]
        self.xg = self.fs[K.FS_XG : K.FS_XG + 12].reshape(3, 4)
        self.x[:4] = quat_normalize(np.asarray(p.q0, dtype=float))
        self.x[4:7] = np.asarray(p.omega0, dtype=float)
        self.aux[K.A_QDET : K.A_QDET + 4] = self.x[:4]
        self.ist = np.zeros(K.N_IST, dtype=np.int64)
        self.out = np.zeros(K.N_OUT)
        g = self.gyro_mats
        parts = [
            self.inertia,
            self.inertia_inv,
            self.w_axes,
            self.w_pinv,
            self.pq,
            self.m_res,
            g[0],
            g[1],
            g[2],
            g[3],
            self.gyro_bias_l,
            self.gyro_bias_adcs,
            self.surfaces,
        ]
        self.fc = np.concatenate([np.ascontiguousarray(a, dtype=float).ravel() for a in parts])
        assert self.fc.size == K.C_SURF + self.surfaces.size
        self._init_sensors()
        K.do_adcs(
            self.x,
            0.0,
            pf,
            pi,
            self.inertia,
            self.w_axes,
            self.w_pinv,
            self.pq,
            self.igrf.values,
            self.gyro_bias_adcs,
            self.aux,
            self.ist,
            self.rnd_adcs,
        )
        self.fs[K.FS_ENV + K.E_TICK] = -1.0
        K.write_outputs(
            self.x,
            0,
            pf,
            pi,
            self.inertia,
            self.w_axes,
            self.pq,
            self.surfaces,
            self.m_res,
            self.igrf.values,
            self.aux,
            self.out,
            self.fs[K.FS_ENV : K.FS_ENV + K.N_ENV],
            self.fs[K.FS_SCR : K.FS_SCR + K.N_SCR],
        )
        self._tick = 0
        self._lim = 0
        self._igrf_values = self.igrf.values
        self._prepare(0)

    @staticmethod
    def _check(p: PlantParams):
        """Every parameter in its valid range (``PlantParams.problems``), else ValueError naming them."""
        problems = p.problems()
        if problems:
            raise ValueError("; ".join(problems))

    def _init_sensors(self):
        """The t = 0 LCT samples: gyro filters in steady state at the initial rate."""
        j = self.ist[K.S_RL]
        self.ist[K.S_RL] = j + 1
        w = self.x[4:7]
        w_l = np.array([-w[0], -w[1], w[2]]) + self.gyro_bias_l
        noise = self.pf[K.F_GSIG] * self.rnd_lct[j, :3]
        gyro_steady_state(self.xg, w_l, noise, self.pf[K.F_GCNT])
        y = np.clip(self.xg[:, 2], -self.pf[K.F_GMAX], self.pf[K.F_GMAX] - 1.0)
        self.aux[K.A_GYRO : K.A_GYRO + 3] = np.floor(y + 0.5) / self.pf[K.F_GCNT]
        self.aux[K.A_WLPREV : K.A_WLPREV + 3] = w_l
        self.aux[K.A_NPREV : K.A_NPREV + 3] = noise
        from lct_common.attitude import rotate
        from plant_src.environment import igrf_interp

        b_n = np.empty(3)
        igrf_interp(self.igrf.values, self.p.igrf_dt, 0.0, b_n)
        b_b = rotate(self.x[:4], b_n)
        m = np.empty(3)
        magn_sample(
            np.array([-b_b[0], -b_b[1], b_b[2]]),
            self.rnd_lct[j, 3:6],
            self.p.magn_sigma,
            self.p.magn_resolution,
            self.p.magn_range,
            m,
        )
        self.aux[K.A_MAGN : K.A_MAGN + 3] = m

    # -- stepping ----------------------------------------------------------------------------------
    @property
    def tick(self) -> int:
        return self._tick

    @property
    def t(self) -> float:
        return self.tick / TICKS_PER_S

    @property
    def adcs_count(self) -> int:
        return int(self.ist[K.S_COUNT])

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
        bad = K.advance(
            t1,
            self.fs,
            self.fc,
            self.pf,
            self.pi,
            self.ist,
            self._igrf_values,
            self.rnd_lct,
            self.rnd_adcs,
            self.out,
        )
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
        saved = (self.fs.copy(), self.ist.copy(), self.out.copy(), self._tick, self._lim, self.rnd_lct,
                 self.rnd_adcs, self._gen_lct.bit_generator.state, self._gen_adcs.bit_generator.state)
        lct = int(self.pi[K.I_LCT])
        try:
            while self._tick < t1:
                t = t1
                if t - self._tick > CHUNK_TICKS:
                    t = (self._tick + CHUNK_TICKS) // lct * lct
                if t >= self._lim:
                    self._prepare(t)
                bad = K.advance(t, self.fs, self.fc, self.pf, self.pi, self.ist, self._igrf_values, self.rnd_lct,
                                self.rnd_adcs, self.out)
                if bad:
                    raise FloatingPointError(self._nonfinite(bad))
                self._tick = t
        except BaseException:
            fs, ist, out, self._tick, self._lim, self.rnd_lct, self.rnd_adcs, g_lct, g_adcs = saved
            self.fs[:], self.ist[:], self.out[:] = fs, ist, out
            self._gen_lct.bit_generator.state = g_lct
            self._gen_adcs.bit_generator.state = g_adcs
            self._igrf_values = self.igrf.values
            raise

    def _prepare(self, t1: int):
        """Refill the random blocks and grow the IGRF grid so that the step to ``t1`` has what it needs."""
        t0 = self._tick
        lct, adcs = int(self.pi[K.I_LCT]), int(self.pi[K.I_ADCS])
        if t1 // lct - t0 // lct > len(self.rnd_lct) - int(self.ist[K.S_RL]):
            self.rnd_lct = self._refill(self.rnd_lct, K.S_RL, self._gen_lct, t1 // lct - t0 // lct)
        if t1 // adcs - t0 // adcs > len(self.rnd_adcs) - int(self.ist[K.S_RA]):
            self.rnd_adcs = self._refill(self.rnd_adcs, K.S_RA, self._gen_adcs, t1 // adcs - t0 // adcs)
        if t1 / TICKS_PER_S > self.igrf.t_end - self.igrf.dt:
            self.igrf.ensure(t1 / TICKS_PER_S + self.igrf.dt)
        self._igrf_values = self.igrf.values
        # the first tick T that the rows left now do not cover: the samples in (t0, T] must fit them
        lim_l = (t0 // lct + len(self.rnd_lct) - int(self.ist[K.S_RL]) + 1) * lct
        lim_a = (t0 // adcs + len(self.rnd_adcs) - int(self.ist[K.S_RA]) + 1) * adcs
        lim_g = int((self.igrf.t_end - self.igrf.dt) * TICKS_PER_S)
        self._lim = min(lim_l, lim_a, lim_g)

    def _refill(self, block, idx, gen, need):
        i = int(self.ist[idx])
        rest = block[i:]
        new = gen.standard_normal((max(len(block), need + 1), block.shape[1]))
        self.ist[idx] = 0
        return np.vstack([rest, new])

    def output(self, name: str) -> np.ndarray:
        off, size = OUTPUTS[name][:2]
        return self.out[off : off + size].copy()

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
                rec[k][i] = self.out[off : off + size]
        return ts, rec
