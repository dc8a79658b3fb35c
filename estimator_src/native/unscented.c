/* The unscented engine of the native filters (see unscented.h); each function mirrors its namesake
 * in estimator_src/unscented.py operation by operation. */
#include "unscented.h"

#include <math.h>
#include <stdio.h>

#include "attitude.h"

#define N UKF_N
#define NS UKF_N_SIGMA

/* Paper Eq. 17 (USQUE) and 21 (USQUESD), as Usque.__init__ and Usquesd.__init__ write them. */
void ukf_start(UnscentedState *s, const double q0[4], double second0, double sigma_dp0, double sigma_second0) {
    *s = (UnscentedState){0};
    for (int i = 0; i < 4; ++i) {
        s->q_hat[i] = q0[i];
        s->q_ref[i] = q0[i];
    }
    const double p_att = pow(sigma_dp0, 2.0), p_second = pow(sigma_second0, 2.0);
    for (int i = 0; i < 3; ++i) {
        s->x[3 + i] = second0;
        s->p[i][i] = p_att;
        s->p[3 + i][3 + i] = p_second;
    }
}

/* Crassidis & Markley 2003: W0 = lambda / (n + lambda), Wi = 1 / (2 (n + lambda)). */
double ukf_weight(int k) { return k == 0 ? UKF_LAMBDA / (N + UKF_LAMBDA) : 0.5 / (N + UKF_LAMBDA); }

/* Lower Cholesky factor of the symmetric a (n x n, row stride N) into out, the square root of the sigma
 * points of Crassidis & Markley 2003; 0 if a is not numerically positive definite (a pivot <= 0
 * or non-finite). unscented.chol_lower. */
static int chol_lower(double a[][N], double out[][N], int n) {
    for (int j = 0; j < n; ++j) {
        double s = a[j][j];
        for (int k = 0; k < j; ++k) s -= out[j][k] * out[j][k];
        if (!(s > 0.0) || !isfinite(s)) return 0;
        const double d = sqrt(s);
        out[j][j] = d;
        for (int i = j + 1; i < n; ++i) {
            s = a[i][j];
            for (int k = 0; k < j; ++k) s -= out[i][k] * out[j][k];
            out[i][j] = s / d;
        }
        for (int i = 0; i < j; ++i) out[i][j] = 0.0;
    }
    return 1;
}

/* P := (P + P^T) / 2, after every covariance update (Crassidis & Markley 2003). */
static void symmetrize(double p[][N]) {
    for (int i = 0; i < N; ++i)
        for (int j = i + 1; j < N; ++j) {
            const double m = 0.5 * (p[i][j] + p[j][i]);
            p[i][j] = m;
            p[j][i] = m;
        }
}

/* Eigen-decomposition of the symmetric a (destroyed) by cyclic Jacobi rotations: eigenvalues w,
 * eigenvectors the columns of v (for the covariance repair of a P of Crassidis & Markley 2003). */
static void jacobi_eigh(double a[][N], double w[N], double v[][N]) {
    for (int i = 0; i < N; ++i)
        for (int j = 0; j < N; ++j) v[i][j] = i == j ? 1.0 : 0.0;
    for (int sweep = 0; sweep < 100; ++sweep) {
        double off = 0.0;
        for (int i = 0; i < N; ++i)
            for (int j = i + 1; j < N; ++j) off += a[i][j] * a[i][j];
        if (!(off > 0.0)) break;
        for (int p = 0; p < N; ++p)
            for (int q = p + 1; q < N; ++q) {
                if (a[p][q] == 0.0) continue;
                const double theta = (a[q][q] - a[p][p]) / (2.0 * a[p][q]);
                const double t = (theta >= 0.0 ? 1.0 : -1.0) / (fabs(theta) + sqrt(theta * theta + 1.0));
                const double c = 1.0 / sqrt(t * t + 1.0), s = t * c;
                for (int k = 0; k < N; ++k) {
                    const double akp = a[k][p], akq = a[k][q];
                    a[k][p] = c * akp - s * akq;
                    a[k][q] = s * akp + c * akq;
                }
                for (int k = 0; k < N; ++k) {
                    const double apk = a[p][k], aqk = a[q][k];
                    a[p][k] = c * apk - s * aqk;
                    a[q][k] = s * apk + c * aqk;
                }
                for (int k = 0; k < N; ++k) {
                    const double vkp = v[k][p], vkq = v[k][q];
                    v[k][p] = c * vkp - s * vkq;
                    v[k][q] = s * vkp + c * vkq;
                }
            }
    }
    for (int i = 0; i < N; ++i) w[i] = a[i][i];
}

/* unscented.repair_spd, for a covariance of Crassidis & Markley 2003: non-finite entries to zero,
 * symmetrise, clip the eigenvalues at
 * max(1e-12 lambda_max, 1e-30) (the nearest SPD matrix in the Frobenius norm up to the floor). The
 * eigen-decomposition is Jacobi's here and LAPACK's in Python: a repaired covariance agrees to
 * rounding, not bit for bit. */
static void repair_spd(double p[][N], double tmp[][N]) {
    double w[N], v[N][N];
    for (int i = 0; i < N; ++i)
        for (int j = 0; j < N; ++j)
            if (!isfinite(p[i][j])) p[i][j] = 0.0;
    symmetrize(p);
    for (int i = 0; i < N; ++i)
        for (int j = 0; j < N; ++j) tmp[i][j] = p[i][j];
    jacobi_eigh(tmp, w, v);
    double wmax = w[0];
    for (int i = 1; i < N; ++i)
        if (w[i] > wmax) wmax = w[i];
    const double floor_ = fmax(1e-12 * fmax(wmax, 0.0), 1e-30);
    for (int i = 0; i < N; ++i)
        if (w[i] < floor_) w[i] = floor_;
    for (int i = 0; i < N; ++i)
        for (int j = 0; j < N; ++j) {
            double acc = 0.0;
            for (int k = 0; k < N; ++k) acc += v[i][k] * w[k] * v[j][k];
            p[i][j] = acc;
        }
    symmetrize(p);
}

/* unscented.factor: l = chol_lower((n + lambda) p) (Crassidis & Markley 2003), repairing p once if
 * needed. 0, 1 (repaired) or -1. */
static int factor(UnscentedState *s, double scale) {
    for (int i = 0; i < N; ++i)
        for (int j = 0; j < N; ++j) s->tmp[i][j] = scale * s->p[i][j];
    if (chol_lower(s->tmp, s->l, N)) return 0;
    repair_spd(s->p, s->tmp);
    for (int i = 0; i < N; ++i)
        for (int j = 0; j < N; ++j) s->tmp[i][j] = scale * s->p[i][j];
    return chol_lower(s->tmp, s->l, N) ? 1 : -1;
}

/* unscented.draw_sigma: Crassidis & Markley 2003, and paper Eq. 9 for the sigma quaternions. */
int ukf_draw_sigma(UnscentedState *s, const double q_center[4]) {
    const int rep = factor(s, N + UKF_LAMBDA);
    if (rep < 0) return -1;
    for (int j = 0; j < N; ++j) s->chi[0][j] = s->x[j];
    for (int i = 0; i < N; ++i)
        for (int j = 0; j < N; ++j) {
            s->chi[1 + i][j] = s->x[j] + s->l[j][i];
            s->chi[1 + N + i][j] = s->x[j] - s->l[j][i];
        }
    const double c[4] = {q_center[0], q_center[1], q_center[2], q_center[3]};
    for (int k = 0; k < NS; ++k) dp_mult(s->chi[k], GRP_A, GRP_F, c, s->qs[k]);
    return rep;
}

/* unscented.to_local_errors: Crassidis & Markley 2003 (paper Eq. 8). */
void ukf_to_local_errors(UnscentedState *s) {
    s->chi[0][0] = 0.0;
    s->chi[0][1] = 0.0;
    s->chi[0][2] = 0.0;
    const double inv0[4] = {-s->qs[0][0], -s->qs[0][1], -s->qs[0][2], s->qs[0][3]};
    for (int k = 1; k < NS; ++k) {
        double e[4];
        quat_mult(s->qs[k], inv0, e);
        dq_to_dp(e, GRP_A, GRP_F, s->chi[k]);
    }
}

/* unscented.predicted_moments: Crassidis & Markley 2003 (the process noise added by the caller). */
void ukf_predicted_moments(UnscentedState *s) {
    for (int j = 0; j < N; ++j) {
        double acc = 0.0;
        for (int k = 0; k < NS; ++k) acc += ukf_weight(k) * s->chi[k][j];
        s->x[j] = acc;
    }
    for (int i = 0; i < N; ++i)
        for (int j = i; j < N; ++j) {
            double acc = 0.0;
            for (int k = 0; k < NS; ++k) acc += ukf_weight(k) * (s->chi[k][i] - s->x[i]) * (s->chi[k][j] - s->x[j]);
            s->p[i][j] = acc;
            s->p[j][i] = acc;
        }
}

/* unscented.measurement_update: Crassidis & Markley 2003 (paper Eq. 12, 15). */
int ukf_measurement_update(UnscentedState *s, int m) {
    double z_bar[6], dz[6], pzz[6][6], pxz[N][6], gain[N][6];
    for (int i = 0; i < m; ++i) {
        z_bar[i] = 0.0;
        for (int j = 0; j < m; ++j) pzz[i][j] = 0.0;
    }
    for (int i = 0; i < N; ++i)
        for (int j = 0; j < m; ++j) pxz[i][j] = 0.0;
    for (int k = 0; k < NS; ++k)
        for (int i = 0; i < m; ++i) z_bar[i] += ukf_weight(k) * s->zs[k][i];
    for (int k = 0; k < NS; ++k) {
        const double wk = ukf_weight(k);
        for (int i = 0; i < m; ++i) dz[i] = s->zs[k][i] - z_bar[i];
        for (int i = 0; i < m; ++i) {
            const double dzi = dz[i];
            for (int j = i; j < m; ++j) pzz[i][j] += wk * dzi * dz[j];
            for (int j = 0; j < N; ++j) pxz[j][i] += wk * (s->chi[k][j] - s->x[j]) * dzi;
        }
    }
    for (int i = 0; i < m; ++i) {
        pzz[i][i] += s->r_diag[i];
        for (int j = i + 1; j < m; ++j) pzz[j][i] = pzz[i][j];
    }
    /* K = Pxz Pzz^-1 row by row, through the lower Cholesky factor of Pzz */
    double lz[6][N];
    if (!chol_lower(pzz, lz, m)) return 0;
    for (int r = 0; r < N; ++r) {
        for (int i = 0; i < m; ++i) {
            double acc = pxz[r][i];
            for (int j = 0; j < i; ++j) acc -= lz[i][j] * gain[r][j];
            gain[r][i] = acc / lz[i][i];
        }
        for (int i = m - 1; i >= 0; --i) {
            double acc = gain[r][i];
            for (int j = i + 1; j < m; ++j) acc -= lz[j][i] * gain[r][j];
            gain[r][i] = acc / lz[i][i];
        }
    }
    for (int i = 0; i < N; ++i) {
        double acc = 0.0;
        for (int j = 0; j < m; ++j) acc += gain[i][j] * (s->z[j] - z_bar[j]);
        s->x[i] += acc;
    }
    for (int i = 0; i < N; ++i)
        for (int j = i; j < N; ++j) {
            double acc = 0.0;
            for (int l = 0; l < m; ++l) acc += gain[i][l] * pxz[j][l];
            s->p[i][j] -= acc;
            s->p[j][i] = s->p[i][j];
        }
    symmetrize(s->p);
    return 1;
}

/* unscented.fold_attitude_error: paper Eq. 9 and 24 (the fold and reset of unscented.unscented_step). */
void ukf_fold(UnscentedState *s) {
    s->dp_norm = sqrt(s->x[0] * s->x[0] + s->x[1] * s->x[1] + s->x[2] * s->x[2]);
    ukf_output_attitude(s);
    s->x[0] = 0.0;
    s->x[1] = 0.0;
    s->x[2] = 0.0;
}

/* Paper Eq. 9, then the normalisation. */
void ukf_output_attitude(UnscentedState *s) {
    dp_mult(s->x, GRP_A, GRP_F, s->q_ref, s->q_hat);
    normalize(s->q_hat, s->q_hat);
}

/* The process noise Qbar on the diagonal (paper Eq. 19, 22). */
void ukf_add_diagonal(UnscentedState *s, double d_att, double d_second) {
    for (int i = 0; i < 3; ++i) {
        s->p[i][i] += d_att;
        s->p[3 + i][3 + i] += d_second;
    }
}

/* unscented.reset_attitude, and the have-sigma flag the filters clear with it: the 1 Hz reset of the
 * attitude (paper Eq. 17 and 21 for the block it sets). */
void ukf_reset_attitude(UnscentedState *s, const double q_adcs[4], double sigma_reset_att_sq) {
    for (int i = 0; i < 4; ++i) {
        s->q_ref[i] = q_adcs[i];
        s->q_hat[i] = q_adcs[i];
    }
    s->x[0] = 0.0;
    s->x[1] = 0.0;
    s->x[2] = 0.0;
    for (int i = 0; i < 3; ++i)
        for (int j = 0; j < N; ++j) {
            s->p[i][j] = 0.0;
            s->p[j][i] = 0.0;
        }
    s->p[0][0] = sigma_reset_att_sq;
    s->p[1][1] = sigma_reset_att_sq;
    s->p[2][2] = sigma_reset_att_sq;
    s->have_sigma = 0.0;
}

/* sqrt(max(trace, 0)) of a block of P (Crassidis & Markley 2003), as the Python diagnostics write
 * it (max(a, 0.0) keeps a unless 0.0 > a). */
double ukf_sigma_block(const UnscentedState *s, int block) {
    const int o = 3 * block;
    const double tr = s->p[o][o] + s->p[o + 1][o + 1] + s->p[o + 2][o + 2];
    return sqrt(0.0 > tr ? 0.0 : tr);
}

/* FilterState.log_repairs, for the repairs of P (Crassidis & Markley 2003): the 1st, 10th, 100th, ... repair, so a persistent problem shows without flooding. */
int ukf_repair_warning(UnscentedState *s, const char *what, char *msg, unsigned long n) {
    const double count = s->repairs;
    if (!(count > s->log_at)) return 0;
    s->log_at = pow(10.0, ceil(log10(count + 0.5))) - 1.0;
    snprintf(msg, n, "%s covariance was not positive definite; repaired (%d so far)", what, (int)count);
    return 1;
}
