/* tau_receptance.c — rank-one delayed state feedback, Araujo et al. 2021 Eq. (2)
 * (see tau_receptance.h). */
#include "tau/tau_receptance.h"

#include <stddef.h>

#include "tau_ctl.h"

static tau_err_t derive(tau_receptance_t *c, const tau_receptance_cfg_t *cfg)
{
    if (cfg->n == 0u || cfg->n > TAU_RECEPTANCE_MAX_COORDS) {
        return TAU_ERR_CONFIG;
    }
    if (cfg->u_min > cfg->u_max) {
        return TAU_ERR_RANGE;
    }
    uint32_t n = cfg->n;
    tau_gain_t g[2u * TAU_RECEPTANCE_MAX_COORDS];
    for (uint32_t i = 0; i < n; i++) {
        g[i] = cfg->f[i];
        g[n + i] = cfg->g[i];
    }
    /* One shift for both paths (they share the narrowing constants); the mantissa-sum rule
     * holds per path, so align with twice the bound and check each path below. */
    int32_t m[2u * TAU_RECEPTANCE_MAX_COORDS];
    uint32_t s;
    int s_max = TAU_RECEPTANCE_SHIFT_MAX;
    for (;;) {
        tau_err_t err = tau_ctl_align(g, 2u * n, s_max, 2u * (uint64_t)TAU_RECEPTANCE_MANT_SUM_MAX,
                                      m, &s);
        if (err != TAU_OK) {
            return err;
        }
        uint64_t sf = 0, sg = 0;
        for (uint32_t i = 0; i < n; i++) {
            sf += (uint64_t)(m[i] < 0 ? -(int64_t)m[i] : m[i]);
            sg += (uint64_t)(m[n + i] < 0 ? -(int64_t)m[n + i] : m[n + i]);
        }
        if (sf < TAU_RECEPTANCE_MANT_SUM_MAX && sg < TAU_RECEPTANCE_MANT_SUM_MAX) {
            break;
        }
        s_max = (int)s - 1; /* one path too large: one bit coarser */
    }
    tau_ctl_narrow_t nw;
    tau_ctl_narrow_setup(&nw, s, INT32_MIN, INT32_MAX);
    for (uint32_t i = 0; i < TAU_RECEPTANCE_MAX_COORDS; i++) {
        c->mf[i] = (i < n) ? m[i] : 0;
        c->mg[i] = (i < n) ? m[n + i] : 0;
    }
    c->acc0 = nw.acc0;
    c->span = nw.span;
    c->t_base = nw.t_base;
    c->t_lo = nw.t_lo;
    c->mul = nw.mul;
    c->sh = nw.sh;
    c->base = nw.base;
    c->n = (uint8_t)n;
    c->u_min = cfg->u_min;
    c->u_max = cfg->u_max;
    c->cfg = cfg;
    return TAU_OK;
}

tau_err_t tau_receptance_init(tau_receptance_t *c, const tau_receptance_cfg_t *cfg,
                              int32_t *buf_f, uint32_t cap_f, int32_t *buf_g, uint32_t cap_g)
{
    if (c == NULL || cfg == NULL || buf_f == NULL || buf_g == NULL) {
        return TAU_ERR_NULL;
    }
    tau_receptance_t tmp;
    tau_err_t err = tau_delay_init(&tmp.line_f, buf_f, cap_f, cfg->delay_f, 0);
    if (err == TAU_OK) {
        err = tau_delay_init(&tmp.line_g, buf_g, cap_g, cfg->delay_g, 0);
    }
    if (err == TAU_OK) {
        err = derive(&tmp, cfg);
    }
    if (err != TAU_OK) {
        return err;
    }
    tmp.status = 0;
    *c = tmp;
    return TAU_OK;
}

void tau_receptance_reset(tau_receptance_t *c)
{
    tau_delay_reset(&c->line_f, 0);
    tau_delay_reset(&c->line_g, 0);
    c->status = 0;
}

tau_err_t tau_receptance_set_cfg(tau_receptance_t *c, const tau_receptance_cfg_t *cfg)
{
    if (c == NULL || cfg == NULL) {
        return TAU_ERR_NULL;
    }
    if (cfg->n != c->n || cfg->delay_f != c->line_f.delay || cfg->delay_g != c->line_g.delay) {
        return TAU_ERR_CONFIG;
    }
    tau_receptance_t tmp = *c;
    tau_err_t err = derive(&tmp, cfg);
    if (err != TAU_OK) {
        return err;
    }
    *c = tmp;
    return TAU_OK;
}

/* A path sum outside Q31 (rare): saturate. */
static __attribute__((noinline)) int32_t path_sat(const tau_receptance_t *c, int64_t acc)
{
    return tau_ctl_below(acc, c->t_base, c->t_lo) ? INT32_MIN : INT32_MAX;
}

/* Round and saturate one path's accumulator to Q31. */
static inline int32_t path_narrow(const tau_receptance_t *c, int64_t acc, uint32_t *st)
{
    if (tau_ctl_in_range(acc, c->span)) {
        return tau_ctl_shift(acc, c->mul, c->sh, c->base);
    }
    *st |= TAU_STATUS_SAT_ACC;
    return path_sat(c, acc);
}

tau_q31_t tau_receptance_step(tau_receptance_t *c, const tau_q31_t *q, const tau_q31_t *qd,
                              tau_q31_t u_ff)
{
    uint32_t st = 0;
    int64_t af = c->acc0, ag = c->acc0;
    uint32_t n = c->n;
    /* Exact: per path |acc| < 1.875·2^62 (mantissa-sum rule). */
    if (n == 2u) {
        af += (int64_t)qd[0] * c->mf[0];
        af += (int64_t)qd[1] * c->mf[1];
        ag += (int64_t)q[0] * c->mg[0];
        ag += (int64_t)q[1] * c->mg[1];
    } else {
        for (uint32_t i = 0; i < n; i++) {
            af += (int64_t)qd[i] * c->mf[i];
            ag += (int64_t)q[i] * c->mg[i];
        }
    }
    int32_t pf = tau_ctl_delay_step(&c->line_f, path_narrow(c, af, &st), &st);
    int32_t pg = tau_ctl_delay_step(&c->line_g, path_narrow(c, ag, &st), &st);
    /* the exact sum of the delayed partial sums and the feed-forward, clamped */
    int64_t sum = (int64_t)pf + pg + u_ff;
    int32_t u;
    if (sum > c->u_max) {
        u = c->u_max;
        st |= TAU_STATUS_SAT_OUT;
    } else if (sum < c->u_min) {
        u = c->u_min;
        st |= TAU_STATUS_SAT_OUT;
    } else {
        u = (int32_t)sum;
    }
    c->status = st;
    return u;
}
