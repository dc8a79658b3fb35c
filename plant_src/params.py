"""Every parameter of the CubeSat plant, with the paper's value (or a stated CubeSat part) as default.

Units are SI and written in each field's ``metadata["unit"]``; ``metadata["doc"]`` is the
description that also becomes the FMU variable's description. Sources:

- spacecraft, orbit, controller gains, LCT sensors: the paper (Garbagnati et al., SSC25),
  section "Satellite and LCT models" and Table 1;
- ADCS sensors and actuators: classes of real CubeSat parts (stated per field) where the
  paper only names the sensor;
- environment: Vallado, *Fundamentals of Astrodynamics and Applications*, 4th ed. (exponential
  atmosphere, Table 8-4; Sun almanac, Alg. 29), Wertz, *Spacecraft Attitude Determination and
  Control* (surface force model).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields

import numpy as np

from lct_common.ranges import Choice, Interval, Quaternion, check, count, non_negative, positive, symmetric

MU_EARTH = 3.986004418e14
"""Earth's gravitational parameter, m^3/s^2 (WGS-84 / EGM-96)."""
R_EARTH = 6378137.0
"""Earth's equatorial radius, m (WGS-84)."""
OMEGA_EARTH = 7.2921158553e-5
"""Earth's rotation rate, rad/s."""
P_SUN_1AU = 4.56e-6
"""Solar radiation pressure at 1 AU on a perfect absorber, N/m^2 (1367 W/m^2 / c)."""
AU = 1.495978707e11
"""Astronomical unit, m."""
JD_1900, JD_2030 = 2415020.5, 2462502.5
"""Julian dates of 1900-01-01 and 2030-01-01 00:00 UTC: the span of the IGRF-14 coefficients."""


def _p(default, unit, doc, kind="real", valid=None):
    """A parameter field: its default, unit, description, FMI kind and valid range (``lct_common.ranges``;
    None only for Booleans)."""
    meta = {"unit": unit, "doc": doc, "kind": kind, "valid": valid}
    if isinstance(default, (list, tuple)):
        return field(default_factory=lambda: list(default), metadata=meta)
    return field(default=default, metadata=meta)


@dataclass
class PlantParams:
    """Parameters of :class:`plant_src.plant.CubeSatPlant` (see the module docstring)."""

    # -- interface parameters ----------------------------------------------------------------------------
    q0: list = _p([0.0, 0.0, 0.0, 1.0], "-", "initial attitude q_BN, scalar-last", valid=Quaternion())
    omega0: list = _p([0.01, 0.01, 0.01], "rad/s", "initial body rate, B frame", valid=symmetric(10.0))
    seed: int = _p(1, "-", "seed of every random number in the plant", "int", valid=count(0, 2**31 - 1))
    adcs_knowledge: int = _p(
        0,
        "-",
        "q_adcs/omega_adcs carry 0 = true state sampled at the ADCS update "
        "(paper), 1 = the ADCS's determined attitude and rate",
        "int",
        valid=Choice((0, 1), "truth, determined"),
    )
    torque_knowledge: int = _p(
        0,
        "-",
        "what the torque output carries: 0 = the true total torque M of Eq. 14, 1 = the commanded actuator "
        "torque only (wheels and torquers as commanded, no disturbances, no actuator noise), 2 = zero",
        "int",
        valid=Choice((0, 1, 2), "true total, commanded, zero"),
    )
    control_mode: int = _p(
        1,
        "-",
        "0 = no control, 1 = reaction-wheel pointing law (Eq. 4), 2 = detumbling (B-dot + wheel rate damping)",
        "int",
        valid=Choice((0, 1, 2), "none, pointing, detumbling"),
    )
    disturbances: bool = _p(True, "-", "environmental torques on/off", "bool")
    adcs_period: float = _p(1.0, "s", "ADCS period (determination, control, telemetry)", valid=Interval(1e-3, 100.0))
    lct_period: float = _p(0.005, "s", "LCT sensor sampling period", valid=Interval(1e-5, 0.1))

    # -- integration -------------------------------------------------------------------------------
    n_substeps: int = _p(
        1,
        "-",
        "RK4 substeps per LCT period (integration step = lct_period/n_substeps)",
        "int",
        valid=count(1, 1000),
    )

    # -- spacecraft (paper: 8 kg 6U box, uniform mass) --------------------------------------------
    mass: float = _p(8.0, "kg", "spacecraft mass", valid=Interval(0.1, 1000.0))
    size_x: float = _p(0.1, "m", "box size along X_B", valid=Interval(0.01, 5.0))
    size_y: float = _p(0.2, "m", "box size along Y_B", valid=Interval(0.01, 5.0))
    size_z: float = _p(0.3, "m", "box size along Z_B", valid=Interval(0.01, 5.0))
    r_cm: list = _p(
        [0.0, 0.0, 0.0],
        "m",
        "centre of mass offset from the box centre, B frame "
        "(paper: uniform mass, so zero; a non-zero offset makes drag and SRP torques grow)",
        valid=symmetric(1.0),
    )
    panel_z: float = _p(
        0.05, "m", "Z_B position of the centre of each stowed 1Ux2U panel on the +-Y faces", valid=symmetric(2.5)
    )
    panel_cs: float = _p(0.05, "-", "solar-cell panel specular reflectivity", valid=non_negative(1.0))
    panel_cd: float = _p(0.05, "-", "solar-cell panel diffuse reflectivity", valid=non_negative(1.0))
    bus_cs: float = _p(0.3, "-", "bus surface specular reflectivity (aluminium/anodised)", valid=non_negative(1.0))
    bus_cd: float = _p(0.2, "-", "bus surface diffuse reflectivity", valid=non_negative(1.0))
    drag_cd: float = _p(2.2, "-", "drag coefficient of each surface", valid=non_negative(10.0))
    m_residual: list = _p(
        [2.0e-3, -3.0e-3, 4.0e-3],
        "A.m^2",
        "residual magnetic dipole, B frame (6U CubeSats: 1e-3..1e-2 A.m^2)",
        valid=symmetric(100.0),
    )

    # -- orbit (paper: circular, 522.17 km; sun-synchronous) --------------------------------------
    altitude: float = _p(
        522.17e3, "m", "circular orbit altitude above R_E = 6378.137 km", valid=Interval(150e3, 40000e3)
    )
    inclination: float = _p(
        math.radians(97.5), "rad", "orbit inclination (sun-synchronous)", valid=Interval(0.0, math.pi)
    )
    raan: float = _p(
        math.radians(30.0),
        "rad",
        "right ascension of the ascending node at epoch (default: Sun beta angle -65 deg, 25 deg from "
        "the star tracker boresight in LVLH pointing, so the tracker is blinded in daylight)",
        valid=symmetric(2.0 * math.pi),
    )
    arg_lat0: float = _p(0.0, "rad", "argument of latitude at epoch", valid=symmetric(2.0 * math.pi))
    epoch_jd: float = _p(
        2460857.5,
        "d",
        "epoch, Julian date UTC (default 2025-06-30 00:00 UTC, inside IGRF-14)",
        valid=Interval(JD_1900, JD_2030),
    )
    igrf_dt: float = _p(
        10.0, "s", "time step of the IGRF grid along the orbit (cubic interpolation)", valid=Interval(1.0, 600.0)
    )

    # -- reaction wheels: 4 in a pyramid; part class: 6U CubeSat wheel, 20 mN.m.s / 2 mN.m ----------
    rw_beta: float = _p(
        math.atan(1.0 / math.sqrt(2.0)),
        "rad",
        "pyramid elevation of the wheel axes (35.26 deg: equal capacity along the three body axes)",
        valid=Interval(0.0, 0.5 * math.pi),
    )
    rw_h_max: float = _p(0.020, "N.m.s", "wheel momentum limit (per wheel)", valid=positive(10.0))
    rw_tau_max: float = _p(0.002, "N.m", "wheel motor torque limit (per wheel)", valid=positive(10.0))
    rw_inertia: float = _p(
        1.2e-5, "kg.m^2", "wheel rotor axial inertia (for the wheel speed output)", valid=positive(1.0)
    )
    rw_tau_noise: float = _p(
        3.0e-6,
        "N.m",
        "wheel torque error, 1 sigma per wheel and control period (speed-loop error and torque ripple of small wheels)",
        valid=non_negative(1.0),
    )

    # -- magnetorquers: 3 along the body axes; part class: CubeSat torque rod/air coil 0.2 A.m^2 ----
    mtq_m_max: float = _p(0.2, "A.m^2", "magnetorquer dipole limit (per axis)", valid=positive(100.0))
    k_bdot: float = _p(2.0e4, "A.m^2.s/T", "B-dot gain: m = -k_bdot dB/dt (then saturated)", valid=non_negative(1e9))

    # -- control (paper Eq. 4) ----------------------------------------------------------------------
    k1: float = _p(0.08, "1/s (gain_form 1) or N.m.s (gain_form 0)", "rate gain k1 of Eq. 4", valid=non_negative(100.0))
    k2: float = _p(
        0.0065, "1/s^2 (gain_form 1) or N.m (gain_form 0)", "attitude gain k2 of Eq. 4", valid=non_negative(100.0)
    )
    gain_form: int = _p(
        1,
        "-",
        "Eq. 4 gains: 0 = literal torques (unstable on Z at 1 Hz), "
        "1 = multiplied by the inertia matrix, u = I(-k1 w_e - k2 (Ae^T-Ae)^v) + w x Iw",
        "int",
        valid=Choice((0, 1), "literal torques, times the inertia"),
    )
    k_rate_damp: float = _p(
        0.006,
        "1/s",
        "wheel rate-damping gain of the detumbling mode, u = -k I w (0.006: |w| < 0.01 rad/s after "
        "~560 s, the paper's Fig. 7 time scale; B-dot alone leaves 0.33 rad/s at 800 s)",
        valid=non_negative(100.0),
    )

    # -- ADCS sensors -------------------------------------------------------------------------------
    sun_sigma: float = _p(
        math.radians(0.1),
        "rad",
        "fine sun sensor noise, 1 sigma per axis (CubeSat fine sun sensor class, ~0.1 deg)",
        valid=positive(1.0),
    )
    adcs_mag_sigma: float = _p(
        50e-9, "T", "ADCS magnetometer noise, 1 sigma per axis (CubeSat MEMS/AMR class)", valid=positive(1e-3)
    )
    horizon_sigma: float = _p(
        math.radians(0.2),
        "rad",
        "horizon (IR Earth) sensor nadir noise, 1 sigma per axis (CubeSat horizon sensor class, ~0.2 deg)",
        valid=positive(1.0),
    )
    horizon_fov: float = _p(
        math.radians(60.0), "rad", "horizon sensor field half-angle about +Z_B", valid=Interval(0.0, math.pi)
    )
    star_sigma: float = _p(
        30.0 / 3600.0 * math.pi / 180.0,
        "rad",
        "star tracker noise per star direction, 1 sigma per axis (nano star tracker class, 10..30 arcsec)",
        valid=positive(0.1),
    )
    star_sep: float = _p(
        math.radians(8.0),
        "rad",
        "angle of the two modelled star directions from the boresight +Y_B",
        valid=Interval(0.0, 0.5 * math.pi, lo_open=True),
    )
    star_rate_max: float = _p(
        math.radians(1.0), "rad/s", "star tracker available below this body rate", valid=non_negative(100.0)
    )
    star_sun_excl: float = _p(
        math.radians(40.0), "rad", "star tracker sun exclusion half-angle", valid=Interval(0.0, math.pi)
    )
    star_earth_excl: float = _p(
        math.radians(80.0), "rad", "star tracker Earth (nadir) exclusion half-angle", valid=Interval(0.0, math.pi)
    )
    adcs_gyro_sigma: float = _p(
        math.radians(0.005),
        "rad/s",
        "ADCS gyro rate noise, 1 sigma per 1 s sample (navigation-grade MEMS, ~0.005 deg/s/sqrt(Hz))",
        valid=non_negative(1.0),
    )
    adcs_gyro_bias_sigma: float = _p(
        math.radians(1.0 / 3600.0),
        "rad/s",
        "ADCS gyro residual bias, 1 sigma per axis (drawn once at start; ~1 deg/h after calibration)",
        valid=non_negative(1.0),
    )

    # -- LCT gyroscope IAM-20380 (paper Table 1) ------------------------------------------------------
    gyro_wn: float = _p(2.0 * math.pi * 1000.0, "rad/s", "gyro sensor dynamics natural frequency", valid=positive(1e6))
    gyro_zeta: float = _p(math.sqrt(2.0) / 2.0, "-", "gyro sensor dynamics damping", valid=positive(10.0))
    gyro_noise_density: float = _p(
        math.radians(0.01), "rad/s/sqrt(Hz)", "gyro rate noise density", valid=non_negative(1.0)
    )
    gyro_lsb_per_dps: float = _p(131.0, "LSB/(deg/s)", "gyro sensitivity", valid=positive(1e6))
    gyro_lpf_hz: float = _p(177.0, "Hz", "gyro digital low-pass cutoff", valid=positive(1e5))
    gyro_lpf_zeta: float = _p(math.sqrt(2.0) / 2.0, "-", "gyro low-pass damping", valid=positive(10.0))
    gyro_bits: int = _p(
        16, "-", "gyro output word length (saturation at +-2^(bits-1) counts)", "int", valid=count(2, 32)
    )
    gyro_bias: list = _p(
        [0.0, 0.0, 0.0], "rad/s", "LCT gyro bias, LCT frame (paper: calibrated, zero)", valid=symmetric(1.0)
    )

    # -- LCT magnetometer RM-3100 (paper Table 1) ---------------------------------------------------
    magn_sigma: float = _p(20e-9, "T", "magnetometer noise, 1 sigma per axis and sample", valid=non_negative(1e-3))
    magn_resolution: float = _p(
        26e-9, "T", "magnetometer quantisation step (Table 1 'sensitivity')", valid=positive(1e-5)
    )
    magn_range: float = _p(800e-6, "T", "magnetometer saturation (+- per axis)", valid=positive(1e-2))

    # ---------------------------------------------------------------------------------------------
    @property
    def inertia(self) -> np.ndarray:
        """Uniform box: I = m/12 diag(y^2 + z^2, x^2 + z^2, x^2 + y^2), kg.m^2."""
        x, y, z, m = self.size_x, self.size_y, self.size_z, self.mass
        return np.diag([m * (y * y + z * z) / 12.0, m * (x * x + z * z) / 12.0, m * (x * x + y * y) / 12.0])

    @property
    def gyro_full_scale(self) -> float:
        """Gyro range, rad/s per axis: where its output word saturates, 2^(bits-1) counts over the sensitivity."""
        return math.radians(2 ** (self.gyro_bits - 1) / self.gyro_lsb_per_dps)

    @property
    def semi_major_axis(self) -> float:
        return R_EARTH + self.altitude

    @property
    def mean_motion(self) -> float:
        return math.sqrt(MU_EARTH / self.semi_major_axis**3)

    def wheel_axes(self) -> np.ndarray:
        """Wheel spin axes as columns, B frame: w_i = [cb cos a_i, cb sin a_i, sb], a_i = 45 + 90 i deg."""
        b = self.rw_beta
        a = np.radians(45.0 + 90.0 * np.arange(4))
        return np.vstack([math.cos(b) * np.cos(a), math.cos(b) * np.sin(a), np.full(4, math.sin(b))])

    def surfaces(self) -> np.ndarray:
        """Surface model rows [n_B(3), centre_B(3) relative to the centre of mass, area, c_spec, c_diff].

        The six box faces; each +-Y face (an X-Z surface) is split into the stowed 1Ux2U solar
        panel (0.1 x 0.2 m, centred at z = panel_z) and the remaining bus strip.
        """
        x, y, z = self.size_x, self.size_y, self.size_z
        rows = []
        for s in (1.0, -1.0):
            rows.append([s, 0, 0, s * x / 2, 0, 0, y * z, self.bus_cs, self.bus_cd])
            rows.append([0, 0, s, 0, 0, s * z / 2, x * y, self.bus_cs, self.bus_cd])
            panel_len = min(0.2, z)
            rows.append([0, s, 0, 0, s * y / 2, self.panel_z, x * panel_len, self.panel_cs, self.panel_cd])
            rest = z - panel_len
            if rest > 0:
                # the bus strip: the part of [-z/2, z/2] the panel does not cover (panel flush with one end)
                zc = self.panel_z - np.sign(self.panel_z or 1.0) * (panel_len + rest) / 2.0
                rows.append([0, s, 0, 0, s * y / 2, zc, x * rest, self.bus_cs, self.bus_cd])
        arr = np.array(rows, dtype=float)
        arr[:, 3:6] -= np.asarray(self.r_cm, dtype=float)
        return arr

    @classmethod
    def names(cls) -> list[str]:
        return [f.name for f in fields(cls)]

    @classmethod
    def meta(cls) -> dict[str, dict]:
        return {f.name: dict(f.metadata) for f in fields(cls)}

    def problems(self) -> list[str]:
        """Every parameter outside its valid range (the ``valid`` rule of its field), then the
        constraints between parameters (periods in whole microseconds, the ADCS period a multiple of
        the LCT period, whole-microsecond substeps, reflectivities), each as one message naming the
        parameter and its range; empty when the set is valid."""
        out = []
        for f in fields(self):
            rule = f.metadata["valid"]
            if rule is not None:
                msg = check(f.name, getattr(self, f.name), rule)
                if msg is not None:
                    out.append(msg)
        if out:
            return out
        ticks = {}
        for name in ("lct_period", "adcs_period"):
            v = getattr(self, name) * 1e6
            if abs(v - round(v)) > 1e-6 * max(1.0, v):
                out.append(
                    f"parameter {name} = {getattr(self, name)!r} is invalid; valid: a whole number of microseconds"
                )
            ticks[name] = round(v)
        if out:
            return out
        if ticks["adcs_period"] % ticks["lct_period"]:
            out.append(
                f"parameter adcs_period = {self.adcs_period!r} is invalid; valid: a whole multiple of"
                f" lct_period = {self.lct_period!r} s"
            )
        if ticks["lct_period"] % int(self.n_substeps):
            out.append(
                f"parameter n_substeps = {self.n_substeps!r} is invalid; valid: a divisor of lct_period"
                f" in microseconds ({ticks['lct_period']})"
            )
        for a, b in (("panel_cs", "panel_cd"), ("bus_cs", "bus_cd")):
            if getattr(self, a) + getattr(self, b) > 1.0:
                out.append(
                    f"parameters {a} + {b} = {getattr(self, a) + getattr(self, b)!r} exceed 1"
                    " (reflected fractions of the incident light); valid: a sum in [0, 1]"
                )
        return out
