"""A throwaway stand-in for the CubeSatPlant FMU, with the names of docs/interface.md, for co-simulation tests.

Truth: a rigid body turning at a constant body rate ``omega0`` (so the total torque of Eq. 14
is ``omega x (I omega)``), attitude propagated exactly (``quat_propagate``). The ADCS sends the
true attitude and rate every ``adcs_period`` (``adcs_knowledge`` 0) or the truth with a 0.05°
error (1). Gyro and magnetometer at ``lct_period`` with white noise (0.141 °/s, 20 nT), in the
LCT frame; the reference field turns slowly in N. ``fail_at`` >= 0 injects a failure at that
time: ``fail_mode`` 1 raises inside the step (the plant's doStep fails), 2 sends a NaN gyro
sample (the estimators' input check fails).
"""

import numpy as np
from pythonfmu import DefaultExperiment

from lct_common.attitude import R_LCT_B, quat_from_rotvec, quat_mult, quat_propagate, rotate
from lct_common.fmu_adapter import VectorSlave

INERTIA = np.array([0.0867, 0.0667, 0.0333])


class CubeSatPlant(VectorSlave):
    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.description = "stub plant for tests (constant-rate rigid body, noisy LCT sensors)"
        self.default_experiment = DefaultExperiment(start_time=0.0, stop_time=800.0, step_size=0.005)
        a = self.add_real
        self.v_q_true = a("q_true", 4, "output", "true attitude q_BN", start=[0, 0, 0, 1])
        self.v_omega_true = a("omega_true", 3, "output", "true body rate, rad/s, B")
        self.v_q_adcs = a("q_adcs", 4, "output", "ADCS attitude q_BN, held at 1 Hz", start=[0, 0, 0, 1])
        self.v_omega_adcs = a("omega_adcs", 3, "output", "ADCS rate, rad/s, B")
        self.add_int("adcs_count", "output", "ADCS updates sent", 0)
        self.v_gyro = a("omega_gyro", 3, "output", "gyro rate, rad/s, LCT")
        self.v_b_magn = a("b_magn", 3, "output", "magnetometer field, T, LCT")
        self.v_b_ref = a("b_ref", 3, "output", "reference field, T, N")
        self.v_torque = a("torque", 3, "output", "total torque, N.m, B")
        self.v_eps = a("eps_adcs", 3, "output", "ADCS pointing error, rad, B")
        self.v_q0 = a("q0", 4, "parameter", "initial attitude", start=[0, 0, 0, 1])
        self.v_omega0 = a("omega0", 3, "parameter", "initial body rate, rad/s", start=[0.01, 0.01, 0.01])
        self.add_int("seed", "parameter", "random seed", 1)
        self.add_int("adcs_knowledge", "parameter", "0 truth, 1 determined", 0)
        self.add_int("control_mode", "parameter", "unused by the stub", 1)
        self.add_bool("disturbances", "parameter", "unused by the stub", True)
        self.v_adcs_period = a("adcs_period", None, "parameter", "ADCS period, s", start=1.0)
        self.v_lct_period = a("lct_period", None, "parameter", "LCT sensor period, s", start=0.005)
        self.v_fail_at = a("fail_at", None, "parameter", "time of an injected failure, s (<0: none)", start=-1.0)
        self.add_int("fail_mode", "parameter", "1 raise in step, 2 NaN gyro sample", 1)

    def start(self):
        r = self._r
        self.rng = np.random.default_rng(self.seed)
        self.q = np.array(r[self.v_q0]) / np.linalg.norm(r[self.v_q0])
        self.w = np.array(r[self.v_omega0], dtype=float)
        self.tick = 0
        self.adcs_ticks = round(r[self.v_adcs_period] * 1e6)
        self.lct_ticks = round(r[self.v_lct_period] * 1e6)
        self.adcs_count = 0
        self._sample(0.0, adcs=True, lct=True)

    def _b_ref(self, t):
        ang = 1.1e-3 * t
        return 4e-5 * np.array([np.cos(ang), np.sin(ang) * 0.6, 0.5 + 0.3 * np.sin(ang)])

    def _sample(self, t, adcs, lct):
        r = self._r
        r[self.v_q_true] = self.q
        r[self.v_omega_true] = self.w
        r[self.v_torque] = np.cross(self.w, INERTIA * self.w)
        if adcs:
            self.adcs_count += 1
            q = self.q
            if self.adcs_knowledge == 1:
                q = quat_mult(quat_from_rotvec(self.rng.normal(0.0, np.radians(0.05), 3)), q)
            r[self.v_q_adcs] = q / np.linalg.norm(q)
            r[self.v_omega_adcs] = self.w
        if lct:
            b = self._b_ref(t)
            r[self.v_b_ref] = b
            r[self.v_b_magn] = R_LCT_B @ rotate(self.q, b) + self.rng.normal(0.0, 2e-8, 3)
            r[self.v_gyro] = R_LCT_B @ self.w + self.rng.normal(0.0, np.radians(0.141), 3)
            fail_at = r[self.v_fail_at]
            if self.fail_mode == 2 and 0.0 <= fail_at <= t:
                r[self.v_gyro][1] = np.nan

    def _nonfinite_output(self):
        # fail_mode 2 emits a NaN gyro sample on purpose, to test the estimators' input checks: let it
        # pass the adapter's check of the outputs
        return None

    def step(self, t, h):
        fail_at = self._r[self.v_fail_at]
        if self.fail_mode == 1 and 0.0 <= fail_at <= t:
            raise RuntimeError("injected failure")
        n = round(h * 1e6)
        self.q = quat_propagate(self.q, self.w, h)
        self.tick += n
        self._sample(self.tick * 1e-6, adcs=self.tick % self.adcs_ticks == 0, lct=self.tick % self.lct_ticks == 0)
