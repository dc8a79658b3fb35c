"""The shared unscented kernels against numpy/scipy, filterpy's sigma-point weights and a linear Kalman
update."""

import numpy as np

from estimator_src.unscented import (
    LAMBDA,
    N_SIGMA,
    W_SIGMA,
    N,
    chol_lower,
    chol_solve_right,
    measurement_update,
    predicted_moments,
    repair_spd,
)


def _spd(n, seed):
    a = np.random.default_rng(seed).standard_normal((n, n))
    return a @ a.T + n * np.eye(n)


def test_cholesky_and_solve_match_numpy():
    p = _spd(6, 0)
    lo = np.zeros((6, 6))
    assert chol_lower(p, lo)
    np.testing.assert_allclose(lo, np.linalg.cholesky(p), rtol=1e-12)
    b = np.random.default_rng(1).standard_normal((4, 6))
    out = np.empty((4, 6))
    chol_solve_right(lo, b, out)
    np.testing.assert_allclose(out, b @ np.linalg.inv(p), rtol=1e-10)
    bad = p.copy()
    bad[2, 2] = -1.0
    assert not chol_lower(bad, lo)


def test_repair_makes_an_indefinite_matrix_positive_definite():
    p = _spd(6, 2)
    p[0, 0] = -5.0
    p[1, 2] += 1e-3  # and slightly asymmetric
    repair_spd(p)
    np.testing.assert_array_equal(p, p.T)
    assert np.linalg.eigvalsh(p).min() > 0.0


def test_weights_are_the_julier_weights_of_filterpy():
    """USQUE's lambda = 1 is Julier's kappa = 1 (Crassidis & Markley 2003): 13 points, the same weights."""
    from filterpy.kalman import JulierSigmaPoints

    pts = JulierSigmaPoints(N, kappa=LAMBDA)
    assert N_SIGMA == pts.num_sigmas() == 13
    np.testing.assert_allclose(W_SIGMA, pts.Wm, rtol=1e-15)
    np.testing.assert_allclose(W_SIGMA, pts.Wc, rtol=1e-15)
    assert abs(W_SIGMA.sum() - 1.0) < 1e-15


def test_update_of_a_linear_measurement_equals_the_kalman_update():
    """For z = H x + v the unscented update is exact: it must equal the Kalman filter's."""
    rng = np.random.default_rng(3)
    p = _spd(6, 4) * 1e-3
    x = rng.standard_normal(6)
    h = rng.standard_normal((3, 6))
    r = np.array([1e-3, 2e-3, 3e-3])
    lo = np.linalg.cholesky((N + LAMBDA) * p)
    chi = np.vstack([x, x + lo.T, x - lo.T])
    w = W_SIGMA
    # the sigma points reproduce the mean and covariance
    x_chk, p_chk = np.empty(6), np.empty((6, 6))
    predicted_moments(chi, x_chk, p_chk, w)
    np.testing.assert_allclose(x_chk, x, atol=1e-14)
    np.testing.assert_allclose(p_chk, p, rtol=1e-10, atol=1e-16)
    z = h @ x + rng.standard_normal(3) * 0.05
    zs = chi @ h.T
    xu, pu = x.copy(), p.copy()
    assert measurement_update(chi, xu, pu, zs, z, r, w, np.empty((20, 6)))
    s = h @ p @ h.T + np.diag(r)
    k = p @ h.T @ np.linalg.inv(s)
    np.testing.assert_allclose(xu, x + k @ (z - h @ x), rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(pu, p - k @ s @ k.T, rtol=1e-8, atol=1e-14)
