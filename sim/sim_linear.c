/* sim_linear.c — user-supplied linear vibrating system (see sim_linear.h). */
#include "sim_linear.h"

#include <math.h>

#define NN SIM_LINEAR_MAX_N

/* Solve M X = R for nr right-hand sides stored column-wise in R (n x nr, row-major, stride nr).
 * M is copied; returns TAU_ERR_CONFIG on a pivot below tol. */
static tau_err_t solve(int n, const double *M, double *R, int nr, double tol)
{
    double A[NN * NN];
    for (int i = 0; i < n * n; i++) {
        A[i] = M[i];
    }
    for (int col = 0; col < n; col++) {
        int piv = col;
        for (int r = col + 1; r < n; r++) {
            if (fabs(A[r * n + col]) > fabs(A[piv * n + col])) {
                piv = r;
            }
        }
        if (!(fabs(A[piv * n + col]) > tol)) {
            return TAU_ERR_CONFIG;
        }
        if (piv != col) {
            for (int j = 0; j < n; j++) {
                double t = A[col * n + j];
                A[col * n + j] = A[piv * n + j];
                A[piv * n + j] = t;
            }
            for (int j = 0; j < nr; j++) {
                double t = R[col * nr + j];
                R[col * nr + j] = R[piv * nr + j];
                R[piv * nr + j] = t;
            }
        }
        for (int r = col + 1; r < n; r++) {
            const double f = A[r * n + col] / A[col * n + col];
            for (int j = col; j < n; j++) {
                A[r * n + j] -= f * A[col * n + j];
            }
            for (int j = 0; j < nr; j++) {
                R[r * nr + j] -= f * R[col * nr + j];
            }
        }
    }
    for (int r = n - 1; r >= 0; r--) {
        for (int j = 0; j < nr; j++) {
            double s = R[r * nr + j];
            for (int k = r + 1; k < n; k++) {
                s -= A[r * n + k] * R[k * nr + j];
            }
            R[r * nr + j] = s / A[r * n + r];
        }
    }
    return TAU_OK;
}

tau_err_t sim_linear_prepare(sim_linear_cache_t *c, const sim_linear_t *p)
{
    const int n = p->n;
    if (n < 1 || n > NN) {
        return TAU_ERR_RANGE;
    }
    double mmax = 0.0;
    for (int i = 0; i < n * n; i++) {
        if (!isfinite(p->M[i]) || !isfinite(p->C[i]) || !isfinite(p->K[i])) {
            return TAU_ERR_CONFIG;
        }
        mmax = fmax(mmax, fabs(p->M[i]));
    }
    for (int i = 0; i < n; i++) {
        if (!isfinite(p->B[i])) {
            return TAU_ERR_CONFIG;
        }
    }
    /* R = [C | K | B], n x (2n + 1) */
    const int nr = 2 * n + 1;
    double R[NN * (2 * NN + 1)];
    for (int i = 0; i < n; i++) {
        for (int j = 0; j < n; j++) {
            R[i * nr + j] = p->C[i * n + j];
            R[i * nr + n + j] = p->K[i * n + j];
        }
        R[i * nr + 2 * n] = p->B[i];
    }
    tau_err_t err = solve(n, p->M, R, nr, 1e-12 * mmax);
    if (err != TAU_OK) {
        return err;
    }
    c->n = n;
    for (int i = 0; i < n; i++) {
        for (int j = 0; j < n; j++) {
            c->MiC[i * n + j] = R[i * nr + j];
            c->MiK[i * n + j] = R[i * nr + n + j];
        }
        c->MiB[i] = R[i * nr + 2 * n];
    }
    c->u_max = p->u_max;
    return TAU_OK;
}

static double clamp_u(const sim_linear_cache_t *c, double u)
{
    if (c->u_max > 0.0) {
        u = (u > c->u_max) ? c->u_max : ((u < -c->u_max) ? -c->u_max : u);
    }
    return u;
}

static inline void derivs(const sim_linear_cache_t *c, const double *x, double u, double *dx)
{
    const int n = c->n;
    const double *q = x, *qd = x + n;
    for (int i = 0; i < n; i++) {
        double a = c->MiB[i] * u;
        for (int j = 0; j < n; j++) {
            a -= c->MiC[i * n + j] * qd[j] + c->MiK[i * n + j] * q[j];
        }
        dx[i] = qd[i];
        dx[n + i] = a;
    }
}

void sim_linear_derivs(const void *params, const double *x, double u, double *dx)
{
    const sim_linear_cache_t *c = params;
    derivs(c, x, clamp_u(c, u), dx);
}

void sim_linear_advance(const sim_linear_cache_t *c, double *x, double u, double h, int n)
{
    const int ns = 2 * c->n;
    const double hs = h / (double)n, h2 = 0.5 * hs, h6 = hs / 6.0;
    u = clamp_u(c, u);
    for (int s = 0; s < n; s++) {
        double k1[2 * NN], k2[2 * NN], k3[2 * NN], k4[2 * NN], y[2 * NN];
        derivs(c, x, u, k1);
        for (int i = 0; i < ns; i++) {
            y[i] = x[i] + h2 * k1[i];
        }
        derivs(c, y, u, k2);
        for (int i = 0; i < ns; i++) {
            y[i] = x[i] + h2 * k2[i];
        }
        derivs(c, y, u, k3);
        for (int i = 0; i < ns; i++) {
            y[i] = x[i] + hs * k3[i];
        }
        derivs(c, y, u, k4);
        for (int i = 0; i < ns; i++) {
            x[i] += h6 * (k1[i] + 2.0 * (k2[i] + k3[i]) + k4[i]);
        }
    }
}

double sim_linear_energy(const sim_linear_t *p, const double *x)
{
    const int n = p->n;
    double e = 0.0;
    for (int i = 0; i < n; i++) {
        for (int j = 0; j < n; j++) {
            e += 0.5 * (x[n + i] * p->M[i * n + j] * x[n + j] + x[i] * p->K[i * n + j] * x[j]);
        }
    }
    return e;
}
