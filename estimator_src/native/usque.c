/*
 * USQUE, the UnScented QUaternion Estimator of Crassidis & Markley (2003), as the paper uses it
 * (Eq. 8-12, 17-20), with the 1 Hz reset to the ADCS attitude. Twin of estimator_src/usque.py.
 *
 * State x = [dp; beta]: dp the local attitude error about q_ref (Eq. 8-9), beta the gyro bias in the
 * LCT frame (rad/s). Gyro model Eq. 11: omega_gyro = R_LCT<-B omega_B + beta + eta_v, beta_dot = eta_u;
 * propagation with omega_B = R_LCT<-B (omega_gyro - beta), R = diag(-1, -1, 1) (Eq. 1). Measurement
 * Eq. 12: y = A(q) b_ref + v with y = R_LCT<-B b_magn, R = sigma_magn^2 I (Eq. 20).
 * A step from t to t + h: measurement update at t with the sigma points propagated in the previous
 * step (drawn afresh after a reset), fold and reset of dp, sigma points of P + Qbar about q_hat, each
 * propagated with its own bias, predicted moments plus Qbar again, with
 * Qbar = h/2 blkdiag((sigma_v^2 - sigma_u^2 h^2 / 6) I3, sigma_u^2 I3) (Eq. 19).
 * Reset at an ADCS update: q_ref := q_adcs, dp := 0, attitude block of P := sigma_reset_att^2 I,
 * cross terms zeroed; the bias and its covariance are kept.
 * Rejected samples (ranges.h, the Python twin's gates): a gyro sample beyond GYRO_GATE is replaced by the
 * previous step's corrected rate; a magnetometer sample or reference field beyond MAGN_GATE skips the
 * measurement update. The step goes on and logs a warning.
 */
#include <math.h>
#include <stdio.h>

#include "attitude.h"
#include "estimator.h"
#include "filter_params.h"
#include "model.h"
#include "ranges.h"
#include "unscented.h"
#include "variables.h"

#define N_DIAG 6 /* bias_hat (3, LCT), sigma_att, sigma_bias, dp_norm */

typedef struct {
    EstimatorBase base;
    UnscentedState f;
    double sigma_v, sigma_u, sigma_magn, sr2; /* rad/s^(1/2), rad/s^(3/2), T, rad^2 */
} Usque;

/* usque_diagnostics: bias_hat, sigma_att, sigma_bias and dp_norm (paper Eq. 24) in the order the FMU
 * declares them. */
static void diagnostics(UnscentedState *f) {
    for (int i = 0; i < 3; ++i) f->diag[i] = f->x[3 + i];
    f->diag[3] = ukf_sigma_block(f, 0);
    f->diag[4] = ukf_sigma_block(f, 1);
    f->diag[5] = f->dp_norm;
}

/* q_hat, omega_hat (bias-corrected, Eq. 11) and the diagnostics into the FMU's values. */
static void write_outputs(const Usque *s, double *v) {
    estimator_write_outputs(v, s->f.q_hat, s->f.omega_hat, s->f.diag, VR_bias_hat, N_DIAG);
}

/* Usque.__init__: the preset with the overrides, x0 = [0; beta0], P0 = blkdiag(sigma_dp0^2 I,
 * sigma_beta0^2 I) (Eq. 17). */
static int start(void *state, double *v, char *msg, size_t n) {
    Usque *s = state;
    UnscentedState *f = &s->f;
    int t, r;
    estimator_base_start(&s->base, v);
    if (!preset_index(v[VR_tuning], v[VR_regime], &t, &r, msg, n)) return MODEL_FAILED;
    UsqueTuning tun = USQUE_PRESETS[t][r];
    USQUE_TUNING_FIELDS(tun, v, APPLY_OVERRIDE)
    s->sigma_v = tun.sigma_v;
    s->sigma_u = tun.sigma_u;
    s->sigma_magn = tun.sigma_magn;
    s->sr2 = pow(tun.sigma_reset_att, 2.0);
    ukf_start(f, s->base.q0, tun.beta0, tun.sigma_dp0, tun.sigma_beta0);
    diagnostics(f);
    write_outputs(s, v);
    return MODEL_OK;
}

/* usque.usque_step after the update: one step (paper Eq. 8-12, 19-20; Crassidis & Markley 2003) from
 * the samples as the LCT delivers them: unscented.unscented_step with USQUE's models (usque.usque_measure,
 * usque_process_noise, usque_propagate, usque_outputs). */
static int advance(Usque *s, double h, const double *omega_L, const double *b_magn_L, const double *b_N) {
    UnscentedState *f = &s->f;
    const double sigma_v = s->sigma_v, sigma_u = s->sigma_u;
    int rep;
    /* a sample beyond its sensor's range (ranges.h) is rejected: a gyro sample by holding the previous
     * step's corrected rate, omega_L = R_LCT<-B omega_hat + beta; a magnetometer sample (or reference
     * field) by skipping the measurement update */
    int gated = 0;
    double g0, g1, g2;
    if (in_range(omega_L, GYRO_GATE)) {
        g0 = omega_L[0];
        g1 = omega_L[1];
        g2 = omega_L[2];
    } else {
        g0 = -f->omega_hat[0] + f->x[3];
        g1 = -f->omega_hat[1] + f->x[4];
        g2 = f->omega_hat[2] + f->x[5];
        gated = 1;
    }
    const int magn_ok = in_range(b_magn_L, MAGN_GATE) && in_range(b_N, MAGN_GATE);
    if (!magn_ok) gated = 1;
    /* 1. measurement update at t (Eq. 12), the magnetometer sample in body axes (Eq. 1) */
    f->z[0] = -b_magn_L[0];
    f->z[1] = -b_magn_L[1];
    f->z[2] = b_magn_L[2];
    if (f->have_sigma == 0.0) {
        if ((rep = ukf_draw_sigma(f, f->q_ref)) < 0) return MODEL_FAILED;
        f->repairs += rep;
    }
    for (int k = 0; k < UKF_N_SIGMA; ++k) rotate(f->qs[k], b_N, f->zs[k]);
    const double r2 = s->sigma_magn * s->sigma_magn;
    f->r_diag[0] = r2;
    f->r_diag[1] = r2;
    f->r_diag[2] = r2;
    if (!magn_ok || !ukf_measurement_update(f, 3))
        f->skipped += 1.0; /* a rejected sample or a degenerate measurement: keep the prediction */
    /* 2. fold dp into the attitude, then reset dp (Eq. 9, 24) */
    ukf_fold(f);
    /* 3. sigma points of (x, P + Qbar) about q_hat (Eq. 19) */
    const double q_att = 0.5 * h * (sigma_v * sigma_v - sigma_u * sigma_u * h * h / 6.0);
    const double q_bias = 0.5 * h * sigma_u * sigma_u;
    ukf_add_diagonal(f, q_att, q_bias);
    if ((rep = ukf_draw_sigma(f, f->q_hat)) < 0) return MODEL_FAILED;
    f->repairs += rep;
    /* 4. each sigma point propagated with its own bias, omega_B = R_LCT<-B (omega_gyro - beta_k) (Eq. 1, 11) */
    for (int k = 0; k < UKF_N_SIGMA; ++k) {
        const double *c = f->chi[k];
        const double w[3] = {-(g0 - c[3]), -(g1 - c[4]), g2 - c[5]};
        rotvec_step(w, h, f->qs[k], f->qs[k]);
    }
    ukf_to_local_errors(f);
    /* 5. predicted mean and covariance, plus Qbar again */
    ukf_predicted_moments(f);
    ukf_add_diagonal(f, q_att, q_bias);
    for (int i = 0; i < 4; ++i) f->q_ref[i] = f->qs[0][i];
    f->have_sigma = 1.0;
    ukf_output_attitude(f);
    /* outputs: the bias-corrected rate in body axes, the diagnostics */
    f->omega_hat[0] = -(g0 - f->x[3]);
    f->omega_hat[1] = -(g1 - f->x[4]);
    f->omega_hat[2] = g2 - f->x[5];
    diagnostics(f);
    return gated ? MODEL_WARNING : MODEL_OK;
}

/* usque_step: the input check, the ADCS-update detection and reset (paper Eq. 17 for the block it
 * sets), the step, the outputs. */
static int step(void *state, double *v, double h, char *msg, size_t n) {
    Usque *s = state;
    const int rc = estimator_check_inputs(v, h, msg, n);
    if (rc != MODEL_OK) return rc;
    if (update_taken(&s->base.cnt, s->base.reset, v[VR_adcs_count])) ukf_reset_attitude(&s->f, v + VR_q_adcs, s->sr2);
    const int rc_step = advance(s, h, v + VR_omega_gyro, v + VR_b_magn, v + VR_b_ref);
    if (rc_step == MODEL_FAILED) {
        snprintf(msg, n, "ValueError in step: covariance not positive definite after repair");
        return MODEL_FAILED;
    }
    write_outputs(s, v);
    const int repaired = ukf_repair_warning(&s->f, "USQUE", msg, n);
    if (rc_step == MODEL_WARNING) return gated_warning(msg, n);
    return repaired ? MODEL_WARNING : MODEL_OK;
}

const ModelInterface MODEL_INTERFACE = {sizeof(Usque), start, step};
