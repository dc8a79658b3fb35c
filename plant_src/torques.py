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

from lct_common.jit import njit


@njit
def gravity_gradient(r_b, inertia, mu):
    """Gravity-gradient torque, N.m, B frame, for the position ``r_b`` (m, B frame)."""
    rn2 = r_b[0] ** 2 + r_b[1] ** 2 + r_b[2] ** 2
    c = 3.0 * mu / (rn2 * rn2 * math.sqrt(rn2))
    ir = np.empty(3)
    for k in range(3):
        ir[k] = inertia[k, 0] * r_b[0] + inertia[k, 1] * r_b[1] + inertia[k, 2] * r_b[2]
    out = np.empty(3)
    out[0] = c * (r_b[1] * ir[2] - r_b[2] * ir[1])
    out[1] = c * (r_b[2] * ir[0] - r_b[0] * ir[2])
    out[2] = c * (r_b[0] * ir[1] - r_b[1] * ir[0])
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
def magnetic_torque(m_b, b_b):
    """Torque of a magnetic dipole ``m_b`` (A.m^2) in the field ``b_b`` (T), N.m, B frame."""
    out = np.empty(3)
    out[0] = m_b[1] * b_b[2] - m_b[2] * b_b[1]
    out[1] = m_b[2] * b_b[0] - m_b[0] * b_b[2]
    out[2] = m_b[0] * b_b[1] - m_b[1] * b_b[0]
    return out
