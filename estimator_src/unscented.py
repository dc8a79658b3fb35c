"""Small numba kernels the two unscented filters share: Cholesky factor, repair, symmetrisation.

Written for the 6x6 and 3x3/6x6 matrices of USQUE and USQUESD and for preallocated arrays, so
the filters' hot step makes no LAPACK call and few allocations.
"""

from __future__ import annotations

import math

import numpy as np

from lct_common.attitude import attitude_matrix, dp_to_dq, dq_to_dp, quat_from_rotvec, quat_inv, quat_mult
from lct_common.jit import njit

N = 6
"""State dimension of both filters: [dp; beta] (USQUE) or [dp; omega] (USQUESD)."""
N_SIGMA = 2 * N + 1
LAMBDA = 1.0
"""Unscented scaling lambda of Crassidis & Markley 2003 (n + lambda = 7 for n = 6)."""
A_GRP, F_GRP = 1.0, 4.0
"""Generalised Rodrigues parameters of the local error, paper Eq. 8: a = 1, f = 2 (a + 1)."""


@njit
def chol_lower(a, out):
    """Lower Cholesky factor of the symmetric matrix ``a`` into ``out``; False if ``a`` is not
    numerically positive definite (a pivot <= 0 or non-finite)."""
    n = a.shape[0]
    for j in range(n):
        s = a[j, j]
        for k in range(j):
            s -= out[j, k] * out[j, k]
        if not (s > 0.0) or not math.isfinite(s):
            return False
        d = math.sqrt(s)
        out[j, j] = d
        for i in range(j + 1, n):
            s = a[i, j]
            for k in range(j):
                s -= out[i, k] * out[j, k]
            out[i, j] = s / d
        for i in range(j):
            out[i, j] = 0.0
    return True


@njit
def chol_solve_right(l, b, out):
    """``out = b (L L^T)^-1`` for a lower factor ``l`` (m x m) and ``b`` (k x m): the gain
    ``K = Pxy Pyy^-1`` without forming the inverse."""
    k_rows, m = b.shape
    for r in range(k_rows):
        # solve (L L^T) z = b[r]^T: forward with L, then backward with L^T
        for i in range(m):
            s = b[r, i]
            for j in range(i):
                s -= l[i, j] * out[r, j]
            out[r, i] = s / l[i, i]
        for i in range(m - 1, -1, -1):
            s = out[r, i]
            for j in range(i + 1, m):
                s -= l[j, i] * out[r, j]
            out[r, i] = s / l[i, i]


@njit
def symmetrize(p):
    n = p.shape[0]
    for i in range(n):
        for j in range(i + 1, n):
            m = 0.5 * (p[i, j] + p[j, i])
            p[i, j] = m
            p[j, i] = m


@njit
def repair_spd(p, floor_rel=1e-12, floor_abs=1e-30):
    """Make ``p`` symmetric positive definite in place: symmetrise, then clip its eigenvalues at
    ``max(floor_rel * lambda_max, floor_abs)`` (the nearest SPD matrix in the Frobenius norm up
    to the floor). Non-finite entries are replaced by zero first."""
    n = p.shape[0]
    for i in range(n):
        for j in range(n):
            if not math.isfinite(p[i, j]):
                p[i, j] = 0.0
    symmetrize(p)
    w, v = np.linalg.eigh(p)
    floor = max(floor_rel * max(w.max(), 0.0), floor_abs)
    for i in range(n):
        if w[i] < floor:
            w[i] = floor
    p[:, :] = (v * w) @ v.T
    symmetrize(p)


@njit
def weights():
    w = np.full(N_SIGMA, 0.5 / (N + LAMBDA))
    w[0] = LAMBDA / (N + LAMBDA)
    return w


@njit
def unit(q):
    n = math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
    for i in range(4):
        q[i] /= n
    return q


@njit
def factor(p, scale, l_out, tmp):
    """``l_out = chol_lower(scale p)``, repairing ``p`` once if needed. Returns 1 if repaired."""
    for i in range(p.shape[0]):
        for j in range(p.shape[0]):
            tmp[i, j] = scale * p[i, j]
    if chol_lower(tmp, l_out):
        return 0
    repair_spd(p)
    for i in range(p.shape[0]):
        for j in range(p.shape[0]):
            tmp[i, j] = scale * p[i, j]
    if not chol_lower(tmp, l_out):
        raise ValueError("covariance not positive definite after repair")
    return 1


@njit
def draw_sigma(x, p, q_center, chi, qs, l_buf, tmp):
    """Sigma points of (x, p) about ``q_center``: ``chi`` (13 x 6) and their quaternions ``qs``."""
    rep = factor(p, N + LAMBDA, l_buf, tmp)
    for j in range(N):
        chi[0, j] = x[j]
    for i in range(N):
        for j in range(N):
            chi[1 + i, j] = x[j] + l_buf[j, i]
            chi[1 + N + i, j] = x[j] - l_buf[j, i]
    for k in range(N_SIGMA):
        qs[k] = quat_mult(dp_to_dq(chi[k, :3], A_GRP, F_GRP), q_center)
    return rep


@njit
def propagate_quat(q, w_b, h):
    """``Omega_bar(w_b) q`` for the rate ``w_b`` held over ``h``, as ``quat_from_rotvec(w_b h) (x) q``
    (the same exact step, Crassidis & Markley 2003 Eq. 29-30, without a 4x4 matrix product)."""
    phi = np.empty(3)
    for j in range(3):
        phi[j] = w_b[j] * h
    return unit(quat_mult(quat_from_rotvec(phi), q))


@njit
def measurement_update(chi, x, p, zs, z, r_diag, w):
    """Unscented update of ``(x, p)`` in place with the sigma-point measurements ``zs`` (13 x m),
    the measurement ``z`` (m) and a diagonal noise ``r_diag`` (m):
    ``K = Pxz Pzz^-1``, ``x += K (z - z_bar)``, ``P -= K Pzz K^T = K Pxz^T``.
    Returns False (and changes nothing) if ``Pzz`` is not positive definite."""
    m = z.shape[0]
    z_bar = np.zeros(m)
    for k in range(N_SIGMA):
        for i in range(m):
            z_bar[i] += w[k] * zs[k, i]
    pzz = np.zeros((m, m))
    pxz = np.zeros((N, m))
    dz = np.empty(m)
    for k in range(N_SIGMA):
        for i in range(m):
            dz[i] = zs[k, i] - z_bar[i]
        for i in range(m):
            for j in range(i, m):
                pzz[i, j] += w[k] * dz[i] * dz[j]
            for j in range(N):
                pxz[j, i] += w[k] * (chi[k, j] - x[j]) * dz[i]
    for i in range(m):
        pzz[i, i] += r_diag[i]
        for j in range(i + 1, m):
            pzz[j, i] = pzz[i, j]
    lzz = np.empty((m, m))
    if not chol_lower(pzz, lzz):
        return False
    gain = np.empty((N, m))
    chol_solve_right(lzz, pxz, gain)
    for i in range(N):
        acc = 0.0
        for j in range(m):
            acc += gain[i, j] * (z[j] - z_bar[j])
        x[i] += acc
    for i in range(N):
        for j in range(i, N):
            acc = 0.0
            for l in range(m):
                acc += gain[i, l] * pxz[j, l]
            p[i, j] -= acc
            p[j, i] = p[i, j]
    symmetrize(p)
    return True


@njit
def to_local_errors(chi, qs):
    """``chi[k, :3] = dp`` of ``dq_k = qs[k] (x) qs[0]^-1`` (Eq. 8, sign of ``dq`` flipped when
    ``dq4 < 0``): the propagated sigma points as local errors about the propagated centre."""
    q0_inv = quat_inv(qs[0])
    chi[0, 0] = 0.0
    chi[0, 1] = 0.0
    chi[0, 2] = 0.0
    for k in range(1, N_SIGMA):
        chi[k, :3] = dq_to_dp(quat_mult(qs[k], q0_inv), A_GRP, F_GRP)


@njit
def predicted_moments(chi, x, p, w):
    """``x = sum W_k chi_k``, ``P = sum W_k (chi_k - x)(chi_k - x)^T`` (in place)."""
    for j in range(N):
        acc = 0.0
        for k in range(N_SIGMA):
            acc += w[k] * chi[k, j]
        x[j] = acc
    for i in range(N):
        for j in range(i, N):
            acc = 0.0
            for k in range(N_SIGMA):
                acc += w[k] * (chi[k, i] - x[i]) * (chi[k, j] - x[j])
            p[i, j] = acc
            p[j, i] = acc


@njit
def rotate_into(q, v_n, out):
    """``out = A(q) v_n`` through ``lct_common.attitude.attitude_matrix`` (one small allocation,
    against five in ``rotate``: this runs 13 times per filter step)."""
    a = attitude_matrix(q)
    for i in range(3):
        out[i] = a[i, 0] * v_n[0] + a[i, 1] * v_n[1] + a[i, 2] * v_n[2]
