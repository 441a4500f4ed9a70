/* test_tau_fblin.c — feedback linearisation against a float64 evaluation of Ochoa-Ortega et al.
 * 2019, Eqs. (35)–(40), on the Section 6.1 plant; the FS law (Eqs. 65–68); a closed loop on the
 * nonlinear plant (Eqs. 30–31) that must follow the linear error dynamics of Eq. (66). */
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>

#include <cmocka.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>

#include "tau/tau_fblin.h"
#include "tau/tau_trig.h"

/* tau_fblin_coords, then the coordinates it left in f->z copied into z. */
static void coords_z(tau_fblin_t *f, const tau_q31_t x[4], tau_q31_t z[4])
{
    tau_fblin_coords(f, x);
    for (int i = 0; i < 4; i++) {
        z[i] = f->z[i];
    }
}

static const double M_PI_ = 3.14159265358979323846;

static const double TWO31 = 2147483648.0;

/* ------------------------------------------------------------------ float64 reference */

typedef struct {
    double z[4];
    double lf4, b;
} ref_t;

/* Eqs. (35)–(38) verbatim (with the paper's kappa names). */
static void ref_eval(const tau_fblin_plant_t *p, const double x[4], ref_t *r)
{
    double k1 = p->k1, k2 = p->k2, k3 = p->k3, k4 = p->k4, d = p->d;
    double phi = x[0] + x[2], w = x[1] + x[3];
    r->z[0] = phi;
    r->z[1] = w;
    r->z[2] = (k2 - k3) * x[2] - k4 * sin(phi);
    r->z[3] = -k4 * w * cos(phi) + (k2 - k3) * x[3];
    r->lf4 = (k2 - k3) * (k1 * x[1] - k3 * x[2]) +
             k4 * sin(phi) * (w * w - (k2 - k3) + k4 * cos(phi)) + k4 * (k3 - k2) * x[2] * cos(phi);
    r->b = -(k2 - k3) * d;
}

/* Plant vector fields, Eq. (34). */
static void plant_f(const tau_fblin_plant_t *p, const double x[4], double V, double dx[4])
{
    dx[0] = x[1];
    dx[1] = -p->k1 * x[1] + p->k2 * x[2] + p->d * V;
    dx[2] = x[3];
    dx[3] = p->k1 * x[1] - p->k3 * x[2] - p->k4 * sin(x[0] + x[2]) - p->d * V;
}

static uint64_t rng_state = 0x243F6A8885A308D3ull;
static double urand(double lo, double hi)
{
    rng_state ^= rng_state << 13;
    rng_state ^= rng_state >> 7;
    rng_state ^= rng_state << 17;
    return lo + (hi - lo) * (double)(rng_state >> 11) / 9007199254740992.0;
}

static tau_q31_t q31_of(double v, double fs)
{
    return tau_q31_from_double(v / fs);
}

typedef struct {
    tau_fblin_plant_t plant;
    tau_fblin_scales_t sc;
    tau_fblin_cfg_t cfg;
    tau_fblin_t f;
} fixture_t;

static int setup(void **state)
{
    static fixture_t fx;
    tau_fblin_plant_default(&fx.plant);
    tau_fblin_scales_default(&fx.sc);
    if (tau_fblin_cfg_design(&fx.plant, &fx.sc, 24.0, &fx.cfg) != TAU_OK) {
        return -1;
    }
    if (tau_fblin_init(&fx.f, &fx.cfg) != TAU_OK) {
        return -1;
    }
    *state = &fx;
    return 0;
}

/* ------------------------------------------------------------------ tests */

static void test_fblin_plant_constants_match_section_6_1(void **state)
{
    fixture_t *fx = *state;
    /* Eq. (32) evaluated by hand from the Section 6.1 values (g = 9.81). */
    assert_true(fabs(fx->plant.k1 - 33.07691) < 1e-5);
    assert_true(fabs(fx->plant.k2 - 294.11765) < 1e-5);
    assert_true(fabs(fx->plant.k3 - 1957.31931) < 1e-5);
    assert_true(fabs(fx->plant.k4 - 166.52526) < 1e-5);
    assert_true(fabs(fx->plant.d - 28.55396) < 1e-5);
    /* k2 - k3 = -ks / J2 exactly (Eq. 32) */
    assert_true(fabs((fx->plant.k2 - fx->plant.k3) + 4.0 / 0.002405) < 1e-9);
}

/* Eqs. (36)–(38) checked against the plant (34) by numerical Lie derivatives: Lf of each z_i is
 * z_{i+1}, Lf of z4 is Lf4, Lg of z1..z3 is 0 and Lg of z4 is the constant b. This validates the
 * reference (and so the paper's formulas) before it is used to test the fixed-point code. */
static void test_fblin_reference_equations_are_lie_derivatives_of_the_plant(void **state)
{
    fixture_t *fx = *state;
    const double eps = 1e-6;
    for (int n = 0; n < 200; n++) {
        double x[4] = {urand(-3, 3), urand(-20, 20), urand(-0.5, 0.5), urand(-20, 20)};
        double f0[4], g0[4], xp[4], xm[4];
        plant_f(&fx->plant, x, 0.0, f0);
        double f1[4];
        plant_f(&fx->plant, x, 1.0, f1);
        for (int i = 0; i < 4; i++) {
            g0[i] = f1[i] - f0[i];
        }
        ref_t r, rp, rm;
        ref_eval(&fx->plant, x, &r);
        /* along f */
        for (int i = 0; i < 4; i++) {
            xp[i] = x[i] + eps * f0[i];
            xm[i] = x[i] - eps * f0[i];
        }
        ref_eval(&fx->plant, xp, &rp);
        ref_eval(&fx->plant, xm, &rm);
        for (int i = 0; i < 3; i++) {
            double lie = (rp.z[i] - rm.z[i]) / (2 * eps);
            assert_true(fabs(lie - r.z[i + 1]) < 1e-6 * (1.0 + fabs(r.z[i + 1])));
        }
        double lf4 = (rp.z[3] - rm.z[3]) / (2 * eps);
        assert_true(fabs(lf4 - r.lf4) < 1e-6 * (1.0 + fabs(r.lf4)));
        /* along g */
        for (int i = 0; i < 4; i++) {
            xp[i] = x[i] + eps * g0[i];
            xm[i] = x[i] - eps * g0[i];
        }
        ref_eval(&fx->plant, xp, &rp);
        ref_eval(&fx->plant, xm, &rm);
        for (int i = 0; i < 3; i++) {
            assert_true(fabs((rp.z[i] - rm.z[i]) / (2 * eps)) < 1e-6);
        }
        double lgz4 = (rp.z[3] - rm.z[3]) / (2 * eps);
        assert_true(fabs(lgz4 - r.b) < 1e-6 * fabs(r.b));
    }
}

static void test_fblin_coords_and_output_match_float64_eqs_35_40(void **state)
{
    fixture_t *fx = *state;
    const tau_fblin_scales_t *sc = &fx->sc;
    const double zs[4] = {sc->pos, sc->vel, sc->z3, sc->z4};
    int64_t max_z[4] = {0, 0, 0, 0}, max_v = 0;
    int checked_v = 0, n_sat = 0;
    for (int n = 0; n < 200000; n++) {
        /* half of the cases at operating amplitudes, half over the whole input range */
        bool wide = (n & 1) != 0;
        double x[4];
        if (wide) {
            x[0] = urand(-8, 8);
            x[1] = urand(-64, 64);
            x[2] = urand(-1.2, 1.2);
            x[3] = urand(-64, 64);
        } else {
            x[0] = urand(-3.5, 3.5);
            x[1] = urand(-15, 15);
            x[2] = urand(-0.3, 0.3);
            x[3] = urand(-15, 15);
        }
        tau_q31_t xq[4] = {q31_of(x[0], sc->pos), q31_of(x[1], sc->vel), q31_of(x[2], sc->pos),
                           q31_of(x[3], sc->vel)};
        /* the reference sees exactly the quantised inputs */
        double xd[4] = {xq[0] / TWO31 * sc->pos, xq[1] / TWO31 * sc->vel,
                        xq[2] / TWO31 * sc->pos, xq[3] / TWO31 * sc->vel};
        ref_t r;
        ref_eval(&fx->plant, xd, &r);
        tau_q31_t z[4];
        coords_z(&fx->f, xq, z);
        if ((fx->f.status & TAU_STATUS_SAT_ACC) != 0) {
            /* a saturated coordinate (|x2 + x4| > W in the wide cases): its flag names it */
            assert_true((fx->f.status & (TAU_FBLIN_STATUS_Z1 | TAU_FBLIN_STATUS_Z2 |
                                         TAU_FBLIN_STATUS_Z3 | TAU_FBLIN_STATUS_Z4)) != 0);
            n_sat++;
            continue;
        }
        for (int i = 0; i < 4; i++) {
            double zr = r.z[i] / zs[i] * TWO31;
            if (fabs(zr) >= TWO31 - 16) {
                continue; /* saturation is tested separately */
            }
            int64_t e = llabs((int64_t)z[i] - (int64_t)llround(zr));
            if (e > max_z[i]) {
                max_z[i] = e;
            }
        }
        /* u and feed-forward: a PR-like command of the size the loop produces */
        double u = urand(-2e6, 2e6), ff = urand(-2e5, 2e5);
        tau_q31_t uq = q31_of(u, sc->u), ffq = q31_of(ff, sc->u);
        double ud = uq / TWO31 * sc->u, ffd = ffq / TWO31 * sc->u;
        tau_q31_t v = tau_fblin_output(&fx->f, uq, ffq);
        double vr = (ud + ffd - r.lf4) / r.b; /* Eq. (40) */
        double vrq = vr / sc->out * TWO31;
        if (fabs(vr) < 24.0 - 1e-6) {
            int64_t e = llabs((int64_t)v - (int64_t)llround(vrq));
            if (e > max_v) {
                max_v = e;
            }
            checked_v++;
            assert_true((fx->f.status & TAU_STATUS_SAT_OUT) == 0);
        } else if (fabs(vr) > 24.0 + 1e-6) {
            assert_true((fx->f.status & TAU_STATUS_SAT_OUT) != 0);
            assert_int_equal(v, vr > 0 ? fx->cfg.v_max : -fx->cfg.v_max);
        }
    }
    printf("# tau_fblin max error vs float64 (LSB): z1 %lld z2 %lld z3 %lld z4 %lld V %lld "
           "(%d unsaturated V cases, %d with a saturated z; bound %d)\n",
           (long long)max_z[0], (long long)max_z[1], (long long)max_z[2], (long long)max_z[3],
           (long long)max_v, checked_v, n_sat, TAU_FBLIN_V_MAX_ERR_LSB);
    /* Analytic bound for V in this input domain, from the actual quantised coefficients:
     * coefficient quantisation sum |m 2^-s f - G| * max|factor| (f = 1, or 1/4, 1/2, 1/2 for
     * the factors held in Q29/Q30), the final rounding (0.5), each product's rounding (0.5 of its
     * format) plus the propagated factor errors, times its gain; the sin/cos error is tau_trig's
     * bound plus the angle's rounding and gain quantisation, times pi for the slope.
     * G: the exact gains on Q31 factors, from Eqs. (38), (40). */
    const tau_fblin_plant_t *p = &fx->plant;
    double c = p->k2 - p->k3, bu = -c * p->d * sc->out, P = sc->pos, W = sc->vel;
    const double G[7] = {sc->u / bu,  -c * p->k1 * W / bu, c * p->k3 * P / bu,
                         -p->k4 * W * W / bu, p->k4 * c / bu, -p->k4 * p->k4 / bu,
                         p->k4 * c * P / bu};
    const double fscale[7] = {1, 1, 1, 0.25, 1, 0.5, 0.5};
    const tau_gain_t *gq[7] = {&fx->cfg.v_u, &fx->cfg.v_x2, &fx->cfg.v_x3, &fx->cfg.v_sw2,
                               &fx->cfg.v_s, &fx->cfg.v_sc, &fx->cfg.v_x3c};
    const double X3 = 1.2 / 8.0 * TWO31;
    const double Xmax[7] = {2.2e6 / sc->u * TWO31, TWO31, X3, TWO31, TWO31, TWO31 / 2, X3};
    double gc[7];
    double bound = 0.5;
    for (int i = 0; i < 7; i++) {
        gc[i] = fabs(tau_gain_to_double(*gq[i]));
        bound += fabs(tau_gain_to_double(*gq[i]) * fscale[i] - G[i]) * Xmax[i];
    }
    double ang_err = 0.5 + fabs(tau_gain_to_double(fx->cfg.ang) - sc->pos / M_PI_) *
                               (9.2 / sc->pos * TWO31);
    double te = TAU_TRIG_MAX_ERR_LSB + M_PI_ * ang_err;
    bound += gc[4] * te;                                    /* s */
    bound += gc[3] * (0.5 + (te * 0.5 + 0.5 * 0.5));        /* s w2 in Q29: s, w2 errors */
    bound += gc[5] * (0.5 + (te + te) * 0.5);               /* s c in Q30 */
    bound += gc[6] * (0.5 + te * (X3 / TWO31) * 0.5);       /* x3 c in Q30 */
    printf("# tau_fblin V: analytic bound %.1f LSB in this domain (stated %d)\n", bound,
           TAU_FBLIN_V_MAX_ERR_LSB);
    assert_true((double)max_v <= bound);
    assert_true(bound <= TAU_FBLIN_V_MAX_ERR_LSB);
    assert_true(checked_v > 50000);
    assert_true(max_z[0] == 0 && max_z[1] == 0);
    assert_true(max_z[2] <= TAU_FBLIN_Z_MAX_ERR_LSB);
    assert_true(max_z[3] <= TAU_FBLIN_Z_MAX_ERR_LSB);
    assert_true(max_v <= TAU_FBLIN_V_MAX_ERR_LSB);
}

static void test_fblin_coordinate_overflow_saturates_with_status_bits(void **state)
{
    fixture_t *fx = *state;
    /* x1 + x3 beyond P: z1 saturates, but the angle (from the exact sum) stays right */
    tau_q31_t x[4] = {q31_of(7.0, 8.0), 0, q31_of(1.5, 8.0), 0};
    tau_q31_t z[4];
    coords_z(&fx->f, x, z);
    assert_int_equal(z[0], INT32_MAX);
    assert_true(fx->f.status & TAU_FBLIN_STATUS_Z1);
    assert_true(fx->f.status & TAU_STATUS_SAT_ACC);
    assert_true(fabs(fx->f.sin_phi / TWO31 - sin(8.5)) < 1e-8);
    /* z3, z4 overflow: with the default scales they fit any input (Z3 > |c| P + k4), so use a
     * design with small Z3, Z4 */
    tau_fblin_scales_t sc = fx->sc;
    sc.z3 = 1024.0; /* |z3| up to ~1.3e4 now overflows */
    sc.z4 = 4096.0;
    tau_fblin_cfg_t cfg;
    assert_int_equal(tau_fblin_cfg_design(&fx->plant, &sc, 12.0, &cfg), TAU_OK);
    tau_fblin_t f;
    assert_int_equal(tau_fblin_init(&f, &cfg), TAU_OK);
    tau_q31_t x2[4] = {0, 0, q31_of(-1.0, 8.0), q31_of(-10.0, 64.0)};
    coords_z(&f, x2, z);
    assert_int_equal(z[2], INT32_MAX); /* c * (-1) = +1663 > 1024 */
    assert_int_equal(z[3], INT32_MAX); /* c * (-10) = +16632 > 4096 */
    assert_true(f.status & TAU_FBLIN_STATUS_Z3);
    assert_true(f.status & TAU_FBLIN_STATUS_Z4);
    assert_false(f.status & TAU_FBLIN_STATUS_Z1);
    /* V clamps at +-v_max (12 V of 24 V) with SAT_OUT */
    tau_q31_t v = tau_fblin_output(&f, INT32_MAX, INT32_MAX);
    assert_int_equal(v, cfg.v_max);
    assert_true(f.status & TAU_STATUS_SAT_OUT);
    v = tau_fblin_output(&f, INT32_MIN, INT32_MIN);
    assert_int_equal(v, -cfg.v_max);
    /* the next coords() starts a fresh status word */
    tau_q31_t x0[4] = {0, 0, 0, 0};
    coords_z(&f, x0, z);
    assert_int_equal(f.status, 0);
    assert_int_equal(z[0] | z[1] | z[2] | z[3], 0);
}

static void test_fblin_rejects_invalid_configs(void **state)
{
    fixture_t *fx = *state;
    tau_fblin_cfg_t bad = fx->cfg;
    tau_fblin_t f;
    assert_int_equal(tau_fblin_init(&f, NULL), TAU_ERR_NULL);
    assert_int_equal(tau_fblin_init(NULL, &fx->cfg), TAU_ERR_NULL);
    bad.v_x3.s++; /* one gain of the V group with its own shift */
    assert_int_equal(tau_fblin_init(&f, &bad), TAU_ERR_CONFIG);
    bad = fx->cfg;
    bad.v_x2.m = INT32_MAX; /* the V group's mantissa sum above 2^31: could overflow */
    assert_int_equal(tau_fblin_init(&f, &bad), TAU_ERR_RANGE);
    bad = fx->cfg;
    bad.z3_x3.s = bad.z3_s.s = 0; /* a group shift of 0 has no rounding bit */
    assert_int_equal(tau_fblin_cfg_check(&bad), TAU_ERR_RANGE);
    bad = fx->cfg;
    bad.v_max = 0;
    assert_int_equal(tau_fblin_cfg_check(&bad), TAU_ERR_RANGE);
    bad = fx->cfg;
    bad.ang.s = 63;
    assert_int_equal(tau_fblin_cfg_check(&bad), TAU_ERR_RANGE);
    /* a scale so small that a group's gains sum beyond 2^30 */
    tau_fblin_scales_t sc = fx->sc;
    sc.out = 1e-6;
    tau_fblin_cfg_t cfg;
    assert_int_equal(tau_fblin_cfg_design(&fx->plant, &sc, 1e-6, &cfg), TAU_ERR_RANGE);
    sc = fx->sc;
    assert_int_equal(tau_fblin_cfg_design(&fx->plant, &sc, 30.0, &cfg), TAU_ERR_RANGE); /* > U */
}

static void test_fblin_fs_law_matches_eq_65_with_eq_68_gains(void **state)
{
    fixture_t *fx = *state;
    double beta[4];
    tau_fblin_fs_beta(1.8, 52.0, beta); /* Section 6.3: zeta = 1.8, omega = 52 */
    /* Eq. (68) by hand */
    assert_true(fabs(beta[0] - 7311616.0) < 1e-6);
    assert_true(fabs(beta[1] - 4.0 * 1.8 * 140608.0) < 1e-6);
    assert_true(fabs(beta[2] - (4.0 * 1.8 * 1.8 + 2.0) * 2704.0) < 1e-6);
    assert_true(fabs(beta[3] - 4.0 * 1.8 * 52.0) < 1e-9);
    tau_fblin_fs_cfg_t fs;
    assert_int_equal(tau_fblin_fs_design(beta, &fx->sc, &fs), TAU_OK);
    assert_int_equal(tau_fblin_fs_check(&fs), TAU_OK);
    const double zs[4] = {fx->sc.pos, fx->sc.vel, fx->sc.z3, fx->sc.z4};
    int64_t max_e = 0;
    for (int n = 0; n < 100000; n++) {
        double e[4] = {urand(-0.5, 0.5), urand(-5, 5), urand(-200, 200), urand(-5000, 5000)};
        tau_q31_t eq[4];
        double u_ref = 0.0;
        for (int i = 0; i < 4; i++) {
            eq[i] = q31_of(e[i], zs[i]);
            u_ref -= beta[i] * (eq[i] / TWO31 * zs[i]);
        }
        uint32_t st = 0;
        tau_q31_t u = tau_fblin_fs_law(&fs, eq, &st);
        double ur = u_ref / fx->sc.u * TWO31;
        if (fabs(ur) < TWO31 - 4) {
            int64_t err = llabs((int64_t)u - (int64_t)llround(ur));
            max_e = err > max_e ? err : max_e;
            assert_int_equal(st, 0);
        } else {
            assert_true(st & TAU_STATUS_SAT_ACC);
            assert_int_equal(u, ur > 0 ? INT32_MAX : INT32_MIN);
        }
    }
    printf("# tau_fblin_fs_law max error %lld LSB\n", (long long)max_e);
    assert_true(max_e <= 2); /* one rounding + coefficient quantisation at s = 26 */
}

/* Closed loop on the nonlinear plant, Eqs. (30)–(31), integrated by RK4 (10 sub-steps) with the
 * output held over each 1 ms period: fblin + FS must make h follow the linear error dynamics of
 * Eq. (66), i.e. the same experiment run on the chain of four integrators with the same sampled
 * FS law. Both start from the same state error; the arm starts at rest at h = 0.1 rad and the target is h* = 0 (rest). */
static void rk4(const tau_fblin_plant_t *p, double x[4], double V, double dt)
{
    double k1[4], k2[4], k3[4], k4[4], t[4];
    plant_f(p, x, V, k1);
    for (int i = 0; i < 4; i++) t[i] = x[i] + 0.5 * dt * k1[i];
    plant_f(p, t, V, k2);
    for (int i = 0; i < 4; i++) t[i] = x[i] + 0.5 * dt * k2[i];
    plant_f(p, t, V, k3);
    for (int i = 0; i < 4; i++) t[i] = x[i] + dt * k3[i];
    plant_f(p, t, V, k4);
    for (int i = 0; i < 4; i++) x[i] += dt / 6.0 * (k1[i] + 2 * k2[i] + 2 * k3[i] + k4[i]);
}

static void test_fblin_fs_closed_loop_follows_linear_error_dynamics(void **state)
{
    fixture_t *fx = *state;
    const tau_fblin_scales_t *sc = &fx->sc;
    double beta[4];
    tau_fblin_fs_beta(1.8, 52.0, beta);
    tau_fblin_fs_cfg_t fs;
    assert_int_equal(tau_fblin_fs_design(beta, sc, &fs), TAU_OK);
    tau_fblin_t f;
    tau_fblin_cfg_t cfg;
    assert_int_equal(tau_fblin_cfg_design(&fx->plant, sc, 24.0, &cfg), TAU_OK);
    assert_int_equal(tau_fblin_init(&f, &cfg), TAU_OK);

    const double T = 1e-3;
    double x[4] = {0.1, 0.0, 0.0, 0.0};
    ref_t r0;
    ref_eval(&fx->plant, x, &r0);
    double zl[4] = {r0.z[0], r0.z[1], r0.z[2], r0.z[3]}; /* linear twin, Eq. (41) */
    double max_dev = 0.0, max_h = 0.0;
    int sat_count = 0;
    for (int k = 0; k < 1500; k++) {
        tau_q31_t xq[4] = {q31_of(x[0], sc->pos), q31_of(x[1], sc->vel), q31_of(x[2], sc->pos),
                           q31_of(x[3], sc->vel)};
        tau_q31_t z[4];
        coords_z(&f, xq, z);
        uint32_t st = 0;
        tau_q31_t u = tau_fblin_fs_law(&fs, z, &st); /* h* = 0: e_z = z */
        tau_q31_t v = tau_fblin_output(&f, u, 0);
        if (f.status & TAU_STATUS_SAT_OUT) {
            sat_count++;
        }
        double V = v / TWO31 * sc->out;
        /* linear twin: same sampled law on the integrator chain (u held over the period) */
        double ul = 0.0;
        for (int i = 0; i < 4; i++) ul -= beta[i] * zl[i];
        double h0 = zl[0], h1 = zl[1], h2 = zl[2], h3 = zl[3];
        zl[0] = h0 + T * h1 + T * T / 2 * h2 + T * T * T / 6 * h3 + T * T * T * T / 24 * ul;
        zl[1] = h1 + T * h2 + T * T / 2 * h3 + T * T * T / 6 * ul;
        zl[2] = h2 + T * h3 + T * T / 2 * ul;
        zl[3] = h3 + T * ul;
        for (int j = 0; j < 10; j++) {
            rk4(&fx->plant, x, V, T / 10);
        }
        double h = x[0] + x[2];
        double dev = fabs(h - zl[0]);
        max_dev = dev > max_dev ? dev : max_dev;
        max_h = fabs(h) > max_h ? fabs(h) : max_h;
    }
    double h_end = x[0] + x[2];
    printf("# fblin+FS closed loop: max |h - h_linear| = %.3g rad (h0 = 0.1 rad), "
           "|h(1.5 s)| = %.3g rad, %d saturated periods\n",
           max_dev, fabs(h_end), sat_count);
    assert_int_equal(sat_count, 0);
    /* exact linearisation up to the nonlinearity within one held period (measured 6.8e-6 rad):
     * 0.1% of the initial error */
    assert_true(max_dev < 1e-3 * 0.1);
    assert_true(fabs(h_end) < 1e-4);
    assert_true(max_h < 0.1 + 1e-3); /* no overshoot: Eq. (67) has real double roots */
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_fblin_plant_constants_match_section_6_1),
        cmocka_unit_test(test_fblin_reference_equations_are_lie_derivatives_of_the_plant),
        cmocka_unit_test(test_fblin_coords_and_output_match_float64_eqs_35_40),
        cmocka_unit_test(test_fblin_coordinate_overflow_saturates_with_status_bits),
        cmocka_unit_test(test_fblin_rejects_invalid_configs),
        cmocka_unit_test(test_fblin_fs_law_matches_eq_65_with_eq_68_gains),
        cmocka_unit_test(test_fblin_fs_closed_loop_follows_linear_error_dynamics),
    };
    return cmocka_run_group_tests(tests, setup, NULL);
}
