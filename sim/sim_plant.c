/* sim_plant.c — dispatch over the plant models (see sim_plant.h). */
#include "sim_plant.h"

#include <math.h>
#include <string.h>

void sim_plant_defaults(sim_plant_params_t *pp)
{
    memset(pp, 0, sizeof(*pp));
    pp->kind = SIM_PLANT_TWO_MASS;
    sim_two_mass_defaults(&pp->two_mass);
    sim_flexible_joint_defaults(&pp->flexible_joint);
    sim_motion_stage_defaults(&pp->motion_stage);
    sim_two_link_arm_defaults(&pp->two_link_arm);
    pp->linear.n = 1;
    pp->linear.M[0] = 1.0;
    pp->linear.K[0] = 1.0;
    pp->linear.B[0] = 1.0;
}

const char *sim_plant_name(int kind)
{
    switch (kind) {
    case SIM_PLANT_TWO_MASS:
        return "two_mass";
    case SIM_PLANT_FLEXIBLE_JOINT:
        return "flexible_joint";
    case SIM_PLANT_MOTION_STAGE:
        return "motion_stage";
    case SIM_PLANT_TWO_LINK_ARM:
        return "two_link_arm";
    case SIM_PLANT_LINEAR:
        return "linear";
    default:
        return NULL;
    }
}

static bool pos(double v)
{
    return isfinite(v) && v > 0.0;
}

static bool nonneg(double v)
{
    return isfinite(v) && v >= 0.0;
}

static tau_err_t check(const sim_plant_params_t *pp)
{
    switch (pp->kind) {
    case SIM_PLANT_TWO_MASS: {
        const sim_two_mass_t *t = &pp->two_mass;
        return (pos(t->m1) && pos(t->m2) && nonneg(t->k) && nonneg(t->C) && nonneg(t->Q))
                   ? TAU_OK
                   : TAU_ERR_CONFIG;
    }
    case SIM_PLANT_FLEXIBLE_JOINT: {
        const sim_flexible_joint_t *f = &pp->flexible_joint;
        return (pos(f->J1) && pos(f->J2) && pos(f->Rm) && nonneg(f->ks) && nonneg(f->m) &&
                nonneg(f->l) && isfinite(f->N) && isfinite(f->km) && isfinite(f->g) &&
                nonneg(f->V_max))
                   ? TAU_OK
                   : TAU_ERR_CONFIG;
    }
    case SIM_PLANT_MOTION_STAGE: {
        const sim_motion_stage_t *m = &pp->motion_stage;
        return (pos(m->mt) && nonneg(m->sigma0) && nonneg(m->sigma1) && nonneg(m->sigma2) &&
                pos(m->fc) && isfinite(m->fs) && m->fs >= m->fc && nonneg(m->a_t) &&
                nonneg(m->u_max))
                   ? TAU_OK
                   : TAU_ERR_CONFIG;
    }
    case SIM_PLANT_TWO_LINK_ARM: {
        const sim_two_link_arm_t *a = &pp->two_link_arm;
        const double m2eq = a->m2 + a->m_enc + a->m_b;
        const double M11 = a->Jm + a->Jd + a->J1 + m2eq * a->l1 * a->l1;
        const double b = 0.5 * a->m2 * a->l1 * a->l2;
        const bool ok = pos(a->J2) && pos(M11) && M11 * a->J2 > b * b && nonneg(a->m1) &&
                        nonneg(a->m2) && nonneg(a->m_enc) && nonneg(a->m_b) && nonneg(a->l1) &&
                        nonneg(a->l2) && isfinite(a->ks) && isfinite(a->g) &&
                        isfinite(a->c11) && isfinite(a->c12) && isfinite(a->c21) &&
                        isfinite(a->c22) && nonneg(a->Tm_max);
        return ok ? TAU_OK : TAU_ERR_CONFIG;
    }
    case SIM_PLANT_LINEAR:
        return nonneg(pp->linear.u_max) ? TAU_OK : TAU_ERR_CONFIG;
    default:
        return TAU_ERR_RANGE;
    }
}

tau_err_t sim_plant_init(sim_plant_t *p, const sim_plant_params_t *pp, const double *q0,
                         const double *qd0)
{
    tau_err_t err = check(pp);
    if (err != TAU_OK) {
        return err;
    }
    memset(p, 0, sizeof(*p));
    p->kind = pp->kind;
    p->params = *pp;
    switch (pp->kind) {
    case SIM_PLANT_TWO_MASS:
        p->n_states = SIM_TWO_MASS_N;
        p->n_coords = 2;
        break;
    case SIM_PLANT_FLEXIBLE_JOINT:
        p->n_states = SIM_FLEXIBLE_JOINT_N;
        p->n_coords = 2;
        sim_flexible_joint_cache(&p->fj, &pp->flexible_joint);
        break;
    case SIM_PLANT_MOTION_STAGE:
        p->n_states = SIM_MOTION_STAGE_N;
        p->n_coords = 1;
        break;
    case SIM_PLANT_TWO_LINK_ARM:
        p->n_states = SIM_TWO_LINK_ARM_N;
        p->n_coords = 2;
        break;
    case SIM_PLANT_LINEAR:
        err = sim_linear_prepare(&p->lin, &pp->linear);
        if (err != TAU_OK) {
            return err;
        }
        p->n_states = 2 * pp->linear.n;
        p->n_coords = pp->linear.n;
        break;
    default:
        return TAU_ERR_RANGE;
    }
    /* Place q0, qd0 into the model's state layout. */
    for (int i = 0; i < p->n_coords; i++) {
        const double q = q0 ? q0[i] : 0.0;
        const double qd = qd0 ? qd0[i] : 0.0;
        switch (p->kind) {
        case SIM_PLANT_TWO_MASS:
        case SIM_PLANT_FLEXIBLE_JOINT: /* [q1, q1', q2, q2'] */
            p->x[2 * i] = q;
            p->x[2 * i + 1] = qd;
            break;
        case SIM_PLANT_MOTION_STAGE: /* [X, X', z], bristles relaxed */
            p->x[0] = q;
            p->x[1] = qd;
            p->x[2] = 0.0;
            break;
        default: /* [q..., q'...] */
            p->x[i] = q;
            p->x[p->n_coords + i] = qd;
            break;
        }
    }
    if (p->kind == SIM_PLANT_TWO_MASS) {
        p->mode = sim_two_mass_mode(&p->params.two_mass, p->x, 0.0);
    }
    return TAU_OK;
}

void sim_plant_advance(sim_plant_t *p, double u, double h, int substeps)
{
    if (substeps < 1) {
        substeps = 1;
    }
    switch (p->kind) {
    case SIM_PLANT_TWO_MASS:
        sim_two_mass_advance(&p->params.two_mass, p->x, &p->mode, u, h, substeps);
        break;
    case SIM_PLANT_FLEXIBLE_JOINT:
        sim_flexible_joint_advance(&p->fj, p->x, u, h, substeps);
        break;
    case SIM_PLANT_MOTION_STAGE:
        sim_motion_stage_advance(&p->params.motion_stage, p->x, u, h, substeps);
        break;
    case SIM_PLANT_TWO_LINK_ARM:
        sim_two_link_arm_advance(&p->params.two_link_arm, p->x, u, h, substeps);
        break;
    case SIM_PLANT_LINEAR:
        sim_linear_advance(&p->lin, p->x, u, h, substeps);
        break;
    default:
        break;
    }
}

void sim_plant_coords(const sim_plant_t *p, double *q, double *qd)
{
    switch (p->kind) {
    case SIM_PLANT_TWO_MASS:
    case SIM_PLANT_FLEXIBLE_JOINT:
        q[0] = p->x[0];
        qd[0] = p->x[1];
        q[1] = p->x[2];
        qd[1] = p->x[3];
        break;
    case SIM_PLANT_MOTION_STAGE:
        q[0] = p->x[0];
        qd[0] = p->x[1];
        break;
    default:
        for (int i = 0; i < p->n_coords; i++) {
            q[i] = p->x[i];
            qd[i] = p->x[p->n_coords + i];
        }
        break;
    }
}

bool sim_plant_ok(const sim_plant_t *p, double bound)
{
    for (int i = 0; i < p->n_states; i++) {
        if (!isfinite(p->x[i]) || (bound > 0.0 && fabs(p->x[i]) > bound)) {
            return false;
        }
    }
    return true;
}

double sim_plant_energy(const sim_plant_t *p)
{
    switch (p->kind) {
    case SIM_PLANT_TWO_MASS:
        return sim_two_mass_energy(&p->params.two_mass, p->x);
    case SIM_PLANT_TWO_LINK_ARM:
        return sim_two_link_arm_energy(&p->params.two_link_arm, p->x);
    case SIM_PLANT_LINEAR:
        return sim_linear_energy(&p->params.linear, p->x);
    default:
        return NAN;
    }
}
