/* sim_linear.h — any linear vibrating system M q'' + C q' + K q = B u (Araujo et al. 2021, Eq. 1)
 * with user matrices in SI units and a single input.
 *
 * State x = [q (n), q' (n)]; input u [N or N·m], clamped to +-u_max when u_max > 0.
 * sim_linear_prepare() factors M once (Gaussian elimination with partial pivoting) and stores
 * M^-1 C, M^-1 K and M^-1 B, so derivs is two n x n matrix-vector products.
 */
#ifndef SIM_LINEAR_H
#define SIM_LINEAR_H

#include "tau/tau_err.h"

#define SIM_LINEAR_MAX_N 8

typedef struct {
    int n;                                  /* number of coordinates, 1..SIM_LINEAR_MAX_N */
    double M[SIM_LINEAR_MAX_N * SIM_LINEAR_MAX_N]; /* mass matrix, row-major packed n x n [kg] */
    double C[SIM_LINEAR_MAX_N * SIM_LINEAR_MAX_N]; /* damping matrix [N·s/m or N·m·s/rad] */
    double K[SIM_LINEAR_MAX_N * SIM_LINEAR_MAX_N]; /* stiffness matrix [N/m or N·m/rad] */
    double B[SIM_LINEAR_MAX_N];             /* input influence vector [-] */
    double u_max;                           /* input limit [N or N·m]; 0 = none */
} sim_linear_t;

typedef struct {
    int n;
    double MiC[SIM_LINEAR_MAX_N * SIM_LINEAR_MAX_N]; /* M^-1 C [1/s] */
    double MiK[SIM_LINEAR_MAX_N * SIM_LINEAR_MAX_N]; /* M^-1 K [1/s^2] */
    double MiB[SIM_LINEAR_MAX_N];                    /* M^-1 B [1/kg or 1/(kg·m^2)] */
    double u_max;
} sim_linear_cache_t;

/* Factor M and fill c. TAU_ERR_RANGE if n is out of range, TAU_ERR_CONFIG if M is singular
 * (pivot below 1e-12 of the largest |M| entry) or any entry is not finite. */
tau_err_t sim_linear_prepare(sim_linear_cache_t *c, const sim_linear_t *p);

/* dx = f(x, u). params: sim_linear_cache_t. */
void sim_linear_derivs(const void *params, const double *x, double u, double *dx);

/* n RK4 sub-steps over h [s] under constant u (n >= 1). */
void sim_linear_advance(const sim_linear_cache_t *c, double *x, double u, double h, int n);

/* 0.5 q'^T M q' + 0.5 q^T K q [J] (meaningful for symmetric M, K). */
double sim_linear_energy(const sim_linear_t *p, const double *x);

#endif /* SIM_LINEAR_H */
