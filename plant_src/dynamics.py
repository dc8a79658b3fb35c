"""Rigid-body attitude dynamics with reaction wheels and quaternion kinematics.

State ``x = [q (4, scalar-last q_BN), omega (3, rad/s, B), h_w (4, N.m.s)]`` where ``h_w[i]`` is
the absolute axial angular momentum of wheel ``i`` (spin axis ``W[:, i]``, B frame).

Euler's equations (paper Eq. 14 extended with the wheels; Markley & Crassidis sec. 3.3.5):
total momentum ``H = I omega + W h_w`` with ``dH/dt|_N = tau_ext``, and the wheel motors
apply ``dh_w/dt = tau_m`` to the wheels, hence

    I domega/dt + omega x (I omega) = M,   M = tau_ext - W tau_m - omega x (W h_w),

``M`` being the plant's ``torque`` output. ``I`` is the whole spacecraft's inertia (wheels
included, their transverse inertia lumped into the box).

Kinematics (paper Eq. 2): ``dq/dt = 1/2 Xi(q) omega`` with ``Xi(q) = [q4 I + [rho x]; -rho^T]``.

Integration: classical RK4 with a fixed step (``PlantParams.n_substeps`` per LCT period), the
quaternion renormalised after each step. Within one RK4 step the wheel torque and the dipole
are constant (they change only at the 1 Hz control updates, on the step grid); gravity-gradient
and magnetic torques are evaluated at each stage, the small SRP and drag torques once per step.
"""

from __future__ import annotations

import math

from lct_common.attitude import rotate_t
from lct_common.jit import njit
from plant_src.torques import gravity_gradient_t, magnetic_torque_t


@njit
def derivative(x, inertia, inertia_inv, w_axes, tau_m, tau_const_b, m_dipole_b, r_n, b_n, mu, with_env, dx):
    """dx/dt of the state (see the module docstring), written into ``dx``.

    ``tau_const_b``: external torque held over the step (SRP + drag), B frame;
    ``m_dipole_b``: total dipole (residual + magnetorquers), B frame; ``r_n``, ``b_n``: position and
    field, N frame, used with the stage's attitude for gravity gradient and magnetic torque.
    """
    q1, q2, q3, q4 = x[0], x[1], x[2], x[3]
    wx, wy, wz = x[4], x[5], x[6]
    # Eq. 2: q_dot = 1/2 Xi(q) omega
    dx[0] = 0.5 * (q4 * wx - q3 * wy + q2 * wz)
    dx[1] = 0.5 * (q3 * wx + q4 * wy - q1 * wz)
    dx[2] = 0.5 * (-q2 * wx + q1 * wy + q4 * wz)
    dx[3] = -0.5 * (q1 * wx + q2 * wy + q3 * wz)
    # wheel momentum in B and the motor reaction
    hx = 0.0
    hy = 0.0
    hz = 0.0
    tx = tau_const_b[0]
    ty = tau_const_b[1]
    tz = tau_const_b[2]
    for i in range(w_axes.shape[1]):
        hi = x[7 + i]
        hx += w_axes[0, i] * hi
        hy += w_axes[1, i] * hi
        hz += w_axes[2, i] * hi
        tx -= w_axes[0, i] * tau_m[i]
        ty -= w_axes[1, i] * tau_m[i]
        tz -= w_axes[2, i] * tau_m[i]
        dx[7 + i] = tau_m[i]
    if with_env:
        # position and field in the stage's body axes (its quaternion is not quite unit: A(q)/|q|^2)
        nq = q1 * q1 + q2 * q2 + q3 * q3 + q4 * q4
        rbx, rby, rbz = rotate_t(q1, q2, q3, q4, r_n[0], r_n[1], r_n[2])
        rbx, rby, rbz = rbx / nq, rby / nq, rbz / nq
        bbx, bby, bbz = rotate_t(q1, q2, q3, q4, b_n[0], b_n[1], b_n[2])
        bbx, bby, bbz = bbx / nq, bby / nq, bbz / nq
        gx, gy, gz = gravity_gradient_t(rbx, rby, rbz, inertia, mu)
        ex, ey, ez = magnetic_torque_t(m_dipole_b[0], m_dipole_b[1], m_dipole_b[2], bbx, bby, bbz, gx, gy, gz)
        tx += ex
        ty += ey
        tz += ez
    # M = tau_ext - W tau_m - omega x (W h_w);  I w_dot = M - omega x (I omega)
    iwx = inertia[0, 0] * wx + inertia[0, 1] * wy + inertia[0, 2] * wz + hx
    iwy = inertia[1, 0] * wx + inertia[1, 1] * wy + inertia[1, 2] * wz + hy
    iwz = inertia[2, 0] * wx + inertia[2, 1] * wy + inertia[2, 2] * wz + hz
    rx = tx - (wy * iwz - wz * iwy)
    ry = ty - (wz * iwx - wx * iwz)
    rz = tz - (wx * iwy - wy * iwx)
    dx[4] = inertia_inv[0, 0] * rx + inertia_inv[0, 1] * ry + inertia_inv[0, 2] * rz
    dx[5] = inertia_inv[1, 0] * rx + inertia_inv[1, 1] * ry + inertia_inv[1, 2] * rz
    dx[6] = inertia_inv[2, 0] * rx + inertia_inv[2, 1] * ry + inertia_inv[2, 2] * rz


@njit
def rk4_step(
    x, dt, inertia, inertia_inv, w_axes, tau_m, tau_const_b, m_dipole_b, r_n, b_n, mu, with_env, work
):
    """One classical RK4 step of length ``dt`` in place; ``work`` is a (5, n) scratch array."""
    n = x.shape[0]
    k1, k2, k3, k4, xs = work[0], work[1], work[2], work[3], work[4]
    derivative(x, inertia, inertia_inv, w_axes, tau_m, tau_const_b, m_dipole_b, r_n, b_n, mu, with_env, k1)
    for i in range(n):
        xs[i] = x[i] + 0.5 * dt * k1[i]
    derivative(xs, inertia, inertia_inv, w_axes, tau_m, tau_const_b, m_dipole_b, r_n, b_n, mu, with_env, k2)
    for i in range(n):
        xs[i] = x[i] + 0.5 * dt * k2[i]
    derivative(xs, inertia, inertia_inv, w_axes, tau_m, tau_const_b, m_dipole_b, r_n, b_n, mu, with_env, k3)
    for i in range(n):
        xs[i] = x[i] + dt * k3[i]
    derivative(xs, inertia, inertia_inv, w_axes, tau_m, tau_const_b, m_dipole_b, r_n, b_n, mu, with_env, k4)
    for i in range(n):
        x[i] += dt / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])
    nq = math.sqrt(x[0] * x[0] + x[1] * x[1] + x[2] * x[2] + x[3] * x[3])
    for i in range(4):
        x[i] /= nq


@njit
def total_torque_t(tx, ty, tz, ux, uy, uz, w0, w1, w2, hx, hy, hz):
    """M of Eq. 14 with wheels (module docstring): ``M = tau - u - omega x h`` for the external torque ``tau``,
    the wheels' motor reaction ``u = W tau_m`` and the wheel momentum ``h = W h_w`` (all B frame); returns
    three scalars."""
    return tx - ux - (w1 * hz - w2 * hy), ty - uy - (w2 * hx - w0 * hz), tz - uz - (w0 * hy - w1 * hx)
