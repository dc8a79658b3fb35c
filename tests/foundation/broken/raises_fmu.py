"""An FMU that raises inside do_step after a few steps."""
from pythonfmu import Fmi2Causality, Fmi2Slave, Real
from pythonfmu.enums import Fmi2Initial


class Raises(Fmi2Slave):
    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.u = 0.0
        self.y = 0.0
        self.n = 0
        self.register_variable(Real("u", causality=Fmi2Causality.input, start=0.0))
        self.register_variable(Real("y", causality=Fmi2Causality.output, initial=Fmi2Initial.exact, start=0.0))

    def do_step(self, t, h):
        self.n += 1
        if self.n > 10:
            raise RuntimeError("deliberate failure inside do_step")
        self.y = self.u
        return True
