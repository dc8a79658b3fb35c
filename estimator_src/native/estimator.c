/* The estimators' shared pieces (see estimator.h), compiled with each FMU's variables.h. */
#include "estimator.h"

#include <math.h>
#include <stdio.h>
#include <string.h>

#include "model.h"
#include "ranges.h"
#include "variables.h"

/* estimator_src.base.update_taken: the ADCS update detection of EstimatorCore.step, the 1 Hz reset of
 * every estimator (paper, "Methods for the Attitude Knowledge Augmentation"; for the filters' covariance
 * at a reset, Eq. 17 and 21). */
int update_taken(UpdateCounter *cnt, int reset, double count) {
    if (cnt->started == 0.0) {
        cnt->started = 1.0;
        cnt->last_count = count;
        return reset && count > 0;
    }
    if (count != cnt->last_count) {
        cnt->last_count = count;
        cnt->n_updates += 1.0;
        return reset;
    }
    return 0;
}

/* EstimatorCore.__init__: q0 / |q0| (paper Table 2's initial attitude; a zero q0 gives NaN there too,
 * and the outputs are refused). */
void estimator_base_start(EstimatorBase *b, const double *v) {
    const double *q0 = v + VR_q0;
    const double n = sqrt(q0[0] * q0[0] + q0[1] * q0[1] + q0[2] * q0[2] + q0[3] * q0[3]);
    b->reset = v[VR_reset] != 0.0;
    for (int i = 0; i < 4; ++i) b->q0[i] = q0[i] / n;
    b->cnt.started = b->cnt.last_count = b->cnt.n_updates = 0.0;
}

/* EstimatorCore.__init__: q_hat = q0 (the initial attitude of paper Table 2), omega_hat = 0. */
int simple_start(void *state, double *v, char *msg, size_t n) {
    SimpleEstimator *s = state;
    (void)msg;
    (void)n;
    estimator_base_start(&s->base, v);
    for (int i = 0; i < 4; ++i) s->q_hat[i] = s->base.q0[i];
    for (int i = 0; i < 3; ++i) s->omega_hat[i] = 0.0;
    estimator_write_outputs(v, s->q_hat, s->omega_hat, NULL, 0, 0);
    return MODEL_OK;
}

/* The checks of VectorSlave.do_step (lct_common/fmu_adapter.py), in its order and with its words: the
 * FMI 2.0 communication step size, the inputs, the unit norm of q_adcs (a quaternion of paper Eq. 6-9). */
int estimator_check_inputs(const double *v, double h, char *msg, size_t n) {
    if (!(h > 0.0) || !isfinite(h)) {
        snprintf(msg, n, "communication step size must be positive and finite, got %.17g", h);
        return MODEL_REFUSED;
    }
    if (h > MAX_STEP) {
        snprintf(msg, n, "communication step size %.17g s exceeds the longest this FMU takes, %g s", h, MAX_STEP);
        return MODEL_REFUSED;
    }
    for (size_t vr = 0; vr < N_VARS; ++vr) {
        const VariableInfo *var = &VARIABLES[vr];
        if (var->causality == VC_INPUT && var->type == VT_REAL && !isfinite(v[vr])) {
            snprintf(msg, n, "input %s is not finite (%g)", var->name, v[vr]);
            return MODEL_REFUSED;
        }
    }
    const double *q = v + VR_q_adcs;
    const double nq = sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]);
    if (!(fabs(nq - 1.0) <= QUAT_NORM_TOL)) {
        snprintf(msg, n, "input q_adcs is not a unit quaternion (norm %.9g)", nq);
        return MODEL_REFUSED;
    }
    return MODEL_OK;
}

/* estimator_src.base.in_range: every component of the 3-vector within [-gate, gate] (the gates are
 * 1.1 times the sensors' ranges of paper Table 1). */
int in_range(const double *x, double gate) { return fabs(x[0]) <= gate && fabs(x[1]) <= gate && fabs(x[2]) <= gate; }

/* The warning of a step that rejected a sample (EstimatorSlave.step_warning, lct_common.estimator_fmu.gated_warning), after any other warning in msg:
 * the step is made, fmi2OK with a warning-level log message (FMI 2.0). */
int gated_warning(char *msg, size_t n) {
    const size_t k = strlen(msg);
    snprintf(msg + k, n - k, "%s%s", k ? "; " : "", GATED_MESSAGE);
    return MODEL_WARNING;
}

/* EstimatorSlave._write_outputs. */
void estimator_write_outputs(double *v, const double q_hat[4], const double omega_hat[3], const double *diag,
                             size_t vr_diag, size_t ndiag) {
    for (int i = 0; i < 4; ++i) v[VR_q_hat + i] = q_hat[i];
    for (int i = 0; i < 3; ++i) v[VR_omega_hat + i] = omega_hat[i];
    for (size_t i = 0; i < ndiag; ++i) v[vr_diag + i] = diag[i];
}
