/* tau_vel.c — velocity from encoder count differences with an optional first-order filter
 * (see tau_vel.h). */
#include "tau/tau_vel.h"

#include <stddef.h>

#include "tau_ctl.h"
#include "tau_vel_fast.h"

static tau_err_t check(const tau_vel_cfg_t *cfg)
{
    if (tau_gain_check(cfg->scale) != TAU_OK || cfg->beta <= 0) {
        return TAU_ERR_RANGE;
    }
    return TAU_OK;
}

tau_err_t tau_vel_cfg_check(const tau_vel_cfg_t *cfg)
{
    return (cfg == NULL) ? TAU_ERR_NULL : check(cfg);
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
    c->dwidth = (c->gate == 2u) ? c->dwidth_run : 0u;
}

/* v0 of count difference d for shift s in [1, 32]: floor((2^(s-1) + d·m) / 2^s), exact. */
static int64_t v0_exact(int32_t m, unsigned s, int64_t d)
{
    return (((int64_t)1 << (s - 1u)) + d * m) >> s;
}

/* v0 made non-decreasing in d (negated for a negative mantissa) and its bounds [-lim, lim]
 * likewise. */
static bool v0_below(int32_t m, unsigned s, int64_t lim, int64_t d)
{
    int64_t v = v0_exact(m, s, d);
    return (m < 0) ? (v > lim) : (v < -lim);
}

static bool v0_above(int32_t m, unsigned s, int64_t lim, int64_t d)
{
    int64_t v = v0_exact(m, s, d);
    return (m < 0) ? (v < -lim) : (v > lim);
}

/* The count differences whose v0 has |v0| <= c->limit (so it fits Q31; v0 is monotonic in d, so
 * they form an interval): [dlo, dlo + width), by two bisections over the int32 differences; a
 * window of all 2^32 is cut to 2^32 - 1 (the difference left out takes the full step). Empty
 * unless s is in [1, 32]. */
static void window(tau_vel_t *c, int32_t m, unsigned s)
{
    const int64_t lim = c->limit;
    c->dlo = 0;
    c->dwidth_run = 0;
    if (s < 1u || s > 32u) {
        return;
    }
    int64_t lo = INT32_MIN, hi = (int64_t)INT32_MAX + 1;
    while (lo < hi) { /* first d not below the range */
        int64_t mid = lo + (hi - lo) / 2;
        if (!v0_below(m, s, lim, mid)) {
            hi = mid;
        } else {
            lo = mid + 1;
        }
    }
    int64_t a = lo;
    lo = INT32_MIN;
    hi = (int64_t)INT32_MAX + 1;
    while (lo < hi) { /* first d above the range */
        int64_t mid = lo + (hi - lo) / 2;
        if (v0_above(m, s, lim, mid)) {
            hi = mid;
        } else {
            lo = mid + 1;
        }
    }
    int64_t b = lo - 1;
    if (b >= a) {
        uint64_t w = (uint64_t)(b - a) + 1u;
        c->dlo = (int32_t)a;
        c->dwidth_run = (w > UINT32_MAX) ? UINT32_MAX : (uint32_t)w;
    }
}

static void bind(tau_vel_t *c, const tau_vel_cfg_t *cfg)
{
    if (!c->bound || c->m != cfg->scale.m || c->s != cfg->scale.s) {
        window(c, cfg->scale.m, (unsigned)(uint8_t)cfg->scale.s);
        c->bound = 1;
    }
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
    c->bound = 0;
    c->limit = TAU_Q31_MAX;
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

tau_err_t tau_vel_set_limit(tau_vel_t *c, tau_q31_t limit)
{
    if (c == NULL) {
        return TAU_ERR_NULL;
    }
    if (limit < 0) {
        return TAU_ERR_RANGE;
    }
    if (limit != c->limit) {
        c->limit = limit;
        window(c, c->m, (unsigned)(uint8_t)c->s);
        gate(c);
    }
    return TAU_OK;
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
            v = tau_vel_filt_out(vf_b);
        }
        c->v = v;
    }
    c->status = st;
    gate(c);
    return v;
}

tau_q31_t tau_vel_step(tau_vel_t *c, int32_t count)
{
    int32_t v;
    if (tau_vel_fast(c, count, &v) || tau_vel_fast_nofilter(c, count, &v)) {
        return v;
    }
    return step_full(c, count);
}
