"""FMU adapter of the CubeSat plant (see CubeSatPlant.md): maps FMI variables to the core."""

from pythonfmu import DefaultExperiment

from lct_common.fmu_adapter import VectorSlave
from lct_common.ranges import describe
from plant_src.params import PlantParams

_ICD_FIRST = (
    "q0",
    "omega0",
    "seed",
    "adcs_knowledge",
    "torque_knowledge",
    "control_mode",
    "disturbances",
    "adcs_period",
    "lct_period",
)


class CubeSatPlant(VectorSlave):
    """6U CubeSat in LEO with its 1 Hz ADCS and the LCT's 200 Hz gyroscope and magnetometer."""

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.description = (
            "6U CubeSat in a circular LEO: environment torques, wheels and magnetorquers, 1 Hz ADCS "
            "(Wahba SVD, Eq. 4 pointing / B-dot detumbling), "
            "LCT IAM-20380 gyro and RM-3100 magnetometer at 200 Hz. Any communication step in (0, 3600] s: "
            "the plant's clock has 1 us resolution (a step's end is rounded to the nearest us, the rounding "
            "carried to the next step); longer steps are refused"
        )
        self.default_experiment = DefaultExperiment(start_time=0.0, stop_time=800.0, step_size=0.005)
        from plant_src.plant import OUTPUTS  # light: the kernels compile at the first call only

        self._out_views = {}
        first = None
        for name, (off, size, unit, desc) in OUTPUTS.items():
            view = self.add_real(name, None if size == 1 else size, "output", f"{desc}, {unit}")
            start = view if isinstance(view, int) else view.start
            if first is None:
                first = start
            assert start - first == off, "outputs must be declared in the core's layout order"
        self._out = slice(first, first + sum(v[1] for v in OUTPUTS.values()))
        self.add_int("adcs_count", "output", "number of ADCS updates sent so far (changes at 1 Hz), -", 0)
        defaults = PlantParams()
        meta = PlantParams.meta()
        self._params = {}
        order = list(_ICD_FIRST) + [n for n in PlantParams.names() if n not in _ICD_FIRST]
        for name in order:
            m = meta[name]
            v = getattr(defaults, name)
            desc = f"{m['doc']}, {m['unit']}"
            if m["valid"] is not None:  # checked by parameter_problems, through PlantParams.problems
                desc = describe(desc, m["valid"])
            if m["kind"] == "int":
                self.add_int(name, "parameter", desc, int(v))
                self._params[name] = ("int", None)
            elif m["kind"] == "bool":
                self.add_bool(name, "parameter", desc, bool(v))
                self._params[name] = ("bool", None)
            elif isinstance(v, list):
                self._params[name] = ("vec", self.add_real(name, len(v), "parameter", desc, v))
            else:
                self._params[name] = ("real", self.add_real(name, None, "parameter", desc, v))
        self.core = None
        self._ticks: dict[float, int] = {}

    def _plant_params(self) -> PlantParams:
        kw = {}
        for name, (kind, slot) in self._params.items():
            if kind == "int":
                kw[name] = int(getattr(self, name))
            elif kind == "bool":
                kw[name] = bool(getattr(self, name))
            elif kind == "vec":
                kw[name] = [float(x) for x in self._r[slot]]
            else:
                kw[name] = float(self._r[slot])
        return PlantParams(**kw)

    def parameter_problems(self) -> list[str]:
        """Each parameter outside the valid range its ``PlantParams`` field declares, and the constraints
        between them (``PlantParams.problems``)."""
        return self._plant_params().problems()

    def start(self):
        from plant_src.plant import CubeSatPlant as Core

        self._ticks = {}
        self.core = Core(self._plant_params())
        # the core writes its outputs straight into the FMU's value array (same layout)
        self._r[self._out] = self.core.out
        self.core.out = self._r[self._out]
        self.adcs_count = self.core.adcs_count

    def step(self, t, h):
        n = self.core.advance(h)
        self.adcs_count = self.core.adcs_count
        if n is not None:
            self._ticks[h] = n  # a whole number of ticks the core accepted: the hot path below takes it

    def do_step(self, current_time, step_size):
        # The hot path, once a step size has been accepted by the checked path below: the plant
        # has no inputs to check, so one step is the core's kernel call and the count. A failed
        # step leaves the core as it was (CubeSatPlant.advance_ticks).
        n = self._ticks.get(step_size)
        if n is None or not self._started:
            return super().do_step(current_time, step_size)
        core = self.core
        try:
            core.advance_ticks(n)
        except Exception as exc:
            return self._step_failed(exc, current_time)
        self.adcs_count = core.adcs_count
        return True
