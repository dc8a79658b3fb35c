"""Space environment along the orbit: Sun, eclipse, atmosphere density, Earth rotation, IGRF-14.

- Sun position: the Astronomical Almanac's low-precision formula (Vallado, Alg. 29), about
  0.01 deg; ECI of date, used as J2000 (the difference is far below the sensors' noise).
- Eclipse: cylindrical Earth shadow (Vallado, Alg. 34 in its simplest form): the satellite
  is in shadow when it is behind the Earth (``r . s < 0``) and within ``R_E`` of the Sun line.
- Density: exponential atmosphere (Vallado, Table 8-4); on a circular orbit it is constant.
- Earth rotation: GMST of IAU 1982 (UT1 taken as UTC), rotation about Z only.
- Geomagnetic field: IGRF-14 (``pyIGRF14``, bundled coefficients, geocentric synthesis),
  evaluated on a uniform time grid along the known orbit at start-up (extended on demand) and
  interpolated with a 4-point cubic (Lagrange) in time, so no field synthesis runs per step.
"""

from __future__ import annotations

import math

import numpy as np

from lct_common.jit import njit
from plant_src.orbit import orbit_rv
from plant_src.params import AU, R_EARTH

JD_J2000 = 2451545.0

# Vallado Table 8-4 (exponential atmosphere): base altitude km, base density kg/m^3, scale height km
_ATMOS = np.array(
    [
        [300.0, 2.418e-11, 53.628],
        [350.0, 9.518e-12, 53.298],
        [400.0, 3.725e-12, 58.515],
        [450.0, 1.585e-12, 60.828],
        [500.0, 6.967e-13, 63.822],
        [600.0, 1.454e-13, 71.835],
        [700.0, 3.614e-14, 88.667],
        [800.0, 1.170e-14, 124.64],
        [900.0, 5.245e-15, 181.05],
        [1000.0, 3.019e-15, 268.00],
    ]
)


def density(altitude_m: float) -> float:
    """Exponential-model atmospheric density, kg/m^3, for 300..1100 km."""
    h = altitude_m / 1e3
    i = int(np.searchsorted(_ATMOS[:, 0], h, side="right")) - 1
    i = min(max(i, 0), len(_ATMOS) - 1)
    h0, rho0, hs = _ATMOS[i]
    return float(rho0 * math.exp(-(h - h0) / hs))


@njit
def sun_position(jd):
    """Earth-to-Sun vector, m, ECI (low-precision almanac)."""
    t = (jd - JD_J2000) / 36525.0
    lam_m = math.radians(280.460 + 36000.771 * t)
    m = math.radians(357.5291092 + 35999.05034 * t)
    lam = lam_m + math.radians(1.914666471) * math.sin(m) + math.radians(0.019994643) * math.sin(2.0 * m)
    r = (1.000140612 - 0.016708617 * math.cos(m) - 0.000139589 * math.cos(2.0 * m)) * AU
    eps = math.radians(23.439291 - 0.0130042 * t)
    out = np.empty(3)
    out[0] = r * math.cos(lam)
    out[1] = r * math.cos(eps) * math.sin(lam)
    out[2] = r * math.sin(eps) * math.sin(lam)
    return out


@njit
def in_eclipse(r_n, sun_n):
    """True if ``r_n`` is inside the cylindrical shadow of the Earth (Sun at ``sun_n``)."""
    sn = math.sqrt(sun_n[0] ** 2 + sun_n[1] ** 2 + sun_n[2] ** 2)
    d = (r_n[0] * sun_n[0] + r_n[1] * sun_n[1] + r_n[2] * sun_n[2]) / sn
    if d >= 0.0:
        return False
    perp2 = r_n[0] ** 2 + r_n[1] ** 2 + r_n[2] ** 2 - d * d
    return perp2 < R_EARTH * R_EARTH


def gmst(jd: float) -> float:
    """Greenwich mean sidereal time, rad (IAU 1982, UT1 = UTC)."""
    t = (jd - JD_J2000) / 36525.0
    sec = 67310.54841 + (876600.0 * 3600.0 + 8640184.812866) * t + 0.093104 * t * t - 6.2e-6 * t**3
    return math.radians((sec % 86400.0) / 240.0)


def decimal_year(jd: float) -> float:
    """Decimal year of a Julian date (Gregorian calendar), for the IGRF coefficients."""
    import datetime

    dt = datetime.datetime(2000, 1, 1, 12) + datetime.timedelta(days=jd - JD_J2000)
    y0 = datetime.datetime(dt.year, 1, 1)
    y1 = datetime.datetime(dt.year + 1, 1, 1)
    return dt.year + (dt - y0).total_seconds() / (y1 - y0).total_seconds()


def igrf_ecef(r_ecef: np.ndarray, year: float) -> np.ndarray:
    """IGRF-14 field, T, ECEF axes, at ECEF position ``r_ecef`` (m), geocentric synthesis."""
    from pyIGRF14 import calculate

    x, y, z = r_ecef
    r = math.sqrt(x * x + y * y + z * z)
    lat = math.degrees(math.asin(z / r))
    lon = math.degrees(math.atan2(y, x)) % 360.0
    b_north, b_east, b_down, _ = calculate.igrf12syn(year, 2, r / 1e3, lat, lon)
    th = math.radians(90.0 - lat)
    ph = math.radians(lon)
    e_r = np.array([math.sin(th) * math.cos(ph), math.sin(th) * math.sin(ph), math.cos(th)])
    e_th = np.array([math.cos(th) * math.cos(ph), math.cos(th) * math.sin(ph), -math.sin(th)])
    e_ph = np.array([-math.sin(ph), math.cos(ph), 0.0])
    return 1e-9 * (-b_north * e_th + b_east * e_ph - b_down * e_r)


def rot_z(angle: float) -> np.ndarray:
    """Frame rotation about Z: v_new = rot_z(angle) v_old."""
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, s, 0.0], [-s, c, 0.0], [0.0, 0.0, 1.0]])


def igrf_eci(t: float, epoch_jd: float, a: float, n: float, u0: float, pq: np.ndarray) -> np.ndarray:
    """IGRF-14 field, T, N frame, at the spacecraft position ``t`` s after epoch (no grid)."""
    r_n = np.empty(3)
    v_n = np.empty(3)
    orbit_rv(t, a, n, u0, pq, r_n, v_n)
    jd = epoch_jd + t / 86400.0
    r_e = rot_z(gmst(jd)) @ r_n
    return rot_z(gmst(jd)).T @ igrf_ecef(r_e, decimal_year(jd))


class IgrfGrid:
    """IGRF-14 along the orbit on a uniform time grid, grown in chunks as the run goes on.

    ``values[k]`` is the field (T, N frame) at ``t = (k - 1) dt`` (one point before t = 0, so the
    cubic stencil is always inside the grid).
    """

    def __init__(self, epoch_jd, a, n, u0, pq, dt=10.0, chunk=1000.0):
        self.epoch_jd, self.a, self.n, self.u0, self.pq = epoch_jd, a, n, u0, np.asarray(pq)
        self.dt = float(dt)
        self.chunk_pts = max(int(chunk / dt), 4)
        self.year = decimal_year(epoch_jd)  # secular variation over a run is < 1e-3 nT/min: one date
        self.values = np.empty((0, 3))
        self._extend(self.chunk_pts + 4)

    def _extend(self, npts):
        k0 = len(self.values)
        new = np.empty((npts, 3))
        for j in range(npts):
            t = (k0 + j - 1) * self.dt
            r_n = np.empty(3)
            v_n = np.empty(3)
            orbit_rv(t, self.a, self.n, self.u0, self.pq, r_n, v_n)
            g = gmst(self.epoch_jd + t / 86400.0)
            new[j] = rot_z(g).T @ igrf_ecef(rot_z(g) @ r_n, self.year)
        self.values = np.vstack([self.values, new])

    @property
    def t_end(self) -> float:
        """Latest time the grid interpolates."""
        return (len(self.values) - 3) * self.dt

    def ensure(self, t: float) -> bool:
        """Grow the grid to cover ``t``; return True if it grew (the array object changed)."""
        grew = False
        while t > self.t_end - self.dt:
            self._extend(self.chunk_pts)
            grew = True
        return grew


@njit
def igrf_interp(values, dt, t, out):
    """4-point cubic Lagrange interpolation of the grid (``values[k]`` at ``(k-1) dt``) at ``t``."""
    s = t / dt + 1.0
    k = int(math.floor(s))
    if k < 1:
        k = 1
    if k > values.shape[0] - 3:
        k = values.shape[0] - 3
    x = s - k
    # nodes at -1, 0, 1, 2 relative to k
    w0 = -x * (x - 1.0) * (x - 2.0) / 6.0
    w1 = (x + 1.0) * (x - 1.0) * (x - 2.0) / 2.0
    w2 = -(x + 1.0) * x * (x - 2.0) / 2.0
    w3 = (x + 1.0) * x * (x - 1.0) / 6.0
    for c in range(3):
        out[c] = w0 * values[k - 1, c] + w1 * values[k, c] + w2 * values[k + 1, c] + w3 * values[k + 2, c]
