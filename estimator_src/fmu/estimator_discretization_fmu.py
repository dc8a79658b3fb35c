"""FMU adapter of the discretization estimator (see EstimatorDiscretization.md)."""

from estimator_src.discretization import Discretization
from lct_common.estimator_fmu import EstimatorSlave, discretization_fmu_step


class EstimatorDiscretization(EstimatorSlave):
    fmu_step = staticmethod(discretization_fmu_step)
    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.description = "ADCS attitude and rate held between the 1 Hz ADCS updates (discretization)"

    def make_core(self):
        return Discretization(reset=self.reset, q0=self.r(self.v_q0))
