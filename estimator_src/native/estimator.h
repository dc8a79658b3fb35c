/*
 * What every native estimator shares (the C twin of estimator_src/base.py and of the input checks
 * of lct_common/fmu_adapter.py): the ADCS-update detection, the reset flag and initial attitude,
 * the per-step input check, and the step skeleton (check, take an update, advance, write outputs).
 *
 * Step semantics: a step from t to t + h gets the samples taken at t; the estimator first takes an
 * ADCS update (a change of adcs_count) and corrects with the samples of t, then propagates to t + h.
 */
#ifndef LCT_ESTIMATOR_H
#define LCT_ESTIMATOR_H

#include <stddef.h>

#define QUAT_NORM_TOL 1e-6 /* largest accepted | |q_adcs| - 1 | */

/* The ADCS-update bookkeeping: started flag, last adcs_count, number of updates (as doubles, as in
 * the Python cores' state buffers). */
typedef struct {
    double started, last_count, n_updates;
} UpdateCounter;

/* The state every estimator starts with: reset flag, initial attitude q0 (normalised), counter. */
typedef struct {
    int reset;
    double q0[4];
    UpdateCounter cnt;
} EstimatorBase;

/* The state of the simple cores (estimator_src.base.SimpleState): the base and the estimate. */
typedef struct {
    EstimatorBase base;
    double q_hat[4], omega_hat[3];
} SimpleEstimator;

/* True when the core must take the ADCS update now: the first step with count > 0, or a changed
 * count, and reset (estimator_src.base.update_taken). */
int update_taken(UpdateCounter *cnt, int reset, double count);

/* reset and q0 from the parameters (q0 normalised as EstimatorCore does). */
void estimator_base_start(EstimatorBase *b, const double *v);

/* EstimatorCore.__init__ of a simple core (a SimpleEstimator in `state`): the base from the parameters,
 * q_hat = q0, omega_hat = 0, and the outputs written; MODEL_OK (the start of MODEL_INTERFACE). */
int simple_start(void *state, double *v, char *msg, size_t n);

/* The per-step input check, in one place: the step size positive and finite, every Real input
 * at most MAX_STEP (ranges.h), every Real input finite, q_adcs of unit norm within QUAT_NORM_TOL. 0 if all is well, else MODEL_REFUSED with the
 * reason (naming the variable) in msg. */
int estimator_check_inputs(const double *v, double h, char *msg, size_t n);

/* True when every component of the 3-vector x lies in [-gate, gate] (the sensor gates of ranges.h: a
 * sample beyond them cannot come from the sensor and is rejected inside the step). */
int in_range(const double *x, double gate);

/* MODEL_WARNING with the rejected-sample warning appended to msg (which may hold another warning). */
int gated_warning(char *msg, size_t n);

/* q_hat, omega_hat and ndiag diagnostics (declared consecutively from VR_diag) into v. */
void estimator_write_outputs(double *v, const double q_hat[4], const double omega_hat[3], const double *diag,
                             size_t vr_diag, size_t ndiag);

#endif
