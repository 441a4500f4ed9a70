/* tau_fblin.c — feedback linearisation of the flexible-joint arm (see tau_fblin.h). */
#include "tau/tau_fblin.h"

#include "tau_plants.h" /* generated from protocol/plants.toml */

#include <stdbool.h>
#include <stddef.h>

#include "tau/tau_trig.h"
#include "tau_ctl.h"
#include "tau_trig_impl.h"

/* One accumulation group: every gain has the same shift s in [1, TAU_FBLIN_SHIFT_MAX] and the
 * mantissa magnitudes sum to at most TAU_FBLIN_MANT_SUM_MAX, so that the sum of products with
 * Q31 factors stays within 2^62 and the rounding constant cannot overflow it. */
static tau_err_t check_group(const tau_gain_t *g, unsigned n)
{
    int8_t s = g[0].s;
    if (s < 1 || s > TAU_FBLIN_SHIFT_MAX) {
        return TAU_ERR_RANGE;
    }
    uint64_t sum = 0;
    for (unsigned i = 0; i < n; i++) {
        if (g[i].s != s) {
            return TAU_ERR_CONFIG;
        }
        sum += (g[i].m < 0) ? (uint64_t)(-(int64_t)g[i].m) : (uint64_t)g[i].m;
    }
    return (sum <= TAU_FBLIN_MANT_SUM_MAX) ? TAU_OK : TAU_ERR_RANGE;
}

tau_err_t tau_fblin_cfg_check(const tau_fblin_cfg_t *cfg)
{
    if (cfg == NULL) {
        return TAU_ERR_NULL;
    }
    /* The angle gain multiplies x1 and x3 (two products < 2^62) and wraps: shift in [1, 32]. */
    if (cfg->ang.s < 1 || cfg->ang.s > TAU_FBLIN_SHIFT_MAX) {
        return TAU_ERR_RANGE;
    }
    const tau_gain_t z3[] = {cfg->z3_x3, cfg->z3_s};
    const tau_gain_t z4[] = {cfg->z4_x4, cfg->z4_cw};
    const tau_gain_t v[] = {cfg->v_u, cfg->v_x2, cfg->v_x3, cfg->v_sw2,
                            cfg->v_s, cfg->v_sc, cfg->v_x3c};
    tau_err_t e = check_group(z3, 2);
    if (e == TAU_OK) {
        e = check_group(z4, 2);
    }
    if (e == TAU_OK) {
        e = check_group(v, 7);
    }
    if (e != TAU_OK) {
        return e;
    }
    if (cfg->v_max <= 0) {
        return TAU_ERR_RANGE;
    }
    return TAU_OK;
}

/* The narrowing constants of a group shift s in [1, 32]. */
static void group_consts(int8_t s, int64_t *acc0, uint32_t *mul, uint32_t *sh)
{
    *acc0 = (int64_t)((uint64_t)1 << (s - 1));
    *mul = (uint32_t)(((uint64_t)1 << 32) >> s);
    *sh = (uint32_t)(s - 1);
}

tau_err_t tau_fblin_init(tau_fblin_t *f, const tau_fblin_cfg_t *cfg)
{
    if (f == NULL) {
        return TAU_ERR_NULL;
    }
    tau_err_t err = tau_fblin_cfg_check(cfg);
    if (err != TAU_OK) {
        return err;
    }
    f->cfg = cfg;
    uint32_t sh;
    group_consts(cfg->ang.s, &f->ang_acc0, &f->ang_mul, &sh);
    f->ang_m = cfg->ang.m;
    group_consts(cfg->z3_x3.s, &f->z3_acc0, &f->z3_mul, &f->z3_sh);
    f->z3_m[0] = cfg->z3_x3.m;
    f->z3_m[1] = cfg->z3_s.m;
    group_consts(cfg->z4_x4.s, &f->z4_acc0, &f->z4_mul, &f->z4_sh);
    f->z4_m[0] = cfg->z4_x4.m;
    f->z4_m[1] = cfg->z4_cw.m;
    group_consts(cfg->v_u.s, &f->v_acc0, &f->v_mul, &f->v_sh);
    const tau_gain_t *v[7] = {&cfg->v_u, &cfg->v_x2, &cfg->v_x3, &cfg->v_sw2,
                              &cfg->v_s, &cfg->v_sc, &cfg->v_x3c};
    for (int i = 0; i < 7; i++) {
        f->v_m[i] = v[i]->m;
    }
    f->v_max = cfg->v_max;
    tau_fblin_reset(f);
    return TAU_OK;
}

void tau_fblin_reset(tau_fblin_t *f)
{
    for (int i = 0; i < 4; i++) {
        f->z[i] = 0;
    }
    f->sin_phi = 0;
    f->cos_phi = INT32_MAX;
    f->x2 = 0;
    f->x3 = 0;
    f->w2 = 0;
    f->v_raw = 0;
    f->status = 0;
}

/* The step path below is written for the Cortex-M4 instruction count (budget in
 * docs/cortex-m4.md): 32-bit operations wherever the range allows, one 64-bit
 * multiply-accumulate per term, a narrowing that needs only 32-bit shifts, and every pair of
 * adjacent state words read or written with one LDRD/STRD (the layout of tau_fblin_t). */

/* a + b saturated to Q31; ORs TAU_STATUS_SAT_ACC | bit into *st when it clamps. The overflow
 * test is the V flag of the add (ADDS + BVS on the M4). */
static inline int32_t add_sat(int32_t a, int32_t b, uint32_t *st, uint32_t bit)
{
    int32_t r;
    if (tau_ctl_add_ovf(a, b, &r)) {
        *st |= TAU_STATUS_SAT_ACC | bit;
        r = (a < 0) ? INT32_MIN : INT32_MAX;
    }
    return r;
}

/* Narrowing of the accumulator hi·2^32 + lo of a group (s in [1, 32]; mul = 2^(32-s), sh =
 * s - 1): the accumulation started from the rounding term 2^(s-1), so the result is
 * floor(acc / 2^s), whose low word is hi·2^(32-s) + floor(lo·2^(32-s) / 2^32) (UMULL + MLA, no
 * 64-bit shift). It fits Q31 iff floor(acc / 2^(31+s)) = hi >> (s - 1) (arithmetic) equals the
 * sign of that low word, i.e. is 0 or -1 with the right sign. |acc| <= 2^62 + 2^31. */
static inline uint32_t narrow_lo(uint32_t lo, uint32_t hi, uint32_t mul)
{
    return hi * mul + (uint32_t)(((uint64_t)lo * mul) >> 32);
}

/* (Saturated: the sign of the true result is the sign of acc.) */
static inline int32_t narrow(uint32_t lo, uint32_t hi, uint32_t mul, uint32_t sh, uint32_t *st,
                             uint32_t bit)
{
    int32_t r = (int32_t)narrow_lo(lo, hi, mul);
    if (((int32_t)hi >> sh) != (r >> 31)) {
        *st |= TAU_STATUS_SAT_ACC | bit;
        r = ((int32_t)hi < 0) ? INT32_MIN : INT32_MAX;
    }
    return r;
}

void tau_fblin_coords(tau_fblin_t *f, const tau_q31_t x[4])
{
    uint32_t st = 0;
    int32_t x1, x2, x3, x4;
    TAU_CTL_LDRD_IDX(x1, x2, x, 0);
    TAU_CTL_LDRD_IDX(x3, x4, x, 2);

    tau_q31_t z1 = add_sat(x1, x3, &st, TAU_FBLIN_STATUS_Z1);
    tau_q31_t z2 = add_sat(x2, x4, &st, TAU_FBLIN_STATUS_Z2);
    TAU_CTL_STRD(z1, z2, f, z[0], z[1]);
    TAU_CTL_STRD(x2, x3, f, x2, x3);

    /* angle of phi = x1 + x3 from the exact sum (a saturated z1 does not corrupt sin/cos):
     * round((x1 + x3) * ang) keeping only the low 32 bits, i.e. modulo one turn */
    uint32_t lo, hi, mul, sh;
    int32_t m0, m1;
    TAU_CTL_LD64W(lo, hi, f, ang_acc0);
    TAU_CTL_LDRD(mul, m0, f, ang_mul, ang_m);
    tau_ctl_smlal_w(&lo, &hi, x1, m0);
    tau_ctl_smlal_w(&lo, &hi, x3, m0);
    TAU_CTL_SCHED_BARRIER();
    uint32_t ang = narrow_lo(lo, hi, mul);
    tau_q31_t s, c;
    tau_trig_sincos_inline((tau_q31_t)ang, &s, &c);
    /* The polynomial needs most registers: take the inputs again from memory rather than
     * keeping them live across it (a reload is one LDRD, a spill two instructions). */
#if defined(__GNUC__)
    __asm__ volatile("" ::: "memory");
#endif
    TAU_CTL_LDRD_IDX(x3, x4, x, 2);
    z2 = f->z[1];
    const tau_q31_t w2 = tau_mulhi_r(z2, z2); /* Q30 of W^2, in [0, 1] */

    /* z3 = c x3 - k4 sin(phi)  [Z3] */
    TAU_CTL_LD64W(lo, hi, f, z3_acc0);
    TAU_CTL_LDRD(m0, m1, f, z3_m[0], z3_m[1]);
    tau_ctl_smlal_w(&lo, &hi, x3, m0);
    tau_ctl_smlal_w(&lo, &hi, s, m1);
    TAU_CTL_LDRD(mul, sh, f, z3_mul, z3_sh);
    tau_q31_t z3 = narrow(lo, hi, mul, sh, &st, TAU_FBLIN_STATUS_Z3);
    /* z4 = c x4 - k4 cos(phi) w  [Z4]; cos * w is taken in Q30 (of W), its gain is doubled */
    TAU_CTL_LD64W(lo, hi, f, z4_acc0);
    TAU_CTL_LDRD(m0, m1, f, z4_m[0], z4_m[1]);
    tau_ctl_smlal_w(&lo, &hi, x4, m0);
    tau_ctl_smlal_w(&lo, &hi, tau_mulhi_r(c, z2), m1);
    TAU_CTL_LDRD(mul, sh, f, z4_mul, z4_sh);
    tau_q31_t z4 = narrow(lo, hi, mul, sh, &st, TAU_FBLIN_STATUS_Z4);

    TAU_CTL_STRD(z3, z4, f, z[2], z[3]);
    TAU_CTL_STRD(s, c, f, sin_phi, cos_phi);
    TAU_CTL_STRD(w2, st, f, w2, status);
}

tau_q31_t tau_fblin_output(tau_fblin_t *f, tau_q31_t u, tau_q31_t ff)
{
    int32_t s, c, x2, x3, w2;
    uint32_t st;
    TAU_CTL_LDRD(s, c, f, sin_phi, cos_phi);
    TAU_CTL_LDRD(x2, x3, f, x2, x3);
    TAU_CTL_LDRD(w2, st, f, w2, status);

    /* V = (u + ff - Lf4) / b with 1/b folded into every coefficient: 7 products of Q31 factors
     * (the three products taken as Q29/Q30, their gains scaled up by 4/2/2) with mantissas
     * sharing one shift (sum of |m| <= 2^31, so |acc| <= 2^62), summed exactly, rounded once. */
    int32_t uf = add_sat(u, ff, &st, 0);
    uint32_t lo, hi, mul, sh;
    int32_t m0, m1, vmax;
    TAU_CTL_LD64W(lo, hi, f, v_acc0);
    TAU_CTL_LDRD(m0, m1, f, v_m[0], v_m[1]);
    tau_ctl_smlal_w(&lo, &hi, uf, m0);
    tau_ctl_smlal_w(&lo, &hi, x2, m1);
    TAU_CTL_LDRD(m0, m1, f, v_m[2], v_m[3]);
    tau_ctl_smlal_w(&lo, &hi, x3, m0);
    tau_ctl_smlal_w(&lo, &hi, tau_mulhi_r(s, w2), m1); /* Q29 of W^2 */
    TAU_CTL_LDRD(m0, m1, f, v_m[4], v_m[5]);
    tau_ctl_smlal_w(&lo, &hi, s, m0);
    tau_ctl_smlal_w(&lo, &hi, tau_mulhi_r(s, c), m1);   /* Q30 */
    TAU_CTL_LDRD(m0, vmax, f, v_m[6], v_max);
    tau_ctl_smlal_w(&lo, &hi, tau_mulhi_r(x3, c), m0);  /* Q30 of P */
    TAU_CTL_SCHED_BARRIER();
    TAU_CTL_LDRD(mul, sh, f, v_mul, v_sh);
    uint32_t sst = 0;
    int32_t v = narrow(lo, hi, mul, sh, &sst, 0);
    const int32_t vraw = v;
    /* |v| > vmax (vmax > 0): one unsigned compare of v + vmax against 2·vmax */
    if (sst != 0 || (uint32_t)v + (uint32_t)vmax > 2u * (uint32_t)vmax) {
        st |= TAU_STATUS_SAT_OUT;
        v = (v < 0) ? -vmax : vmax;
    }
    TAU_CTL_STRD(st, vraw, f, status, v_raw);
    return v;
}

tau_err_t tau_fblin_fs_check(const tau_fblin_fs_cfg_t *cfg)
{
    if (cfg == NULL) {
        return TAU_ERR_NULL;
    }
    return check_group(cfg->beta, 4);
}

tau_q31_t tau_fblin_fs_law(const tau_fblin_fs_cfg_t *cfg, const tau_q31_t e[4], uint32_t *status)
{
    int64_t acc = tau_ctl_smlal(0, e[0], cfg->beta[0].m);
    acc = tau_ctl_smlal(acc, e[1], cfg->beta[1].m);
    acc = tau_ctl_smlal(acc, e[2], cfg->beta[2].m);
    acc = tau_ctl_smlal(acc, e[3], cfg->beta[3].m);
    TAU_CTL_SCHED_BARRIER();
    /* u = -acc, rounded half up once (negating first keeps the tie rule of the whole law);
     * |acc| <= 2^62 by the group rule */
    const uint32_t sb = (uint32_t)(uint8_t)cfg->beta[0].s; /* [1, 32], checked */
    const uint64_t r = (uint64_t)((int64_t)((uint32_t)1 << (sb - 1u)) - acc);
    return narrow((uint32_t)r, (uint32_t)(r >> 32), (uint32_t)1 << (32u - sb) /* 1 << 0 at 32 */,
                  sb - 1u, status, 0);
}

/* ------------------------------------------------------------------ host/test design (double) */

tau_err_t tau_fblin_plant_from_physical(double J1, double J2, double m, double l, double g,
                                        double ks, double N, double km, double Rm,
                                        tau_fblin_plant_t *p)
{
    if (p == NULL) {
        return TAU_ERR_NULL;
    }
    if (!(J1 > 0.0) || !(J2 > 0.0) || !(ks > 0.0) || !(km > 0.0) || !(Rm > 0.0)) {
        return TAU_ERR_RANGE;
    }
    p->k1 = km * km * N * N / (J1 * Rm);
    p->k2 = ks / J1;
    p->k3 = ks * (J1 + J2) / (J1 * J2);
    p->k4 = m * g * l / (2.0 * J2);
    p->d = km * N / (J1 * Rm);
    return TAU_OK;
}

void tau_fblin_plant_default(tau_fblin_plant_t *p)
{
    (void)tau_fblin_plant_from_physical(TAU_PLANT_OCHOA2019_J1, TAU_PLANT_OCHOA2019_J2,
                                        TAU_PLANT_OCHOA2019_M, TAU_PLANT_OCHOA2019_L,
                                        TAU_PLANT_OCHOA2019_G, TAU_PLANT_OCHOA2019_KS,
                                        TAU_PLANT_OCHOA2019_N, TAU_PLANT_OCHOA2019_KM,
                                        TAU_PLANT_OCHOA2019_RM, p);
}

void tau_fblin_scales_default(tau_fblin_scales_t *s)
{
    s->pos = 8.0;
    s->vel = 64.0;
    s->z3 = 16384.0;
    s->z4 = 262144.0;
    s->u = 33554432.0;
    s->out = 24.0;
}

static const double PI = 3.14159265358979323846;

/* Quantise n gains to mantissas sharing the largest shift s <= 32 with sum |m| <= 2^31 (the
 * check_group rule): block scaling, every coefficient exact to 2^-(s+1) absolutely. */
static tau_err_t quantise_group(const double *v, unsigned n, tau_gain_t *out)
{
    double sum = 0.0;
    for (unsigned i = 0; i < n; i++) {
        if (!(v[i] == v[i]) || v[i] > 1e30 || v[i] < -1e30) {
            return TAU_ERR_RANGE;
        }
        sum += (v[i] < 0.0) ? -v[i] : v[i];
    }
    int s = TAU_FBLIN_SHIFT_MAX;
    if (sum > 0.0) {
        /* largest s with sum * 2^s <= 2^31 */
        double lim = 2147483648.0;
        s = 0;
        double scaled = sum;
        if (scaled > lim) {
            return TAU_ERR_RANGE;
        }
        while (s < TAU_FBLIN_SHIFT_MAX && scaled * 2.0 <= lim) {
            scaled *= 2.0;
            s++;
        }
    }
    for (; s >= 1; s--) {
        double scale = 1.0;
        for (int i = 0; i < s; i++) {
            scale *= 2.0;
        }
        uint64_t msum = 0;
        bool ok = true;
        for (unsigned i = 0; i < n; i++) {
            double m = v[i] * scale;
            m = (m < 0.0) ? -(double)(int64_t)(-m + 0.5) : (double)(int64_t)(m + 0.5);
            if (m > 2147483647.0 || m < -2147483647.0) {
                ok = false;
                break;
            }
            out[i].m = (int32_t)m;
            out[i].s = (int8_t)s;
            msum += (uint64_t)((m < 0.0) ? -m : m);
        }
        if (ok && msum <= TAU_FBLIN_MANT_SUM_MAX) {
            return TAU_OK;
        }
    }
    return TAU_ERR_RANGE;
}

tau_err_t tau_fblin_cfg_design(const tau_fblin_plant_t *p, const tau_fblin_scales_t *s,
                               double v_max, tau_fblin_cfg_t *cfg)
{
    if (p == NULL || s == NULL || cfg == NULL) {
        return TAU_ERR_NULL;
    }
    if (!(s->pos > 0.0) || !(s->vel > 0.0) || !(s->z3 > 0.0) || !(s->z4 > 0.0) ||
        !(s->u > 0.0) || !(s->out > 0.0) || !(v_max > 0.0) || !(v_max <= s->out)) {
        return TAU_ERR_RANGE;
    }
    double c = p->k2 - p->k3;
    double b = -c * p->d; /* Lg Lf3 h, Eq. (38) */
    if (!(b != 0.0)) {
        return TAU_ERR_RANGE;
    }
    double bu = b * s->out;
    const double P = s->pos, W = s->vel, k1 = p->k1, k3 = p->k3, k4 = p->k4;
    tau_fblin_cfg_t out;
    const double ga = P / PI;
    tau_err_t e = quantise_group(&ga, 1, &out.ang);
    const double g3[2] = {c * P / s->z3, -k4 / s->z3};
    /* product factors are held in Q30 (c w, s c, x3 c) and Q29 (s w^2): gains x2, x4 */
    const double g4[2] = {c * W / s->z4, -2.0 * k4 * W / s->z4};
    const double gv[7] = {s->u / bu,        -c * k1 * W / bu,      c * k3 * P / bu,
                          -4.0 * k4 * W * W / bu, k4 * c / bu, -2.0 * k4 * k4 / bu,
                          2.0 * k4 * c * P / bu};
    tau_gain_t q3[2], q4[2], qv[7];
    if (e == TAU_OK) {
        e = quantise_group(g3, 2, q3);
    }
    if (e == TAU_OK) {
        e = quantise_group(g4, 2, q4);
    }
    if (e == TAU_OK) {
        e = quantise_group(gv, 7, qv);
    }
    if (e != TAU_OK) {
        return TAU_ERR_RANGE;
    }
    out.z3_x3 = q3[0];
    out.z3_s = q3[1];
    out.z4_x4 = q4[0];
    out.z4_cw = q4[1];
    out.v_u = qv[0];
    out.v_x2 = qv[1];
    out.v_x3 = qv[2];
    out.v_sw2 = qv[3];
    out.v_s = qv[4];
    out.v_sc = qv[5];
    out.v_x3c = qv[6];
    out.v_max = tau_q31_from_double(v_max / s->out);
    *cfg = out;
    return TAU_OK;
}

tau_err_t tau_fblin_fs_design(const double beta[4], const tau_fblin_scales_t *s,
                              tau_fblin_fs_cfg_t *cfg)
{
    if (beta == NULL || s == NULL || cfg == NULL) {
        return TAU_ERR_NULL;
    }
    const double zs[4] = {s->pos, s->vel, s->z3, s->z4};
    double g[4];
    for (int i = 0; i < 4; i++) {
        g[i] = beta[i] * zs[i] / s->u;
    }
    tau_fblin_fs_cfg_t out;
    if (quantise_group(g, 4, out.beta) != TAU_OK) {
        return TAU_ERR_RANGE;
    }
    *cfg = out;
    return TAU_OK;
}

void tau_fblin_fs_beta(double zeta, double omega, double beta[4])
{
    double w2 = omega * omega;
    beta[0] = w2 * w2;
    beta[1] = 4.0 * zeta * w2 * omega;
    beta[2] = (4.0 * zeta * zeta + 2.0) * w2;
    beta[3] = 4.0 * zeta * omega;
}
