/*
 * Quaternion kinematics propagated with the LCT gyro (paper Eq. 6-7): between ADCS updates the gyro
 * sample of t, rotated to body axes with R_B<-LCT = diag(-1, -1, 1) (paper Eq. 1), is held over
 * [t, t + h] and q(t + h) = Omega_bar(omega_B) q(t) (Crassidis & Markley 2003, Eq. 29-30). At each
 * ADCS update q_hat := q_adcs. omega_hat is the gyro rate in body axes; a gyro sample beyond GYRO_GATE
 * (ranges.h) is rejected and the previous step's rate held. Twin of
 * estimator_src/propagation.py.
 */
#include "attitude.h"
#include "estimator.h"
#include "model.h"
#include "ranges.h"
#include "variables.h"

typedef SimpleEstimator Propagation;

/* propagation_step: the update, then omega_B = R_B<-LCT omega_gyro (Eq. 1) and the exact step of
 * Eq. 6-7 for the held rate (Crassidis & Markley 2003, Eq. 29-30). */
static int step(void *state, double *v, double h, char *msg, size_t n) {
    Propagation *s = state;
    const int rc = estimator_check_inputs(v, h, msg, n);
    if (rc != MODEL_OK) return rc;
    if (update_taken(&s->base.cnt, s->base.reset, v[VR_adcs_count]))
        for (int i = 0; i < 4; ++i) s->q_hat[i] = v[VR_q_adcs + i];
    const double *g = v + VR_omega_gyro;
    const int gyro_ok = in_range(g, GYRO_GATE);
    if (gyro_ok) {
        s->omega_hat[0] = -g[0];
        s->omega_hat[1] = -g[1];
        s->omega_hat[2] = g[2];
    } /* else a sample beyond the gyro's range is rejected: the previous step's rate is held */
    quat_propagate(s->q_hat, s->omega_hat, h, s->q_hat);
    estimator_write_outputs(v, s->q_hat, s->omega_hat, NULL, 0, 0);
    return gyro_ok ? MODEL_OK : gated_warning(msg, n);
}

const ModelInterface MODEL_INTERFACE = {sizeof(Propagation), simple_start, step};
