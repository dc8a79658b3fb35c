"""Tunings of the two filters: the paper's Table 2 as printed, and one consistent with the sensors.

The numbers are data: Table 2 in ``data/paper/table2.csv`` (as printed, with its units), the few
figures of neither Table 2 nor the sensors in ``data/paper/tunings.toml``, and the simulated sensors'
and the spacecraft's figures in the plant's parameter defaults (``plant_src.params.PlantParams``).
This module reads them (the one reader of those two files) and derives the ``consistent`` figures.

Two presets per filter, selected by ``tuning`` (0 = ``paper``, 1 = ``consistent``), each for the
two regimes of Table 2 (``regime`` 0 = dynamic, 1 = nominal: only the initial state and covariance
depend on it). All values are SI (rad, rad/s, T); the derivation of every number is below.

Reading of Table 2 (paper, "Convergence Study for the Kalman Filters")
---------------------------------------------------------------------------
- ``sigma_beta,dyn = 1 deg`` and ``sigma_omega = 10 deg / 1 deg`` are printed without a time unit.
  They are initial standard deviations of a *rate*; the reading taken is deg/s (a MATLAB
  ``deg2rad`` of the printed number, used as rad/s). With deg/h a 0.05 deg/s bias would sit
  180 sigma away from the initial guess and could not be learnt.
- ``beta_0 = 0.1 deg/h`` and ``omega_0 = 0.2 rad/s`` (dyn) / ``0.01 rad/s`` (nom) are scalars:
  applied to every axis (the paper's truths start at [0.22; 0.24; 0.24] and [0.01; 0.01; 0.01]).
- ``sigma_v = 2.0569e-6 rad/s^(1/2)`` and ``sigma_u = 4.6651e-10 rad/s^(3/2)`` are the printed
  values of Eq. 18. ``sigma_u = BRW / sqrt(3 t_bias)`` with BRW = 0.01 deg/h = 4.848e-8 rad/s and
  t_bias = 3600 s reproduces it. ``sigma_v`` is 0.1 deg/sqrt(h) = 2.909e-5 rad/s^(1/2) divided by
  sqrt(200), not ``ARW sqrt(B)`` (which would give 4.11e-4 with ARW in deg/sqrt(h)); the printed
  number is used (the data sheets' noise figures).
- USQUESD ``sigma_gyro = 0.01 deg/s/sqrt(Hz)`` is the data-sheet *density*; "as printed" uses the
  number as a per-sample standard deviation, 0.01 deg/s = 1.745e-4 rad/s.
- ``sigma_Q,omega = 0.05 deg/s`` and ``sigma_Q,dp = 1e-9 rad`` are per-step standard deviations
  (Eq. 22 is a discrete covariance: it is added per filter step).
- ``sigma_magn = 0.2 uT`` for both filters (Eq. 20, 23).

The ``consistent`` tuning (the sensors the plant simulates)
-----------------------------------------------------------------------------------
- Gyro IAM-20380, rate-noise density N_g = 0.01 deg/s/sqrt(Hz) = 1.7453e-4 rad/s/sqrt(Hz) (the
  plant's ``gyro_noise_density``), white noise drawn per 200 Hz sample (its ``lct_period``) with band
  B = 200 Hz (as the paper's Simulink block): per-sample
  standard deviation ``sigma_g = N_g sqrt(B) = 0.1414 deg/s = 2.4682e-3 rad/s``.
  USQUE's angle random walk ``sigma_v`` is the density itself: over a step dt a zero-order-held
  sample adds an attitude error of variance ``(sigma_g dt)^2 = N_g^2 B dt^2 = sigma_v^2 dt`` with
  ``B dt = 1``, so ``sigma_v = N_g = 1.7453e-4 rad/s^(1/2)``. USQUESD's gyro measurement noise is
  the per-sample value, ``sigma_gyro = sigma_g = 2.4682e-3 rad/s``.
- Gyro bias random walk: the data sheet gives no figure; the paper's ``sigma_u`` (above) is kept
  (no sensor figure replaces it).
- Magnetometer RM-3100 as the plant simulates it: 20 nT white noise (paper Table 1) and
  quantisation to the 26 nT sensitivity step of Table 1, whose uniform error adds
  26/sqrt(12) = 7.5 nT (the plant's ``magn_sigma`` and ``magn_resolution``):
  ``sigma_magn = sqrt(20^2 + 26^2/12) nT = 21.4 nT``. (The data sheet's 15 nT RMS at cycle count
  200 and 13 nT resolution would give 15.5 nT.)
- USQUESD rate process noise: the plant hands the filter the total torque (its ``torque`` output), so the model
  error of Eq. 14 is what the torque held over one 5 ms step and the unmodelled remainder leave.
  Taking an unmodelled torque of ``sigma_M = 1e-6 N m`` (ten times the largest environmental
  torque of this 6U; ``tunings.toml``) on the smallest principal inertia of the plant's box,
  0.0333 kg m^2, over its LCT period dt = 5 ms:
  ``sigma_Q,omega = sigma_M dt / I_z = 1.5e-7 rad/s`` per step.
- ``sigma_Q,dp``: the attitude kinematics is exact given the rate, so the paper's 1e-9 rad floor
  (per step) is kept.
- Initial states and covariances (Eq. 17, 21) are those of Table 2 in both tunings: they describe
  the initial knowledge, not the sensors.

Not from Table 2: ``sigma_reset_att`` (rad), the attitude uncertainty a filter takes at an ADCS
reset (its covariance block is set to ``sigma_reset_att^2 I``, cross terms zeroed; see the filter
modules). Default 1e-6 rad: the ADCS sends the truth in the paper's set-up
(``adcs_knowledge = 0``); for a determined attitude use the ADCS knowledge error (about 0.1 deg =
1.745e-3 rad).
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass, fields, replace
from functools import cache
from pathlib import Path

import tomllib

from plant_src.params import PlantParams

DATA_DIR = Path(__file__).resolve().parent.parent / "data" / "paper"
"""The paper's data files (bundled with the estimator FMUs by ``orchestrator.build``)."""
REGIMES = ("dynamic", "nominal")
DEG = math.pi / 180.0

PAPER, CONSISTENT = 0, 1
DYNAMIC, NOMINAL = 0, 1

UNITS_SI = {"rad": 1.0, "rad/s": 1.0, "rad/s^(1/2)": 1.0, "rad/s^(3/2)": 1.0, "N.m": 1.0, "deg": DEG,
            "deg/s": DEG, "deg/h": DEG / 3600.0, "uT": 1e-6}
"""Factor from each unit of the data files to SI."""


@cache
def table2() -> dict[str, dict[str, dict[str, float]]]:
    """Table 2 (``table2.csv``) in SI: ``{filter: {regime: {field: value}}}``, the fields named as the
    tunings' are."""
    out: dict = {}
    with open(DATA_DIR / "table2.csv", newline="") as f:
        for r in csv.DictReader(f):
            for regime in (REGIMES if r["regime"] == "both" else (r["regime"],)):
                out.setdefault(r["filter"], {}).setdefault(regime, {})[r["field"]] = (
                    float(r["value"]) * UNITS_SI[r["unit"]])
    return out


@cache
def tunings_data() -> dict:
    """``tunings.toml``: ``{section: {name: SI value}}`` from each ``{value, unit}``."""
    with open(DATA_DIR / "tunings.toml", "rb") as f:
        raw = tomllib.load(f)
    return {sec: {k: v["value"] * UNITS_SI[v["unit"]] for k, v in body.items()} for sec, body in raw.items()}


_PLANT = PlantParams()
LCT_DT = _PLANT.lct_period
"""LCT sample interval, s (200 Hz): the plant's ``lct_period``."""
GYRO_DENSITY = _PLANT.gyro_noise_density
"""IAM-20380 rate-noise density, rad/s/sqrt(Hz) (Table 1; the plant's ``gyro_noise_density``)."""
GYRO_BAND = 1.0 / LCT_DT
"""Band of the simulated white gyro noise, Hz (one draw per 200 Hz sample)."""
GYRO_SIGMA_SAMPLE = GYRO_DENSITY * math.sqrt(GYRO_BAND)
"""Per-sample gyro noise standard deviation, rad/s (2.4682e-3 = 0.1414 deg/s)."""
MAGN_SIGMA = math.sqrt(_PLANT.magn_sigma**2 + _PLANT.magn_resolution**2 / 12.0)
"""RM-3100 noise standard deviation as simulated (20 nT noise and 26 nT quantisation, Table 1), T."""
INERTIA_DEFAULT = tuple(float(v) for v in _PLANT.inertia.diagonal())
"""Principal inertia of the plant's 8 kg, 0.1 x 0.2 x 0.3 m uniform box, kg m^2: (0.0867, 0.0667, 0.0333)."""
SIGMA_RESET_ATT = tunings_data()["reset"]["sigma_reset_att"]
"""Default attitude standard deviation taken at an ADCS reset, rad (ADCS sends the truth)."""
SIGMA_TORQUE_UNMODELLED = tunings_data()["consistent"]["sigma_torque_unmodelled"]
"""Unmodelled torque behind the consistent USQUESD rate process noise, N m."""


class _Tuning:
    def with_overrides(self, **kw):
        """Replace the fields given with a non-negative value (negative = keep the preset)."""
        unknown = set(kw) - {f.name for f in fields(self)}
        if unknown:
            raise ValueError(f"unknown tuning fields {sorted(unknown)}")
        return replace(self, **{k: float(v) for k, v in kw.items() if v is not None and v >= 0.0})


@dataclass(frozen=True)
class UsqueTuning(_Tuning):
    """USQUE numbers (SI). State order inside the filter: ``[dp; beta]`` (Eq. 10 lists ``[beta; dp]``)."""

    beta0: float  # initial gyro bias, each LCT axis, rad/s
    sigma_beta0: float  # Eq. 17, rad/s
    sigma_dp0: float  # Eq. 17, rad
    sigma_v: float  # angle random walk, rad/s^(1/2), Eq. 18-19
    sigma_u: float  # bias random walk, rad/s^(3/2), Eq. 18-19
    sigma_magn: float  # Eq. 20, T
    sigma_reset_att: float = SIGMA_RESET_ATT  # rad


@dataclass(frozen=True)
class UsquesdTuning(_Tuning):
    """USQUESD numbers (SI). State order inside the filter: ``[dp; omega]`` (Eq. 13 lists ``[omega; dp]``)."""

    omega0: float  # initial rate, each body axis, rad/s
    sigma_omega0: float  # Eq. 21, rad/s
    sigma_dp0: float  # Eq. 21, rad
    sigma_Q_omega: float  # Eq. 22, rad/s per step
    sigma_Q_dp: float  # Eq. 22, rad per step
    sigma_gyro: float  # Eq. 23, rad/s per sample
    sigma_magn: float  # Eq. 23, T
    sigma_reset_att: float = SIGMA_RESET_ATT  # rad
    sigma_reset_omega: float = tunings_data()["reset"]["sigma_reset_omega"]  # rad/s, with reset_rate only


CONSISTENT_SENSORS = {
    "usque": {"sigma_v": GYRO_DENSITY, "sigma_magn": MAGN_SIGMA},
    "usquesd": {"sigma_Q_omega": SIGMA_TORQUE_UNMODELLED * LCT_DT / min(INERTIA_DEFAULT),
                "sigma_gyro": GYRO_SIGMA_SAMPLE, "sigma_magn": MAGN_SIGMA},
}
"""The ``consistent`` tuning's noise figures (the module docstring derives them); its other fields are
Table 2's (the initial values, USQUE's ``sigma_u`` and USQUESD's ``sigma_Q_dp``)."""


def _preset(filt: str, cls, tuning: int, regime: int):
    _check(tuning, regime)
    preset = cls(**table2()[filt][REGIMES[int(regime)]])
    return preset if tuning == PAPER else replace(preset, **CONSISTENT_SENSORS[filt])


def usque_tuning(tuning: int = CONSISTENT, regime: int = DYNAMIC) -> UsqueTuning:
    """USQUE preset: Table 2 initial values of the ``regime`` with the ``tuning``'s noise figures."""
    return _preset("usque", UsqueTuning, tuning, regime)


def usquesd_tuning(tuning: int = CONSISTENT, regime: int = DYNAMIC) -> UsquesdTuning:
    """USQUESD preset: Table 2 initial values of the ``regime`` with the ``tuning``'s noise figures."""
    return _preset("usquesd", UsquesdTuning, tuning, regime)


def _check(tuning, regime):
    if int(tuning) not in (PAPER, CONSISTENT):
        raise ValueError(f"tuning must be 0 (paper) or 1 (consistent), got {tuning}")
    if int(regime) not in (DYNAMIC, NOMINAL):
        raise ValueError(f"regime must be 0 (dynamic) or 1 (nominal), got {regime}")
