"""A stand-in estimator for the runner's tests: another FMU with an estimator's connectors.

Plain pythonfmu (none of the project's code), as an FMU exported from another tool would be.
``q_hat`` holds the last ``q_adcs`` it received (discretization); ``omega_hat`` is ``gain``
times the gyro sample it received, rad/s. ``crash_at`` >= 0 kills the process hosting the FMU
with SIGABRT in the first step from a time at or after it, s (a crashing native FMU).
"""

import os

from pythonfmu import Fmi2Causality, Fmi2Initial, Fmi2Slave, Fmi2Variability, Integer, Real


class SwapEstimator(Fmi2Slave):
    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.description = "test stand-in estimator (zero-order hold of q_adcs, scaled gyro rate)"
        self.u = {}
        self.y = {f"q_hat[{i}]": 0.0 for i in range(1, 5)}
        self.y["q_hat[4]"] = 1.0
        self.y.update({f"omega_hat[{i}]": 0.0 for i in range(1, 4)})
        for base, n, what in (("omega_gyro", 3, "gyro rate, rad/s, LCT"), ("b_magn", 3, "field, T, LCT"),
                              ("b_ref", 3, "reference field, T, N"), ("q_adcs", 4, "ADCS attitude q_BN"),
                              ("omega_adcs", 3, "ADCS rate, rad/s, B")):
            for i in range(1, n + 1):
                self._input(f"{base}[{i}]", f"{what}, component {i}")
        self.adcs_count = 0
        self.register_variable(Integer("adcs_count", causality=Fmi2Causality.input, description="ADCS updates"))
        for name in self.y:
            self.register_variable(Real(name, causality=Fmi2Causality.output, initial=Fmi2Initial.exact,
                                        variability=Fmi2Variability.continuous, description="estimate",
                                        getter=lambda n=name: self.y[n]))
        self.gain = 1.0
        self.crash_at = -1.0
        self.register_variable(Real("gain", causality=Fmi2Causality.parameter, variability=Fmi2Variability.tunable,
                                    description="omega_hat / omega_gyro, -"))
        self.register_variable(Real("crash_at", causality=Fmi2Causality.parameter,
                                    variability=Fmi2Variability.tunable, description="time of a crash, s (<0: none)"))

    def _input(self, name, description):
        self.u[name] = 0.0
        self.register_variable(Real(name, causality=Fmi2Causality.input, description=description,
                                    getter=lambda: self.u[name], setter=lambda v: self.u.__setitem__(name, v)))

    def do_step(self, current_time, step_size):
        if 0.0 <= self.crash_at <= current_time + 1e-9:
            os.abort()
        for i in range(1, 5):
            self.y[f"q_hat[{i}]"] = self.u[f"q_adcs[{i}]"]
        for i in range(1, 4):
            self.y[f"omega_hat[{i}]"] = self.gain * self.u[f"omega_gyro[{i}]"]
        return True
