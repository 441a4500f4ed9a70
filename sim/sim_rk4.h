/* sim_rk4.h — fixed-step integrators shared by the plants.
 *
 * sim_rk4_step: the classical 4-stage Runge–Kutta method on dx/dt = f(x, u) with the input u held
 * constant over the step (the actuator is a zero-order hold, so within a control sub-interval the
 * plant is autonomous). Local error O(h^5), global O(h^4).
 *
 * sim_phi123: the exponential-integrator functions phi_k(x) = sum_j x^j / (j + k)!, k = 1..3,
 * evaluated without cancellation for small |x| (used by the LuGre plant's ETDRK4 step).
 */
#ifndef SIM_RK4_H
#define SIM_RK4_H

#define SIM_MAX_STATES 16 /* largest plant state: linear plant with 8 coordinates */

/* dx = f(x, u); params is the plant's parameter struct. */
typedef void (*sim_derivs_fn)(const void *params, const double *x, double u, double *dx);

/* One RK4 step of size h [s] on the n-dimensional state x (n <= SIM_MAX_STATES), in place. */
void sim_rk4_step(sim_derivs_fn f, const void *params, int n, double *x, double u, double h);

/* Same, writing the result to out (x is left unchanged; out may not alias x). */
void sim_rk4_trial(sim_derivs_fn f, const void *params, int n, const double *x, double u, double h,
                   double *out);

/* phi_1(x), phi_2(x), phi_3(x) with relative error below 1e-14 for every finite x <= 0. */
void sim_phi123(double x, double *phi1, double *phi2, double *phi3);

#endif /* SIM_RK4_H */
