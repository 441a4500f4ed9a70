/* sim_rk4.c — classical RK4 and the phi functions of exponential integrators (see sim_rk4.h). */
#include "sim_rk4.h"

#include <math.h>

void sim_rk4_trial(sim_derivs_fn f, const void *params, int n, const double *x, double u, double h,
                   double *out)
{
    double k1[SIM_MAX_STATES], k2[SIM_MAX_STATES], k3[SIM_MAX_STATES], k4[SIM_MAX_STATES];
    double y[SIM_MAX_STATES];
    const double h2 = 0.5 * h, h6 = h / 6.0;

    f(params, x, u, k1);
    for (int i = 0; i < n; i++) {
        y[i] = x[i] + h2 * k1[i];
    }
    f(params, y, u, k2);
    for (int i = 0; i < n; i++) {
        y[i] = x[i] + h2 * k2[i];
    }
    f(params, y, u, k3);
    for (int i = 0; i < n; i++) {
        y[i] = x[i] + h * k3[i];
    }
    f(params, y, u, k4);
    for (int i = 0; i < n; i++) {
        out[i] = x[i] + h6 * (k1[i] + 2.0 * (k2[i] + k3[i]) + k4[i]);
    }
}

void sim_rk4_step(sim_derivs_fn f, const void *params, int n, double *x, double u, double h)
{
    double out[SIM_MAX_STATES];
    sim_rk4_trial(f, params, n, x, u, h, out);
    for (int i = 0; i < n; i++) {
        x[i] = out[i];
    }
}

/* 1/(k)! for k = 3..18: the Taylor coefficients of phi_3. */
static const double inv_fact3[16] = {
    1.0 / 6.0,
    1.0 / 24.0,
    1.0 / 120.0,
    1.0 / 720.0,
    1.0 / 5040.0,
    1.0 / 40320.0,
    1.0 / 362880.0,
    1.0 / 3628800.0,
    1.0 / 39916800.0,
    1.0 / 479001600.0,
    1.0 / 6227020800.0,
    1.0 / 87178291200.0,
    1.0 / 1307674368000.0,
    1.0 / 20922789888000.0,
    1.0 / 355687428096000.0,
    1.0 / 6402373705728000.0,
};

void sim_phi123(double x, double *phi1, double *phi2, double *phi3)
{
    if (fabs(x) < 0.5) {
        /* phi_3 = sum_j x^j / (j+3)! by Horner (|x| < 0.5: the dropped term is < 2^-70), then
         * phi_k = 1/k! + x phi_{k+1} downwards. */
        /* terms needed for a truncation below 2^-60 relative: 16 at |x| < 0.5, fewer below */
        const double ax = fabs(x);
        const int n = (ax < 1e-3) ? 6 : ((ax < 0.05) ? 10 : 16);
        double p3 = inv_fact3[n - 1];
        for (int j = n - 2; j >= 0; j--) {
            p3 = p3 * x + inv_fact3[j];
        }
        const double p2 = 0.5 + x * p3;
        *phi3 = p3;
        *phi2 = p2;
        *phi1 = 1.0 + x * p2;
        return;
    }
    const double e = exp(x);
    const double p1 = (e - 1.0) / x;
    const double p2 = (p1 - 1.0) / x;
    *phi1 = p1;
    *phi2 = p2;
    *phi3 = (p2 - 0.5) / x;
}
