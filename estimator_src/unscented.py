"""Small numba kernels the two unscented filters share: Cholesky factor, repair, symmetrisation.

Written for the 6x6 and 3x3/6x6 matrices of USQUE and USQUESD and for preallocated arrays, so
the filters' hot step makes no LAPACK call and few allocations.
"""

from __future__ import annotations

import math

import numpy as np

from lct_common.jit import njit

N_STATE = 6
LAMBDA = 1.0
"""Unscented scaling lambda of Crassidis & Markley 2003 (n + lambda = 7 for n = 6)."""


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
