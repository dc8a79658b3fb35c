"""FMU adapter of the linear-extrapolation estimator (see EstimatorExtrapolation.md)."""

from estimator_src.extrapolation import Extrapolation
from lct_common.estimator_fmu import EstimatorSlave, extrapolation_fmu_step
from lct_common.ranges import Choice


class EstimatorExtrapolation(EstimatorSlave):
    fmu_step = staticmethod(extrapolation_fmu_step)
    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.description = "Attitude extrapolated from the two most recent ADCS updates (linear extrapolation)"

    def declare(self):
        self.add_int("method", "parameter", "0 = linear in the quaternion components, normalised (paper);"
                     " 1 = geodesic (constant-rate continuation of the last update interval)", 0,
                     valid=Choice((0, 1), "linear, geodesic"))

    def make_core(self):
        return Extrapolation(reset=self.reset, q0=self.r(self.v_q0), method=self.method)
