/* tau_ctl.c — init-time helpers shared by the controllers (see tau_ctl.h). Never on a step path. */
#include "tau_ctl.h"

int64_t tau_ctl_shr_round(int64_t m, unsigned k)
{
    return tau_i64_shr_round(m, k);
}

tau_err_t tau_ctl_align(const tau_gain_t *g, unsigned n, int s_max, uint64_t sum_max, int32_t *m,
                        uint32_t *s)
{
    int s_min = TAU_GAIN_SHIFT_MAX;
    for (unsigned i = 0; i < n; i++) {
        if (g[i].m == 0) {
            continue; /* a zero gain cannot overflow: any shift is accepted */
        }
        if (tau_gain_check_acc(g[i]) != TAU_OK || g[i].m == INT32_MIN) {
            return TAU_ERR_RANGE;
        }
        if (g[i].m != 0 && g[i].s < s_min) {
            s_min = g[i].s;
        }
    }
    /* The largest gain has the smallest shift; every other gain is shifted right onto it. */
    int S = (s_min < s_max) ? s_min : s_max;
    for (; S >= TAU_GAIN_ACC_SHIFT_MIN; S--) {
        uint64_t sum = 0;
        for (unsigned i = 0; i < n; i++) {
            int64_t a = (g[i].m == 0) ? 0 : tau_ctl_shr_round(g[i].m, (unsigned)(g[i].s - S));
            sum += (uint64_t)(a < 0 ? -a : a);
        }
        if (sum < sum_max) {
            break;
        }
    }
    if (S < TAU_GAIN_ACC_SHIFT_MIN) {
        return TAU_ERR_RANGE;
    }
    for (unsigned i = 0; i < n; i++) {
        if (g[i].m == 0) {
            continue;
        }
        int64_t a = tau_ctl_shr_round(g[i].m, (unsigned)(g[i].s - S));
        if (a < TAU_CTL_MANT_MIN && a > -TAU_CTL_MANT_MIN) {
            return TAU_ERR_RANGE; /* fewer than 24 significant bits at the common shift */
        }
    }
    for (unsigned i = 0; i < n; i++) {
        m[i] = (g[i].m == 0) ? 0 : (int32_t)tau_ctl_shr_round(g[i].m, (unsigned)(g[i].s - S));
    }
    *s = (uint32_t)S;
    return TAU_OK;
}

/* v · 2^s saturated to the int64 range (v a 33-bit value, s in 1..62). */
static int64_t mul_pow2_sat(int64_t v, uint32_t s)
{
    int64_t lim = INT64_MAX >> s; /* v·2^s representable  <=>  -lim-1 <= v <= lim */
    if (v > lim) {
        return INT64_MAX;
    }
    if (v < -lim - 1) {
        return INT64_MIN;
    }
    return (int64_t)((uint64_t)v << s);
}

void tau_ctl_narrow_setup(tau_ctl_narrow_t *nw, uint32_t s, tau_q31_t lo, tau_q31_t hi)
{
    /* |acc| < 0.75·2^62 + 2^(s-1) <= 0.875·2^62, so every result r has |r| < B. */
    int64_t B = (s >= 31u) ? (((int64_t)7 << (59u - s)) + 1) : INT64_MAX;
    int64_t base = (lo > -B) ? lo : -B;
    int64_t hi_eff = (hi < B) ? hi : B;
    nw->t_lo = mul_pow2_sat(lo, s);
    if (base > hi_eff) { /* no reachable result inside [lo, hi]: always clamp */
        base = 0;
        nw->span = 0;
    } else {
        nw->span = (uint64_t)(hi_eff - base + 1) << s; /* <= (2B+1)·2^s < 2^63 */
    }
    nw->base = (int32_t)base;
    nw->t_base = (int64_t)((uint64_t)base << s); /* |base·2^s| <= max(2^61, B·2^s) <= 2^62 */
    nw->acc0 = (int64_t)(((uint64_t)1 << (s - 1u)) - (uint64_t)nw->t_base);
    if (s <= 32u) {
        nw->mul = (uint32_t)1 << (32u - s); /* s >= 5: at most 2^27 */
        nw->sh = 0;
    } else {
        nw->mul = 1;
        nw->sh = s - 32u;
    }
}
