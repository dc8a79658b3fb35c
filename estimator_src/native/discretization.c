/*
 * Discretization (paper, "Discretization and Linear Extrapolation of the Attitude"): q_hat is q_adcs
 * taken at each ADCS update and held for the whole interval, omega_hat is omega_adcs held likewise
 * (the baseline of paper Eq. 27). With reset = false it holds q0. Twin of estimator_src/discretization.py.
 */
#include "estimator.h"
#include "model.h"
#include "variables.h"

typedef SimpleEstimator Discretization;

/* The zero-order hold of the ADCS telemetry at an update (discretization_step), the reference of
 * paper Eq. 27. */
static int step(void *state, double *v, double h, char *msg, size_t n) {
    Discretization *s = state;
    const int rc = estimator_check_inputs(v, h, msg, n);
    if (rc != MODEL_OK) return rc;
    if (update_taken(&s->base.cnt, s->base.reset, v[VR_adcs_count])) {
        for (int i = 0; i < 4; ++i) s->q_hat[i] = v[VR_q_adcs + i];
        for (int i = 0; i < 3; ++i) s->omega_hat[i] = v[VR_omega_adcs + i];
    }
    estimator_write_outputs(v, s->q_hat, s->omega_hat, NULL, 0, 0);
    return MODEL_OK;
}

const ModelInterface MODEL_INTERFACE = {sizeof(Discretization), simple_start, step};
