/* sim_two_link_arm.c — nonlinear two-link flexible arm (see sim_two_link_arm.h). */
#include "sim_two_link_arm.h"

#include <math.h>

void sim_two_link_arm_defaults(sim_two_link_arm_t *p)
{
    p->ks = 0.1772;
    p->Jm = 2.70e-5;
    p->Jd = 1.08e-5;
    p->m1 = 0.050;
    p->m2 = 0.021;
    p->l1 = 0.170;
    p->l2 = 0.155;
    p->J1 = 4.82e-4;
    p->J2 = 1.68e-4;
    p->m_enc = 0.100;
    p->m_b = 0.025;
    p->g = 9.81;
    p->c11 = 1.20e-2;
    p->c12 = 4.00e-4;
    p->c21 = 4.00e-4;
    p->c22 = 3.00e-4;
    p->Tm_max = 0.4;
}

void sim_two_link_arm_derivs(const void *params, const double *x, double Tm, double *dx)
{
    const sim_two_link_arm_t *p = params;
    if (p->Tm_max > 0.0) {
        Tm = (Tm > p->Tm_max) ? p->Tm_max : ((Tm < -p->Tm_max) ? -p->Tm_max : Tm);
    }
    const double m2eq = p->m2 + p->m_enc + p->m_b;
    const double b = 0.5 * p->m2 * p->l1 * p->l2;
    const double d = x[0] - x[1];
    const double cd = cos(d), sd = sin(d);
    const double w1 = x[2], w2 = x[3];
    const double M11 = p->Jm + p->Jd + p->J1 + m2eq * p->l1 * p->l1;
    const double M12 = b * cd;
    const double M22 = p->J2;
    const double spring = p->ks * (x[0] - x[1]);
    /* Right-hand side: T - c(q, q') - C q' - G(q) - K_s q */
    const double r1 = Tm - b * sd * w2 * w2 - (p->c11 * w1 + p->c12 * w2) -
                      (0.5 * p->m1 + m2eq) * p->g * p->l1 * sin(x[0]) - spring;
    const double r2 = b * sd * w1 * w1 - (p->c21 * w1 + p->c22 * w2) -
                      0.5 * p->m2 * p->g * p->l2 * sin(x[1]) + spring;
    const double det = M11 * M22 - M12 * M12; /* > 0: M is positive definite for Table 1 */
    dx[0] = w1;
    dx[1] = w2;
    dx[2] = (M22 * r1 - M12 * r2) / det;
    dx[3] = (M11 * r2 - M12 * r1) / det;
}

double sim_two_link_arm_energy(const sim_two_link_arm_t *p, const double *x)
{
    const double m2eq = p->m2 + p->m_enc + p->m_b;
    const double b = 0.5 * p->m2 * p->l1 * p->l2;
    const double M11 = p->Jm + p->Jd + p->J1 + m2eq * p->l1 * p->l1;
    const double M12 = b * cos(x[0] - x[1]);
    const double w1 = x[2], w2 = x[3];
    const double kin = 0.5 * (M11 * w1 * w1 + 2.0 * M12 * w1 * w2 + p->J2 * w2 * w2);
    const double d = x[0] - x[1];
    const double pot = 0.5 * p->ks * d * d +
                       (0.5 * p->m1 + m2eq) * p->g * p->l1 * (1.0 - cos(x[0])) +
                       0.5 * p->m2 * p->g * p->l2 * (1.0 - cos(x[1]));
    return kin + pot;
}

void sim_two_link_arm_linear(const sim_two_link_arm_t *p, double M[4], double C[4], double K[4])
{
    const double m2eq = p->m2 + p->m_enc + p->m_b;
    const double b = 0.5 * p->m2 * p->l1 * p->l2;
    M[0] = p->Jm + p->Jd + p->J1 + m2eq * p->l1 * p->l1;
    M[1] = b;
    M[2] = b;
    M[3] = p->J2;
    C[0] = p->c11;
    C[1] = p->c12;
    C[2] = p->c21;
    C[3] = p->c22;
    K[0] = p->ks + (0.5 * p->m1 + m2eq) * p->g * p->l1;
    K[1] = -p->ks;
    K[2] = -p->ks;
    K[3] = p->ks + 0.5 * p->m2 * p->g * p->l2;
}
