/*
 * Quaternion and frame maths of the native estimators: the C twin of lct_common/attitude.py, with
 * the same operations in the same order (so the same bits). Conventions: quaternions scalar-last
 * q = [rho; q4], unit norm; A(q) maps inertial to body coordinates; Shuster's product order,
 * A(q (x) p) = A(q) A(p) (Crassidis & Markley 2003, Eq. 4-5). Every function reads all of its
 * inputs before writing `out`, so `out` may alias an input.
 */
#ifndef LCT_ATTITUDE_H
#define LCT_ATTITUDE_H

/* q (x) p, Shuster's order (Crassidis & Markley 2003, Eq. 4-5). */
void quat_mult(const double q[4], const double p[4], double out[4]);
/* Generalised Rodrigues parameters to error quaternion (paper Eq. 9). */
void dp_to_dq(const double dp[3], double a, double f, double out[4]);
/* Error quaternion to generalised Rodrigues parameters, dq4 >= 0 representative (paper Eq. 8). */
void dq_to_dp(const double dq[4], double a, double f, double out[3]);
/* dp_to_dq(dp) (x) q: the attitude of a local error dp about q (paper Eq. 9, Eq. 4-5). */
void dp_mult(const double dp[3], double a, double f, const double q[4], double out[4]);
/* Quaternion of the rotation vector phi (Crassidis & Markley 2003, Eq. 29-30 for phi = w dt). */
void rotvec_quat(const double phi[3], double out[4]);
/* Rotation vector phi of dq with rotvec_quat(phi) = +-dq (the shorter rotation). */
void rotvec_of(const double dq[4], double out[3]);
/* q / |q| with no check (quaternions known to be near unit). */
void normalize(const double q[4], double out[4]);
/* rotvec_quat(w dt) (x) p, normalised: the exact step of q_dot = 1/2 Xi(q) w (paper Eq. 6-7) for a
 * rate held over dt (Crassidis & Markley 2003, Eq. 29-30). */
void rotvec_step(const double w[3], double dt, const double p[4], double out[4]);
/* Omega_bar(w) q, renormalised: the same exact step written with the 4x4 matrix entries
 * (Crassidis & Markley 2003, Eq. 29-30). */
void quat_propagate(const double q[4], const double w[3], double dt, double out[4]);
/* A(q) v (inertial to body), through the entries of the attitude matrix (paper Eq. 12). */
void rotate(const double q[4], const double v[3], double out[3]);

#endif
