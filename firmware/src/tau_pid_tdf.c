/* tau_pid_tdf.c — PID plus time-delayed feedback with anti-windup and bumpless gain change
 * (see tau_pid_tdf.h). */
#include "tau/tau_pid_tdf.h"

#include <stddef.h>

#include "tau_ctl.h"

#define PEND_FIRST (1u << 31) /* private pending bit: no step since init/reset */

static void gate(tau_pid_tdf_t *c);

/* The integrator is stored biased by ihi·2^32 (isum_b), and the kernels start from acc0k =
 * acc0 − ihi·m_i, so that ki·Σα = floor(isum·m_i / 2^32) = H_b·m_i + floor(L·m_i / 2^32) −
 * ihi·m_i (isum_b = H_b·2^32 + L) is UMULL + UMAAL on unsigned words, and the bound test is one
 * unsigned compare of H_b. Both are exact integer identities: every result is unchanged. */
static inline int64_t isum_of(const tau_pid_tdf_t *c)
{
    return (int64_t)((uint64_t)c->isum_b - ((uint64_t)(uint32_t)c->ihi << 32));
}

static inline void isum_set(tau_pid_tdf_t *c, int64_t v)
{
    c->isum_b = (int64_t)((uint64_t)v + ((uint64_t)(uint32_t)c->ihi << 32));
}

/* The range bound of the accumulator (see tau_ctl.h), from its two words. */
static inline uint64_t span_of(const tau_pid_tdf_t *c)
{
    return ((uint64_t)c->span_hi << 32) | c->span_lo;
}

static inline void acc0_set(tau_pid_tdf_t *c, int64_t a)
{
    c->acc0 = a;
    c->acc0k = (int64_t)((uint64_t)a - (uint64_t)((int64_t)c->ihi * (int64_t)c->m_i));
}

/* round(a · b / 2^31) for |a| <= 2^62, 0 <= b < 2^31, from the exact 96-bit product
 * a·b = H·2^32 + L: the result 2H + round(L / 2^31) fits int64 because |a·b| < 2^93. */
static int64_t mul_i64_q31(int64_t a, uint32_t b)
{
    uint64_t al = (uint32_t)(uint64_t)a;
    int64_t ah = a >> 32;
    uint64_t pl = al * b;
    int64_t H = ah * (int64_t)b + (int64_t)(pl >> 32);
    uint64_t L = (uint32_t)pl;
    return H * 2 + (int64_t)((L + ((uint64_t)1 << 30)) >> 31);
}

/* v·2^k for k >= 0 saturated to ±lim, or round(v·2^k) for k < 0. */
static int64_t scale_pow2(int64_t v, int k, int64_t lim)
{
    if (k <= 0) {
        return tau_i64_shr_round(v, (unsigned)(-k));
    }
    if (k >= 63 || v > (lim >> k) || v < -(lim >> k)) {
        return (v > 0) ? lim : (v < 0 ? -lim : 0);
    }
    return (int64_t)((uint64_t)v << k);
}

/* Validate cfg and derive every step constant into *c (c untouched on error). The integrator,
 * filter and bias are not touched. */
static tau_err_t derive(tau_pid_tdf_t *c, const tau_pid_tdf_cfg_t *cfg)
{
    if (cfg->aw != TAU_PID_TDF_AW_CONDITIONAL && cfg->aw != TAU_PID_TDF_AW_BACKCALC) {
        return TAU_ERR_CONFIG;
    }
    if (cfg->u_min > cfg->u_max || cfg->d_beta <= 0 || cfg->kb < 0) {
        return TAU_ERR_RANGE;
    }
    const tau_gain_t gv[4] = {cfg->kp, cfg->kd, cfg->ki, cfg->k0};
    for (unsigned i = 0; i < 4u; i++) {
        if (gv[i].m != 0 && (tau_gain_check_acc(gv[i]) != TAU_OK || gv[i].m == INT32_MIN)) {
            return TAU_ERR_RANGE;
        }
    }
    const tau_gain_t kp = cfg->kp, kd = cfg->kd, k0 = cfg->k0;
    int S0 = TAU_PID_TDF_SHIFT_MAX;
    if (kp.m != 0 && kp.s < S0) {
        S0 = kp.s;
    }
    if (k0.m != 0 && k0.s < S0) {
        S0 = k0.s;
    }
    int S = S0;
    int32_t m_p = 0, m_d = 0, m_0 = 0;
    uint32_t dsh = 0;
    for (; S >= TAU_GAIN_ACC_SHIFT_MIN; S--) {
        int64_t a_p = (kp.m == 0) ? 0 : tau_i64_shr_round(kp.m, (unsigned)(kp.s - S));
        int64_t a_0 = (k0.m == 0) ? 0 : tau_i64_shr_round(k0.m, (unsigned)(k0.s - S));
        int64_t a_d = 0;
        dsh = 0;
        if (kd.m != 0) {
            if (kd.s <= S) {
                a_d = kd.m;
                dsh = (uint32_t)(S - kd.s);
            } else {
                a_d = tau_i64_shr_round(kd.m, (unsigned)(kd.s - S));
            }
        }
        int64_t a_pk = a_p + a_0;
        uint64_t sum = (uint64_t)(a_pk < 0 ? -a_pk : a_pk) + (uint64_t)(a_d < 0 ? -a_d : a_d) +
                       (uint64_t)(a_0 < 0 ? -a_0 : a_0);
        if (sum < TAU_PID_TDF_MANT_SUM_MAX) {
            if ((kp.m != 0 && a_p < TAU_CTL_MANT_MIN && a_p > -TAU_CTL_MANT_MIN) ||
                (k0.m != 0 && a_0 < TAU_CTL_MANT_MIN && a_0 > -TAU_CTL_MANT_MIN) ||
                (kd.m != 0 && a_d < TAU_CTL_MANT_MIN && a_d > -TAU_CTL_MANT_MIN)) {
                return TAU_ERR_RANGE; /* fewer than 24 significant bits on the grid */
            }
            m_p = (int32_t)-a_pk;
            m_d = (int32_t)-a_d;
            m_0 = (int32_t)a_0;
            break;
        }
    }
    if (S < TAU_GAIN_ACC_SHIFT_MIN || dsh > TAU_PID_TDF_DSHIFT_MAX) {
        return TAU_ERR_RANGE;
    }
    /* ki: normalise exactly, then place its shift 2..32 above the grid (see the header). */
    int32_t pk = 0;
    uint32_t m_i = 0;
    int64_t isum_lim = (int64_t)1 << 62;
    if (cfg->ki.m != 0) {
        int64_t m = cfg->ki.m < 0 ? -(int64_t)cfg->ki.m : cfg->ki.m; /* |ki| */
        int si = cfg->ki.s;
        while (m < ((int64_t)1 << 30) && si < 94) {
            m <<= 1;
            si++;
        }
        int di = si - S;
        if (di < 2) {
            /* ki >= 2^(29-S): its mantissa on the integrator's grid, ki·2^(S+2), would not fit
             * 31 bits (a per-sample integral gain above 1/4 of the largest proportional one) */
            return TAU_ERR_RANGE;
        }
        if (di > 32) {
            return TAU_ERR_RANGE; /* ki below 2^-(s+2): beyond the integrator's resolution */
        }
        int k = 32 - di; /* 0..30 */
        pk = (cfg->ki.m > 0) ? -((int32_t)1 << k) : ((int32_t)1 << k); /* the law is −ki·Σα */
        m_i = (uint32_t)m;
        /* |ki·Σα| <= 2 output full scales: |isum| <= 2^(32+S)·2^32 / m_i (< 2^62). */
        uint64_t q = ((uint64_t)1 << 62) / m_i;
        isum_lim = (q > (((uint64_t)1 << 62) >> (S + 2))) ? ((int64_t)1 << 62)
                                                          : (int64_t)(q << (S + 2));
    }
    tau_ctl_narrow_t nw;
    tau_ctl_narrow_setup(&nw, (uint32_t)S, cfg->u_min, cfg->u_max);
    c->acc0_nb = nw.acc0;
    c->span_hi = (uint32_t)(nw.span >> 32);
    c->span_lo = (uint32_t)nw.span;
    c->t_base = nw.t_base;
    c->t_lo = nw.t_lo;
    c->mul = nw.mul; /* s <= 28: nw.sh is 0 */
    c->base = nw.base;
    c->m_p = m_p;
    c->m_d = m_d;
    c->m_0 = m_0;
    c->pk = pk;
    c->m_i = m_i;
    c->isum_lim = isum_lim;
    c->ihi = (int32_t)(isum_lim >> 32);
    c->ihi2 = 2u * (uint32_t)c->ihi;
    c->dsh = dsh;
    c->d_beta = cfg->d_beta;
    c->kb = cfg->kb;
    c->u_min = cfg->u_min;
    c->u_max = cfg->u_max;
    c->s = (uint8_t)S;
    c->aw = cfg->aw;
    c->bias_lim = (int64_t)1 << (32 + S); /* ±2 output full scales */
    return TAU_OK;
}

/* dfilt_b with nothing filtered yet: 0 plus the rounding bias. */
#define DFILT_BIAS ((int64_t)1 << 30)

static void clear_dynamic(tau_pid_tdf_t *c)
{
    c->bias = 0;
    acc0_set(c, c->acc0_nb);
    isum_set(c, 0);
    c->dfilt_b = DFILT_BIAS;
    c->df = 0;
    c->y_prev = 0;
    c->u_last = 0;
    c->status = 0;
    c->pending = PEND_FIRST;
    gate(c);
}

tau_err_t tau_pid_tdf_init(tau_pid_tdf_t *c, const tau_pid_tdf_cfg_t *cfg, int32_t *buf,
                           uint32_t capacity)
{
    if (c == NULL || cfg == NULL || buf == NULL) {
        return TAU_ERR_NULL;
    }
    tau_pid_tdf_t tmp;
    tau_err_t err = tau_delay_init(&tmp.delay, buf, capacity, cfg->delay, 0);
    if (err != TAU_OK) {
        return err;
    }
    err = derive(&tmp, cfg);
    if (err != TAU_OK) {
        return err;
    }
    clear_dynamic(&tmp);
    *c = tmp;
    return TAU_OK;
}

void tau_pid_tdf_reset(tau_pid_tdf_t *c)
{
    tau_delay_reset(&c->delay, 0);
    clear_dynamic(c);
}

/* α·m_p + df·m_d + αd·m_0 with the state's mantissas (accumulator units). */
static int64_t main_terms(const tau_pid_tdf_t *c, int32_t alpha, int32_t df, int32_t alpha_d)
{
    return (int64_t)alpha * c->m_p + (int64_t)df * c->m_d + (int64_t)alpha_d * c->m_0;
}

static int32_t last_output(const tau_pid_tdf_t *c);

tau_err_t tau_pid_tdf_set_cfg(tau_pid_tdf_t *c, const tau_pid_tdf_cfg_t *cfg)
{
    if (c == NULL || cfg == NULL) {
        return TAU_ERR_NULL;
    }
    if (cfg->delay != c->delay.delay) {
        return TAU_ERR_CONFIG;
    }
    tau_pid_tdf_t tmp = *c;
    tau_err_t err = derive(&tmp, cfg);
    if (err != TAU_OK) {
        return err;
    }
    int64_t isum = isum_of(c); /* re-biased for the new bound below */
    if ((c->pending & PEND_FIRST) == 0u) {
        /* Re-express the derivative state on the new pre-scale, then choose the bias so that
         * the new law gives the last output on the last inputs, with the integral folded in. */
        int dk = (int)tmp.dsh - (int)c->dsh;
        tmp.df = (int32_t)scale_pow2(c->df, dk, INT32_MAX);
        if (c->d_beta != TAU_Q31_MAX) {
            tmp.dfilt_b =
                scale_pow2(c->dfilt_b - DFILT_BIAS, dk, (int64_t)INT32_MAX << 31) + DFILT_BIAS;
        } else {
            /* the filter was off (its state not kept): it restarts from the current df */
            tmp.dfilt_b = (int64_t)((uint64_t)(int64_t)tmp.df << 31) + DFILT_BIAS;
        }
        int32_t alpha = tau_delay_tap(&c->delay, 0u);
        int32_t alpha_d = tau_delay_read(&c->delay);
        int64_t target = (int64_t)last_output(c) * ((int64_t)1 << tmp.s);
        int64_t bias = target - main_terms(&tmp, alpha, tmp.df, alpha_d);
        if (bias > tmp.bias_lim || bias < -tmp.bias_lim) {
            bias = (bias > 0) ? tmp.bias_lim : -tmp.bias_lim;
            tmp.pending |= TAU_STATUS_SAT_INT;
        }
        tmp.bias = bias;
        isum = 0;
        tmp.pending |= TAU_PID_TDF_STATUS_BUMPLESS;
    }
    isum_set(&tmp, isum);
    acc0_set(&tmp, tmp.acc0_nb + tmp.bias);
    gate(&tmp);
    *c = tmp;
    return TAU_OK;
}

/* acc + ki·Σα in accumulator units: adds the high 64 bits of the 96-bit isum·m_i (floor). */
static inline int64_t add_integral(int64_t acc, int64_t isum, uint32_t m_i)
{
    uint32_t lo = (uint32_t)(uint64_t)isum;
    int32_t hi = (int32_t)(uint32_t)((uint64_t)isum >> 32);
    acc += (int64_t)(((uint64_t)lo * m_i) >> 32); /* UMULL */
    return tau_ctl_smlal(acc, hi, (int32_t)m_i);   /* m_i < 2^31 */
}

/* Integrator bound (rare): clamp isum to ±isum_lim. */
static __attribute__((noinline)) int64_t isum_clamp(const tau_pid_tdf_t *c, int64_t isum)
{
    if (isum > c->isum_lim) {
        return c->isum_lim;
    }
    if (isum < -c->isum_lim) {
        return -c->isum_lim;
    }
    return isum;
}

/* True when the new isum's high word is beyond the bound (cheap test; exact clamp follows). */
static inline bool isum_out(int64_t isum, int32_t ihi, uint32_t ihi2)
{
    return (uint32_t)(isum >> 32) + (uint32_t)ihi > ihi2;
}

/* The output is outside [u_min, u_max]: clamp, and apply the anti-windup. Returns the clamped
 * output in the low word and the status bits raised in the high word. */
static __attribute__((noinline)) uint64_t saturated(tau_pid_tdf_t *c, int64_t acc, int32_t alpha)
{
    uint32_t st = TAU_STATUS_SAT_OUT;
    bool below = tau_ctl_below(acc, c->t_base, c->t_lo);
    int32_t u = below ? c->u_min : c->u_max;
    int64_t inc = (int64_t)alpha * c->pk; /* sign of the integral term's change */
    int64_t isum = isum_of(c);
    if (c->aw == TAU_PID_TDF_AW_CONDITIONAL) {
        if ((below && inc < 0) || (!below && inc > 0)) {
            st |= TAU_STATUS_SAT_INT; /* would drive u* further out: hold the integral */
        } else {
            isum += inc;
        }
    } else {
        isum += inc;
        /* bias += kb·(u − u*), in accumulator units: u*·2^s = acc_true − 2^(s−1). */
        int64_t acc_true = acc + c->t_base;
        int64_t e = (int64_t)u * ((int64_t)1 << c->s) - acc_true + ((int64_t)1 << (c->s - 1u));
        int64_t bias = c->bias + mul_i64_q31(e, (uint32_t)c->kb);
        if (bias > c->bias_lim || bias < -c->bias_lim) {
            bias = (bias > 0) ? c->bias_lim : -c->bias_lim;
        }
        if (e != 0) {
            st |= TAU_STATUS_SAT_INT;
        }
        c->bias = bias;
        acc0_set(c, c->acc0_nb + bias);
    }
    if (isum_out(isum, c->ihi, c->ihi2)) {
        int64_t cl = isum_clamp(c, isum);
        if (cl != isum) {
            st |= TAU_STATUS_SAT_INT;
        }
        isum = cl;
    }
    isum_set(c, isum);
    return ((uint64_t)st << 32) | (uint32_t)u;
}

/* First step after init/reset: no previous measurement, so d = 0. */
static __attribute__((noinline)) void first_step(tau_pid_tdf_t *c, tau_q31_t y)
{
    c->y_prev = y;
    c->pending &= ~PEND_FIRST;
}

/* df = round(dfilt / 2^31) = dfilt_b >> 31 saturated to Q31, from its two words: the saturating
 * sum hi + (hi + (lo >> 31)) (QADD on the M4), whose inner add cannot overflow. Bound: df is
 * round(dfilt / 2^31) (saturated), so the state D = dfilt / 2^31 is within 1/2 of df, or within
 * 2^(k−1) after set_cfg re-expresses both on a pre-scale 2^k larger (k <= 30), or D = df after
 * it restarts a filter that was off; each step moves D by β·(dl − df) towards dl, so D stays in
 * [−2^31 − 2^29, 2^31 + 2^29] and |hi| <= 2^30 + 2^28 + 1. Inside [−2^31, 2^31] (a convex
 * combination of the inputs and the ±1/2 rounding feedback: the usual case) only the top end
 * saturates (hi = 2^30, lo = 0 gives INT32_MAX); beyond, the result saturates, never wraps. */
static inline int32_t filt_out(int64_t dfilt_b)
{
    int32_t hi = (int32_t)(uint32_t)((uint64_t)dfilt_b >> 32);
    uint32_t lo = (uint32_t)(uint64_t)dfilt_b;
    return tau_ctl_qadd(hi, (int32_t)((uint32_t)hi + (lo >> 31)));
}

/* Every step the kernels do not take (the first one, one after set_cfg or a step with status
 * bits, while the line fills, and any step where an intermediate saturates): the whole law
 * with every check; reopens the gate. */
static __attribute__((noinline)) int32_t step_full(tau_pid_tdf_t *c, tau_q31_t r, tau_q31_t y,
                                                   int32_t y_prev_unused)
{
    (void)y_prev_unused; /* c->y_prev (the dispatch's copy of it) */
    uint32_t st = c->pending;
    if (st != 0u) {
        if (st & PEND_FIRST) {
            first_step(c, y);
        }
        c->pending = 0;
        st &= ~PEND_FIRST;
    }
    uint32_t qf = 0;
    TAU_CTL_Q_CLEAR();
    int32_t alpha = TAU_CTL_QSUB(y, r, qf);
    int32_t d = TAU_CTL_QSUB(y, c->y_prev, qf);
    c->y_prev = y;
    /* Pre-scale d by 2^dsh (kd keeps its own bits), saturating. */
    uint32_t dsh = c->dsh;
    int32_t dl = (int32_t)((uint32_t)d << dsh);
    if ((dl >> dsh) != d) {
        dl = (d < 0) ? INT32_MIN : INT32_MAX;
        st |= TAU_STATUS_SAT_ACC;
    }
    int32_t df = dl;
    if (c->d_beta != TAU_Q31_MAX) {
        /* df += β·(d − df), state kept in Q31.31 so there is no dead band. */
        int64_t f = c->dfilt_b + (int64_t)TAU_CTL_QSUB(dl, c->df, qf) * c->d_beta;
        c->dfilt_b = f;
        df = filt_out(f);
    }
    c->df = df;
    TAU_CTL_Q_READ(qf);
    st |= qf << 1; /* TAU_STATUS_SAT_ACC */
    int32_t alpha_d = tau_ctl_delay_step(&c->delay, alpha, &st);
    /* Exact: |acc| < 1.6·2^62 (mantissa sum < 2^31, |integral|, |bias| <= 2^(32+s), s <= 28). */
    int64_t isum = isum_of(c);
    int64_t acc = tau_ctl_smlal(c->acc0, alpha, c->m_p);
    acc = tau_ctl_smlal(acc, df, c->m_d);
    acc = tau_ctl_smlal(acc, alpha_d, c->m_0);
    acc = add_integral(acc, isum, c->m_i);
    int32_t u;
    if (tau_ctl_in_range(acc, span_of(c))) {
        u = tau_ctl_shift(acc, c->mul, 0u, c->base);
        isum = tau_ctl_smlal(isum, alpha, c->pk); /* forward Euler: I[n+1] = I[n] − ki·α[n] */
        if (isum_out(isum, c->ihi, c->ihi2)) {
            int64_t cl = isum_clamp(c, isum);
            if (cl != isum) {
                st |= TAU_STATUS_SAT_INT;
            }
            isum = cl;
        }
        isum_set(c, isum);
    } else {
        uint64_t rs = saturated(c, acc, alpha);
        u = (int32_t)(uint32_t)rs;
        st |= (uint32_t)(rs >> 32);
    }
    c->u_last = u;
    c->status = st;
    gate(c);
    return u;
}

/* The kernels' output left [u_min, u_max]: clamp and anti-windup as in the full step; SAT_OUT
 * closes the gate. */
static __attribute__((noinline)) int32_t kernel_saturated(tau_pid_tdf_t *c, int32_t alpha,
                                                          int64_t acc)
{
    uint64_t rs = saturated(c, acc, alpha);
    int32_t u = (int32_t)(uint32_t)rs;
    c->u_last = u;
    c->status = (uint32_t)(rs >> 32);
    c->step = step_full;
    return u;
}

/* The state from the kernels' pointer to its span_hi word (where their loads leave it). */
static inline tau_pid_tdf_t *state_of(const uint32_t *q)
{
    return (tau_pid_tdf_t *)(void *)((char *)(uintptr_t)q - offsetof(tau_pid_tdf_t, span_hi));
}

/* The kernels' new integrator sum, already stored, may be beyond its bound: clamp it as in the
 * full step; the output from the in-range accumulator (ahi:alo). */
static __attribute__((noinline)) int32_t kernel_isum(const uint32_t *q, uint32_t alo, uint32_t ahi)
{
    tau_pid_tdf_t *c = state_of(q);
    int64_t isum = isum_of(c);
    int64_t cl = isum_clamp(c, isum);
    isum_set(c, cl);
    int32_t u = tau_ctl_shift((int64_t)(((uint64_t)ahi << 32) | alo), c->mul, 0u, c->base);
    c->u_last = u;
    if (cl != isum) {
        c->status = TAU_STATUS_SAT_INT;
        c->step = step_full;
    }
    return u;
}

/* The kernels' constant and state loads on the M4: acc0k, m_p, m_d, m_0, m_i and isum_b are
 * 8 adjacent words (one LDM into r4..r11, leaving its base at span_hi), span_hi, mul, base, pk
 * and ihi2 the next 5 (one LDM from there into r6..r9 and ip, once m_p..m_i are used). GCC
 * neither forms LDM from C nor lets an asm name a register list, so the registers are bound
 * (local register variables, as GCC documents for asm operands). Elsewhere plain loads: the same
 * values. */
#if defined(__GNUC__) && defined(__thumb2__)
typedef char tau_pid_tdf_ldm_layout[(offsetof(tau_pid_tdf_t, m_p) == offsetof(tau_pid_tdf_t, acc0k) + 8u &&
                                     offsetof(tau_pid_tdf_t, m_d) == offsetof(tau_pid_tdf_t, acc0k) + 12u &&
                                     offsetof(tau_pid_tdf_t, m_0) == offsetof(tau_pid_tdf_t, acc0k) + 16u &&
                                     offsetof(tau_pid_tdf_t, m_i) == offsetof(tau_pid_tdf_t, acc0k) + 20u &&
                                     offsetof(tau_pid_tdf_t, isum_b) == offsetof(tau_pid_tdf_t, acc0k) + 24u &&
                                     offsetof(tau_pid_tdf_t, span_hi) == offsetof(tau_pid_tdf_t, acc0k) + 32u &&
                                     offsetof(tau_pid_tdf_t, mul) == offsetof(tau_pid_tdf_t, acc0k) + 36u &&
                                     offsetof(tau_pid_tdf_t, base) == offsetof(tau_pid_tdf_t, acc0k) + 40u &&
                                     offsetof(tau_pid_tdf_t, pk) == offsetof(tau_pid_tdf_t, acc0k) + 44u &&
                                     offsetof(tau_pid_tdf_t, ihi2) == offsetof(tau_pid_tdf_t, acc0k) + 48u)
                                        ? 1
                                        : -1];
#define LOAD_SUMS(q, c, a0lo, a0hi, mp, md, m0, mi, ilo, ihb)                                    \
    do {                                                                                       \
        register uint32_t l4_ __asm__("r4"), l5_ __asm__("r5"), l6_ __asm__("r6");             \
        register uint32_t l7_ __asm__("r7"), l8_ __asm__("r8"), l9_ __asm__("r9");             \
        register uint32_t l10_ __asm__("r10"), l11_ __asm__("r11");                            \
        (q) = (const uint32_t *)(const void *)&(c)->acc0k;                                     \
        __asm__("ldmia %0!, {r4, r5, r6, r7, r8, r9, r10, r11}"                                \
                : "+r"(q), "=&r"(l4_), "=&r"(l5_), "=&r"(l6_), "=&r"(l7_), "=&r"(l8_),        \
                  "=&r"(l9_), "=&r"(l10_), "=&r"(l11_)                                         \
                : "m"(*(const uint32_t(*)[8])(q)));                                            \
        (a0lo) = l4_;                                                                          \
        (a0hi) = l5_;                                                                          \
        (mp) = (int32_t)l6_;                                                                   \
        (md) = (int32_t)l7_;                                                                   \
        (m0) = (int32_t)l8_;                                                                   \
        (mi) = l9_;                                                                            \
        (ilo) = l10_;                                                                          \
        (ihb) = l11_;                                                                          \
    } while (0)
#define LOAD_NARROW(q, c, sh, mul, base, pk, ihi2)                                               \
    do {                                                                                       \
        register uint32_t l6_ __asm__("r6"), l7_ __asm__("r7"), l8_ __asm__("r8");             \
        register uint32_t l9_ __asm__("r9"), l12_ __asm__("ip");                               \
        __asm__("ldmia %5, {r6, r7, r8, r9, ip}"                                               \
                : "=r"(l6_), "=r"(l7_), "=r"(l8_), "=r"(l9_), "=r"(l12_)                       \
                : "r"(q), "m"(*(const uint32_t(*)[5])(q)));                                    \
        (sh) = l6_;                                                                            \
        (mul) = l7_;                                                                           \
        (base) = (int32_t)l8_;                                                                 \
        (pk) = (int32_t)l9_;                                                                   \
        (ihi2) = l12_;                                                                         \
    } while (0)
/* isum_b = ihb·2^32 + ilo, addressed from q (8 bytes below span_hi): one STRD */
typedef char tau_pid_tdf_isum_q[(offsetof(tau_pid_tdf_t, span_hi) == offsetof(tau_pid_tdf_t, isum_b) + 8u) ? 1 : -1];
#define STORE_ISUM(q, ilo, ihb)                                                                 \
    __asm__("strd %1, %2, [%3, #-8]"                                                           \
            : "=m"(*(uint32_t(*)[2])(uintptr_t)((q) - 2))                                      \
            : "r"(ilo), "r"(ihb), "r"(q))
#else
#define STORE_ISUM(q, ilo, ihb) (state_of(q)->isum_b = (int64_t)(((uint64_t)(ihb) << 32) | (ilo)))
#define LOAD_SUMS(q, c, a0lo, a0hi, mp, md, m0, mi, ilo, ihb)                                    \
    do {                                                                                       \
        (q) = &(c)->span_hi;                                                                   \
        (a0lo) = (uint32_t)(uint64_t)(c)->acc0k;                                               \
        (a0hi) = (uint32_t)((uint64_t)(c)->acc0k >> 32);                                       \
        (mp) = (c)->m_p;                                                                       \
        (md) = (c)->m_d;                                                                       \
        (m0) = (c)->m_0;                                                                       \
        (mi) = (c)->m_i;                                                                       \
        (ilo) = (uint32_t)(uint64_t)(c)->isum_b;                                               \
        (ihb) = (uint32_t)((uint64_t)(c)->isum_b >> 32);                                       \
    } while (0)
#define LOAD_NARROW(q, c, sh, mul, base, pk, ihi2)                                               \
    do {                                                                                       \
        (void)(q);                                                                             \
        (sh) = (c)->span_hi;                                                                   \
        (mul) = (c)->mul;                                                                      \
        (base) = (c)->base;                                                                    \
        (pk) = (c)->pk;                                                                        \
        (ihi2) = (c)->ihi2;                                                                    \
    } while (0)
#endif

#if defined(__GNUC__) && defined(__thumb2__)
#define KERNEL_ALPHA(v) register int32_t v __asm__("lr")
#else
#define KERNEL_ALPHA(v) int32_t v
#endif

/* (hi:lo) += a·b written out where a may be a register variable (an inline function's
 * parameter would be a copy, free of the binding); the same as tau_ctl_smlal_w. */
#if defined(__GNUC__) && defined(__thumb2__)
#define SMLAL_W(lo, hi, a, b) __asm__("smlal %0, %1, %2, %3" : "+r"(lo), "+r"(hi) : "r"(a), "r"(b))
#else
#define SMLAL_W(lo, hi, a, b) tau_ctl_smlal_w(&(lo), &(hi), (a), (b))
#endif

/* α = y − r, d = y − y_prev and e = d − df into *a, *d, *e: true when one of them overflows
 * int32 (the later ones are then unspecified). On the M4 SUBS and two SUBSVC in one IT block,
 * so one branch on V decides all three; elsewhere three exact overflow tests. */
static inline bool sub3_ovf(int32_t y, int32_t r, int32_t yp, int32_t df, int32_t *a, int32_t *d,
                            int32_t *e)
{
#if defined(__GNUC__) && defined(__thumb2__) && defined(__GCC_ASM_FLAG_OUTPUTS__)
    bool v;
    __asm__("subs %0, %4, %5\n\t"
            "itt vc\n\t"
            "subsvc %1, %4, %6\n\t"
            "subsvc %2, %1, %7"
            : "=&r"(*a), "=&r"(*d), "=&r"(*e), "=@ccvs"(v)
            : "r"(y), "r"(r), "r"(yp), "r"(df));
    return v;
#else
    bool o = tau_ctl_sub_ovf(y, r, a);
    o |= tau_ctl_sub_ovf(y, yp, d);
    o |= tau_ctl_sub_ovf(*d, df, e);
    return o;
#endif
}

/* The kernels' accumulator at or above span's high word: in range (the band below span), the
 * narrowing and the integrator as in the kernel; else the saturated completion. */
static __attribute__((noinline)) int32_t kernel_band(const uint32_t *q, int32_t alpha,
                                                     uint32_t alo, uint32_t ahi)
{
    tau_pid_tdf_t *c = state_of(q);
    int64_t acc = (int64_t)(((uint64_t)ahi << 32) | alo);
    if (!tau_ctl_in_range(acc, span_of(c))) {
        return kernel_saturated(c, alpha, acc);
    }
    uint32_t ilo = (uint32_t)(uint64_t)c->isum_b, ihb = (uint32_t)((uint64_t)c->isum_b >> 32);
    tau_ctl_smlal_w(&ilo, &ihb, alpha, c->pk);
    c->isum_b = (int64_t)(((uint64_t)ihb << 32) | ilo);
    if (ihb > c->ihi2) {
        return kernel_isum(q, alo, ahi);
    }
    return tau_ctl_shift(acc, c->mul, 0u, c->base);
}

/* The step while the gate is open (no pending bits, the line valid, the last status 0): the
 * same law as step_full, specialised at init on the filter (filt: d_beta != TAU_Q31_MAX) and
 * the derivative pre-scale (dshift: dsh != 0). A saturating α, d, pre-scale or filter
 * difference (where step_full would saturate and raise SAT_ACC) hands the step to step_full
 * before anything is written; the saturated output and the integrator bound go to their out-of-
 * line completions. Otherwise nothing but the state the law updates is written: no fill count,
 * no status (it is 0 already). */
static inline __attribute__((always_inline)) int32_t kernel(tau_pid_tdf_t *c, tau_q31_t r,
                                                            tau_q31_t y, tau_q31_t y_prev,
                                                            const bool filt, const bool dshift)
{
    int32_t a0, d, df;
    int32_t dl;
    if (filt && !dshift) {
        int32_t e, beta;
        TAU_CTL_LDRD(df, beta, c, df, d_beta);
        if (sub3_ovf(y, r, y_prev, df, &a0, &d, &e)) {
            return step_full(c, r, y, y_prev);
        }
        uint32_t flo, fhi;
        TAU_CTL_LD64W(flo, fhi, c, dfilt_b);
        tau_ctl_smlal_w(&flo, &fhi, e, beta);
        TAU_CTL_ST64W(flo, fhi, c, dfilt_b);
        df = filt_out((int64_t)(((uint64_t)fhi << 32) | flo));
    } else {
        if (tau_ctl_sub_ovf(y, r, &a0) || tau_ctl_sub_ovf(y, y_prev, &d)) {
            return step_full(c, r, y, y_prev);
        }
        dl = d;
        if (dshift) {
            uint32_t dsh = c->dsh;
            dl = (int32_t)((uint32_t)d << dsh);
            if ((dl >> dsh) != d) {
                return step_full(c, r, y, y_prev);
            }
        }
        if (filt) {
            int32_t e, beta;
            TAU_CTL_LDRD(df, beta, c, df, d_beta);
            if (tau_ctl_sub_ovf(dl, df, &e)) {
                return step_full(c, r, y, y_prev);
            }
            uint32_t flo, fhi;
            TAU_CTL_LD64W(flo, fhi, c, dfilt_b);
            tau_ctl_smlal_w(&flo, &fhi, e, beta);
            TAU_CTL_ST64W(flo, fhi, c, dfilt_b);
            df = filt_out((int64_t)(((uint64_t)fhi << 32) | flo));
        } else {
            df = dl;
        }
    }
    TAU_CTL_STRD(y, df, c, y_prev, df);
    /* α stays live across both LDMs (r4..r11, then r6..r9 and ip): kept in lr on the M4 */
    KERNEL_ALPHA(alpha) = a0;
    int32_t alpha_d;
    TAU_CTL_DELAY_STEP_VALID(alpha_d, c, delay, alpha);
    const uint32_t *q;
    uint32_t alo, ahi, ilo, ihb, m_i;
    int32_t m_p, m_d, m_0;
    LOAD_SUMS(q, c, alo, ahi, m_p, m_d, m_0, m_i, ilo, ihb);
    /* from here on the state is addressed from q (at span_hi): c need not stay live across the
     * loads */
    SMLAL_W(alo, ahi, alpha, m_p);
    tau_ctl_smlal_w(&alo, &ahi, df, m_d);
    tau_ctl_smlal_w(&alo, &ahi, alpha_d, m_0);
    /* + ki·Σα: UMULL + UMAAL on the biased integrator (see isum_of), exact */
    uint32_t xlo = (uint32_t)(((uint64_t)ilo * m_i) >> 32), xhi = alo;
    tau_ctl_umaal(&xlo, &xhi, ihb, m_i);
    alo = xlo;
    ahi += xhi;
    /* in range iff acc < span: certainly when the high word is below span's, the rest (the
     * band of one high word, and beyond) is decided exactly out of line */
    uint32_t span_hi, mul, ihi2;
    int32_t base, pk;
    LOAD_NARROW(q, c, span_hi, mul, base, pk, ihi2);
    if (ahi >= span_hi) {
        return kernel_band(q, alpha, alo, ahi);
    }
    /* forward Euler: I[n+1] = I[n] − ki·α[n], on the two words */
    SMLAL_W(ilo, ihb, alpha, pk);
    STORE_ISUM(q, ilo, ihb);
    if (ihb > ihi2) { /* beyond the bound (cheap test; kernel_isum clamps exactly) */
        return kernel_isum(q, alo, ahi);
    }
    return (int32_t)(ahi * mul + (uint32_t)(((uint64_t)alo * mul) >> 32) + (uint32_t)base);
    /* u_last is not stored: see last_output() */
}

static __attribute__((noinline)) int32_t kernel_f0(tau_pid_tdf_t *c, tau_q31_t r, tau_q31_t y,
                                                   tau_q31_t y_prev)
{
    return kernel(c, r, y, y_prev, true, false);
}

static __attribute__((noinline)) int32_t kernel_fs(tau_pid_tdf_t *c, tau_q31_t r, tau_q31_t y,
                                                   tau_q31_t y_prev)
{
    return kernel(c, r, y, y_prev, true, true);
}

static __attribute__((noinline)) int32_t kernel_n0(tau_pid_tdf_t *c, tau_q31_t r, tau_q31_t y,
                                                   tau_q31_t y_prev)
{
    return kernel(c, r, y, y_prev, false, false);
}

static __attribute__((noinline)) int32_t kernel_ns(tau_pid_tdf_t *c, tau_q31_t r, tau_q31_t y,
                                                   tau_q31_t y_prev)
{
    return kernel(c, r, y, y_prev, false, true);
}

/* A step with the gate open but the last status not 0 (the step after one that raised a bit,
 * e.g. the BUMPLESS step after set_cfg): the status goes back to 0 and the kernel runs, its
 * rare paths writing the status as they do. The kernel's early hand-over to step_full happens
 * before it writes anything, and step_full does not read the last status. */
#define KERNEL_CLEAR(name, k)                                                                  \
    static __attribute__((noinline)) int32_t name(tau_pid_tdf_t *c, tau_q31_t r, tau_q31_t y,   \
                                                  tau_q31_t y_prev)                            \
    {                                                                                          \
        c->status = 0u;                                                                        \
        c->step = k;                                                                           \
        return k(c, r, y, y_prev);                                                             \
    }
KERNEL_CLEAR(kernel_f0_clear, kernel_f0)
KERNEL_CLEAR(kernel_fs_clear, kernel_fs)
KERNEL_CLEAR(kernel_n0_clear, kernel_n0)
KERNEL_CLEAR(kernel_ns_clear, kernel_ns)

/* Select the next step: while nothing is pending and the line is valid a kernel (through its
 * status-clearing entry when the last status was not 0), else step_full. */
static void gate(tau_pid_tdf_t *c)
{
    const bool clear = c->status != 0u;
    if (c->pending != 0u || !c->delay.valid) {
        c->step = step_full;
    } else if (c->d_beta != TAU_Q31_MAX) {
        if (c->dsh != 0u) {
            c->step = clear ? kernel_fs_clear : kernel_fs;
        } else {
            c->step = clear ? kernel_f0_clear : kernel_f0;
        }
    } else if (c->dsh != 0u) {
        c->step = clear ? kernel_ns_clear : kernel_ns;
    } else {
        c->step = clear ? kernel_n0_clear : kernel_n0;
    }
}

/* The output of the last step, u[n] (set_cfg's bumpless target). The kernels do not store it:
 * while the gate is open with the status 0, the last step ended in range with a plain
 * integrator increment (any clamp, saturation or bound sets a status bit, which closes the
 * gate or selects a status-clearing entry; init, reset and set_cfg close it too), so u[n] is
 * the narrowed sum of its terms, recomputed here from the state that step left: α[n] and
 * α[n−N] in the line, df[n], and Σα before the increment. Otherwise the step that raised the
 * bit, or step_full, stored it. */
static int32_t last_output(const tau_pid_tdf_t *c)
{
    if (c->step == step_full || c->status != 0u) {
        return c->u_last;
    }
    int32_t alpha = tau_delay_tap(&c->delay, 0u);
    int32_t alpha_d = tau_delay_read(&c->delay);
    int64_t isum = (int64_t)((uint64_t)isum_of(c) - (uint64_t)((int64_t)alpha * c->pk));
    int64_t acc = tau_ctl_smlal(c->acc0, alpha, c->m_p);
    acc = tau_ctl_smlal(acc, c->df, c->m_d);
    acc = tau_ctl_smlal(acc, alpha_d, c->m_0);
    acc = add_integral(acc, isum, c->m_i);
    return tau_ctl_shift(acc, c->mul, 0u, c->base);
}

#if defined(__GNUC__) && defined(__thumb2__)
/* A tail call through c->step in two instructions, handing it y_prev (the next word) in r3; the
 * same as the C form below. */
typedef char tau_pid_tdf_step_first[(offsetof(tau_pid_tdf_t, step) == 0u &&
                                     offsetof(tau_pid_tdf_t, y_prev) == 4u) ? 1 : -1];
#pragma GCC diagnostic push
#pragma GCC diagnostic ignored "-Wunused-parameter"
__attribute__((naked)) tau_q31_t tau_pid_tdf_step(tau_pid_tdf_t *c, tau_q31_t r, tau_q31_t y)
{
    __asm__("ldrd ip, r3, [r0]\n\t"
            "bx ip");
}
#pragma GCC diagnostic pop
#else
tau_q31_t tau_pid_tdf_step(tau_pid_tdf_t *c, tau_q31_t r, tau_q31_t y)
{
    return c->step(c, r, y, c->y_prev);
}
#endif
