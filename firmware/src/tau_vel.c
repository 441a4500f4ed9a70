/* tau_vel.c — velocity from encoder count differences with an optional first-order filter
 * (see tau_vel.h). */
#include "tau/tau_vel.h"

#include <stddef.h>

#include "tau_ctl.h"

static tau_err_t check(const tau_vel_cfg_t *cfg)
{
    if (tau_gain_check(cfg->scale) != TAU_OK || cfg->beta <= 0) {
        return TAU_ERR_RANGE;
    }
    return TAU_OK;
}

tau_err_t tau_vel_init(tau_vel_t *c, const tau_vel_cfg_t *cfg)
{
    if (c == NULL || cfg == NULL) {
        return TAU_ERR_NULL;
    }
    tau_err_t err = check(cfg);
    if (err != TAU_OK) {
        return err;
    }
    c->cfg = cfg;
    c->scale = cfg->scale;
    c->beta = cfg->beta;
    tau_vel_reset(c);
    return TAU_OK;
}

void tau_vel_reset(tau_vel_t *c)
{
    c->vf = 0;
    c->v = 0;
    c->prev = 0;
    c->have_prev = 0;
    c->status = 0;
}

tau_err_t tau_vel_set_cfg(tau_vel_t *c, const tau_vel_cfg_t *cfg)
{
    if (c == NULL || cfg == NULL) {
        return TAU_ERR_NULL;
    }
    tau_err_t err = check(cfg);
    if (err != TAU_OK) {
        return err;
    }
    c->cfg = cfg;
    c->scale = cfg->scale;
    c->beta = cfg->beta;
    return TAU_OK;
}

tau_q31_t tau_vel_step(tau_vel_t *c, int32_t count)
{
    uint32_t st = 0;
    if (!c->have_prev) {
        c->prev = (uint32_t)count;
        c->have_prev = 1;
        c->status = TAU_VEL_STATUS_PRIMING;
        return c->v;
    }
    int32_t d = tau_vel_count_diff(count, (int32_t)c->prev);
    c->prev = (uint32_t)count;
    /* round(d · scale), saturated to Q31: error <= 0.5 LSB. */
    int32_t v0 = tau_gain_mul_flag(c->scale, d, &st);
    int32_t v;
    if (c->beta == TAU_Q31_MAX) {
        v = v0;
        c->vf = (int64_t)v0 * ((int64_t)1 << 31);
    } else {
        /* vf += β·(v0 − v): the state keeps 31 fraction bits below the output LSB, so the
         * filter has no dead band; the output is round(vf / 2^31). */
        uint32_t qf = 0;
        TAU_CTL_Q_CLEAR();
        int32_t e = TAU_CTL_QSUB(v0, c->v, qf);
        TAU_CTL_Q_READ(qf);
        st |= qf << 1; /* TAU_STATUS_SAT_ACC */
        int64_t vf = c->vf + (int64_t)e * c->beta;
        c->vf = vf;
        v = tau_sat_q31((vf + ((int64_t)1 << 30)) >> 31);
    }
    c->v = v;
    c->status = st;
    return v;
}
