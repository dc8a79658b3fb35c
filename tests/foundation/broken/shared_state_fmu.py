"""An FMU whose instances share their state through a class attribute."""
from pythonfmu import Fmi2Causality, Fmi2Slave, Real
from pythonfmu.enums import Fmi2Initial


class SharedState(Fmi2Slave):
    total = [0.0]

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.u = 0.0
        self.register_variable(Real("u", causality=Fmi2Causality.input, start=0.0))
        self.register_variable(Real("y", causality=Fmi2Causality.output, initial=Fmi2Initial.exact, start=0.0,
                                    getter=lambda: SharedState.total[0]))

    def do_step(self, t, h):
        if h <= 0 or self.u != self.u:
            return False
        SharedState.total[0] += self.u
        return True
