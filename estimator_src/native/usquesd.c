/*
 * USQUESD: the unscented quaternion estimator with the satellite's dynamics (paper Eq. 13-15, 21-23),
 * on the unscented engine of USQUE (Crassidis & Markley 2003). Twin of estimator_src/usquesd.py.
 *
 * State x = [dp; omega]: dp the local attitude error about q_ref (Eq. 8-9), omega the body rate
 * (rad/s, B). Rate model Eq. 14 (Euler's equations, diagonal inertia, the plant's total torque M held
 * over the step), one RK4 step per sigma point; each sigma point's attitude propagated with its own
 * rate held over h: the RK4 midpoint omega + h/2 omega_dot (hold_rate = false) or omega at t
 * (hold_rate = true). Measurements Eq. 15: [R omega_gyro; R b_magn] = [omega; A(q) b_ref] + v,
 * R = blkdiag(sigma_gyro^2 I, sigma_magn^2 I) (Eq. 23), updated whitened by diag(1/sigma_gyro,
 * 1/sigma_magn). Process noise Eq. 22 split as Qbar = Q/2 before and after the propagation (the rate
 * part all after with a held rate). The measurement update draws its sigma points afresh from the
 * predicted (x, P). Reset at an ADCS update as USQUE's; with reset_rate also omega := omega_adcs and
 * its block := sigma_reset_omega^2 I.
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

#define N_DIAG 3 /* sigma_att, sigma_omega, dp_norm */

typedef struct {
    EstimatorBase base;
    UnscentedState f;
    double sigma_q_dp, sigma_q_omega, sigma_gyro, sigma_magn, sr2, sro2;
    int reset_rate, hold_rate;
    double inertia[3]; /* principal moments, kg m^2 */
} Usquesd;

/* Eq. 14 solved for the rate derivative (diagonal inertia). */
static void euler_rate_dot(const double w[3], const double in[3], const double m[3], double out[3]) {
    const double w0 = w[0], w1 = w[1], w2 = w[2], ix = in[0], iy = in[1], iz = in[2];
    out[0] = (m[0] - (iz - iy) * w2 * w1) / ix;
    out[1] = (m[1] - (ix - iz) * w0 * w2) / iy;
    out[2] = (m[2] - (iy - ix) * w1 * w0) / iz;
}

/* One RK4 step of Eq. 14 from w over h (torque held): the midpoint estimate w + h/2 w_dot(w) and the
 * end rate (usquesd.rk4_rate_t). */
static void rk4_rate(const double w[3], const double in[3], const double m[3], double h, double mid[3],
                     double end[3]) {
    double a[3], b[3], c[3], d[3], t[3], u[3];
    euler_rate_dot(w, in, m, a);
    for (int i = 0; i < 3; ++i) t[i] = w[i] + 0.5 * h * a[i];
    euler_rate_dot(t, in, m, b);
    for (int i = 0; i < 3; ++i) u[i] = w[i] + 0.5 * h * b[i];
    euler_rate_dot(u, in, m, c);
    for (int i = 0; i < 3; ++i) u[i] = w[i] + h * c[i];
    euler_rate_dot(u, in, m, d);
    const double k = h / 6.0;
    for (int i = 0; i < 3; ++i) {
        mid[i] = t[i];
        end[i] = w[i] + k * (a[i] + 2.0 * b[i] + 2.0 * c[i] + d[i]);
    }
}

/* usquesd_diagnostics: sigma_att, sigma_omega, dp_norm (paper Eq. 24). */
static void diagnostics(UnscentedState *f) {
    f->diag[0] = ukf_sigma_block(f, 0);
    f->diag[1] = ukf_sigma_block(f, 1);
    f->diag[2] = f->dp_norm;
}

/* q_hat, omega_hat (the predicted rate of Eq. 14) and the diagnostics into the FMU's values. */
static void write_outputs(const Usquesd *s, double *v) {
    estimator_write_outputs(v, s->f.q_hat, s->f.omega_hat, s->f.diag, VR_sigma_att, N_DIAG);
}

/* Usquesd.__init__: the preset with the overrides, the inertia checked, x0 = [0; omega0],
 * P0 = blkdiag(sigma_dp0^2 I, sigma_omega0^2 I) (Eq. 21). */
static int start(void *state, double *v, char *msg, size_t n) {
    Usquesd *s = state;
    UnscentedState *f = &s->f;
    int t, r;
    estimator_base_start(&s->base, v);
    if (!preset_index(v[VR_tuning], v[VR_regime], &t, &r, msg, n)) return MODEL_FAILED;
    UsquesdTuning tun = USQUESD_PRESETS[t][r];
    USQUESD_TUNING_FIELDS(tun, v, APPLY_OVERRIDE)
    const double *in = v + VR_inertia;
    if (!(in[0] > 0.0 && in[1] > 0.0 && in[2] > 0.0)) {
        snprintf(msg, n, "initialisation failed: inertia must be three positive principal moments, got [%g %g %g]",
                 in[0], in[1], in[2]);
        return MODEL_FAILED;
    }
    s->sigma_q_dp = tun.sigma_Q_dp;
    s->sigma_q_omega = tun.sigma_Q_omega;
    s->sigma_gyro = tun.sigma_gyro;
    s->sigma_magn = tun.sigma_magn;
    s->sr2 = pow(tun.sigma_reset_att, 2.0);
    s->sro2 = pow(tun.sigma_reset_omega, 2.0);
    for (int i = 0; i < 3; ++i) s->inertia[i] = in[i];
    s->reset_rate = v[VR_reset_rate] != 0.0;
    s->hold_rate = v[VR_hold_rate] != 0.0;
    ukf_start(f, s->base.q0, tun.omega0, tun.sigma_dp0, tun.sigma_omega0);
    for (int i = 0; i < 3; ++i) f->omega_hat[i] = f->x[3 + i];
    diagnostics(f);
    write_outputs(s, v);
    return MODEL_OK;
}

/* usquesd_on_update: the attitude reset, and with reset_rate the rate's (the blocks of paper Eq. 21). */
static void on_update(Usquesd *s, const double *q_adcs, const double *omega_adcs) {
    UnscentedState *f = &s->f;
    ukf_reset_attitude(f, q_adcs, s->sr2);
    if (s->reset_rate)
        for (int i = 0; i < 3; ++i) {
            f->x[3 + i] = omega_adcs[i];
            for (int j = 0; j < 3; ++j) f->p[3 + i][3 + j] = i == j ? s->sro2 : 0.0;
        }
}

/* usquesd.usquesd_step after the update: one step from the samples as the LCT delivers them (R_B<-LCT =
 * diag(-1, -1, 1), Eq. 1): unscented.unscented_step with USQUESD's models (usquesd.usquesd_measure,
 * usquesd_process_noise, usquesd_propagate, usquesd_outputs). */
static int advance(Usquesd *s, double h, const double *omega_gyro_L, const double *b_magn_L, const double *b_N,
                   const double *torque_B) {
    UnscentedState *f = &s->f;
    const double sigma_q_dp = s->sigma_q_dp, sigma_q_omega = s->sigma_q_omega;
    int rep;
    /* 1. measurement update at t (Eq. 15), whitened, from sigma points drawn afresh */
    if ((rep = ukf_draw_sigma(f, f->q_ref)) < 0) return MODEL_FAILED;
    f->repairs += rep;
    const double ig = 1.0 / s->sigma_gyro, im = 1.0 / s->sigma_magn;
    for (int k = 0; k < UKF_N_SIGMA; ++k) {
        double y[3];
        rotate(f->qs[k], b_N, y);
        for (int j = 0; j < 3; ++j) f->zs[k][j] = f->chi[k][3 + j] * ig;
        f->zs[k][3] = y[0] * im;
        f->zs[k][4] = y[1] * im;
        f->zs[k][5] = y[2] * im;
    }
    f->z[0] = -omega_gyro_L[0] * ig;
    f->z[1] = -omega_gyro_L[1] * ig;
    f->z[2] = omega_gyro_L[2] * ig;
    f->z[3] = -b_magn_L[0] * im;
    f->z[4] = -b_magn_L[1] * im;
    f->z[5] = b_magn_L[2] * im;
    for (int j = 0; j < 6; ++j) f->r_diag[j] = 1.0;
    /* a sample beyond its sensor's range (ranges.h) is rejected: its three rows leave the measurement,
     * which then has the other sensor's rows only (or is skipped) */
    const int gyro_ok = in_range(omega_gyro_L, GYRO_GATE);
    const int magn_ok = in_range(b_magn_L, MAGN_GATE) && in_range(b_N, MAGN_GATE);
    int gated = !(gyro_ok && magn_ok), updated = 0;
    if (gyro_ok && magn_ok) {
        updated = ukf_measurement_update(f, 6);
    } else if (gyro_ok || magn_ok) {
        if (!gyro_ok) { /* the magnetometer rows into the first three columns */
            for (int k = 0; k < UKF_N_SIGMA; ++k)
                for (int j = 0; j < 3; ++j) f->zs[k][j] = f->zs[k][3 + j];
            for (int j = 0; j < 3; ++j) f->z[j] = f->z[3 + j];
        }
        updated = ukf_measurement_update(f, 3);
    }
    if (!updated) f->skipped += 1.0;
    /* 2. fold and reset dp */
    ukf_fold(f);
    /* 3. sigma points of P + Qbar, Qbar = Q / 2 (Eq. 22); a held rate takes its noise after the step */
    const double q_dp = 0.5 * sigma_q_dp * sigma_q_dp;
    const double q_om_post = s->hold_rate ? sigma_q_omega * sigma_q_omega : 0.5 * sigma_q_omega * sigma_q_omega;
    const double q_om_pre = sigma_q_omega * sigma_q_omega - q_om_post;
    ukf_add_diagonal(f, q_dp, q_om_pre);
    if ((rep = ukf_draw_sigma(f, f->q_hat)) < 0) return MODEL_FAILED;
    f->repairs += rep;
    /* 4. rate (Eq. 14) and attitude of every sigma point with its own rate; a torque no actuator of the
     * satellite can give (beyond TORQUE_GATE) is rejected: the step is torque-free */
    static const double zero[3] = {0.0, 0.0, 0.0};
    if (!in_range(torque_B, TORQUE_GATE)) {
        torque_B = zero;
        gated = 1;
    }
    for (int k = 0; k < UKF_N_SIGMA; ++k) {
        double *c = f->chi[k];
        const double w[3] = {c[3], c[4], c[5]};
        double mid[3], end[3];
        rk4_rate(w, s->inertia, torque_B, h, mid, end);
        rotvec_step(s->hold_rate ? w : mid, h, f->qs[k], f->qs[k]);
        c[3] = end[0];
        c[4] = end[1];
        c[5] = end[2];
    }
    ukf_to_local_errors(f);
    /* 5. predicted moments plus Qbar */
    ukf_predicted_moments(f);
    ukf_add_diagonal(f, q_dp, q_om_post);
    for (int i = 0; i < 4; ++i) f->q_ref[i] = f->qs[0][i];
    f->have_sigma = 1.0;
    ukf_output_attitude(f);
    for (int i = 0; i < 3; ++i) f->omega_hat[i] = f->x[3 + i];
    diagnostics(f);
    return gated ? MODEL_WARNING : MODEL_OK;
}

/* usquesd_step: the input check, the ADCS-update detection and reset (paper Eq. 21 for the blocks it
 * sets), the step (Eq. 13-15, 22-23), the outputs. */
static int step(void *state, double *v, double h, char *msg, size_t n) {
    Usquesd *s = state;
    const int rc = estimator_check_inputs(v, h, msg, n);
    if (rc != MODEL_OK) return rc;
    if (update_taken(&s->base.cnt, s->base.reset, v[VR_adcs_count])) on_update(s, v + VR_q_adcs, v + VR_omega_adcs);
    const int rc_step = advance(s, h, v + VR_omega_gyro, v + VR_b_magn, v + VR_b_ref, v + VR_torque);
    if (rc_step == MODEL_FAILED) {
        snprintf(msg, n, "ValueError in step: covariance not positive definite after repair");
        return MODEL_FAILED;
    }
    write_outputs(s, v);
    const int repaired = ukf_repair_warning(&s->f, "USQUESD", msg, n);
    if (rc_step == MODEL_WARNING) return gated_warning(msg, n);
    return repaired ? MODEL_WARNING : MODEL_OK;
}

const ModelInterface MODEL_INTERFACE = {sizeof(Usquesd), start, step};
