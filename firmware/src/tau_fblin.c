/* tau_fblin.c — feedback linearisation of the flexible-joint arm (see tau_fblin.h). */
#include "tau/tau_fblin.h"

#include <stddef.h>

#include "tau/tau_trig.h"

tau_err_t tau_fblin_cfg_check(const tau_fblin_cfg_t *cfg)
{
    if (cfg == NULL) {
        return TAU_ERR_NULL;
    }
    /* The angle gain is used on |x| <= 2^32 with a plain (wrapping) shift: any valid shift. */
    if (tau_gain_check(cfg->ang) != TAU_OK) {
        return TAU_ERR_RANGE;
    }
    const tau_gain_t acc[] = {cfg->z3_x3, cfg->z3_s, cfg->z4_x4, cfg->z4_cw, cfg->v_u, cfg->v_x2,
                              cfg->v_x3,  cfg->v_sw2, cfg->v_s, cfg->v_sc, cfg->v_x3c};
    for (size_t i = 0; i < sizeof acc / sizeof acc[0]; i++) {
        if (tau_gain_check_acc(acc[i]) != TAU_OK) {
            return TAU_ERR_RANGE;
        }
    }
    if (cfg->v_max <= 0) {
        return TAU_ERR_RANGE;
    }
    return TAU_OK;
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

/* Saturate a 64-bit sum to Q31, ORing TAU_STATUS_SAT_ACC and `bit` when it clamps. */
static inline tau_q31_t sat_bits(int64_t x, uint32_t *status, uint32_t bit)
{
    if (x > INT32_MAX) {
        *status |= TAU_STATUS_SAT_ACC | bit;
        return INT32_MAX;
    }
    if (x < INT32_MIN) {
        *status |= TAU_STATUS_SAT_ACC | bit;
        return INT32_MIN;
    }
    return (tau_q31_t)x;
}

void tau_fblin_coords(tau_fblin_t *f, const tau_q31_t x[4], tau_q31_t *z)
{
    const tau_fblin_cfg_t *k = f->cfg;
    uint32_t st = 0;

    /* phi = x1 + x3 and w = x2 + x4 are exact in 64 bits; the angle uses the exact phi, so a
     * saturated z1 does not corrupt sin/cos. */
    int64_t phi = (int64_t)x[0] + x[2];
    int64_t w64 = (int64_t)x[1] + x[3];
    tau_q31_t z1 = sat_bits(phi, &st, TAU_FBLIN_STATUS_Z1);
    tau_q31_t z2 = sat_bits(w64, &st, TAU_FBLIN_STATUS_Z2);

    tau_q31_t s, c;
    tau_trig_sincos(tau_trig_angle_from(phi, k->ang), &s, &c);

    /* z3 = c x3 - k4 sin(phi)  [Z3] */
    tau_q31_t z3 = sat_bits(tau_gain_term(k->z3_x3, x[2]) + tau_gain_term(k->z3_s, s), &st,
                            TAU_FBLIN_STATUS_Z3);
    /* z4 = c x4 - k4 cos(phi) w  [Z4]; |cos| <= 1 so cos * w cannot overflow Q31 of W */
    tau_q31_t cw = tau_q31_mul(c, z2);
    tau_q31_t z4 = sat_bits(tau_gain_term(k->z4_x4, x[3]) + tau_gain_term(k->z4_cw, cw), &st,
                            TAU_FBLIN_STATUS_Z4);

    f->z[0] = z1;
    f->z[1] = z2;
    f->z[2] = z3;
    f->z[3] = z4;
    f->sin_phi = s;
    f->cos_phi = c;
    f->x2 = x[1];
    f->x3 = x[2];
    f->w2 = tau_q31_mul(z2, z2); /* Q31 of W^2, in [0, 1] (1 saturates to 1 - 2^-31) */
    f->status = st;
    if (z != NULL) {
        z[0] = z1;
        z[1] = z2;
        z[2] = z3;
        z[3] = z4;
    }
}

tau_q31_t tau_fblin_output(tau_fblin_t *f, tau_q31_t u, tau_q31_t ff)
{
    const tau_fblin_cfg_t *k = f->cfg;
    uint32_t st = f->status;
    tau_q31_t s = f->sin_phi;
    tau_q31_t c = f->cos_phi;

    /* V = (u + ff - Lf4) / b with 1/b folded into every coefficient; 7 terms of <= 2^57 each,
     * summed exactly in 64 bits. */
    tau_q31_t uf = tau_sat_q31_flag((int64_t)u + ff, &st);
    int64_t acc = tau_gain_term(k->v_u, uf);
    acc += tau_gain_term(k->v_x2, f->x2);
    acc += tau_gain_term(k->v_x3, f->x3);
    acc += tau_gain_term(k->v_sw2, tau_q31_mul(s, f->w2));
    acc += tau_gain_term(k->v_s, s);
    acc += tau_gain_term(k->v_sc, tau_q31_mul(s, c));
    acc += tau_gain_term(k->v_x3c, tau_q31_mul(f->x3, c));

    tau_q31_t vmax = k->v_max;
    tau_q31_t v;
    if (acc > vmax) {
        v = vmax;
        st |= TAU_STATUS_SAT_OUT;
    } else if (acc < -(int64_t)vmax) {
        v = -vmax;
        st |= TAU_STATUS_SAT_OUT;
    } else {
        v = (tau_q31_t)acc;
    }
    f->v_raw = tau_sat_q31(acc);
    f->status = st;
    return v;
}

tau_err_t tau_fblin_fs_check(const tau_fblin_fs_cfg_t *cfg)
{
    if (cfg == NULL) {
        return TAU_ERR_NULL;
    }
    for (int i = 0; i < 4; i++) {
        if (tau_gain_check_acc(cfg->beta[i]) != TAU_OK) {
            return TAU_ERR_RANGE;
        }
    }
    return TAU_OK;
}

tau_q31_t tau_fblin_fs_law(const tau_fblin_fs_cfg_t *cfg, const tau_q31_t e[4], uint32_t *status)
{
    int64_t acc = tau_gain_term(cfg->beta[0], e[0]);
    acc += tau_gain_term(cfg->beta[1], e[1]);
    acc += tau_gain_term(cfg->beta[2], e[2]);
    acc += tau_gain_term(cfg->beta[3], e[3]);
    return tau_sat_q31_flag(-acc, status);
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
    (void)tau_fblin_plant_from_physical(0.0136, 0.002405, 0.1633, 0.5, 9.81, 4.0, 16.0, 0.0724,
                                        2.983, p);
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
    const int sm = TAU_GAIN_ACC_SHIFT_MIN;
    tau_err_t e = tau_gain_from_double(P / PI, 0, &out.ang);
    e |= tau_gain_from_double(c * P / s->z3, sm, &out.z3_x3);
    e |= tau_gain_from_double(-k4 / s->z3, sm, &out.z3_s);
    e |= tau_gain_from_double(c * W / s->z4, sm, &out.z4_x4);
    e |= tau_gain_from_double(-k4 * W / s->z4, sm, &out.z4_cw);
    e |= tau_gain_from_double(s->u / bu, sm, &out.v_u);
    e |= tau_gain_from_double(-c * k1 * W / bu, sm, &out.v_x2);
    e |= tau_gain_from_double(c * k3 * P / bu, sm, &out.v_x3);
    e |= tau_gain_from_double(-k4 * W * W / bu, sm, &out.v_sw2);
    e |= tau_gain_from_double(k4 * c / bu, sm, &out.v_s);
    e |= tau_gain_from_double(-k4 * k4 / bu, sm, &out.v_sc);
    e |= tau_gain_from_double(k4 * c * P / bu, sm, &out.v_x3c);
    if (e != TAU_OK) {
        return TAU_ERR_RANGE;
    }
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
    tau_fblin_fs_cfg_t out;
    for (int i = 0; i < 4; i++) {
        if (tau_gain_from_double(beta[i] * zs[i] / s->u, TAU_GAIN_ACC_SHIFT_MIN, &out.beta[i]) !=
            TAU_OK) {
            return TAU_ERR_RANGE;
        }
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
