/* sim_flexible_joint.c — DC-motor-driven flexible-joint arm (see sim_flexible_joint.h). */
#include "sim_flexible_joint.h"

#include <math.h>

void sim_flexible_joint_defaults(sim_flexible_joint_t *p)
{
    p->l = 0.5;
    p->m = 0.1633;
    p->J1 = 0.0136;
    p->J2 = 0.002405;
    p->ks = 4.0;
    p->N = 16.0;
    p->km = 0.0724;
    p->Rm = 2.983;
    p->g = 9.81;
    p->V_max = 0.0;
}

void sim_flexible_joint_kappa(const sim_flexible_joint_t *p, double k[5])
{
    k[0] = p->km * p->km * p->N * p->N / (p->J1 * p->Rm);
    k[1] = p->ks / p->J1;
    k[2] = p->ks * (p->J1 + p->J2) / (p->J1 * p->J2);
    k[3] = p->m * p->g * p->l / (2.0 * p->J2);
    k[4] = p->km * p->N / (p->J1 * p->Rm);
}

void sim_flexible_joint_cache(sim_flexible_joint_cache_t *c, const sim_flexible_joint_t *p)
{
    double k[5];
    sim_flexible_joint_kappa(p, k);
    c->p = *p;
    c->kappa1 = k[0];
    c->kappa2 = k[1];
    c->kappa3 = k[2];
    c->kappa4 = k[3];
    c->delta = k[4];
}

void sim_flexible_joint_derivs(const void *params, const double *x, double V, double *dx)
{
    const sim_flexible_joint_cache_t *c = params;
    if (c->p.V_max > 0.0) {
        V = (V > c->p.V_max) ? c->p.V_max : ((V < -c->p.V_max) ? -c->p.V_max : V);
    }
    const double base = c->kappa2 * x[2] - c->kappa1 * x[1] + c->delta * V;
    dx[0] = x[1];
    dx[1] = base;
    dx[2] = x[3];
    /* theta2'' = -kappa3 theta2 - kappa4 sin(theta1 + theta2) + kappa1 theta1' - delta V */
    dx[3] = -c->kappa3 * x[2] - c->kappa4 * sin(x[0] + x[2]) + c->kappa1 * x[1] - c->delta * V;
}
