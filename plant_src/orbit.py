"""Circular two-body orbit and the LVLH frame (``docs/interface.md``).

The orbit is circular (paper: 522.17 km), so the argument of latitude grows uniformly,
``u(t) = u0 + n t`` with ``n = sqrt(mu / a^3)``, and

    r_N = a (cos u P + sin u Q),   v_N = a n (-sin u P + cos u Q),

with ``P = [cos RAAN, sin RAAN, 0]`` (ascending node) and
``Q = [-sin RAAN cos i, cos RAAN cos i, sin i]`` (Vallado, perifocal to ECI for e = 0).

LVLH (docs/interface.md): ``z_L = -r/|r|`` (nadir), ``y_L = -(r x v)/|r x v|`` (negative orbit normal),
``x_L = y_L x z_L`` (along the velocity for a circular orbit). ``A_LN`` has these axes as rows,
so ``v_L = A_LN v_N``; the frame turns at ``omega_LN = [0, -n, 0]`` in L coordinates.
"""

from __future__ import annotations

import math

import numpy as np

from lct_common.jit import njit


def orbit_basis(raan: float, inclination: float) -> np.ndarray:
    """Rows P (ascending node) and Q (90 deg ahead in the orbit plane), N frame."""
    cr, sr, ci, si = math.cos(raan), math.sin(raan), math.cos(inclination), math.sin(inclination)
    return np.array([[cr, sr, 0.0], [-sr * ci, cr * ci, si]])


def period(a: float, mu: float) -> float:
    """Orbital period 2 pi sqrt(a^3/mu), s."""
    return 2.0 * math.pi * math.sqrt(a**3 / mu)


@njit
def orbit_rv(t, a, n, u0, pq, r_out, v_out):
    """Position (m) and velocity (m/s), N frame, at ``t`` seconds after epoch (written in place)."""
    u = u0 + n * t
    cu = math.cos(u)
    su = math.sin(u)
    for k in range(3):
        r_out[k] = a * (cu * pq[0, k] + su * pq[1, k])
        v_out[k] = a * n * (-su * pq[0, k] + cu * pq[1, k])


@njit
def lvlh_matrix_into(r_n, v_n, a):
    """A_LN (rows x_L, y_L, z_L in N coordinates, module docstring) from position and velocity, into ``a``."""
    rn = math.sqrt(r_n[0] ** 2 + r_n[1] ** 2 + r_n[2] ** 2)
    hx = r_n[1] * v_n[2] - r_n[2] * v_n[1]
    hy = r_n[2] * v_n[0] - r_n[0] * v_n[2]
    hz = r_n[0] * v_n[1] - r_n[1] * v_n[0]
    hn = math.sqrt(hx * hx + hy * hy + hz * hz)
    for k in range(3):
        a[2, k] = -r_n[k] / rn
    a[1, 0] = -hx / hn
    a[1, 1] = -hy / hn
    a[1, 2] = -hz / hn
    # x_L = y_L x z_L
    a[0, 0] = a[1, 1] * a[2, 2] - a[1, 2] * a[2, 1]
    a[0, 1] = a[1, 2] * a[2, 0] - a[1, 0] * a[2, 2]
    a[0, 2] = a[1, 0] * a[2, 1] - a[1, 1] * a[2, 0]


@njit
def lvlh_matrix(r_n, v_n):
    """A_LN of :func:`lvlh_matrix_into`, as a new array."""
    a = np.empty((3, 3))
    lvlh_matrix_into(r_n, v_n, a)
    return a


@njit
def mat_vec3_into(a, v, out):
    """``out = a v`` for a 3x3 matrix ``a`` (a frame change; written out: numba's ``@`` calls BLAS, slow for
    this size). ``out`` must not be ``v``."""
    v0, v1, v2 = v[0], v[1], v[2]
    for r in range(3):
        out[r] = a[r, 0] * v0 + a[r, 1] * v1 + a[r, 2] * v2
