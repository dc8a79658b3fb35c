"""FMU adapter of the USQUESD filter (see EstimatorUsquesd.md)."""

from estimator_src.tuning import INERTIA_DEFAULT
from estimator_src.usquesd import Usquesd
from lct_common.estimator_fmu import EstimatorSlave, usquesd_fmu_step
from lct_common.ranges import Interval, non_negative, positive

# name, description, valid range of a value that is not negative (negative: the preset's value)
_OVERRIDES = (
    ("sigma_Q_omega", "rate process noise per step sigma_Q,omega, rad/s (Eq. 22)", non_negative(1.0)),
    ("sigma_Q_dp", "attitude process noise per step sigma_Q,dp, rad (Eq. 22)", non_negative(1.0)),
    ("sigma_gyro", "gyro noise per sample sigma_gyro, rad/s (Eq. 23)", positive(1.0)),
    ("sigma_magn", "magnetometer noise sigma_magn, T (Eq. 23)", positive(1e-3)),
    ("omega0", "initial rate on every body axis, rad/s (Table 2)", non_negative(10.0)),
    ("sigma_omega0", "initial rate standard deviation, rad/s (Eq. 21)", positive(10.0)),
    ("sigma_dp0", "initial attitude-error standard deviation, rad (Eq. 21)", positive(4.0)),
    ("sigma_reset_att", "attitude standard deviation taken at an ADCS reset, rad", positive(1.0)),
    ("sigma_reset_omega", "rate standard deviation taken at an ADCS reset when reset_rate is true, rad/s",
     positive(10.0)),
)
INERTIA_RANGE = Interval(1e-4, 1e3)
"""Valid principal moment of inertia, kg.m2 (each)."""


class EstimatorUsquesd(EstimatorSlave):
    fmu_step = staticmethod(usquesd_fmu_step)
    uses_torque = True

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.description = "USQUESD unscented filter with the satellite dynamics: attitude error and body rate"

    def declare(self):
        self.declare_presets(_OVERRIDES)
        self.v_inertia = self.add_real("inertia", 3, "parameter", "principal moments of inertia Ix, Iy, Iz,"
                                       " kg.m2 (Eq. 14)", start=list(INERTIA_DEFAULT), valid=INERTIA_RANGE)
        self.add_bool("reset_rate", "parameter", "at an ADCS reset also set the rate to omega_adcs"
                      " (default false: keep the filter's rate)", False)
        self.add_bool("hold_rate", "parameter", "propagate each sigma point's attitude with its rate at t"
                      " (true) instead of the Euler-equation midpoint rate (false, default)", False)
        self.v_sigma_att = self.add_real("sigma_att", None, "output",
                                         "sqrt of the trace of the attitude-error covariance, rad")
        self.v_sigma_omega = self.add_real("sigma_omega", None, "output", "sqrt of the trace of the rate"
                                           " covariance, rad/s")
        self.v_dp_norm = self.add_real("dp_norm", None, "output", "norm of the updated local error dp before"
                                       " its reset (Eq. 24), rad")
        # the core's ``diag``: sigma_att, sigma_omega, dp_norm
        self.declare_diagnostics(self.v_sigma_att, self.v_dp_norm)

    def make_core(self):
        return Usquesd(reset=self.reset, q0=self.r(self.v_q0), inertia=self.r(self.v_inertia),
                       reset_rate=self.reset_rate, hold_rate=self.hold_rate, **self.preset_kwargs())
