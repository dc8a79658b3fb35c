/*
 * Linear extrapolation of the ADCS attitude (paper, "Discretization and Linear Extrapolation of the
 * Attitude"), from the two most recent ADCS updates q_{k-1} (at t_{k-1}) and q_k (at t_k), evaluated
 * at every LCT step and restarted from q_k at each update, with s = (t - t_k) / (t_k - t_{k-1}):
 *   method 0 (linear, the paper's): q_hat = normalise(q_k + s (q_k - q_{k-1})), q_{k-1} first put in
 *            the hemisphere of q_k;
 *   method 1 (geodesic): q_hat = quat_from_rotvec(s phi) (x) q_k, phi the rotation vector of
 *            q_k (x) q_{k-1}^-1.
 * Held until two updates have arrived; omega_hat = phi / (t_k - t_{k-1}) (omega_adcs before). With
 * reset = false the estimate stays at q0. Twin of estimator_src/extrapolation.py.
 */
#include <math.h>
#include <stdio.h>

#include "attitude.h"
#include "estimator.h"
#include "model.h"
#include "variables.h"

enum { LINEAR = 0, GEODESIC = 1 };

typedef struct {
    SimpleEstimator e; /* first: base, q_hat, omega_hat */
    double q_k[4], q_km1[4];
    double have_km1, interval, elapsed; /* flag; t_k - t_{k-1}, s; t - t_k, s */
    double phi[3];                      /* rotation vector from q_{k-1} to q_k, rad */
    double n_used;                      /* number of updates used */
    int method;
} Extrapolation;

/* Extrapolation.__init__ (the method checked as there): q_hat = q0 (paper Table 2). */
static int start(void *state, double *v, char *msg, size_t n) {
    Extrapolation *s = state;
    simple_start(&s->e, v, msg, n);
    const int method = (int)v[VR_method];
    if (method != LINEAR && method != GEODESIC) {
        snprintf(msg, n, "initialisation failed: method must be 0 (linear) or 1 (geodesic), got %d", method);
        return MODEL_FAILED;
    }
    s->method = method;
    for (int i = 0; i < 4; ++i) s->q_k[i] = s->e.q_hat[i];
    for (int i = 0; i < 4; ++i) s->q_km1[i] = 0.0;
    s->have_km1 = s->interval = s->elapsed = s->n_used = 0.0;
    for (int i = 0; i < 3; ++i) s->phi[i] = 0.0;
    return MODEL_OK;
}

/* extrapolation_on_update: q_{k-1} in the hemisphere of the new update, the interval, phi of
 * dq = q_k (x) q_{k-1}^-1 (Crassidis & Markley 2003, Eq. 4-5), then restart from q_k. */
static void on_update(Extrapolation *s, const double *q_adcs, const double *omega_adcs) {
    if (s->n_used > 0.0) {
        double dot = 0.0;
        for (int i = 0; i < 4; ++i) dot += s->q_k[i] * q_adcs[i];
        const double sign = dot < 0.0 ? -1.0 : 1.0;
        for (int i = 0; i < 4; ++i) s->q_km1[i] = sign * s->q_k[i];
        s->have_km1 = 1.0;
        s->interval = s->elapsed;
        const double inv[4] = {-s->q_km1[0], -s->q_km1[1], -s->q_km1[2], s->q_km1[3]};
        double e[4];
        quat_mult(q_adcs, inv, e);
        rotvec_of(e, s->phi);
    }
    s->n_used += 1.0;
    for (int i = 0; i < 4; ++i) {
        s->q_k[i] = q_adcs[i];
        s->e.q_hat[i] = q_adcs[i];
    }
    s->elapsed = 0.0;
    const double interval = s->interval;
    for (int i = 0; i < 3; ++i)
        s->e.omega_hat[i] = (s->have_km1 != 0.0 && interval > 0.0) ? s->phi[i] / interval : omega_adcs[i];
}

/* extrapolation.extrapolation_step after the update: q_hat at t + h by the method (the paper's linear extrapolation, or the
 * geodesic one with Crassidis & Markley 2003, Eq. 29-30); held until two updates. */
static int advance(Extrapolation *s, double h, char *msg, size_t n) {
    s->elapsed += h;
    const double interval = s->interval;
    if (s->have_km1 == 0.0 || !(interval > 0.0)) return MODEL_OK;
    const double sc = s->elapsed / interval;
    if (s->method == LINEAR) {
        double q[4];
        for (int i = 0; i < 4; ++i) q[i] = s->q_k[i] + sc * (s->q_k[i] - s->q_km1[i]);
        const double nq = sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]);
        if (!(nq > 0.0) || !isfinite(nq)) {
            snprintf(msg, n, "ValueError in step: quaternion with zero or non-finite norm");
            return MODEL_FAILED;
        }
        for (int i = 0; i < 4; ++i) s->e.q_hat[i] = q[i] / nq;
    } else {
        const double phi[3] = {sc * s->phi[0], sc * s->phi[1], sc * s->phi[2]};
        double r[4];
        rotvec_quat(phi, r);
        quat_mult(r, s->q_k, s->e.q_hat);
    }
    return MODEL_OK;
}

/* extrapolation_step: the input check, an ADCS update, the extrapolation to t + h (the paper's
 * "Discretization and Linear Extrapolation of the Attitude"; the geodesic method with Crassidis &
 * Markley 2003, Eq. 29-30). */
static int step(void *state, double *v, double h, char *msg, size_t n) {
    Extrapolation *s = state;
    int rc = estimator_check_inputs(v, h, msg, n);
    if (rc != MODEL_OK) return rc;
    if (update_taken(&s->e.base.cnt, s->e.base.reset, v[VR_adcs_count])) on_update(s, v + VR_q_adcs, v + VR_omega_adcs);
    rc = advance(s, h, msg, n);
    if (rc != MODEL_OK) return rc;
    estimator_write_outputs(v, s->e.q_hat, s->e.omega_hat, NULL, 0, 0);
    return MODEL_OK;
}

const ModelInterface MODEL_INTERFACE = {sizeof(Extrapolation), start, step};
