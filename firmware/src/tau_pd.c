/* tau_pd.c — PD with saturated delayed force (see tau_pd.h). */
#include "tau/tau_pd.h"

#include <stddef.h>

#include "tau_ctl.h"
#include "tau_pd_fast.h"

/* tanh(k/32) in Q31, k = 0..385, round to nearest, capped at INT32_MAX. Generated with
 *   python3 -c "import math; print([min(2**31-1, math.floor(math.tanh(k/32)*2**31+0.5))
 *               for k in range(386)])"
 * and checked against tanh() through tau_pd_tanh by tests/firmware/test_tau_pd.c. */
static const int32_t tanh_tab[386] = {
    0, 67087027, 134043238, 200738834, 267046038, 332840059,
    398000016, 462409793, 525958823, 588542781, 650064194, 710432940,
    769566653, 827391017, 883839965, 938855767, 992389039, 1044398644,
    1094851532, 1143722488, 1190993835, 1236655069, 1280702458, 1323138607,
    1363971989, 1403216471, 1440890820, 1477018219, 1511625774, 1544744046,
    1576406585, 1606649491, 1635510996, 1663031067, 1689251036, 1714213263,
    1737960815, 1760537185, 1781986033, 1802350947, 1821675246, 1840001788,
    1857372819, 1873829831, 1889413451, 1904163334, 1918118093, 1931315227,
    1943791074, 1955580771, 1966718233, 1977236130, 1987165888, 1996537682,
    2005380453, 2013721914, 2021588576, 2029005763, 2035997648, 2042587275,
    2048796596, 2054646501, 2060156855, 2065346536, 2070233464, 2074834649,
    2079166216, 2083243450, 2087080830, 2090692061, 2094090114, 2097287257,
    2100295089, 2103124571, 2105786059, 2108289334, 2110643629, 2112857658,
    2114939645, 2116897344, 2118738072, 2120468724, 2122095801, 2123625428,
    2125063379, 2126415091, 2127685686, 2128879988, 2130002540, 2131057616,
    2132049242, 2132981208, 2133857079, 2134680210, 2135453758, 2136180694,
    2136863812, 2137505741, 2138108952, 2138675772, 2139208386, 2139708851,
    2140179101, 2140620954, 2141036119, 2141426204, 2141792720, 2142137087,
    2142460640, 2142764634, 2143050249, 2143318595, 2143570713, 2143807583,
    2144030125, 2144239206, 2144435637, 2144620183, 2144793563, 2144956451,
    2145109482, 2145253251, 2145388318, 2145515209, 2145634419, 2145746413,
    2145851627, 2145950471, 2146043330, 2146130567, 2146212522, 2146289514,
    2146361844, 2146429794, 2146493629, 2146553598, 2146609936, 2146662861,
    2146712581, 2146759290, 2146803170, 2146844392, 2146883117, 2146919496,
    2146953672, 2146985778, 2147015939, 2147044273, 2147070891, 2147095897,
    2147119387, 2147141455, 2147162186, 2147181661, 2147199956, 2147217143,
    2147233289, 2147248457, 2147262705, 2147276091, 2147288666, 2147300479,
    2147311576, 2147322001, 2147331794, 2147340994, 2147349637, 2147357756,
    2147365383, 2147372548, 2147379279, 2147385602, 2147391543, 2147397123,
    2147402365, 2147407290, 2147411916, 2147416262, 2147420345, 2147424180,
    2147427783, 2147431167, 2147434347, 2147437334, 2147440140, 2147442776,
    2147445252, 2147447579, 2147449764, 2147451817, 2147453745, 2147455557,
    2147457259, 2147458858, 2147460360, 2147461771, 2147463096, 2147464341,
    2147465511, 2147466610, 2147467642, 2147468612, 2147469523, 2147470379,
    2147471183, 2147471938, 2147472647, 2147473314, 2147473940, 2147474528,
    2147475081, 2147475600, 2147476087, 2147476545, 2147476976, 2147477380,
    2147477760, 2147478117, 2147478452, 2147478766, 2147479062, 2147479340,
    2147479601, 2147479846, 2147480077, 2147480293, 2147480496, 2147480687,
    2147480867, 2147481035, 2147481193, 2147481342, 2147481482, 2147481613,
    2147481736, 2147481852, 2147481961, 2147482063, 2147482159, 2147482249,
    2147482334, 2147482414, 2147482489, 2147482559, 2147482625, 2147482687,
    2147482745, 2147482800, 2147482851, 2147482899, 2147482945, 2147482987,
    2147483027, 2147483065, 2147483100, 2147483133, 2147483165, 2147483194,
    2147483221, 2147483247, 2147483272, 2147483294, 2147483316, 2147483336,
    2147483355, 2147483373, 2147483389, 2147483405, 2147483420, 2147483434,
    2147483447, 2147483459, 2147483470, 2147483481, 2147483491, 2147483501,
    2147483510, 2147483518, 2147483526, 2147483533, 2147483540, 2147483547,
    2147483553, 2147483559, 2147483564, 2147483569, 2147483574, 2147483578,
    2147483583, 2147483587, 2147483590, 2147483594, 2147483597, 2147483600,
    2147483603, 2147483606, 2147483608, 2147483611, 2147483613, 2147483615,
    2147483617, 2147483619, 2147483621, 2147483622, 2147483624, 2147483625,
    2147483627, 2147483628, 2147483629, 2147483630, 2147483631, 2147483632,
    2147483633, 2147483634, 2147483635, 2147483636, 2147483637, 2147483637,
    2147483638, 2147483639, 2147483639, 2147483640, 2147483640, 2147483641,
    2147483641, 2147483642, 2147483642, 2147483642, 2147483643, 2147483643,
    2147483643, 2147483644, 2147483644, 2147483644, 2147483644, 2147483645,
    2147483645, 2147483645, 2147483645, 2147483645, 2147483645, 2147483646,
    2147483646, 2147483646, 2147483646, 2147483646, 2147483646, 2147483646,
    2147483646, 2147483647, 2147483647, 2147483647, 2147483647, 2147483647,
    2147483647, 2147483647, 2147483647, 2147483647, 2147483647, 2147483647,
    2147483647, 2147483647, 2147483647, 2147483647, 2147483647, 2147483647,
    2147483647, 2147483647, 2147483647, 2147483647, 2147483647, 2147483647,
    2147483647, 2147483647, 2147483647, 2147483647, 2147483647, 2147483647,
    2147483647, 2147483647, 2147483647, 2147483647, 2147483647, 2147483647,
    2147483647, 2147483647,
};

#define TANH_KNOT_BITS 26 /* knots h = 2^-5 apart on a Q31 argument: index = |a| >> 26 */
#define TANH_A_MAX ((uint64_t)12 << 31)

/* h·tanh'(x_k) = h·(1 − y²) in Q36 (h = 2^-5), from the knot value y (Q31). */
static int64_t knot_d(int64_t y)
{
    uint64_t one_minus = ((uint64_t)1 << 62) - (uint64_t)(y * y); /* Q62, y in [0, 2^31) */
    return (int64_t)((one_minus + ((uint64_t)1 << 30)) >> 31);  /* Q62 · 2^-5 -> Q36 */
}

/* h²·tanh''(x_k) / 2 = −h·y·(h·(1 − y²)) in Q36. */
static int64_t knot_e(int64_t y, int64_t d)
{
    return -((y * d + ((int64_t)1 << 35)) >> 36);
}

/* (t · u) / 2^31 rounded, u in [0, 2^31). */
static int64_t mul_u(int64_t t, int64_t u)
{
    return (t * u + ((int64_t)1 << 30)) >> 31;
}

tau_q31_t tau_pd_tanh(int64_t a)
{
    uint64_t mag = (a < 0) ? (uint64_t)0 - (uint64_t)a : (uint64_t)a;
    int32_t r;
    if (mag >= TANH_A_MAX) {
        r = INT32_MAX; /* 1 − tanh(12) < 2^-32 */
    } else {
        /* Quintic Hermite on [x_k, x_k + h] through the knot values and the exact first and
         * second derivatives there (1 − y², −2y(1 − y²)). The value basis is a convex
         * combination, so knot rounding adds at most 0.5 LSB; the interpolation error is below
         * 0.003 LSB (h^6·max|tanh^(6)|/46080); the polynomial runs in Q36, so only the final
         * rounding adds (0.5 LSB). */
        uint32_t k = (uint32_t)(mag >> TANH_KNOT_BITS);
        int64_t u = (int64_t)((uint32_t)(mag & ((1u << TANH_KNOT_BITS) - 1u)) << 5); /* Q31 */
        int64_t y0 = tanh_tab[k];
        int64_t y1 = tanh_tab[k + 1u];
        int64_t d0 = knot_d(y0), d1 = knot_d(y1);
        int64_t e0 = knot_e(y0, d0), e1 = knot_e(y1, d1);
        int64_t dy = (y1 - y0) * 32; /* Q36 */
        int64_t c3 = 10 * dy - 6 * d0 - 4 * d1 - 3 * e0 + e1;
        int64_t c4 = -15 * dy + 8 * d0 + 7 * d1 + 3 * e0 - 2 * e1;
        int64_t c5 = 6 * dy - 3 * d0 - 3 * d1 - e0 + e1;
        int64_t t = c4 + mul_u(c5, u);
        t = c3 + mul_u(t, u);
        t = e0 + mul_u(t, u);
        t = d0 + mul_u(t, u);
        int64_t p = y0 * 32 + mul_u(t, u); /* Q36 */
        p = (p + 16) >> 5;
        r = (p > INT32_MAX) ? INT32_MAX : (int32_t)p;
    }
    return (a < 0) ? -r : r;
}

/* round(acc · R / 2^s) for R < 2^32 and s in [1, 94], saturated to ±2^40 (far beyond tanh's
 * range): the 96-bit product is formed exactly from two 32x32 partial products. */
static int64_t mul_recip(int64_t acc, uint32_t R, unsigned s)
{
    const int64_t lim = (int64_t)1 << 40;
    uint64_t al = (uint32_t)(uint64_t)acc;
    int64_t ah = acc >> 32;
    uint64_t pl = al * R;                                 /* < 2^64 */
    int64_t H = ah * (int64_t)R + (int64_t)(pl >> 32);   /* product = H·2^32 + (pl & ~0u) */
    uint32_t L = (uint32_t)pl;
    if (s >= 33u) {
        unsigned k = s - 32u;
        if (k >= 63u) {
            return 0;
        }
        H += (int64_t)1 << (k - 1u);
        int64_t r = H >> k;
        return (r > lim) ? lim : (r < -lim ? -lim : r);
    }
    /* s <= 32: value = H·2^(32-s) + (L + 2^(s-1)) >> s */
    unsigned k = 32u - s;
    if (H > (lim >> k) || H < -(lim >> k)) {
        return (H > 0) ? lim : -lim;
    }
    uint64_t lr = ((uint64_t)L + ((uint64_t)1 << (s - 1u))) >> s;
    return (int64_t)((uint64_t)H << k) + (int64_t)lr;
}

/* The fast path of tau_pd_step (an in-range clamp-mode force on a valid line, no status bits)
 * writes neither the line's fill count nor the status: it runs only while both are settled,
 * i.e. the line is valid and the last step's status was 0. Otherwise span is 0, the in-range
 * test fails and slow_step does the whole step, then reopens the gate. */
static void gate(tau_pd_t *c)
{
    c->span = (c->delay.valid && c->status == 0u) ? c->span_run : 0u;
}

/* Validate cfg and derive the step constants into *c (c untouched on error); c->delay and
 * c->status must be set. */
static tau_err_t derive(tau_pd_t *c, const tau_pd_cfg_t *cfg)
{
    if (cfg->sat != TAU_PD_SAT_CLAMP && cfg->sat != TAU_PD_SAT_TANH) {
        return TAU_ERR_CONFIG;
    }
    if (cfg->q <= 0) {
        return TAU_ERR_RANGE;
    }
    tau_gain_t g[2] = {cfg->kp, cfg->kd};
    for (unsigned i = 0; i < 2u; i++) {
        if (g[i].m == INT32_MIN) {
            return TAU_ERR_RANGE;
        }
        g[i].m = -g[i].m; /* the law is −kp·x − kd·v */
    }
    int32_t m[2];
    uint32_t s;
    tau_err_t err = tau_ctl_align(g, 2u, TAU_PD_SHIFT_MAX, TAU_PD_MANT_SUM_MAX, m, &s);
    if (err != TAU_OK) {
        return err;
    }
    tau_ctl_narrow_t nw;
    tau_ctl_narrow_setup(&nw, s, -cfg->q, cfg->q);
    /* tanh: a = p/Q = acc · (2^(31+r)/q) / 2^(s+r), with 2^(r-1) < q <= 2^r so that the
     * reciprocal R is in [2^31, 2^32) (31 significant bits). */
    unsigned r = 0;
    while (((uint32_t)1 << r) < (uint32_t)cfg->q) {
        r++;
    }
    uint64_t num = (uint64_t)1 << (31u + r);
    uint64_t R = (num + (uint32_t)cfg->q / 2u) / (uint32_t)cfg->q;
    if (R > UINT32_MAX) {
        return TAU_ERR_CONFIG;
    }
    c->m[0] = m[0];
    c->m[1] = m[1];
    if (cfg->sat == TAU_PD_SAT_CLAMP) {
        c->acc0 = nw.acc0;
        c->span_run = nw.span;
        c->t_base = nw.t_base;
    } else { /* tanh: always the slow path, on the plain rounded accumulator */
        c->acc0 = (int64_t)1 << (s - 1u);
        c->span_run = 0;
        c->t_base = 0;
    }
    c->t_lo = nw.t_lo;
    c->mul = nw.mul;
    c->sh = nw.sh;
    c->base = nw.base;
    c->recip = (uint32_t)R;
    c->recip_sh = s + r;
    c->q = cfg->q;
    c->sat = cfg->sat;
    gate(c);
    return TAU_OK;
}

tau_err_t tau_pd_init(tau_pd_t *c, const tau_pd_cfg_t *cfg, int32_t *buf, uint32_t capacity)
{
    if (c == NULL || cfg == NULL || buf == NULL) {
        return TAU_ERR_NULL;
    }
    tau_pd_t tmp;
    tau_err_t err = tau_delay_init(&tmp.delay, buf, capacity, cfg->delay, 0);
    if (err != TAU_OK) {
        return err;
    }
    tmp.status = 0;
    err = derive(&tmp, cfg);
    if (err != TAU_OK) {
        return err;
    }
    *c = tmp;
    return TAU_OK;
}

void tau_pd_reset(tau_pd_t *c)
{
    tau_delay_reset(&c->delay, 0);
    c->status = 0;
    gate(c);
}

tau_err_t tau_pd_set_cfg(tau_pd_t *c, const tau_pd_cfg_t *cfg)
{
    if (c == NULL || cfg == NULL) {
        return TAU_ERR_NULL;
    }
    if (cfg->delay != c->delay.delay) {
        return TAU_ERR_CONFIG;
    }
    tau_pd_t tmp = *c;
    tau_err_t err = derive(&tmp, cfg);
    if (err != TAU_OK) {
        return err;
    }
    *c = tmp;
    return TAU_OK;
}

/* Every step the fast path does not take: a clamped force on either side, the tanh law (tanh
 * mode has span = 0, so it always lands here), and any step while the line fills or after a
 * step with status bits (the gate, see gate()). Out of line, and reached by a tail call, so
 * that the common path of tau_pd_step stays short. */
static __attribute__((noinline)) int32_t slow_step(tau_pd_t *c, int64_t acc)
{
    int32_t p;
    uint32_t st = 0;
    if (c->sat == TAU_PD_SAT_CLAMP) {
        if (tau_ctl_in_range(acc, c->span_run)) {
            p = tau_ctl_shift(acc, c->mul, c->sh, c->base);
        } else {
            st = TAU_STATUS_SAT_OUT;
            p = tau_ctl_below(acc, c->t_base, c->t_lo) ? -c->q : c->q;
        }
    } else {
        int64_t a = mul_recip(acc, c->recip, c->recip_sh);
        st = (a >= ((int64_t)1 << 31) || a <= -((int64_t)1 << 31)) ? TAU_STATUS_SAT_OUT : 0u;
        p = tau_q31_mul(c->q, tau_pd_tanh(a));
    }
    int32_t u = tau_ctl_delay_step(&c->delay, p, &st);
    c->status = st;
    gate(c);
    return u;
}

tau_q31_t tau_pd_step(tau_pd_t *c, tau_q31_t x, tau_q31_t v)
{
    /* Exact: |acc| < 1.875·2^62 by the mantissa-sum rule (firmware/src/tau_ctl.h). */
    int64_t acc = tau_pd_acc(c, x, v);
    uint64_t span;
    TAU_CTL_LD64(span, c, span);
    if (!tau_ctl_in_range(acc, span)) {
        return slow_step(c, acc);
    }
    /* Gate open: clamp mode, in range, the line valid and the status already 0. */
    uint32_t mul, sh;
    TAU_CTL_LDRD(mul, sh, c, mul, sh);
    int32_t p = tau_ctl_shift(acc, mul, sh, c->base);
    int32_t u;
    TAU_CTL_DELAY_STEP_VALID(u, c, delay, p);
    return u;
}
