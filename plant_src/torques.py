"""Environmental torques on the spacecraft, body axes (paper: "implemented as external torques
in the principal inertia axes reference frame"; models after Wertz, *Spacecraft Attitude
Determination and Control*, ch. 17, and Markley & Crassidis, *Fundamentals of Spacecraft
Attitude Determination and Control*, sec. 3.3).

- gravity gradient: ``tau = 3 mu / |r|^5 (r_B x I r_B) = 3 n^2 r_hat x (I r_hat)``;
- solar radiation pressure on flat plates, per lit surface with ``cos th = n . s > 0``:
  ``F = -P A cos th [(1 - c_s) s + 2 (c_s cos th + c_d / 3) n]``, applied at the surface centre;
- aerodynamic drag on flat plates: ``F = -1/2 rho c_D A max(0, n . v_hat) |v|^2 v_hat``
  (``v`` the velocity relative to the co-rotating atmosphere);
- magnetic: ``tau = m x b_B`` for the residual dipole plus the magnetorquers' dipole.

The surface rows are ``[n_B(3), centre_B(3) from the centre of mass, area, c_spec, c_diff]``
(``PlantParams.surfaces``).
"""

from __future__ import annotations

import math

import numpy as np

from lct_common.attitude import attitude_matrix_into
from lct_common.jit import njit
from plant_src.orbit import mat_vec3_into
from plant_src.params import AU


@njit
def gravity_gradient_t(rbx, rby, rbz, inertia, mu):
    """Gravity-gradient torque ``3 mu / |r|^5 r_B x (I r_B)``,
    N.m, B frame, for the position ``r_B`` (m, B frame, as three scalars); returns three scalars."""
    rn2 = rbx * rbx + rby * rby + rbz * rbz
    c = 3.0 * mu / (rn2 * rn2 * math.sqrt(rn2))
    irx = inertia[0, 0] * rbx + inertia[0, 1] * rby + inertia[0, 2] * rbz
    iry = inertia[1, 0] * rbx + inertia[1, 1] * rby + inertia[1, 2] * rbz
    irz = inertia[2, 0] * rbx + inertia[2, 1] * rby + inertia[2, 2] * rbz
    return c * (rby * irz - rbz * iry), c * (rbz * irx - rbx * irz), c * (rbx * iry - rby * irx)


@njit
def gravity_gradient(r_b, inertia, mu):
    """:func:`gravity_gradient_t` for a position vector ``r_b``, as a vector."""
    out = np.empty(3)
    out[0], out[1], out[2] = gravity_gradient_t(r_b[0], r_b[1], r_b[2], inertia, mu)
    return out


@njit
def magnetic_torque_t(m0, m1, m2, b0, b1, b2, t0, t1, t2):
    """``t + m x b``: the torque of the dipole ``m`` (A.m^2) in the field ``b`` (T), B frame,
    added to the torque ``t`` term by term (``(t + m_y b_z) - m_z b_y``, ...; ``t = 0`` for the torque
    alone); returns three scalars."""
    return t0 + m1 * b2 - m2 * b1, t1 + m2 * b0 - m0 * b2, t2 + m0 * b1 - m1 * b0


@njit
def magnetic_torque(m_b, b_b):
    """:func:`magnetic_torque_t` of the vectors ``m_b``, ``b_b`` alone, as a vector."""
    out = np.empty(3)
    out[0], out[1], out[2] = magnetic_torque_t(m_b[0], m_b[1], m_b[2], b_b[0], b_b[1], b_b[2], 0.0, 0.0, 0.0)
    return out


@njit
def srp_torque(sun_b_unit, pressure, surfaces):
    """Solar radiation pressure torque, N.m, B frame (``pressure`` in N/m^2, 0 in eclipse)."""
    tau = np.zeros(3)
    srp_torque_add(sun_b_unit, pressure, surfaces, tau)
    return tau


@njit
def srp_torque_add(sun_b_unit, pressure, surfaces, tau):
    """Add the SRP torque to ``tau`` (no allocation; the kernel's form)."""
    if pressure == 0.0:
        return
    for i in range(surfaces.shape[0]):
        nx, ny, nz = surfaces[i, 0], surfaces[i, 1], surfaces[i, 2]
        cth = nx * sun_b_unit[0] + ny * sun_b_unit[1] + nz * sun_b_unit[2]
        if cth <= 0.0:
            continue
        area, cs, cd = surfaces[i, 6], surfaces[i, 7], surfaces[i, 8]
        ks = -pressure * area * cth * (1.0 - cs)
        kn = -pressure * area * cth * 2.0 * (cs * cth + cd / 3.0)
        fx = ks * sun_b_unit[0] + kn * nx
        fy = ks * sun_b_unit[1] + kn * ny
        fz = ks * sun_b_unit[2] + kn * nz
        cx, cy, cz = surfaces[i, 3], surfaces[i, 4], surfaces[i, 5]
        tau[0] += cy * fz - cz * fy
        tau[1] += cz * fx - cx * fz
        tau[2] += cx * fy - cy * fx


@njit
def drag_torque(v_rel_b, rho, cd_drag, surfaces):
    """Aerodynamic drag torque, N.m, B frame, for the air-relative velocity ``v_rel_b`` (m/s)."""
    tau = np.zeros(3)
    drag_torque_add(v_rel_b, rho, cd_drag, surfaces, tau)
    return tau


@njit
def drag_torque_add(v_rel_b, rho, cd_drag, surfaces, tau):
    """Add the drag torque to ``tau`` (no allocation; the kernel's form)."""
    vn = math.sqrt(v_rel_b[0] ** 2 + v_rel_b[1] ** 2 + v_rel_b[2] ** 2)
    if vn == 0.0 or rho == 0.0:
        return
    ux, uy, uz = v_rel_b[0] / vn, v_rel_b[1] / vn, v_rel_b[2] / vn
    q = 0.5 * rho * cd_drag * vn * vn
    for i in range(surfaces.shape[0]):
        cth = surfaces[i, 0] * ux + surfaces[i, 1] * uy + surfaces[i, 2] * uz
        if cth <= 0.0:
            continue
        k = -q * surfaces[i, 6] * cth
        fx, fy, fz = k * ux, k * uy, k * uz
        cx, cy, cz = surfaces[i, 3], surfaces[i, 4], surfaces[i, 5]
        tau[0] += cy * fz - cz * fy
        tau[1] += cz * fx - cx * fz
        tau[2] += cx * fy - cy * fx


@njit
def srp_drag_torque(q, p_sun, rho, cd_drag, omega_earth, surfaces, r_n, v_n, sun_n, eclipse, a, tmp, vb, out):
    """SRP + drag torque (N.m, B frame) at the attitude ``q`` into ``out``: the SRP pressure ``p_sun`` at 1 AU
    scaled by ``(1 AU / d)^2`` for the spacecraft-Sun distance ``d`` (0 in eclipse), drag on the velocity
    relative to the atmosphere co-rotating at ``omega_earth`` about Z_N.
    ``a``, ``tmp``, ``vb``: scratch (3x3, 3, 3)."""
    attitude_matrix_into(q, a)
    dsx = sun_n[0] - r_n[0]
    dsy = sun_n[1] - r_n[1]
    dsz = sun_n[2] - r_n[2]
    d = math.sqrt(dsx * dsx + dsy * dsy + dsz * dsz)
    tmp[0] = dsx / d
    tmp[1] = dsy / d
    tmp[2] = dsz / d
    mat_vec3_into(a, tmp, vb)  # Sun direction, B
    p = 0.0 if eclipse else p_sun * (AU / d) ** 2
    out[0] = 0.0
    out[1] = 0.0
    out[2] = 0.0
    srp_torque_add(vb, p, surfaces, out)
    tmp[0] = v_n[0] + omega_earth * r_n[1]  # velocity relative to the co-rotating atmosphere
    tmp[1] = v_n[1] - omega_earth * r_n[0]
    tmp[2] = v_n[2]
    mat_vec3_into(a, tmp, vb)
    drag_torque_add(vb, rho, cd_drag, surfaces, out)
