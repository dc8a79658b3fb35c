"""FMU adapter of the gyro quaternion-propagation estimator (see EstimatorPropagation.md)."""

from estimator_src.propagation import Propagation
from lct_common.estimator_fmu import EstimatorSlave, propagation_fmu_step


class EstimatorPropagation(EstimatorSlave):
    fmu_step = staticmethod(propagation_fmu_step)
    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.description = "ADCS attitude propagated with the LCT gyro (quaternion kinematics, Eq. 6-7)"

    def make_core(self):
        return Propagation(reset=self.reset, q0=self.r(self.v_q0))
