"""An FMU that accepts NaN inputs and non-positive steps without complaint."""
from pythonfmu import Fmi2Causality, Fmi2Slave, Real
from pythonfmu.enums import Fmi2Initial


class AcceptsNan(Fmi2Slave):
    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.u = 0.0
        self.y = 0.0
        self.register_variable(Real("u", causality=Fmi2Causality.input, start=0.0))
        self.register_variable(Real("y", causality=Fmi2Causality.output, initial=Fmi2Initial.exact, start=0.0))

    def do_step(self, t, h):
        self.y = 2.0 * self.u
        return True
