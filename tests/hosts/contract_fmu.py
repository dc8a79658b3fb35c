"""A minimal slave for the statuses of the FMUs' binary: it refuses initialisation when asked, refuses
a step of a negative input, raises on a huge one, and otherwise copies its input to its output."""
from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability, Real
from pythonfmu.enums import Fmi2Initial, Fmi2Status
from pythonfmu.variables import Boolean


class Contract(Fmi2Slave):
    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.u = 0.0
        self.y = 0.0
        self.refuse_init = False
        self.register_variable(Real("u", causality=Fmi2Causality.input, start=0.0))
        self.register_variable(Real("y", causality=Fmi2Causality.output, initial=Fmi2Initial.exact, start=0.0))
        self.register_variable(Boolean("refuse_init", causality=Fmi2Causality.parameter,
                                       variability=Fmi2Variability.fixed, start=False))

    def exit_initialization_mode(self):
        if self.refuse_init:
            self.log("refuse_init is set: initialisation refused", Fmi2Status.error)
            return False
        return True

    def do_step(self, t, h):
        if self.u < 0.0:
            self.log(f"u = {self.u} < 0: step refused", Fmi2Status.error)
            return False
        if self.u > 100.0:
            raise ValueError(f"u = {self.u} is far too large")
        self.y = self.u
        return True
