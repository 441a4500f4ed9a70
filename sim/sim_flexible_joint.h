/* sim_flexible_joint.h — flexible-joint arm driven by a DC motor through a belt (Ochoa-Ortega et
 * al. 2019, Eqs. 26–32):
 *
 *     theta1'' =  kappa2 theta2 - kappa1 theta1' + delta V
 *     theta2'' = -kappa3 theta2 - kappa4 sin(theta1 + theta2) + kappa1 theta1' - delta V
 *
 * with kappa1 = km^2 N^2 / (J1 Rm) (back-EMF damping reflected through the gear ratio N),
 * kappa2 = ks / J1, kappa3 = ks (J1 + J2) / (J1 J2), kappa4 = m g l / (2 J2),
 * delta = km N / (J1 Rm). theta1 is the base angle, theta2 the arm angle relative to the base,
 * so the link's absolute angle is h = theta1 + theta2 (Eq. 35).
 *
 * State x = [theta1 [rad], theta1' [rad/s], theta2 [rad], theta2' [rad/s]]; input V [V],
 * clamped to +-V_max when V_max > 0.
 */
#ifndef SIM_FLEXIBLE_JOINT_H
#define SIM_FLEXIBLE_JOINT_H

#define SIM_FLEXIBLE_JOINT_N 4

typedef struct {
    double l;     /* arm length [m] */
    double m;     /* arm mass [kg] */
    double J1;    /* rotating base inertia [kg·m^2] */
    double J2;    /* arm inertia [kg·m^2] */
    double ks;    /* joint spring stiffness [N·m/rad] */
    double N;     /* belt/pulley ratio (motor turns per base turn) [-] */
    double km;    /* motor torque constant [N·m/A] */
    double Rm;    /* armature resistance [ohm] */
    double g;     /* gravitational acceleration [m/s^2] */
    double V_max; /* motor voltage limit [V]; 0 = none */
} sim_flexible_joint_t;

/* Section 6.1: l = 0.5 m, m = 0.1633 kg, J1 = 0.0136 kg·m^2, J2 = 0.002405 kg·m^2,
 * ks = 4 N·m/rad, N = 16, km = 0.0724 N·m/A, Rm = 2.983 ohm; g = 9.81 m/s^2; no voltage limit. */
void sim_flexible_joint_defaults(sim_flexible_joint_t *p);

/* The lumped coefficients of Eq. 32: k[0..3] = kappa1..kappa4 [1/s, 1/s^2, 1/s^2, 1/s^2],
 * k[4] = delta [rad/(s^2 V)]. */
void sim_flexible_joint_kappa(const sim_flexible_joint_t *p, double k[5]);

/* dx = f(x, V) (Eqs. 30–31). params: a sim_flexible_joint_cache_t (see below). */
void sim_flexible_joint_derivs(const void *params, const double *x, double V, double *dx);

/* The coefficients precomputed once, so derivs costs one sin(). */
typedef struct {
    sim_flexible_joint_t p;
    double kappa1, kappa2, kappa3, kappa4, delta;
} sim_flexible_joint_cache_t;

void sim_flexible_joint_cache(sim_flexible_joint_cache_t *c, const sim_flexible_joint_t *p);

/* n RK4 sub-steps over h [s] under constant V (n >= 1); sin(theta1 + theta2) at the stages is
 * rotated from its value at the call's start (one sin/cos per call; equal to libm to rounding). */
void sim_flexible_joint_advance(const sim_flexible_joint_cache_t *c, double *x, double V, double h,
                                int n);

#endif /* SIM_FLEXIBLE_JOINT_H */
