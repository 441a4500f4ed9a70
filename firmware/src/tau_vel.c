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

/* vf_b with the filter at 0: the rounding bias alone. */
#define VF_BIAS ((int64_t)1 << 30)

/* The fast steps (see tau_vel_step) run while the previous count is known, the last status was
 * 0 and the shift s is in [1, 32]; every other step is step_full, which reopens the gate. */
static void gate(tau_vel_t *c)
{
    if (!c->have_prev || c->status != 0u || c->mul == 0u) {
        c->gate = 0;
    } else {
        c->gate = (c->beta == TAU_Q31_MAX) ? 1u : 2u;
    }
}

static void bind(tau_vel_t *c, const tau_vel_cfg_t *cfg)
{
    unsigned sh = (unsigned)(uint8_t)cfg->scale.s; /* [0, 62], checked */
    c->s = cfg->scale.s;
    c->beta = cfg->beta;
    c->m = cfg->scale.m;
    c->acc0 = (sh == 0u) ? 0 : (int64_t)((uint64_t)1 << (sh - 1u));
    c->mul = (sh >= 1u && sh <= 32u) ? (uint32_t)(((uint64_t)1 << 32) >> sh) : 0u;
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
    bind(c, cfg);
    tau_vel_reset(c);
    return TAU_OK;
}

void tau_vel_reset(tau_vel_t *c)
{
    c->vf_b = VF_BIAS;
    c->v = 0;
    c->prev = 0;
    c->have_prev = 0;
    c->status = 0;
    gate(c);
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
    bind(c, cfg);
    gate(c);
    return TAU_OK;
}

/* round(vf / 2^31) = vf_b >> 31 saturated to Q31, from its two words (as in tau_pid_tdf). */
static inline int32_t filt_out(int64_t vf_b)
{
    int32_t hi = (int32_t)(uint32_t)((uint64_t)vf_b >> 32);
    uint32_t lo = (uint32_t)(uint64_t)vf_b;
    return tau_ctl_qadd(hi, (int32_t)((uint32_t)hi + (lo >> 31)));
}

/* Every step the fast paths do not take; reopens the gate. */
static __attribute__((noinline)) int32_t step_full(tau_vel_t *c, int32_t count)
{
    uint32_t st = 0;
    int32_t v;
    if (!c->have_prev) {
        c->prev = (uint32_t)count;
        c->have_prev = 1;
        st = TAU_VEL_STATUS_PRIMING;
        v = c->v;
    } else {
        int32_t d = tau_vel_count_diff(count, (int32_t)c->prev);
        c->prev = (uint32_t)count;
        /* round(d · scale), saturated to Q31: error <= 0.5 LSB. */
        tau_gain_t g = {c->m, c->s};
        int32_t v0 = tau_gain_mul_flag(g, d, &st);
        if (c->beta == TAU_Q31_MAX) {
            v = v0;
            c->vf_b = (int64_t)((uint64_t)(int64_t)v0 << 31) + VF_BIAS;
        } else {
            /* vf += β·(v0 − v): the state keeps 31 fraction bits below the output LSB, so the
             * filter has no dead band; the output is round(vf / 2^31). */
            uint32_t qf = 0;
            TAU_CTL_Q_CLEAR();
            int32_t e = TAU_CTL_QSUB(v0, c->v, qf);
            TAU_CTL_Q_READ(qf);
            st |= qf << 1; /* TAU_STATUS_SAT_ACC */
            int64_t vf_b = c->vf_b + (int64_t)e * c->beta;
            c->vf_b = vf_b;
            v = filt_out(vf_b);
        }
        c->v = v;
    }
    c->status = st;
    gate(c);
    return v;
}

tau_q31_t tau_vel_step(tau_vel_t *c, int32_t count)
{
    unsigned g = c->gate;
    if (g == 0u) {
        return step_full(c, count);
    }
    /* Fast: a previous count, the last status 0, s in [1, 32]. v0 = floor((2^(s-1) + d·m) /
     * 2^s) from the low word hi·2^(32-s) + floor(lo·2^(32-s) / 2^32) (UMULL + MLA); it fits Q31
     * iff hi >> (s-1) (s - 1 = CLZ(mul)) equals its sign, else step_full saturates it. */
    int32_t d = tau_vel_count_diff(count, (int32_t)c->prev);
    int64_t acc = c->acc0 + (int64_t)d * c->m;
    uint32_t mul = c->mul;
    uint32_t lo = (uint32_t)(uint64_t)acc;
    int32_t hi = (int32_t)(uint32_t)((uint64_t)acc >> 32);
    int32_t v0 = (int32_t)((uint32_t)hi * mul + (uint32_t)(((uint64_t)lo * mul) >> 32));
    if ((hi >> tau_ctl_clz(mul)) != (v0 >> 31)) {
        return step_full(c, count);
    }
    int32_t v = v0;
    if (g == 1u) {
        c->vf_b = (int64_t)((uint64_t)(int64_t)v0 << 31) + VF_BIAS;
    } else {
        int32_t e;
        if (tau_ctl_sub_ovf(v0, c->v, &e)) {
            return step_full(c, count);
        }
        int64_t vf_b = c->vf_b + (int64_t)e * c->beta;
        c->vf_b = vf_b;
        v = filt_out(vf_b);
    }
    c->prev = (uint32_t)count;
    c->v = v;
    return v;
}
