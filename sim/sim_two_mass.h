/* sim_two_mass.h — two blocks and a spring with Coulomb friction on the driven block
 * (Szaksz & Stepan 2021, Eqs. 1–2):
 *
 *     m1 x1'' + k (x1 - x2) = F - F_C,      m2 x2'' + k (x2 - x1) = 0,
 *     F_C = C sgn(x1')  if x1' != 0,        F_C in [-C, C]  if x1' = 0.
 *
 * Stick and slip are integrated as a switching (hybrid) system, not with sign() chatter: the
 * block is in one of three modes, slip+ (F_C = +C), slip- (F_C = -C) or stick (x1' = 0,
 * F_C = F - k (x1 - x2)). A slip mode ends when x1' reaches zero (the crossing time is located
 * inside the step by regula falsi on the RK4 solution); the block then sticks if the net force
 * |F - k (x1 - x2)| <= C, else it slips the other way. Stick ends when the net force reaches
 * +-C, located the same way. Between events the motion is smooth and RK4 is used.
 *
 * State x = [x1 [m], x1' [m/s], x2 [m], x2' [m/s]]; input F [N], clamped to +-Q when Q > 0.
 */
#ifndef SIM_TWO_MASS_H
#define SIM_TWO_MASS_H

#define SIM_TWO_MASS_N 4

#define SIM_MODE_SLIP_NEG (-1)
#define SIM_MODE_STICK 0
#define SIM_MODE_SLIP_POS 1

typedef struct {
    double m1; /* driven (collocated) block mass [kg] */
    double m2; /* end-effector block mass [kg] */
    double k;  /* connecting spring stiffness [N/m] */
    double C;  /* Coulomb friction force on m1 [N]; 0 = frictionless */
    double Q;  /* actuator force limit [N]; 0 = none */
} sim_two_mass_t;

/* Paper values: m1 = m2 = 1 kg, k = 10 kN/m (Fig. 6b); C = 0 and Q = 0 (the paper gives no
 * numbers: friction is neglected in its analysis, and the saturation lives in the controller). */
void sim_two_mass_defaults(sim_two_mass_t *p);

/* Derivatives in slip (x1' free) with F_C = C * sgn(x1'), for reference and tests. */
void sim_two_mass_derivs(const void *params, const double *x, double F, double *dx);

/* The mode consistent with state x and force F: slip in the direction of x1' if it is nonzero,
 * else stick if |F - k (x1 - x2)| <= C, else slip in the direction of the net force. */
int sim_two_mass_mode(const sim_two_mass_t *p, const double *x, double F);

/* Advance x by h [s] under constant force F, handling stick/slip events; *mode is updated. */
void sim_two_mass_step(const sim_two_mass_t *p, double *x, int *mode, double F, double h);

/* n equal sub-steps of sim_two_mass_step over h [s] (n >= 1). */
void sim_two_mass_advance(const sim_two_mass_t *p, double *x, int *mode, double F, double h,
                          int n);

/* Mechanical energy 0.5 m1 x1'^2 + 0.5 m2 x2'^2 + 0.5 k (x1 - x2)^2 [J]. */
double sim_two_mass_energy(const sim_two_mass_t *p, const double *x);

#endif /* SIM_TWO_MASS_H */
