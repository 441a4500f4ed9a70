/* sim_two_link_arm.h — underactuated two-link arm with a passive torsional spring at the
 * second joint (Araujo et al. 2021, Eq. 13, Table 1), absolute link angles theta1, theta2:
 *
 *   M(q) q'' + c(q, q') + C q' + G(q) + K_s q = [1 0]^T T_m
 *   M = [[J_m + J_d + J_1 + m2eq l1^2,  b cos(theta1 - theta2)], [b cos(theta1 - theta2), J_2]]
 *   c = [b sin(theta1 - theta2) theta2'^2,  -b sin(theta1 - theta2) theta1'^2],  b = m2 l1 l2 / 2
 *   G = [(m1/2 + m2eq) g l1 sin theta1,  m2 g l2 sin(theta2) / 2],  K_s = ks [[1, -1], [-1, 1]]
 *
 * with m2eq = m2 + m_enc + m_b. State x = [theta1, theta2 [rad], theta1', theta2' [rad/s]];
 * input T_m [N·m], clamped to +-Tm_max (the motor limit, 0.4 N·m) when Tm_max > 0.
 */
#ifndef SIM_TWO_LINK_ARM_H
#define SIM_TWO_LINK_ARM_H

#define SIM_TWO_LINK_ARM_N 4

typedef struct {
    double ks;     /* passive joint torsional stiffness [N·m/rad] */
    double Jm;     /* motor rotor inertia [kg·m^2] */
    double Jd;     /* coupling inertia [kg·m^2] */
    double m1;     /* link 1 mass [kg] */
    double m2;     /* link 2 mass [kg] */
    double l1;     /* link 1 length [m] */
    double l2;     /* link 2 length [m] */
    double J1;     /* link 1 inertia about joint A [kg·m^2] */
    double J2;     /* link 2 inertia about joint B [kg·m^2] */
    double m_enc;  /* second encoder mass, carried at joint B [kg] */
    double m_b;    /* encoder mounting bracket mass [kg] */
    double g;      /* gravitational acceleration [m/s^2] */
    double c11;    /* viscous damping matrix entries [N·m·s/rad] */
    double c12;
    double c21;
    double c22;
    double Tm_max; /* motor torque limit [N·m]; 0 = none */
} sim_two_link_arm_t;

/* Table 1 values, and the 0.4 N·m motor torque limit of Section 4.3.2. */
void sim_two_link_arm_defaults(sim_two_link_arm_t *p);

/* dx = f(x, T_m): solves the 2x2 mass matrix in closed form. params: sim_two_link_arm_t. */
void sim_two_link_arm_derivs(const void *params, const double *x, double Tm, double *dx);

/* n RK4 sub-steps over h [s] under constant T_m (n >= 1). Within a sub-step the stage angles
 * sines and cosines are rotated from those at the sub-step start by short Taylor series of the
 * angle increment, and carried from sub-step to sub-step the same way; libm is called twice per
 * call (not 16 times per sub-step). The result equals the libm evaluation to rounding (a few ulp
 * per sub-step, reset at every call). */
void sim_two_link_arm_advance(const sim_two_link_arm_t *p, double *x, double Tm, double h, int n);

/* Kinetic plus potential energy (gravity taken zero at theta = 0) [J]. */
double sim_two_link_arm_energy(const sim_two_link_arm_t *p, const double *x);

/* The linearisation about theta = 0 (Eq. 14): row-major 2x2 M, C, K. */
void sim_two_link_arm_linear(const sim_two_link_arm_t *p, double M[4], double C[4], double K[4]);

#endif /* SIM_TWO_LINK_ARM_H */
