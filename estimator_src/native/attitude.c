/* Quaternion and frame maths (see attitude.h); each function mirrors lct_common/attitude.py. */
#include "attitude.h"

#include <math.h>

/* Crassidis & Markley 2003, Eq. 4-5: q (x) p = [q4 p_v + p4 q_v - q_v x p_v; q4 p4 - q_v . p_v]. */
void quat_mult(const double q[4], const double p[4], double out[4]) {
    const double q1 = q[0], q2 = q[1], q3 = q[2], q4 = q[3];
    const double p1 = p[0], p2 = p[1], p3 = p[2], p4 = p[3];
    out[0] = q4 * p1 + p4 * q1 - (q2 * p3 - q3 * p2);
    out[1] = q4 * p2 + p4 * q2 - (q3 * p1 - q1 * p3);
    out[2] = q4 * p3 + p4 * q3 - (q1 * p2 - q2 * p1);
    out[3] = q4 * p4 - (q1 * p1 + q2 * p2 + q3 * p3);
}

/* Paper Eq. 9: dq4 = (-a|dp|^2 + f sqrt(f^2 + (1 - a^2)|dp|^2)) / (f^2 + |dp|^2), drho = (a + dq4) dp / f. */
void dp_to_dq(const double dp[3], double a, double f, double out[4]) {
    const double d0 = dp[0], d1 = dp[1], d2 = dp[2];
    const double n2 = d0 * d0 + d1 * d1 + d2 * d2;
    const double dq4 = (-a * n2 + f * sqrt(f * f + (1.0 - a * a) * n2)) / (f * f + n2);
    const double k = (a + dq4) / f;
    out[0] = k * d0;
    out[1] = k * d1;
    out[2] = k * d2;
    out[3] = dq4;
}

/* Paper Eq. 8: dp = f drho / (a + dq4), with the dq4 >= 0 representative. */
void dq_to_dp(const double dq[4], double a, double f, double out[3]) {
    const double s = dq[3] >= 0.0 ? 1.0 : -1.0;
    const double k = f / (a + s * dq[3]);
    const double e0 = dq[0], e1 = dq[1], e2 = dq[2];
    out[0] = k * s * e0;
    out[1] = k * s * e1;
    out[2] = k * s * e2;
}

/* Paper Eq. 9, then Eq. 4-5 of Crassidis & Markley 2003. */
void dp_mult(const double dp[3], double a, double f, const double q[4], double out[4]) {
    double e[4];
    dp_to_dq(dp, a, f, e);
    quat_mult(e, q, out);
}

/* q = [sin(|phi|/2) phi/|phi|; cos(|phi|/2)] (Crassidis & Markley 2003, Eq. 29-30). */
void rotvec_quat(const double phi[3], double out[4]) {
    const double ph0 = phi[0], ph1 = phi[1], ph2 = phi[2];
    const double ang = sqrt(ph0 * ph0 + ph1 * ph1 + ph2 * ph2);
    double s;
    if (ang > 1e-12)
        s = sin(0.5 * ang) / ang;
    else
        s = 0.5 - ang * ang / 48.0;
    out[0] = s * ph0;
    out[1] = s * ph1;
    out[2] = s * ph2;
    out[3] = cos(0.5 * ang);
}

/* The inverse of rotvec_quat (Crassidis & Markley 2003, Eq. 29-30) for the dq4 >= 0 representative:
 * phi = 2 atan2(|drho|, dq4) drho / |drho|. */
void rotvec_of(const double dq[4], double out[3]) {
    double d0 = dq[0], d1 = dq[1], d2 = dq[2], d3 = dq[3];
    if (d3 < 0.0) {
        d0 = -d0;
        d1 = -d1;
        d2 = -d2;
        d3 = -d3;
    }
    const double nv = sqrt(d0 * d0 + d1 * d1 + d2 * d2);
    if (nv < 1e-15) {
        out[0] = 2.0 * d0;
        out[1] = 2.0 * d1;
        out[2] = 2.0 * d2;
        return;
    }
    const double k = 2.0 * atan2(nv, d3) / nv;
    out[0] = k * d0;
    out[1] = k * d1;
    out[2] = k * d2;
}

/* Unit quaternion in the direction of q: the normalisation after every fold (paper Eq. 9) and
 * propagation (Eq. 6-7). */
void normalize(const double q[4], double out[4]) {
    const double q1 = q[0], q2 = q[1], q3 = q[2], q4 = q[3];
    const double n = sqrt(q1 * q1 + q2 * q2 + q3 * q3 + q4 * q4);
    out[0] = q1 / n;
    out[1] = q2 / n;
    out[2] = q3 / n;
    out[3] = q4 / n;
}

/* Crassidis & Markley 2003, Eq. 29-30, as the product rotvec_quat(w dt) (x) p. */
void rotvec_step(const double w[3], double dt, const double p[4], double out[4]) {
    double phi[3], r[4], q[4];
    phi[0] = w[0] * dt;
    phi[1] = w[1] * dt;
    phi[2] = w[2] * dt;
    rotvec_quat(phi, r);
    quat_mult(r, p, q);
    normalize(q, out);
}

/* Crassidis & Markley 2003, Eq. 29-30: Omega_bar = [[cos I - [psi x], psi], [-psi^T, cos]],
 * psi = sin(|w| dt/2) w / |w|, summed entry by entry as lct_common.attitude.quat_propagate_t. */
void quat_propagate(const double q[4], const double w[3], double dt, double out[4]) {
    const double q1 = q[0], q2 = q[1], q3 = q[2], q4 = q[3];
    const double w0 = w[0], w1 = w[1], w2 = w[2];
    const double wn = sqrt(w0 * w0 + w1 * w1 + w2 * w2);
    const double half = 0.5 * wn * dt;
    const double c = cos(half);
    double s;
    if (half > 1e-8)
        s = sin(half) / wn;
    else
        s = 0.5 * dt * (1.0 - half * half / 6.0);
    const double p0 = s * w0, p1 = s * w1, p2 = s * w2;
    double n[4];
    n[0] = c * q1 + p2 * q2 - p1 * q3 + p0 * q4;
    n[1] = -p2 * q1 + c * q2 + p0 * q3 + p1 * q4;
    n[2] = p1 * q1 - p0 * q2 + c * q3 + p2 * q4;
    n[3] = -p0 * q1 - p1 * q2 - p2 * q3 + c * q4;
    normalize(n, out);
}

/* A(q) = (q4^2 - |rho|^2) I + 2 rho rho^T - 2 q4 [rho x] (paper Eq. 12, ICD), applied to v. */
void rotate(const double q[4], const double v[3], double out[3]) {
    const double q1 = q[0], q2 = q[1], q3 = q[2], q4 = q[3];
    const double v0 = v[0], v1 = v[1], v2 = v[2];
    const double a00 = q1 * q1 - q2 * q2 - q3 * q3 + q4 * q4;
    const double a01 = 2.0 * (q1 * q2 + q3 * q4);
    const double a02 = 2.0 * (q1 * q3 - q2 * q4);
    const double a10 = 2.0 * (q1 * q2 - q3 * q4);
    const double a11 = -q1 * q1 + q2 * q2 - q3 * q3 + q4 * q4;
    const double a12 = 2.0 * (q2 * q3 + q1 * q4);
    const double a20 = 2.0 * (q1 * q3 + q2 * q4);
    const double a21 = 2.0 * (q2 * q3 - q1 * q4);
    const double a22 = -q1 * q1 - q2 * q2 + q3 * q3 + q4 * q4;
    out[0] = a00 * v0 + a01 * v1 + a02 * v2;
    out[1] = a10 * v0 + a11 * v1 + a12 * v2;
    out[2] = a20 * v0 + a21 * v1 + a22 * v2;
}
