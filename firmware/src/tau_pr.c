/* tau_pr.c — proportional-retarded control, Eq. (42) and the general form of Eq. (4)
 * (see tau_pr.h). */
#include "tau/tau_pr.h"

#include <stddef.h>

#include "tau_ctl.h"

/* Lines: distinct delayed states in order of first appearance in cfg->d[]. Writes the line of
 * each term and the source of each line; returns the number of lines. cfg must be in range. */
static uint32_t map_lines(const tau_pr_cfg_t *cfg, uint8_t *d_line, uint8_t *line_src)
{
    uint32_t n_lines = 0;
    for (uint32_t j = 0; j < cfg->n_delayed; j++) {
        uint32_t l = 0;
        while (l < n_lines && line_src[l] != cfg->d[j].src) {
            l++;
        }
        if (l == n_lines) {
            line_src[n_lines++] = cfg->d[j].src;
        }
        d_line[j] = (uint8_t)l;
    }
    return n_lines;
}

static tau_err_t check_shape(const tau_pr_cfg_t *cfg)
{
    if (cfg->n_states == 0u || cfg->n_states > TAU_PR_MAX_STATES ||
        cfg->n_delayed > TAU_PR_MAX_DELAYED) {
        return TAU_ERR_CONFIG;
    }
    for (uint32_t j = 0; j < cfg->n_delayed; j++) {
        if (cfg->d[j].src >= cfg->n_states) {
            return TAU_ERR_RANGE;
        }
    }
    return TAU_OK;
}

uint32_t tau_pr_lines(const tau_pr_cfg_t *cfg)
{
    if (cfg == NULL || check_shape(cfg) != TAU_OK) {
        return 0;
    }
    uint8_t d_line[TAU_PR_MAX_DELAYED];
    uint8_t line_src[TAU_PR_MAX_DELAYED];
    return map_lines(cfg, d_line, line_src);
}

/* The Eq. (42) kernel of tau_pr_step (4 states, no gain on e2, one delayed term on e1) neither
 * updates the line's fill count nor writes the status: it runs only while the line is valid and
 * the last status was 0 (the gate); every other step, and every step of another shape, is
 * step_generic, which reopens the gate. */
static void gate(tau_pr_t *c)
{
    c->gate = (uint8_t)(c->fast && c->status == 0u && c->line[0].valid);
}

/* Gains, limits and the narrowing constants into *c (c untouched on error); c->line[] and
 * c->status must be set. */
static tau_err_t derive(tau_pr_t *c, const tau_pr_cfg_t *cfg)
{
    tau_err_t err = check_shape(cfg);
    if (err != TAU_OK) {
        return err;
    }
    if (cfg->u_min > cfg->u_max) {
        return TAU_ERR_RANGE;
    }
    tau_gain_t g[TAU_PR_MAX_STATES + TAU_PR_MAX_DELAYED];
    unsigned n = 0;
    for (uint32_t i = 0; i < cfg->n_states; i++) {
        g[n++] = cfg->k[i];
    }
    for (uint32_t j = 0; j < cfg->n_delayed; j++) {
        g[n++] = cfg->d[j].r;
    }
    int32_t m[TAU_PR_MAX_STATES + TAU_PR_MAX_DELAYED];
    uint32_t s;
    err = tau_ctl_align(g, n, TAU_PR_SHIFT_MAX, TAU_PR_MANT_SUM_MAX, m, &s);
    if (err != TAU_OK) {
        return err;
    }
    tau_ctl_narrow_t nw;
    tau_ctl_narrow_setup(&nw, s, cfg->u_min, cfg->u_max);
    for (uint32_t i = 0; i < TAU_PR_MAX_STATES; i++) {
        c->k_m[i] = (i < cfg->n_states) ? m[i] : 0;
    }
    for (uint32_t j = 0; j < TAU_PR_MAX_DELAYED; j++) {
        c->d_m[j] = (j < cfg->n_delayed) ? m[cfg->n_states + j] : 0;
        c->d_tap[j] = (j < cfg->n_delayed) ? cfg->d[j].delay : 0u;
    }
    c->acc0 = nw.acc0;
    c->span = nw.span;
    c->t_base = nw.t_base;
    c->t_lo = nw.t_lo;
    c->mul = nw.mul;
    c->sh = nw.sh;
    c->base = nw.base;
    c->u_min = cfg->u_min;
    c->u_max = cfg->u_max;
    /* The Eq. (42) shape, decided on the gains in use (set_cfg may change k_m[1]). */
    c->fast = (uint8_t)(cfg->n_states == 4u && cfg->n_delayed == 1u && cfg->d[0].src == 0u &&
                        c->k_m[1] == 0);
    c->r0 = c->d_m[0];
    gate(c);
    return TAU_OK;
}

tau_err_t tau_pr_init(tau_pr_t *c, const tau_pr_cfg_t *cfg, int32_t *const bufs[],
                      const uint32_t caps[])
{
    if (c == NULL || cfg == NULL) {
        return TAU_ERR_NULL;
    }
    tau_err_t err = check_shape(cfg);
    if (err != TAU_OK) {
        return err;
    }
    tau_pr_t tmp;
    uint32_t n_lines = map_lines(cfg, tmp.d_line, tmp.line_src);
    if (n_lines > 0u && (bufs == NULL || caps == NULL)) {
        return TAU_ERR_NULL;
    }
    for (uint32_t l = 0; l < n_lines; l++) {
        uint32_t longest = 0;
        for (uint32_t j = 0; j < cfg->n_delayed; j++) {
            if (tmp.d_line[j] == l && cfg->d[j].delay > longest) {
                longest = cfg->d[j].delay;
            }
        }
        err = tau_delay_init(&tmp.line[l], bufs[l], caps[l], longest, 0);
        if (err != TAU_OK) {
            return err;
        }
    }
    tmp.status = 0;
    err = derive(&tmp, cfg);
    if (err != TAU_OK) {
        return err;
    }
    tmp.n_states = cfg->n_states;
    tmp.n_del = cfg->n_delayed;
    tmp.n_lines = (uint8_t)n_lines;
    *c = tmp;
    return TAU_OK;
}

void tau_pr_reset(tau_pr_t *c)
{
    for (uint32_t l = 0; l < c->n_lines; l++) {
        tau_delay_reset(&c->line[l], 0);
    }
    c->status = 0;
    gate(c);
}

tau_err_t tau_pr_set_cfg(tau_pr_t *c, const tau_pr_cfg_t *cfg)
{
    if (c == NULL || cfg == NULL) {
        return TAU_ERR_NULL;
    }
    if (cfg->n_states != c->n_states || cfg->n_delayed != c->n_del) {
        return TAU_ERR_CONFIG;
    }
    for (uint32_t j = 0; j < cfg->n_delayed; j++) {
        if (cfg->d[j].src != c->line_src[c->d_line[j]] || cfg->d[j].delay != c->d_tap[j]) {
            return TAU_ERR_CONFIG;
        }
    }
    tau_pr_t tmp = *c;
    tau_err_t err = derive(&tmp, cfg);
    if (err != TAU_OK) {
        return err;
    }
    *c = tmp;
    return TAU_OK;
}

/* The clamped output (out of line: the rare case). */
static __attribute__((noinline)) int32_t clamp_side(const tau_pr_t *c, int64_t acc)
{
    return tau_ctl_below(acc, c->t_base, c->t_lo) ? c->u_min : c->u_max;
}

/* Narrow and clamp the accumulator, raising SAT_OUT into *st when clamped. */
static inline int32_t narrow(const tau_pr_t *c, int64_t acc, uint32_t *st)
{
    if (tau_ctl_in_range(acc, c->span)) {
        return tau_ctl_shift(acc, c->mul, c->sh, c->base);
    }
    *st |= TAU_STATUS_SAT_OUT;
    return clamp_side(c, acc);
}

/* Every shape and every step the kernel does not take: loops over the states, the lines and
 * the delayed terms, with the fill bookkeeping; reopens the gate. */
static __attribute__((noinline)) int32_t step_generic(tau_pr_t *c, const tau_q31_t *x)
{
    uint32_t st = 0;
    int64_t acc = c->acc0;
    for (uint32_t i = 0; i < c->n_states; i++) {
        acc += (int64_t)x[i] * c->k_m[i];
    }
    for (uint32_t l = 0; l < c->n_lines; l++) {
        tau_delay_push(&c->line[l], x[c->line_src[l]]);
        if (!c->line[l].valid) {
            st |= TAU_STATUS_DELAY_FILL;
        }
    }
    for (uint32_t j = 0; j < c->n_del; j++) {
        acc += (int64_t)tau_delay_tap(&c->line[c->d_line[j]], c->d_tap[j]) * c->d_m[j];
    }
    int32_t u = narrow(c, acc, &st);
    c->status = st;
    gate(c);
    return u;
}

/* The kernel's output left [u_min, u_max]: clamp, raise SAT_OUT and close the gate (the next
 * step, generic, writes its own status). */
static __attribute__((noinline)) int32_t kernel_clamped(tau_pr_t *c, int64_t acc)
{
    c->status = TAU_STATUS_SAT_OUT;
    c->gate = 0;
    return clamp_side(c, acc);
}

tau_q31_t tau_pr_step(tau_pr_t *c, const tau_q31_t *x)
{
    if (c->gate == 0u) {
        return step_generic(c, x);
    }
    /* The Eq. (42) kernel, gate open: states (e1, e2, e3, e4), no gain on e2, one delayed term
     * on e1, the line valid, the status already 0. Exact; |acc| < 1.875·2^62 by the
     * mantissa-sum rule. Same sum as step_generic (exact integer terms, any order). */
    int64_t acc;
    int32_t k0, k2, k3, r0, e1, e2, e3, e4;
    TAU_CTL_LD64(acc, c, acc0);
    TAU_CTL_LDRD(r0, k0, c, r0, k_m[0]);
    TAU_CTL_LDRD(k2, k3, c, k_m[2], k_m[3]);
    TAU_CTL_LDRD_IDX(e1, e2, x, 0);
    TAU_CTL_LDRD_IDX(e3, e4, x, 2);
    (void)e2;
    acc += (int64_t)e1 * k0;
    acc += (int64_t)e3 * k2;
    acc += (int64_t)e4 * k3;
    int32_t e1_del;
    TAU_CTL_DELAY_STEP_VALID(e1_del, c, line[0], e1);
    acc += (int64_t)e1_del * r0;
    uint64_t span;
    TAU_CTL_LD64(span, c, span);
    if (!tau_ctl_in_range(acc, span)) {
        return kernel_clamped(c, acc);
    }
    uint32_t mul, sh;
    TAU_CTL_LDRD(mul, sh, c, mul, sh);
    return tau_ctl_shift(acc, mul, sh, c->base);
}

static tau_err_t neg_gain(tau_gain_t g, tau_gain_t *out)
{
    if (g.m == INT32_MIN) {
        return TAU_ERR_RANGE;
    }
    out->m = -g.m;
    out->s = g.s;
    return TAU_OK;
}

tau_err_t tau_pr_cfg_eq42(tau_pr_cfg_t *cfg, tau_gain_t kp, tau_gain_t kr, tau_gain_t alpha1,
                          tau_gain_t alpha2, uint32_t delay, tau_q31_t u_min, tau_q31_t u_max)
{
    if (cfg == NULL) {
        return TAU_ERR_NULL;
    }
    tau_pr_cfg_t t = {0};
    t.n_states = 4;
    t.n_delayed = 1;
    tau_err_t err = neg_gain(kp, &t.k[0]);
    if (err == TAU_OK) {
        err = neg_gain(alpha1, &t.k[2]);
    }
    if (err == TAU_OK) {
        err = neg_gain(alpha2, &t.k[3]);
    }
    if (err != TAU_OK) {
        return err;
    }
    t.k[1].m = 0;
    t.k[1].s = kp.s;
    t.d[0].r = kr;
    t.d[0].src = 0;
    t.d[0].delay = delay;
    t.u_min = u_min;
    t.u_max = u_max;
    *cfg = t;
    return TAU_OK;
}
