"""Small numba kernels the two unscented filters share: Cholesky factor, repair, symmetrisation.

Written for the 6x6 and 3x3/6x6 matrices of USQUE and USQUESD and for preallocated arrays, so
the filters' hot step makes no LAPACK call and no array allocation (only the rare covariance
repair allocates). The filters keep their whole state and work space in one float64 buffer laid
out by the offsets below (:func:`state_views`), so that one compiled call with a handful of
arguments makes a step.
"""

from __future__ import annotations

import logging
import math

import numpy as np

from estimator_src.base import update_taken
from lct_common.attitude import (
    dp_mult_into,
    dp_to_dq_t,
    dq_to_dp_t,
    normalize_into,
    quat_mult_t,
)
from lct_common.jit import njit, unowned
from lct_common.kernel_status import FMU_REPAIRED

N = 6
"""State dimension of both filters: [dp; beta] (USQUE) or [dp; omega] (USQUESD)."""
N_SIGMA = 2 * N + 1
LAMBDA = 1.0
"""Unscented scaling lambda of Crassidis & Markley 2003 (n + lambda = 7 for n = 6)."""
A_GRP, F_GRP = 1.0, 4.0
"""Generalised Rodrigues parameters of the local error, paper Eq. 8: a = 1, f = 2 (a + 1)."""
W_SIGMA = np.full(N_SIGMA, 0.5 / (N + LAMBDA))
W_SIGMA[0] = LAMBDA / (N + LAMBDA)
"""Sigma-point weights ``W_0 = lambda / (n + lambda)``, ``W_i = 1 / (2 (n + lambda))``, a compile-time
constant in the kernels."""

# -- the filters' state buffer: one C-contiguous float64 array of ST_COLS = N columns, these blocks of
# rows. 2-D and full-width, so that a kernel takes every block as a C-contiguous slice, which costs
# nothing (a reshape of a 1-D buffer calls a helper; a column slice loses the contiguity). ``qs`` uses
# 4 of its 6 columns.
_BLOCKS = (("q_ref", 1, 4), ("x", 1, N), ("p", N, N), ("chi", N_SIGMA, N), ("qs", N_SIGMA, 4), ("s", 1, 5),
           ("cnt", 1, 3), ("l", N, N), ("tmp", N, N), ("q_hat", 1, 4), ("omega_hat", 1, 3), ("zs", N_SIGMA, 6),
           ("wk", 20, 6), ("z", 1, 6), ("r_diag", 1, 6), ("u", 1, 6), ("diag", 1, 6), ("par", 1, 6),
           ("flags", 1, 6), ("inertia", 1, 3))
ST_COLS = N
BLOCK = {}
_r = 0
for _name, _n, _m in _BLOCKS:
    BLOCK[_name] = (_r, _n, _m)
    _r += _n
ST_ROWS = _r
"""Shape of a filter's state buffer: (ST_ROWS, ST_COLS)."""
(R_QREF, R_X, R_P, R_CHI, R_QS, R_S, R_CNT, R_L, R_TMP, R_QHAT, R_WHAT, R_ZS, R_WK, R_Z, R_RD, R_U, R_DIAG, R_PAR,
 R_FLAGS, R_INERTIA) = (BLOCK[name][0] for name, _, _ in _BLOCKS)
# the scalar slots ``s``: have-sigma flag, dp_norm, repair and skipped-update counters, the repair count at
# which the next warning is due; ``cnt``: the ADCS-update bookkeeping of estimator_src.base.EstimatorCore
# (started flag, last adcs_count, number of updates)
S_HAVE_SIGMA, S_DP_NORM, S_REPAIRS, S_SKIPPED, S_LOG_AT = range(5)
C_STARTED, C_LAST_COUNT, C_N_UPDATES = range(3)  # the counter block of estimator_src.base.update_taken
F_RESET = 0  # the slot of the reset flag in ``flags`` (both filters; the further slots are the model's)


def state_views(st):
    """Named numpy views of a state buffer ``st`` (the blocks of :func:`kernel_views`; one-row ones as vectors)."""
    v = {}
    for name, (r, n, m) in BLOCK.items():
        v[name] = st[r, :m] if n == 1 else st[r:r + n, :m]
    return v


@njit(inline="always")
def kernel_views(st):
    """``(q_ref, x, p, chi, qs, s, cnt, l, tmp, q_hat, omega_hat, zs, wk, z, r_diag, u, diag, par, flags)``:
    the blocks of the state buffer as views (inlined: the views a kernel does not use cost nothing; ``qs``
    with all 6 columns, of which 4 are used; ``u``: what a model propagates with, :func:`unscented_step`)."""
    return (st[R_QREF], st[R_X], st[R_P:R_P + N], st[R_CHI:R_CHI + N_SIGMA], st[R_QS:R_QS + N_SIGMA], st[R_S],
            st[R_CNT], st[R_L:R_L + N], st[R_TMP:R_TMP + N], st[R_QHAT], st[R_WHAT], st[R_ZS:R_ZS + N_SIGMA],
            st[R_WK:R_WK + 20], st[R_Z], st[R_RD], st[R_U], st[R_DIAG], st[R_PAR], st[R_FLAGS])


SAVED_ROWS = np.array([[R_QREF, R_L], [R_QHAT, R_WHAT + 1], [R_DIAG, R_DIAG + 1]], dtype=np.int64)
"""Row ranges ``[start, stop)`` of the state buffer a step carries to the next one (reference, estimate,
covariance, sigma points, counters, outputs), which an FMU step saves and puts back on failure; the
others are work space, written before they are read, or constants (``par``, ``flags``)."""
assert R_L - R_QREF == 36 and R_WHAT == R_QHAT + 1  # the blocks of SAVED_ROWS: q_ref .. cnt, q_hat, omega_hat


@njit
def filter_save(st, bk):
    """The :data:`SAVED_ROWS` of the state ``st`` into the same rows of its backup ``bk`` (explicit loops:
    cheaper than array assignments for these few hundred values)."""
    for k in range(SAVED_ROWS.shape[0]):
        for i in range(SAVED_ROWS[k, 0], SAVED_ROWS[k, 1]):
            for j in range(ST_COLS):
                bk[i, j] = st[i, j]


@njit
def filter_restore(st, bk):
    """The :data:`SAVED_ROWS` of the state back from its backup."""
    for k in range(SAVED_ROWS.shape[0]):
        for i in range(SAVED_ROWS[k, 0], SAVED_ROWS[k, 1]):
            for j in range(ST_COLS):
                st[i, j] = bk[i, j]


@njit
def filter_ok(st):
    """True when the reference attitude, the estimate and the covariance (what a step carries on besides
    the outputs) are finite (one sum of ``v * 0``, no branches)."""
    chk = 0.0
    for i in range(R_QREF, R_P + N):
        for j in range(ST_COLS):
            chk += st[i, j] * 0.0
    return chk == 0.0


@njit(inline="always")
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


@njit(inline="always")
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
    c1, c2, c3, c4 = q_center[0], q_center[1], q_center[2], q_center[3]
    for k in range(N_SIGMA):
        e1, e2, e3, e4 = dp_to_dq_t(chi[k, 0], chi[k, 1], chi[k, 2], A_GRP, F_GRP)
        qs[k, 0], qs[k, 1], qs[k, 2], qs[k, 3] = quat_mult_t(e1, e2, e3, e4, c1, c2, c3, c4)
    return rep


@njit(inline="always")
def measurement_update(chi, x, p, zs, z, r_diag, w, wk):
    """Unscented update of ``(x, p)`` in place with the sigma-point measurements ``zs`` (13 x m, m <= 6), the
    measurement ``z`` (m) and a diagonal noise ``r_diag`` (m): ``K = Pxz Pzz^-1``, ``x += K (z - z_bar)``,
    ``P -= K Pzz K^T = K Pxz^T``. Returns False (and changes nothing) if ``Pzz`` is not positive definite.
    Inlined into each filter's step, where its ``m`` is a constant, so the loops over it unroll. Work space
    ``wk`` (20 x 6): rows 0 and 1 ``z_bar`` and ``dz``, rows 2-7 ``Pzz`` (factored in place), rows 8-13
    ``Pxz``, rows 14-19 the gain."""
    m = z.shape[0]
    z_bar = wk[0]
    dz = wk[1]
    pzz = wk[2:2 + m, 0:m]
    pxz = wk[8:8 + N, 0:m]
    gain = wk[14:14 + N, 0:m]
    for i in range(m):
        z_bar[i] = 0.0
        for j in range(m):
            pzz[i, j] = 0.0
    for i in range(N):
        for j in range(m):
            pxz[i, j] = 0.0
    for k in range(N_SIGMA):
        for i in range(m):
            z_bar[i] += w[k] * zs[k, i]
    for k in range(N_SIGMA):
        wk_ = w[k]
        for i in range(m):
            dz[i] = zs[k, i] - z_bar[i]
        for i in range(m):
            dzi = dz[i]
            for j in range(i, m):
                pzz[i, j] += wk_ * dzi * dz[j]
            for j in range(N):
                pxz[j, i] += wk_ * (chi[k, j] - x[j]) * dzi
    for i in range(m):
        pzz[i, i] += r_diag[i]
        for j in range(i + 1, m):
            pzz[j, i] = pzz[i, j]
    # K = Pxz Pzz^-1 through the Cholesky factor of Pzz, made in place
    if not chol_lower(pzz, pzz):
        return False
    chol_solve_right(pzz, pxz, gain)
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
    chi[0, 0] = 0.0
    chi[0, 1] = 0.0
    chi[0, 2] = 0.0
    p1, p2, p3, p4 = -qs[0, 0], -qs[0, 1], -qs[0, 2], qs[0, 3]
    for k in range(1, N_SIGMA):
        e0, e1, e2, e3 = quat_mult_t(qs[k, 0], qs[k, 1], qs[k, 2], qs[k, 3], p1, p2, p3, p4)
        chi[k, 0], chi[k, 1], chi[k, 2] = dq_to_dp_t(e0, e1, e2, e3, A_GRP, F_GRP)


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


class FilterState:
    """The Python face of a filter's state buffer (mixin of the two unscented filter cores).

    ``self._st`` is the buffer (``(ST_ROWS, ST_COLS)``), ``self._v`` its named views
    (:func:`state_views`). The attributes the cores have always had (``q_ref``, ``x``, ``P``, ``s``,
    ``q_hat``, ``omega_hat``, ``diag``, ``last_count``, ``n_updates``, ``reset``)
    read the buffer; assigning one writes into it, so a compiled step always sees it. A filter sets
    ``_NAME``, ``_N_DIAG`` and ``_STEP`` (its compiled step).
    """

    _N_DIAG = 6

    def step(self, h, omega_gyro_L, b_magn_L, b_ref_N, q_adcs, omega_adcs, adcs_count, torque_B):
        """``EstimatorCore.step`` in one compiled call, the filter's ``_STEP`` (its ``*_step``)."""
        if self._STEP(self._st, h, omega_gyro_L, b_magn_L, b_ref_N, q_adcs, omega_adcs, int(adcs_count), torque_B):
            self.log_repairs()

    def restore_backup(self):
        filter_restore(self._st, self._full[ST_ROWS:])

    def _init_state(self):
        # the state and, below it, the room for a backup of it
        self._full = np.zeros((2 * ST_ROWS, ST_COLS))
        self._st = self._full[:ST_ROWS]
        self._v = state_views(self._st)

    def _view_prop(name):  # noqa: N805 - a helper run at class creation
        def get(self):
            return self._v[name]

        def set_(self, value):
            self._v[name][...] = value

        return property(get, set_)

    q_ref = _view_prop("q_ref")
    x = _view_prop("x")
    P = _view_prop("p")
    s = _view_prop("s")
    q_hat = _view_prop("q_hat")
    omega_hat = _view_prop("omega_hat")
    del _view_prop

    @property
    def diag(self):
        return self._v["diag"][:self._N_DIAG]

    @property
    def last_count(self):
        c = self._v["cnt"]
        return int(c[C_LAST_COUNT]) if c[C_STARTED] != 0.0 else None

    @last_count.setter
    def last_count(self, value):
        c = self._v["cnt"]
        c[C_STARTED] = 0.0 if value is None else 1.0
        c[C_LAST_COUNT] = 0.0 if value is None else float(value)

    @property
    def n_updates(self):
        return int(self._v["cnt"][C_N_UPDATES])

    @n_updates.setter
    def n_updates(self, value):
        self._v["cnt"][C_N_UPDATES] = value

    @property
    def reset(self):
        return bool(self._v["flags"][F_RESET])

    @reset.setter
    def reset(self, value):
        self._v["flags"][F_RESET] = 1.0 if value else 0.0

    @property
    def n_repairs(self) -> int:
        return int(self._v["s"][S_REPAIRS])

    @property
    def dp_norm(self) -> float:
        return float(self._v["s"][S_DP_NORM])

    def log_repairs(self):
        """Log the 1st, 10th, 100th, ... covariance repair on the filter module's logger: a persistent problem
        shows without flooding."""
        s = self._v["s"]
        n = s[S_REPAIRS]
        if n > s[S_LOG_AT]:
            s[S_LOG_AT] = 10 ** math.ceil(math.log10(n + 0.5)) - 1
            logging.getLogger(type(self).__module__).warning(
                "%s covariance was not positive definite; repaired (%d so far)", self._NAME, int(n))


@njit(inline="always")
def fold_attitude_error(x, s, q_ref, q_hat):
    """The fold and reset of the attitude error: ``dp_norm = |dp|`` (paper Eq. 24) into ``s``,
    ``q_hat = dq(dp) (x) q_ref`` normalised (Eq. 9), then ``dp := 0``."""
    s[S_DP_NORM] = math.sqrt(x[0] * x[0] + x[1] * x[1] + x[2] * x[2])
    dp_mult_into(x, A_GRP, F_GRP, q_ref, q_hat)
    normalize_into(q_hat)
    x[0] = 0.0
    x[1] = 0.0
    x[2] = 0.0


@njit(inline="always")
def add_process_noise(p, q_att, q_rest):
    """``P += blkdiag(q_att I3, q_rest I3)``: the attitude and the second block of both filters' state."""
    for i in range(3):
        p[i, i] += q_att
        p[3 + i, 3 + i] += q_rest


@njit(inline="always")
def close_prediction(chi, qs, x, p, s, q_ref, q_hat, q_att, q_rest):
    """The end of both filters' prediction, once the model has propagated the sigma points ``chi``
    (second block) and their quaternions ``qs``: their local errors about the propagated centre,
    the predicted moments plus ``blkdiag(q_att I3, q_rest I3)``, ``q_ref = qs[0]`` (the sigma points
    stay valid for the next measurement update) and the output ``q_hat = dq(dp) (x) q_ref``."""
    to_local_errors(chi, qs)
    predicted_moments(chi, x, p, W_SIGMA)
    add_process_noise(p, q_att, q_rest)
    for i in range(4):
        q_ref[i] = qs[0, i]
    s[S_HAVE_SIGMA] = 1.0
    dp_mult_into(x, A_GRP, F_GRP, q_ref, q_hat)
    normalize_into(q_hat)


@njit
def reset_attitude(q_ref, q_hat, x, p, q_adcs, sigma_reset_att_sq):
    """The attitude part of both filters' reset at an ADCS update: ``q_ref = q_hat = q_adcs``,
    ``dp = 0``, the attitude block of ``P`` set to ``sigma_reset_att^2 I`` and its cross terms
    zeroed (the update's own uncertainty; see ``estimator_src.usque``)."""
    for i in range(4):
        q_ref[i] = q_adcs[i]
        q_hat[i] = q_adcs[i]
    x[0] = 0.0
    x[1] = 0.0
    x[2] = 0.0
    p[:3, :] = 0.0
    p[:, :3] = 0.0
    p[0, 0] = sigma_reset_att_sq
    p[1, 1] = sigma_reset_att_sq
    p[2, 2] = sigma_reset_att_sq


@njit(inline="always")
def unscented_step(st, h, omega_gyro_L, b_magn_L, b_N, q_adcs, omega_adcs, count, torque_B, fresh_sigma, on_update,
                   measure, process_noise, propagate, outputs):
    """One step from ``t`` to ``t + h`` of an unscented quaternion filter (Crassidis & Markley 2003) on its
    state buffer ``st``, inputs sampled at ``t``: the engine both filters run with their model set, as
    filterpy's ``UnscentedKalmanFilter`` runs its ``fx``/``hx`` (the model functions are compiled and bound
    when a filter's step, into which this is inlined, is compiled). The stages: an ADCS update
    (``estimator_src.base.update_taken``) and the model's reset ``on_update(st, q_adcs, omega_adcs)``; the
    measurement update at ``t`` (:func:`measurement_update`) on the sigma points propagated in the
    previous step, or drawn afresh (:func:`draw_sigma`) after a reset or with ``fresh_sigma``; the fold and
    reset of the attitude error (:func:`fold_attitude_error`); sigma points of ``P + Qbar_pre`` about
    ``q_hat``, each propagated by the model; their local errors, moments plus ``Qbar_post`` and the new
    reference (:func:`close_prediction`); the model's outputs.

    The models: ``measure(st, omega_gyro_L, b_magn_L, b_N) -> (m, status)`` (``hx``) writes the sigma
    points' predicted measurements ``zs[:, :m]``, the measurement ``z[:m]`` and its diagonal noise
    ``r_diag[:m]`` (``m = 0``: no update) and the input it propagates with into ``u``;
    ``process_noise(par, flags, h)`` gives ``(q_att_pre, q_rest_pre, q_att_post, q_rest_post)``;
    ``propagate(st, h, torque_B) -> status`` (``fx``) moves each ``qs[k]`` and ``chi[k, 3:]`` over ``h``;
    ``outputs(st)`` writes ``omega_hat`` and ``diag`` (a model ignores the inputs it has no use for; a
    status is ``FMU_GATED`` after a rejected sample, else 0). Allocates nothing. Returns ``FMU_REPAIRED``
    when a covariance repair is due to be logged, else the models' status."""
    st = unowned(st)  # the buffer without its owner: the views below and in the models cost no reference count
    if update_taken(st[R_CNT], st[R_FLAGS, F_RESET] != 0.0, count):
        on_update(st, q_adcs, omega_adcs)
        st[R_S, S_HAVE_SIGMA] = 0.0
    q_ref, x, p, chi, qs, s, cnt, l_buf, tmp, q_hat, omega_hat, zs, wk, z, r_diag, u, diag, par, flags = (
        kernel_views(st))
    # -- measurement update at t ------------------------------------------------------------------------------
    if fresh_sigma or s[S_HAVE_SIGMA] == 0.0:
        s[S_REPAIRS] += draw_sigma(x, p, q_ref, chi, qs, l_buf, tmp)
    m, status = measure(st, omega_gyro_L, b_magn_L, b_N)
    if m == 0 or not measurement_update(chi, x, p, zs[:, 0:m], z[0:m], r_diag[0:m], W_SIGMA, wk):
        s[S_SKIPPED] += 1.0  # a rejected sample or a degenerate measurement: keep the prediction
    # -- fold dp into the attitude, then reset dp (Eq. 9, 24) -------------------------------------------------
    fold_attitude_error(x, s, q_ref, q_hat)
    # -- sigma points of P + Qbar_pre about q_hat, each propagated by the model ----------------------------
    q_att_pre, q_rest_pre, q_att_post, q_rest_post = process_noise(par, flags, h)
    add_process_noise(p, q_att_pre, q_rest_pre)
    s[S_REPAIRS] += draw_sigma(x, p, q_hat, chi, qs, l_buf, tmp)
    prop_status = propagate(st, h, torque_B)
    if prop_status != 0:
        status = prop_status
    # -- predicted moments plus Qbar_post, the outputs at t + h ------------------------------------------------
    close_prediction(chi, qs, x, p, s, q_ref, q_hat, q_att_post, q_rest_post)
    outputs(st)
    return FMU_REPAIRED if s[S_REPAIRS] > s[S_LOG_AT] else status
