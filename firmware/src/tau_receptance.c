/* tau_receptance.c — rank-one delayed state feedback, Araujo et al. 2021 Eq. (2)
 * (see tau_receptance.h). */
#include "tau/tau_receptance.h"

#include <stddef.h>

#include "tau_ctl.h"

static void gate(tau_receptance_t *c);

/* c->line_f, c->line_g and c->status must be set. */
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
    uint8_t nosat;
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
            /* no input can saturate a path sum (see kernel2) */
            nosat = (uint8_t)(sf < ((uint64_t)1 << s) && sg < ((uint64_t)1 << s));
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
    /* Both path sums are in Q31 iff accb < span; for s <= 30 span = 2^(32+s), i.e. the high word
     * shifted right by s is 0; for s >= 31 no path sum can leave Q31 (|Σ x·m| <= 0.75·2^62) and
     * accb < 2^63, so the high word shifted right by 31 is 0 (tau_ctl.h, headroom). */
    c->tsh = (s <= 30u) ? s : 31u;
    c->n = (uint8_t)n;
    c->nosat = nosat;
    c->u_min = cfg->u_min;
    c->u_max = cfg->u_max;
    c->u_range = (uint32_t)cfg->u_max - (uint32_t)cfg->u_min;
    gate(c);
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
    tmp.status = 0;
    if (err == TAU_OK) {
        err = derive(&tmp, cfg);
    }
    if (err != TAU_OK) {
        return err;
    }
    *c = tmp;
    return TAU_OK;
}

void tau_receptance_reset(tau_receptance_t *c)
{
    tau_delay_reset(&c->line_f, 0);
    tau_delay_reset(&c->line_g, 0);
    c->status = 0;
    gate(c);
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

/* The step from the two path accumulators (af, c->acc_g) on: narrow (saturating), the lines with their fill
 * bookkeeping, the exact output sum and clamp; writes the status and reopens the gate. */
static __attribute__((noinline)) int32_t step_from_acc(tau_receptance_t *c, tau_q31_t u_ff,
                                                       int64_t af)
{
    uint32_t st = 0;
    int64_t ag = c->acc_g;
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
    gate(c);
    return u;
}

/* Any n, any step. */
static __attribute__((noinline)) int32_t step_generic(tau_receptance_t *c, const tau_q31_t *q,
                                                      const tau_q31_t *qd, tau_q31_t u_ff)
{
    int64_t af = c->acc0, ag = c->acc0;
    uint32_t n = c->n;
    /* Exact: per path |acc| < 1.875·2^62 (mantissa-sum rule). */
    for (uint32_t i = 0; i < n; i++) {
        af += (int64_t)qd[i] * c->mf[i];
        ag += (int64_t)q[i] * c->mg[i];
    }
    c->acc_g = ag;
    return step_from_acc(c, u_ff, af);
}

/* The kernel's output: pf + pg + u_ff overflowed int32 on the way or left [u_min, u_max]. The
 * exact sum, clamped; a clamp raises SAT_OUT and closes the gate. */
static __attribute__((noinline)) int32_t kernel_out(tau_receptance_t *c, int32_t pf, int32_t pg,
                                                    tau_q31_t u_ff)
{
    int64_t sum = (int64_t)pf + pg + u_ff;
    if (sum >= c->u_min && sum <= c->u_max) {
        return (int32_t)sum; /* an intermediate overflow only: in range, status stays 0 */
    }
    c->status = TAU_STATUS_SAT_OUT;
    c->step = step_generic;
    return (sum > c->u_max) ? c->u_max : c->u_min;
}

/* The two-coordinate kernel, run while its gate is open: n = 2, both lines valid with one head
 * (equal capacities), the last status 0. It updates neither the fill counts nor the status
 * unless it clamps; a saturating path sum falls back to the generic step before anything is
 * written. Specialised on the common shift s at init (see gate()):
 *   big:   s > 32, the narrowing is a shift of the high word (mul = 1);
 *   else   s <= 32, a multiply of both words (sh = 0); tau_ctl_shift() computes both.
 *   check: a path sum can leave Q31. It cannot when each path's Σ|m| <= 2^s − 1 (the path
 *          gains sum to less than one: |Σ x·m| <= (2^s − 1)·2^31, so the rounded sum lies in
 *          [−2^31 + 2^(31−s) − 1/2, 2^31 − 2^(31−s) + 1/2], inside Q31 for s <= 31; for s >= 32
 *          the mantissa-sum rule already gives it), and then the test is left out. */
static inline __attribute__((always_inline)) int32_t kernel2(tau_receptance_t *c,
                                                             const tau_q31_t *q,
                                                             const tau_q31_t *qd, tau_q31_t u_ff,
                                                             const bool big, const bool check)
{
    int64_t af, ag;
    int32_t mf0, mf1, mg0, mg1, qd0, qd1, q0, q1;
    TAU_CTL_LD64(af, c, acc0);
    TAU_CTL_LDRD(mf0, mf1, c, mf[0], mf[1]);
    TAU_CTL_LDRD_IDX(qd0, qd1, qd, 0);
    af += (int64_t)qd0 * mf0; /* exact: per path |acc| < 1.875·2^62 */
    af += (int64_t)qd1 * mf1;
    TAU_CTL_LD64(ag, c, acc0);
    TAU_CTL_LDRD(mg0, mg1, c, mg[0], mg[1]);
    TAU_CTL_LDRD_IDX(q0, q1, q, 0);
    ag += (int64_t)q0 * mg0;
    ag += (int64_t)q1 * mg1;
    int32_t base;
    uint32_t tsh;
    TAU_CTL_LDRD(base, tsh, c, base, tsh);
    /* both in range <=> (hi_f | hi_g) >> tsh == 0, the same test as acc < span (see derive) */
    if (check && ((((uint64_t)af | (uint64_t)ag) >> 32) >> tsh) != 0u) {
        /* a path saturates (nothing written yet): the generic step from these sums */
        c->acc_g = ag;
        return step_from_acc(c, u_ff, af);
    }
    int32_t xf, xg;
    if (big) { /* mul = 1: floor(accb / 2^s) = hi >> (s - 32) */
        uint32_t sh = c->sh;
        xf = (int32_t)(((uint32_t)((uint64_t)af >> 32) >> sh) + (uint32_t)base);
        xg = (int32_t)(((uint32_t)((uint64_t)ag >> 32) >> sh) + (uint32_t)base);
    } else { /* sh = 0: floor(accb / 2^s) = hi·2^(32-s) + floor(lo·2^(32-s) / 2^32) */
        uint32_t mul = c->mul;
        xf = tau_ctl_shift(af, mul, 0u, base);
        xg = tau_ctl_shift(ag, mul, 0u, base);
    }
    /* push both lines with the shared head, read both delayed partial sums */
    int32_t *buf_f, *buf_g;
    uint32_t mask, head, nf, ng, unused;
    TAU_CTL_LDRD(buf_f, mask, c, line_f.buf, line_f.mask);
    TAU_CTL_LDRD(head, nf, c, line_f.head, line_f.delay);
    TAU_CTL_LDRD(buf_g, unused, c, line_g.buf, line_g.mask);
    TAU_CTL_LDRD(unused, ng, c, line_g.head, line_g.delay);
    (void)unused;
    head = (head + 1u) & mask;
    c->line_f.head = head;
    c->line_g.head = head;
    buf_f[head] = xf;
    buf_g[head] = xg;
    int32_t pf = buf_f[(head - nf) & mask];
    int32_t pg = buf_g[(head - ng) & mask];
    /* the exact sum pf + pg + u_ff in [u_min, u_max]: no int32 overflow on the way and one
     * unsigned range compare; otherwise kernel_out does it in 64 bits */
    int32_t s1, s2;
    tau_q31_t u_min;
    uint32_t u_range;
    TAU_CTL_LDRD(u_min, u_range, c, u_min, u_range);
    if (tau_ctl_add_ovf(pf, pg, &s1) || tau_ctl_add_ovf(s1, u_ff, &s2) ||
        (uint32_t)s2 - (uint32_t)u_min > u_range) {
        return kernel_out(c, pf, pg, u_ff);
    }
    return s2;
}

static __attribute__((noinline)) int32_t kernel2_check(tau_receptance_t *c, const tau_q31_t *q,
                                                       const tau_q31_t *qd, tau_q31_t u_ff)
{
    return kernel2(c, q, qd, u_ff, false, true);
}

static __attribute__((noinline)) int32_t kernel2_mid(tau_receptance_t *c, const tau_q31_t *q,
                                                     const tau_q31_t *qd, tau_q31_t u_ff)
{
    return kernel2(c, q, qd, u_ff, false, false);
}

static __attribute__((noinline)) int32_t kernel2_big(tau_receptance_t *c, const tau_q31_t *q,
                                                     const tau_q31_t *qd, tau_q31_t u_ff)
{
    return kernel2(c, q, qd, u_ff, true, false);
}

/* Select the next step: a kernel while the gate is open, else the generic step. The kernel
 * advances one head for both lines, so it needs equal capacities (which keep the heads equal:
 * both start at 0 and move once per step). */
static void gate(tau_receptance_t *c)
{
    bool open = c->n == 2u && c->status == 0u && c->line_f.valid && c->line_g.valid &&
                c->line_f.mask == c->line_g.mask && c->line_f.head == c->line_g.head;
    if (!open) {
        c->step = step_generic;
    } else if (c->sh != 0u) {
        c->step = kernel2_big; /* s > 32 */
    } else if (c->nosat) {
        c->step = kernel2_mid; /* s <= 32, no path sum can saturate */
    } else {
        c->step = kernel2_check; /* s <= 32 */
    }
}

#if defined(__GNUC__) && defined(__thumb2__)
/* A tail call through c->step in two instructions (GCC saves a register around an indirect
 * tail call with four arguments). The same as the C form below; step is the first member. */
typedef char tau_receptance_step_first[(offsetof(tau_receptance_t, step) == 0u) ? 1 : -1];
#pragma GCC diagnostic push
#pragma GCC diagnostic ignored "-Wunused-parameter"
__attribute__((naked)) tau_q31_t tau_receptance_step(tau_receptance_t *c, const tau_q31_t *q,
                                                     const tau_q31_t *qd, tau_q31_t u_ff)
{
    __asm__("ldr ip, [r0]\n\t"
            "bx ip");
}
#pragma GCC diagnostic pop
#else
tau_q31_t tau_receptance_step(tau_receptance_t *c, const tau_q31_t *q, const tau_q31_t *qd,
                              tau_q31_t u_ff)
{
    return c->step(c, q, qd, u_ff);
}
#endif
