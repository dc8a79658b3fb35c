/*
 * The unscented engine both native filters share (the C twin of estimator_src/unscented.py, whose
 * unscented_step runs each filter's model set): sigma points, their propagation back
 * to local errors, predicted moments, the measurement update, the fold of the local attitude error
 * into the attitude and its reset, the attitude part of an ADCS reset. The state is
 * x = [dp; second] (dp the local attitude error as generalised Rodrigues parameters about q_ref,
 * paper Eq. 8-9 with a = 1, f = 4; `second` the gyro bias for USQUE, the body rate for USQUESD),
 * n = 6, lambda = 1, weights W0 = lambda/(n + lambda), Wi = 1/(2(n + lambda)) (Crassidis & Markley
 * 2003). Each filter keeps its own models (propagation and measurement) in its own file.
 */
#ifndef LCT_UNSCENTED_H
#define LCT_UNSCENTED_H

#define UKF_N 6
#define UKF_N_SIGMA (2 * UKF_N + 1)
#define UKF_LAMBDA 1.0
#define GRP_A 1.0
#define GRP_F 4.0

typedef struct {
    double q_ref[4];                  /* reference attitude of dp, q_BN */
    double x[UKF_N];                  /* [dp; second] */
    double p[UKF_N][UKF_N];           /* covariance of x */
    double chi[UKF_N_SIGMA][UKF_N];   /* sigma points */
    double qs[UKF_N_SIGMA][4];        /* their attitudes */
    double have_sigma;                /* the propagated sigma points are current (no reset since) */
    double dp_norm;                   /* |dp| of the last update before its reset, rad (paper Eq. 24) */
    double repairs, skipped, log_at;  /* covariance repairs, skipped updates, next repair count to log */
    double l[UKF_N][UKF_N], tmp[UKF_N][UKF_N];
    double q_hat[4], omega_hat[3];
    double zs[UKF_N_SIGMA][6];        /* the sigma points' predicted measurements */
    double z[6], r_diag[6];           /* the measurement and its diagonal noise */
    double diag[6];                   /* the diagnostics in the order the FMU declares them */
} UnscentedState;

/* The initial state of both filters (paper Eq. 17, 21): everything zero, then q_ref = q_hat = q0,
 * x0 = [0; second0 on each axis], P0 = blkdiag(sigma_dp0^2 I, sigma_second0^2 I). */
void ukf_start(UnscentedState *s, const double q0[4], double second0, double sigma_dp0, double sigma_second0);
/* The sigma-point weights W_k. */
double ukf_weight(int k);
/* Sigma points of (x, p) about q_center: chi_0 = x, chi_i, chi_{i+n} = x +- col_i(chol_lower((n + lambda) p)),
 * q_i = dq(dp_i) (x) q_center (paper Eq. 9). Returns the number of covariance repairs (0 or 1), or -1
 * if p is not positive definite even after a repair. */
int ukf_draw_sigma(UnscentedState *s, const double q_center[4]);
/* The propagated sigma points as local errors about the propagated centre:
 * dp_k of dq_k = qs_k (x) qs_0^-1 (paper Eq. 8, sign of dq flipped when dq4 < 0), dp_0 = 0. */
void ukf_to_local_errors(UnscentedState *s);
/* x = sum W_k chi_k, P = sum W_k (chi_k - x)(chi_k - x)^T. */
void ukf_predicted_moments(UnscentedState *s);
/* The unscented measurement update with zs[:, 0:m], z[0:m], r_diag[0:m]: K = Pxz Pzz^-1,
 * x += K (z - z_bar), P -= K Pxz^T. Returns 0 (and changes nothing) if Pzz is not positive definite. */
int ukf_measurement_update(UnscentedState *s, int m);
/* The fold (paper Eq. 9, 24): dp_norm = |dp|, q_hat = dq(dp) (x) q_ref normalised, then dp := 0. */
void ukf_fold(UnscentedState *s);
/* q_hat = dq(x_dp) (x) q_ref, normalised: the output attitude after the prediction. */
void ukf_output_attitude(UnscentedState *s);
/* Add (d_att, d_second) to the diagonal of the two blocks of P (the process noise Qbar). */
void ukf_add_diagonal(UnscentedState *s, double d_att, double d_second);
/* The attitude part of both filters' reset at an ADCS update: q_ref = q_hat = q_adcs, dp = 0, the
 * attitude block of P := sigma_reset_att^2 I and its cross terms zeroed; the sigma points are then
 * drawn afresh at the next update. */
void ukf_reset_attitude(UnscentedState *s, const double q_adcs[4], double sigma_reset_att_sq);
/* sqrt of the trace of the attitude block (first) or the second block of P. */
double ukf_sigma_block(const UnscentedState *s, int block);
/* When a repair is due to be logged (the 1st, 10th, 100th, ...): 1 and the warning in msg. */
int ukf_repair_warning(UnscentedState *s, const char *what, char *msg, unsigned long n);

#endif
