"""The plant kernel's named records: its constants, its state and its outputs, each laid out once here.

Each is a numpy structured dtype; the kernel receives arrays of them and reads the fields by name
(``st.tau_wheels``, ``pr.inertia``, ``out.eps_adcs``), numba compiling a field access to a fixed offset.
A record array costs a kernel call about 1 us to pass (a plain array 0.1 us), so the state and its
backup are one array of two. :func:`pack_params` fills the constants from
:class:`~plant_src.params.PlantParams`, :func:`new_state` the state; :data:`OUTPUT_FIELDS` is also the
order of the FMU's outputs.
"""

from __future__ import annotations

import math

import numpy as np

from lct_common.attitude import quat_normalize
from plant_src.environment import density, gmst
from plant_src.orbit import orbit_basis
from plant_src.params import MU_EARTH, OMEGA_EARTH, P_SUN_1AU, PlantParams
from plant_src.sensors import gyro_discretisation

F8, I8 = np.float64, np.int64
N_WHEELS = 4
N_X = 7 + N_WHEELS
"""Length of the integrated state ``x = [q (4), omega (3), h_w (wheels)]`` (plant_src.dynamics)."""

PARAMS = np.dtype(
    [
        # orbit and environment
        ("semi_major_axis", F8), ("mean_motion", F8), ("arg_lat0", F8), ("mu", F8), ("epoch_jd", F8),
        ("gmst0", F8), ("omega_earth", F8), ("rho", F8), ("drag_cd", F8), ("p_sun", F8), ("igrf_dt", F8),
        ("pq", F8, (2, 3)),  # rows P, Q of the orbit plane (plant_src.orbit.orbit_basis)
        # spacecraft and actuators
        ("inertia", F8, (3, 3)), ("inertia_inv", F8, (3, 3)), ("w_axes", F8, (3, N_WHEELS)),
        ("w_pinv", F8, (N_WHEELS, 3)), ("m_res", F8, (3,)), ("rw_inertia", F8), ("rw_tau_max", F8),
        ("rw_h_max", F8), ("rw_tau_noise", F8), ("mtq_m_max", F8),
        # ADCS control and sensors
        ("k_bdot", F8), ("k1", F8), ("k2", F8), ("k_rate_damp", F8), ("sun_sigma", F8), ("adcs_mag_sigma", F8),
        ("horizon_sigma", F8), ("horizon_fov", F8), ("star_sigma", F8), ("star_sep", F8), ("star_rate_max", F8),
        ("star_sun_excl", F8), ("star_earth_excl", F8), ("adcs_gyro_sigma", F8), ("gyro_bias_adcs", F8, (3,)),
        # LCT sensors
        ("magn_sigma", F8), ("magn_resolution", F8), ("magn_range", F8), ("gyro_counts_per_rads", F8),
        ("gyro_count_max", F8), ("gyro_noise_sigma", F8), ("gyro_bias_lct", F8, (3,)), ("gyro_phi", F8, (4, 4)),
        ("gyro_g0", F8, (4,)), ("gyro_g1", F8, (4,)), ("gyro_gn", F8, (4,)),
        # switches and the tick grid
        ("control_mode", I8), ("gain_form", I8), ("adcs_knowledge", I8), ("disturbances", I8),
        ("torque_knowledge", I8), ("lct_ticks", I8), ("adcs_ticks", I8), ("sub_ticks", I8),
    ],
    align=True,
)
"""The plant's constants (set at construction)."""

OUTPUT_FIELDS = (
    # name, size, unit, description
    ("q_true", 4, "-", "true attitude q_BN, scalar-last"),
    ("omega_true", 3, "rad/s", "true body rate, B frame"),
    ("q_adcs", 4, "-", "attitude sent by the ADCS (held between 1 Hz updates), q_BN"),
    ("omega_adcs", 3, "rad/s", "body rate sent by the ADCS (held), B frame"),
    ("omega_gyro", 3, "rad/s", "LCT gyroscope measurement (200 Hz, held), LCT frame"),
    ("b_magn", 3, "T", "LCT magnetometer measurement (200 Hz, held), LCT frame"),
    ("b_ref", 3, "T", "IGRF-14 geomagnetic field at the spacecraft, N frame"),
    ("torque", 3, "N.m",
     "torque sent to USQUESD, B frame: with torque_knowledge 0 the total torque M of Eq. 14 "
     "(I dw/dt + w x Iw = M), wheels included; 1 the actuators as commanded (no disturbances, no wheel "
     "torque error); 2 zero"),
    ("eps_adcs", 3, "rad", "ADCS pointing error [alpha_x, alpha_y, alpha_z] of Eq. 16, B frame"),
    # the ADCS's own determination, whatever adcs_knowledge: what q_adcs/omega_adcs carry with
    # adcs_knowledge = 1 (the study feeds it to its estimators fed with a determined attitude)
    ("q_det", 4, "-",
     "ADCS determined attitude q_BN (Wahba SVD), scalar-last, held between 1 Hz updates, "
     "whatever adcs_knowledge (= q_adcs when adcs_knowledge = 1)"),
    ("omega_det", 3, "rad/s",
     "ADCS determined body rate (ADCS gyro), B frame, held between 1 Hz updates, "
     "whatever adcs_knowledge (= omega_adcs when adcs_knowledge = 1)"),
    ("h_wheel", 4, "N.m.s", "reaction wheel axial angular momentum, per wheel"),
    ("tau_wheel", 4, "N.m", "reaction wheel motor torque (held over the control period), per wheel"),
    ("m_mtq", 3, "A.m^2", "magnetorquer dipole (held), B frame"),
    ("r_N", 3, "m", "spacecraft position, N frame"),
    ("eclipse", 1, "-", "1 in the Earth's shadow, else 0"),
    ("wheel_speed", 4, "rad/s", "reaction wheel speed relative to the body, per wheel"),
    ("tau_ext", 3, "N.m", "environmental torque (GG + SRP + drag + magnetic incl. torquers), B frame"),
    ("adcs_vectors", 1, "-",
     "vector observations (sun, magnetometer, horizon, 2 stars) in the last Wahba solution, 0 if none"),
)
OUTPUTS_DTYPE = np.dtype([(name, F8) if n == 1 else (name, F8, (n,)) for name, n, _, _ in OUTPUT_FIELDS])
"""The outputs as one record over a float64 vector (no padding: every field is float64)."""
N_OUT = OUTPUTS_DTYPE.itemsize // 8
STATE = np.dtype(
    [
        # carried from step to step (saved and put back by a failed step)
        ("x", F8, (N_X,)), ("xg", F8, (3, 4)),  # integrated state; LCT gyro filter states per axis
        ("tau_wheels", F8, (N_WHEELS,)), ("tau_wheels_cmd", F8, (N_WHEELS,)), ("m_mtq", F8, (3,)),
        ("q_det", F8, (4,)), ("omega_det", F8, (3,)), ("q_adcs", F8, (4,)), ("omega_adcs", F8, (3,)),
        ("n_vectors", F8), ("b_prev", F8, (3,)), ("w_lct_prev", F8, (3,)), ("noise_prev", F8, (3,)),
        ("omega_gyro", F8, (3,)), ("b_magn", F8, (3,)),
        ("tick", I8), ("adcs_count", I8), ("row_lct", I8), ("row_adcs", I8), ("have_b_prev", I8),
        ("started", I8),
        # environment at env_tick (a cache: computed once per tick), also carried
        ("env_tick", I8), ("r_n", F8, (3,)), ("v_n", F8, (3,)), ("b_n", F8, (3,)), ("sun_n", F8, (3,)),
        ("eclipse", F8), ("tau_slow", F8, (3,)), ("tau_slow_ok", I8),
        # work space, written before it is read
        ("rk4", F8, (5, N_X)), ("a_bn", F8, (3, 3)), ("a_ln", F8, (3, 3)), ("v1", F8, (3,)), ("v2", F8, (3,)),
        ("v3", F8, (3,)), ("out_backup", F8, (N_OUT,)),
    ],
    align=True,
)
"""The plant's state, and the kernel's work space. The plant holds two: its state (row 0) and the backup
of it a step keeps to undo itself (row 1)."""

WORK_FIELDS = ("rk4", "a_bn", "a_ln", "v1", "v2", "v3", "out_backup")
""":data:`STATE`'s work space: the fields a step writes before it reads them (the rest it carries)."""
N_RND_LCT = 6
"""Normal draws per LCT sample: gyro noise (3), magnetometer noise (3)."""
N_RND_ADCS = 22
"""Normal draws per ADCS cycle: sun, magnetometer, horizon, two stars (3 each), gyro (3), wheels (4)."""


def ticks(seconds: float, what: str, per_s: int = 1_000_000) -> int:
    """``seconds`` as a whole number of 1 us ticks, else ValueError."""
    n = round(seconds * per_s)
    if n <= 0 or abs(n - seconds * per_s) > 1e-6 * max(1.0, n):
        raise ValueError(f"{what} = {seconds!r} s is not a positive whole number of 1 us ticks")
    return int(n)


def pack_params(p: PlantParams, gyro_bias_adcs: np.ndarray) -> np.ndarray:
    """The kernel's constants (one :data:`PARAMS` record) from ``p`` and the ADCS gyro's drawn bias."""
    lct = ticks(p.lct_period, "lct_period")
    adcs = ticks(p.adcs_period, "adcs_period")
    if adcs % lct:
        raise ValueError("adcs_period must be a whole multiple of lct_period")
    if lct % int(p.n_substeps):
        raise ValueError("lct_period must be a whole number of ticks per substep")
    rec = np.zeros(1, PARAMS)
    r = rec[0]
    r["semi_major_axis"], r["mean_motion"], r["arg_lat0"] = p.semi_major_axis, p.mean_motion, p.arg_lat0
    r["mu"], r["epoch_jd"], r["gmst0"], r["omega_earth"] = MU_EARTH, p.epoch_jd, gmst(p.epoch_jd), OMEGA_EARTH
    r["rho"], r["drag_cd"], r["p_sun"], r["igrf_dt"] = density(p.altitude), p.drag_cd, P_SUN_1AU, p.igrf_dt
    r["pq"] = orbit_basis(p.raan, p.inclination)
    r["inertia"] = p.inertia
    r["inertia_inv"] = np.linalg.inv(p.inertia)
    w_axes = p.wheel_axes()
    r["w_axes"], r["w_pinv"] = w_axes, np.linalg.pinv(w_axes)
    r["m_res"] = np.asarray(p.m_residual, dtype=float)
    r["rw_inertia"], r["rw_tau_max"], r["rw_h_max"] = p.rw_inertia, p.rw_tau_max, p.rw_h_max
    r["rw_tau_noise"], r["mtq_m_max"] = p.rw_tau_noise, p.mtq_m_max
    r["k_bdot"], r["k1"], r["k2"], r["k_rate_damp"] = p.k_bdot, p.k1, p.k2, p.k_rate_damp
    r["sun_sigma"], r["adcs_mag_sigma"], r["horizon_sigma"] = p.sun_sigma, p.adcs_mag_sigma, p.horizon_sigma
    r["horizon_fov"], r["star_sigma"], r["star_sep"] = p.horizon_fov, p.star_sigma, p.star_sep
    r["star_rate_max"], r["star_sun_excl"], r["star_earth_excl"] = p.star_rate_max, p.star_sun_excl, p.star_earth_excl
    r["adcs_gyro_sigma"], r["gyro_bias_adcs"] = p.adcs_gyro_sigma, gyro_bias_adcs
    r["magn_sigma"], r["magn_resolution"], r["magn_range"] = p.magn_sigma, p.magn_resolution, p.magn_range
    counts_per_rads = p.gyro_lsb_per_dps * 180.0 / math.pi
    r["gyro_counts_per_rads"], r["gyro_count_max"] = counts_per_rads, float(2 ** (int(p.gyro_bits) - 1))
    r["gyro_noise_sigma"] = p.gyro_noise_density / math.sqrt(p.lct_period)  # white noise of power ND^2, sample T
    r["gyro_bias_lct"] = np.asarray(p.gyro_bias, dtype=float)
    r["gyro_phi"], r["gyro_g0"], r["gyro_g1"], r["gyro_gn"] = gyro_discretisation(
        p.lct_period, p.gyro_wn, p.gyro_zeta, 2 * math.pi * p.gyro_lpf_hz, p.gyro_lpf_zeta, counts_per_rads
    )
    r["control_mode"], r["gain_form"] = int(p.control_mode), int(p.gain_form)
    r["adcs_knowledge"] = int(p.adcs_knowledge)
    r["disturbances"], r["torque_knowledge"] = int(bool(p.disturbances)), int(p.torque_knowledge)
    r["lct_ticks"], r["adcs_ticks"], r["sub_ticks"] = lct, adcs, lct // int(p.n_substeps)
    return rec


def new_state(p: PlantParams) -> np.ndarray:
    """The state before the t = 0 samples (row 0 of two :data:`STATE` records, row 1 the room for the
    backup): the initial attitude and rate."""
    rec = np.zeros(2, STATE)
    s = rec[0]
    s["x"][:4] = quat_normalize(np.asarray(p.q0, dtype=float))
    s["x"][4:7] = np.asarray(p.omega0, dtype=float)
    s["q_det"] = s["x"][:4]
    s["env_tick"] = -1  # no environment cached yet
    return rec
