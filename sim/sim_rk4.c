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

void sim_phi123(double x, double *phi1, double *phi2, double *phi3)
{
    if (fabs(x) < 0.5) {
        /* Taylor series phi_k = sum_j x^j / (j+k)!; with |x| < 0.5 the 18th term is below 2^-80. */
        double t = 1.0, p1 = 0.0, p2 = 0.0, p3 = 0.0; /* t = x^j */
        double c1 = 1.0, c2 = 0.5, c3 = 1.0 / 6.0; /* 1/(j+1)!, 1/(j+2)!, 1/(j+3)! at j = 0 */
        for (int j = 0; j < 18; j++) {
            p1 += c1 * t;
            p2 += c2 * t;
            p3 += c3 * t;
            t *= x;
            c1 /= (double)(j + 2);
            c2 /= (double)(j + 3);
            c3 /= (double)(j + 4);
        }
        *phi1 = p1;
        *phi2 = p2;
        *phi3 = p3;
        return;
    }
    const double e = exp(x);
    const double p1 = (e - 1.0) / x;
    const double p2 = (p1 - 1.0) / x;
    *phi1 = p1;
    *phi2 = p2;
    *phi3 = (p2 - 0.5) / x;
}
