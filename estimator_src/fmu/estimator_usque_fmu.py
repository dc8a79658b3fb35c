"""FMU adapter of the USQUE filter (see EstimatorUsque.md)."""

from estimator_src.usque import Usque
from lct_common.estimator_fmu import EstimatorSlave, usque_fmu_step
from lct_common.ranges import non_negative, positive

# name, description, valid range of a value that is not negative (negative: the preset's value)
_OVERRIDES = (
    ("sigma_v", "gyro angle random walk sigma_v, rad/s^(1/2) (Eq. 18-19)", positive(1.0)),
    ("sigma_u", "gyro bias random walk sigma_u, rad/s^(3/2) (Eq. 18-19)", non_negative(1e-2)),
    ("sigma_magn", "magnetometer noise sigma_magn, T (Eq. 20)", positive(1e-3)),
    ("beta0", "initial gyro bias on every LCT axis, rad/s (Table 2)", non_negative(1.0)),
    ("sigma_beta0", "initial bias standard deviation, rad/s (Eq. 17)", positive(1.0)),
    ("sigma_dp0", "initial attitude-error standard deviation, rad (Eq. 17)", positive(4.0)),
    ("sigma_reset_att", "attitude standard deviation taken at an ADCS reset, rad", positive(1.0)),
)


class EstimatorUsque(EstimatorSlave):
    fmu_step = staticmethod(usque_fmu_step)
    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.description = "USQUE unscented filter (Crassidis & Markley 2003): attitude error and gyro bias"

    def declare(self):
        self.declare_presets(_OVERRIDES)
        self.v_bias_hat = self.add_real("bias_hat", 3, "output", "estimated gyro bias, rad/s, LCT frame")
        self.v_sigma_att = self.add_real("sigma_att", None, "output",
                                         "sqrt of the trace of the attitude-error covariance, rad")
        self.v_sigma_bias = self.add_real("sigma_bias", None, "output", "sqrt of the trace of the bias covariance,"
                                          " rad/s")
        self.v_dp_norm = self.add_real("dp_norm", None, "output", "norm of the updated local error dp before"
                                       " its reset (Eq. 24), rad")
        # the core's ``diag``: bias_hat, sigma_att, sigma_bias, dp_norm
        self.declare_diagnostics(self.v_bias_hat.start, self.v_dp_norm)

    def make_core(self):
        return Usque(reset=self.reset, q0=self.r(self.v_q0), **self.preset_kwargs())
