"""An FMU whose output lacks initial="exact": fmpy's validation must reject it."""
from pythonfmu import Fmi2Causality, Fmi2Slave, Real


class NoExact(Fmi2Slave):
    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.u = 0.0
        self.y = 0.0
        self.register_variable(Real("u", causality=Fmi2Causality.input, start=0.0))
        self.register_variable(Real("y", causality=Fmi2Causality.output))

    def do_step(self, t, h):
        self.y = self.u
        return True
