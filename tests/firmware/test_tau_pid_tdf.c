/* test_tau_pid_tdf.c — tau_pid_tdf against a float64 reference of Gupta–Wang–Barry Eqs. (2)–(3)
 * (same sampled law: derivative on the measurement with a first-order filter, forward-Euler
 * integral, output clamp, conditional integration or back-calculation), across saturation and
 * the ring wrap; anti-windup behaviour; bumpless gain switch; config rejection. */
#include <math.h>
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <string.h>

#include <cmocka.h>

#define TEST_RNG_SEED 0xA0761D6478BD642Full
#include "test_support.h"

#include "tau/tau_pid_tdf.h"

#define FS 2147483648.0 /* raw units: signals are handled as their Q31 integers */

static double sat_raw(double v)
{
    return fmin(fmax(v, -FS), FS - 1.0);
}

/* ------------------------------------------------------------------ float64 reference */

#define H 8192
typedef struct {
    double kp, kd, ki, k0, kb, beta, umin, umax;
    unsigned aw, dsh;
    uint32_t N;
    long double I;
    double df, yprev, u_last;
    int first;
    long n;
    double hist[H];
    /* last inputs, for the bumpless switch */
    double a_last, ad_last;
} ref_t;

static void ref_init(ref_t *r, const tau_pid_tdf_cfg_t *cfg, unsigned dsh)
{
    memset(r, 0, sizeof *r);
    r->kp = tau_gain_to_double(cfg->kp);
    r->kd = tau_gain_to_double(cfg->kd);
    r->ki = tau_gain_to_double(cfg->ki);
    r->k0 = tau_gain_to_double(cfg->k0);
    r->kb = cfg->kb / FS;
    r->beta = (cfg->d_beta == INT32_MAX) ? 1.0 : cfg->d_beta / FS;
    r->umin = cfg->u_min;
    r->umax = cfg->u_max;
    r->aw = cfg->aw;
    r->dsh = dsh;
    r->N = cfg->delay;
    r->first = 1;
}

/* the proportional, derivative and delayed terms, raw units */
static long double ref_main(const ref_t *r, double a, double df, double ad)
{
    return -((long double)r->kp + r->k0) * a - (long double)r->kd * df +
           (long double)r->k0 * ad;
}

static double ref_step(ref_t *r, int32_t rr, int32_t y, int *saturated)
{
    double a = sat_raw((double)y - rr);
    double d = r->first ? 0.0 : sat_raw((double)y - r->yprev);
    r->first = 0;
    r->yprev = y;
    double sc = ldexp(1.0, (int)r->dsh);
    double dl = sat_raw(d * sc) / sc; /* the documented saturating pre-scale */
    r->df = (r->beta == 1.0) ? dl : r->df + r->beta * (dl - r->df);
    r->hist[r->n % H] = a;
    double ad = (r->n >= (long)r->N) ? r->hist[(r->n - (long)r->N) % H] : 0.0;
    r->n++;
    r->a_last = a;
    r->ad_last = ad;
    long double us = ref_main(r, a, r->df, ad) + r->I;
    /* fixed point rounds half up then clamps: u* in [lo - 0.5, hi + 0.5) is in range */
    double u;
    long double inc = -(long double)r->ki * a;
    if (us < r->umin - 0.5 || us >= r->umax + 0.5) {
        int below = us < r->umin - 0.5;
        u = below ? r->umin : r->umax;
        *saturated = 1;
        if (r->aw == TAU_PID_TDF_AW_CONDITIONAL) {
            if (!((below && inc < 0) || (!below && inc > 0))) {
                r->I += inc;
            }
        } else {
            r->I += inc + r->kb * (u - us);
        }
    } else {
        u = (double)floorl(us + 0.5L);
        *saturated = 0;
        r->I += inc;
    }
    r->u_last = u;
    return u;
}

/* ------------------------------------------------------------------ runs */

typedef struct {
    double worst;
    int n_sat, n_lin, n_satint;
} run_stats_t;

/* Setpoint steps plus a noisy first-order "plant" response as the measurement. */
static run_stats_t run_vs_ref(const tau_pid_tdf_cfg_t *cfg, unsigned dsh, uint32_t cap,
                              int steps)
{
    static int32_t buf[H];
    tau_pid_tdf_t c;
    assert_int_equal(tau_pid_tdf_init(&c, cfg, buf, cap), TAU_OK);
    ref_t r;
    ref_init(&r, cfg, dsh);
    run_stats_t s = {0};
    double y = 0.0;
    int32_t sp = 0;
    for (int n = 0; n < steps; n++) {
        if (n % 700 == 0) {
            sp = rq31() / 2;
        }
        y += 0.02 * (sp - y) + (double)(rq31() / 4096);
        y = fmin(fmax(y, -FS), FS - 1);
        int32_t yi = (int32_t)y;
        int sat;
        double ur = ref_step(&r, sp, yi, &sat);
        int32_t u = tau_pid_tdf_step(&c, sp, yi);
        double err = fabs((double)u - ur);
        if (err > s.worst) {
            s.worst = err;
        }
        assert_int_equal((c.status & TAU_STATUS_SAT_OUT) != 0, sat);
        assert_int_equal((c.status & TAU_STATUS_DELAY_FILL) != 0, (uint32_t)n < cfg->delay);
        s.n_sat += sat;
        s.n_lin += !sat;
        s.n_satint += (c.status & TAU_STATUS_SAT_INT) != 0;
    }
    return s;
}

static tau_pid_tdf_cfg_t base_cfg(void)
{
    tau_pid_tdf_cfg_t cfg = {0};
    /* per-sample normalised gains on the grid s = 27: kp = 1.6, K0 = 0.5; kd = 12 (its own
     * shift 24: pre-scale 2^3); ki = 2.1e-4 (its own shift, 31 bits) */
    cfg.kp = gain((int32_t)(1.6 * (1 << 27)), 27);
    cfg.k0 = gain((int32_t)(0.5 * (1 << 27)), 27);
    cfg.kd = gain((int32_t)(12.0 * (1 << 24)), 24);
    assert_int_equal(tau_gain_from_double(2.1e-4, 0, &cfg.ki), TAU_OK);
    cfg.delay = 45;
    cfg.u_min = (int32_t)(-0.3 * FS);
    cfg.u_max = (int32_t)(0.35 * FS);
    cfg.d_beta = (int32_t)(0.15 * FS);
    cfg.kb = 0;
    cfg.aw = TAU_PID_TDF_AW_CONDITIONAL;
    return cfg;
}

static void test_pid_tdf_matches_double_reference_conditional_integration(void **state)
{
    (void)state;
    tau_pid_tdf_cfg_t cfg = base_cfg();
    run_stats_t s = run_vs_ref(&cfg, 3, 64, 40000); /* 625 ring wraps */
    print_message("pid_tdf conditional: max |u - u_ref| = %.3f LSB (%d clamped, %d linear, "
                  "%d anti-windup)\n",
                  s.worst, s.n_sat, s.n_lin, s.n_satint);
    assert_true(s.n_sat > 1000 && s.n_lin > 1000 && s.n_satint > 100);
    /* 0.5 (output rounding) + |kd|·2^-3·1 (filtered derivative within 1 LSB of its pre-scaled
     * units) = 2.0 */
    assert_true(s.worst <= 0.5 + 12.0 / 8.0);
}

static void test_pid_tdf_matches_double_reference_back_calculation(void **state)
{
    (void)state;
    tau_pid_tdf_cfg_t cfg = base_cfg();
    cfg.aw = TAU_PID_TDF_AW_BACKCALC;
    cfg.kb = (int32_t)(0.05 * FS);
    cfg.d_beta = INT32_MAX; /* no filter: the derivative is exact */
    run_stats_t s = run_vs_ref(&cfg, 3, 64, 40000);
    print_message("pid_tdf back-calculation, unfiltered: max |u - u_ref| = %.3f LSB (%d clamped, "
                  "%d linear)\n",
                  s.worst, s.n_sat, s.n_lin);
    assert_true(s.n_sat > 2000 && s.n_lin > 2000);
    assert_true(s.worst <= 0.5 + 1e-3);
}

static void test_pid_tdf_common_shift_gains_and_no_delay(void **state)
{
    (void)state;
    tau_pid_tdf_cfg_t cfg = {0};
    cfg.kp = gain(700000000, 28);
    cfg.kd = gain(300000000, 28);
    cfg.ki = gain(90000000, 30);
    cfg.k0 = gain(0, 0);
    cfg.delay = 0;
    cfg.u_min = INT32_MIN;
    cfg.u_max = INT32_MAX;
    cfg.d_beta = INT32_MAX;
    cfg.aw = TAU_PID_TDF_AW_CONDITIONAL;
    run_stats_t s = run_vs_ref(&cfg, 0, 1, 20000);
    print_message("pid (no TDF term): max error %.3f LSB (%d clamped)\n", s.worst, s.n_sat);
    assert_true(s.worst <= 0.5 + 1e-3);
}

static void test_pid_tdf_small_ki_integrates_with_full_precision(void **state)
{
    (void)state;
    /* ki = 3e-7 per sample next to kp = 1: 8 bits short of 24 on a common grid; here exact */
    tau_pid_tdf_cfg_t cfg = {0};
    cfg.kp = gain(1 << 30, 30);
    assert_int_equal(tau_gain_from_double(3e-7, 0, &cfg.ki), TAU_OK);
    cfg.u_min = INT32_MIN;
    cfg.u_max = INT32_MAX;
    cfg.d_beta = INT32_MAX;
    int32_t buf[1];
    tau_pid_tdf_t c;
    assert_int_equal(tau_pid_tdf_init(&c, &cfg, buf, 1), TAU_OK);
    const double ki = tau_gain_to_double(cfg.ki);
    const int32_t alpha = -(1 << 28); /* y = 0, r = 2^28 */
    double worst = 0.0;
    for (long n = 0; n < 200000; n++) {
        int32_t u = tau_pid_tdf_step(&c, 1 << 28, 0);
        double ref = floor(-1.0 * alpha - ki * alpha * (double)n + 0.5);
        double err = fabs((double)u - ref);
        if (err > worst) {
            worst = err;
        }
    }
    print_message("pid small ki (%.3g): max error over 2e5 steps %.3f LSB\n", ki, worst);
    assert_true(worst <= 0.5 + 1e-6);
}

/* ------------------------------------------------------------------ anti-windup behaviour */

/* Drive the output into saturation for `hold` steps with a constant error, then reverse the
 * error; returns the number of steps until the output leaves the upper limit. */
static int recovery_steps(const tau_pid_tdf_cfg_t *cfg, int hold, int *satint)
{
    int32_t buf[2];
    tau_pid_tdf_t c;
    assert_int_equal(tau_pid_tdf_init(&c, cfg, buf, 2), TAU_OK);
    *satint = 0;
    for (int n = 0; n < hold; n++) {
        (void)tau_pid_tdf_step(&c, 1 << 29, 0); /* alpha = -2^29: u = +kp·2^29 + integral */
        *satint += (c.status & TAU_STATUS_SAT_INT) != 0;
    }
    for (int n = 0; n < 100000; n++) {
        int32_t u = tau_pid_tdf_step(&c, -(1 << 26), 0); /* small reversed error */
        if (u < cfg->u_max) {
            return n;
        }
    }
    return 100000;
}

static tau_pid_tdf_cfg_t windup_cfg(unsigned aw, double kb)
{
    tau_pid_tdf_cfg_t cfg = {0};
    cfg.kp = gain(1 << 29, 30); /* 0.5 */
    cfg.ki = gain(1 << 30, 40); /* ~1e-3 per sample */
    cfg.u_min = (int32_t)(-0.3 * FS);
    cfg.u_max = (int32_t)(0.3 * FS);
    cfg.d_beta = INT32_MAX;
    cfg.kb = (int32_t)(kb * FS);
    cfg.aw = (uint8_t)aw;
    return cfg;
}

static void test_pid_tdf_conditional_integration_limits_windup(void **state)
{
    (void)state;
    int si;
    tau_pid_tdf_cfg_t cfg = windup_cfg(TAU_PID_TDF_AW_CONDITIONAL, 0.0);
    int fast = recovery_steps(&cfg, 20000, &si);
    /* without anti-windup the integral after 20000 steps is ki·2^29·20000 ~ 10 full scales
     * (kept by back-calculation with kb = 0 up to the ±2 full-scale integral range) */
    tau_pid_tdf_cfg_t none = windup_cfg(TAU_PID_TDF_AW_BACKCALC, 0.0);
    int dummy;
    int slow = recovery_steps(&none, 20000, &dummy);
    print_message("recovery after saturation: conditional %d steps, no anti-windup %d steps\n",
                  fast, slow);
    assert_true(si > 19000); /* the hold was reported on (almost) every saturated step */
    assert_true(fast <= 400);
    assert_true(slow > 10 * fast);
}

static void test_pid_tdf_back_calculation_limits_windup(void **state)
{
    (void)state;
    int si;
    tau_pid_tdf_cfg_t cfg = windup_cfg(TAU_PID_TDF_AW_BACKCALC, 0.2);
    int fast = recovery_steps(&cfg, 20000, &si);
    tau_pid_tdf_cfg_t none = windup_cfg(TAU_PID_TDF_AW_BACKCALC, 0.0);
    int dummy;
    int slow = recovery_steps(&none, 20000, &dummy);
    print_message("recovery: back-calculation (kb = 0.2) %d steps, none %d steps\n", fast, slow);
    assert_true(si > 19000);
    assert_true(fast <= 400);
    assert_true(slow > 10 * fast);
}

static void test_pid_tdf_integral_range_is_bounded_and_reported(void **state)
{
    (void)state;
    /* no anti-windup: the integral stops at 2 output full scales, with SAT_INT */
    tau_pid_tdf_cfg_t cfg = windup_cfg(TAU_PID_TDF_AW_BACKCALC, 0.0);
    int32_t buf[2];
    tau_pid_tdf_t c;
    assert_int_equal(tau_pid_tdf_init(&c, &cfg, buf, 2), TAU_OK);
    int satint = 0;
    for (int n = 0; n < 100000; n++) {
        (void)tau_pid_tdf_step(&c, INT32_MAX, INT32_MIN); /* alpha saturates too */
        satint += (c.status & TAU_STATUS_SAT_INT) != 0;
        assert_true(c.status & TAU_STATUS_SAT_ACC);
    }
    assert_true(satint > 50000);
}

/* ------------------------------------------------------------------ bumpless switch */

static void test_pid_tdf_bumpless_gain_switch_keeps_output_continuous(void **state)
{
    (void)state;
    tau_pid_tdf_cfg_t a = base_cfg();
    tau_pid_tdf_cfg_t b = a;
    b.kp = gain((int32_t)(0.4 * (1 << 30)), 30); /* different shift: new grid */
    b.k0 = gain((int32_t)(0.2 * (1 << 30)), 30);
    b.kd = gain((int32_t)(40.0 * (1 << 24)), 24);
    assert_int_equal(tau_gain_from_double(7e-4, 0, &b.ki), TAU_OK);
    b.d_beta = (int32_t)(0.3 * FS);
    int32_t buf[64], buf2[64];
    tau_pid_tdf_t c, fresh;
    assert_int_equal(tau_pid_tdf_init(&c, &a, buf, 64), TAU_OK);
    int32_t sp = 1 << 28, y = 0;
    for (int n = 0; n < 500; n++) {
        y += (sp - y) / 50;
        (void)tau_pid_tdf_step(&c, sp, y);
    }
    int32_t last = tau_pid_tdf_step(&c, sp, y);
    assert_false(c.status & TAU_STATUS_SAT_OUT);
    assert_int_equal(tau_pid_tdf_set_cfg(&c, &b), TAU_OK);
    /* the same inputs again: with the new gains the output starts exactly where it was */
    int32_t next = tau_pid_tdf_step(&c, sp, y);
    assert_true(c.status & TAU_PID_TDF_STATUS_BUMPLESS);
    /* the derivative saw y - y_prev = 0 now, not at the switch: allow kd·|df| of one step */
    print_message("bumpless: last %d, next %d (delta %d LSB)\n", last, next, next - last);
    /* a switch that does not rewrite the integral jumps: compare with the new gains on a
     * controller holding the old integral */
    assert_int_equal(tau_pid_tdf_init(&fresh, &b, buf2, 64), TAU_OK);
    int32_t jump = tau_pid_tdf_step(&fresh, sp, y);
    double delta = fabs((double)next - last), jump_delta = fabs((double)jump - last);
    print_message("bumpless delta %.0f LSB vs %.0f LSB without the integral rewrite\n", delta,
                  jump_delta);
    assert_true(delta < 0.01 * jump_delta);
    /* and with a step of exactly the last inputs (no derivative change) it is exact */
    tau_pid_tdf_t d;
    int32_t buf3[64];
    assert_int_equal(tau_pid_tdf_init(&d, &a, buf3, 64), TAU_OK);
    for (int n = 0; n < 300; n++) {
        (void)tau_pid_tdf_step(&d, sp, 12345);
    }
    int32_t held = tau_pid_tdf_step(&d, sp, 12345);
    assert_int_equal(tau_pid_tdf_set_cfg(&d, &b), TAU_OK);
    int32_t after = tau_pid_tdf_step(&d, sp, 12345);
    /* only the new ki's first increment (integral is forward Euler: none yet) and the delayed
     * term's sample move it: both constant inputs, so the output is unchanged */
    assert_int_equal(after, held);
    /* a failed switch leaves everything as it was */
    tau_pid_tdf_cfg_t bad = b;
    bad.delay = 3;
    tau_pid_tdf_t before = d;
    assert_int_equal(tau_pid_tdf_set_cfg(&d, &bad), TAU_ERR_CONFIG);
    assert_memory_equal(&before, &d, sizeof d);
}

static void test_pid_tdf_bumpless_matches_reference_through_the_switch(void **state)
{
    (void)state;
    tau_pid_tdf_cfg_t a = base_cfg(), b = base_cfg();
    b.kp = gain((int32_t)(2.4 * (1 << 27)), 27);
    b.k0 = gain((int32_t)(0.1 * (1 << 27)), 27);
    b.kd = gain((int32_t)(6.0 * (1 << 24)), 24);
    assert_int_equal(tau_gain_from_double(5e-4, 0, &b.ki), TAU_OK);
    b.d_beta = INT32_MAX;
    a.d_beta = INT32_MAX;
    static int32_t buf[64];
    tau_pid_tdf_t c;
    assert_int_equal(tau_pid_tdf_init(&c, &a, buf, 64), TAU_OK);
    ref_t r;
    ref_init(&r, &a, 3);
    double worst = 0.0, y = 0.0;
    int32_t sp = 1 << 27;
    for (int n = 0; n < 6000; n++) {
        if (n == 3000) {
            assert_int_equal(tau_pid_tdf_set_cfg(&c, &b), TAU_OK);
            /* the reference switch: I := u_last − main_new(last inputs) */
            ref_t nb;
            ref_init(&nb, &b, 3);
            long double I_new = r.u_last - ref_main(&nb, r.a_last, r.df, r.ad_last);
            ref_t keep = r;
            ref_init(&r, &b, 3);
            memcpy(r.hist, keep.hist, sizeof r.hist);
            r.n = keep.n;
            r.first = 0;
            r.yprev = keep.yprev;
            r.df = keep.df;
            r.I = I_new;
        }
        if (n % 900 == 0) {
            sp = rq31() / 4;
        }
        y += 0.03 * (sp - y) + (double)(rq31() / 8192);
        int32_t yi = (int32_t)y;
        int sat;
        double ur = ref_step(&r, sp, yi, &sat);
        int32_t u = tau_pid_tdf_step(&c, sp, yi);
        double err = fabs((double)u - ur);
        if (err > worst) {
            worst = err;
        }
    }
    print_message("pid_tdf through a bumpless switch: max error %.3f LSB\n", worst);
    assert_true(worst <= 0.5 + 1e-3);
}

/* ------------------------------------------------------------------ derivative, reset */

static void test_pid_tdf_derivative_on_measurement_has_no_setpoint_kick(void **state)
{
    (void)state;
    tau_pid_tdf_cfg_t cfg = {0};
    cfg.kd = gain(1 << 30, 28); /* kd = 4 */
    cfg.u_min = INT32_MIN;
    cfg.u_max = INT32_MAX;
    cfg.d_beta = INT32_MAX;
    int32_t buf[1];
    tau_pid_tdf_t c;
    assert_int_equal(tau_pid_tdf_init(&c, &cfg, buf, 1), TAU_OK);
    assert_int_equal(tau_pid_tdf_step(&c, 0, 5000), 0); /* first step: no previous y */
    assert_int_equal(tau_pid_tdf_step(&c, 1 << 29, 5000), 0); /* setpoint step: no kick */
    assert_int_equal(tau_pid_tdf_step(&c, 1 << 29, 6000), -4000); /* y step: -kd·Δy */
    tau_pid_tdf_reset(&c);
    assert_int_equal(tau_pid_tdf_step(&c, 0, -7000), 0);
    assert_int_equal(tau_pid_tdf_step(&c, 0, -7000), 0);
}

static void test_pid_tdf_extreme_inputs_never_overflow(void **state)
{
    (void)state;
    tau_pid_tdf_cfg_t cfg = {0};
    cfg.kp = gain(700000000, 5);
    cfg.k0 = gain(-700000000, 5);
    cfg.kd = gain(700000000, 5);
    cfg.ki = gain(1 << 30, 7);
    cfg.delay = 1;
    cfg.u_min = INT32_MIN;
    cfg.u_max = INT32_MAX;
    cfg.d_beta = 12345;
    cfg.kb = INT32_MAX;
    const int32_t ext[3] = {INT32_MIN, INT32_MAX, 0};
    for (unsigned aw = 0; aw < 2; aw++) {
        cfg.aw = (uint8_t)aw;
        int32_t buf[2];
        tau_pid_tdf_t c;
        assert_int_equal(tau_pid_tdf_init(&c, &cfg, buf, 2), TAU_OK);
        for (int n = 0; n < 3000; n++) {
            int32_t u = tau_pid_tdf_step(&c, ext[rng() % 3], ext[rng() % 3]);
            (void)u;
        }
    }
}

/* ------------------------------------------------------------------ config */

static void test_pid_tdf_rejects_bad_configs_with_their_error_codes(void **state)
{
    (void)state;
    tau_pid_tdf_cfg_t ok = base_cfg();
    int32_t buf[64];
    tau_pid_tdf_t c;
    assert_int_equal(tau_pid_tdf_init(&c, &ok, buf, 64), TAU_OK);
    assert_int_equal(tau_pid_tdf_init(NULL, &ok, buf, 64), TAU_ERR_NULL);
    assert_int_equal(tau_pid_tdf_init(&c, NULL, buf, 64), TAU_ERR_NULL);
    assert_int_equal(tau_pid_tdf_init(&c, &ok, NULL, 64), TAU_ERR_NULL);
    assert_int_equal(tau_pid_tdf_init(&c, &ok, buf, 48), TAU_ERR_CAPACITY);
    assert_int_equal(tau_pid_tdf_init(&c, &ok, buf, 32), TAU_ERR_RANGE); /* delay 45 > 31 */
    tau_pid_tdf_cfg_t bad = ok;
    bad.u_min = bad.u_max + 1;
    assert_int_equal(tau_pid_tdf_init(&c, &bad, buf, 64), TAU_ERR_RANGE);
    bad = ok;
    bad.d_beta = 0;
    assert_int_equal(tau_pid_tdf_init(&c, &bad, buf, 64), TAU_ERR_RANGE);
    bad = ok;
    bad.kb = -1;
    assert_int_equal(tau_pid_tdf_init(&c, &bad, buf, 64), TAU_ERR_RANGE);
    bad = ok;
    bad.aw = 7;
    assert_int_equal(tau_pid_tdf_init(&c, &bad, buf, 64), TAU_ERR_CONFIG);
    bad = ok;
    bad.kp.s = 4; /* overflows the accumulator format */
    assert_int_equal(tau_pid_tdf_init(&c, &bad, buf, 64), TAU_ERR_RANGE);
    bad = ok;
    bad.k0 = gain(1 << 30, 40); /* 2^10 below kp on the grid: < 24 bits */
    assert_int_equal(tau_pid_tdf_init(&c, &bad, buf, 64), TAU_ERR_RANGE);
    bad = ok;
    bad.kd = gain(1 << 30, 5); /* 2^22 above the grid: pre-scale beyond 30 bits? no: 22 */
    assert_int_equal(tau_pid_tdf_init(&c, &bad, buf, 64), TAU_OK);
    bad = ok;
    bad.kp = gain(1 << 30, 40); /* all proportional gains tiny: grid capped at s = 28 */
    bad.k0 = gain(0, 0);
    assert_int_equal(tau_pid_tdf_init(&c, &bad, buf, 64), TAU_ERR_RANGE);
    bad = ok;
    bad.ki = gain(1 << 30, 62); /* 2^-32: below the integrator's resolution on s = 27 */
    assert_int_equal(tau_pid_tdf_init(&c, &bad, buf, 64), TAU_ERR_RANGE);
    bad = ok;
    bad.ki = gain(1 << 30, 26); /* ki = 16 per sample: above 2^(29-27) = 4 */
    assert_int_equal(tau_pid_tdf_init(&c, &bad, buf, 64), TAU_ERR_RANGE);
    bad.ki = gain(1 << 30, 29); /* ki = 2: inside the window, exact */
    assert_int_equal(tau_pid_tdf_init(&c, &bad, buf, 64), TAU_OK);
    bad = ok;
    bad.ki = gain(INT32_MIN, 30);
    assert_int_equal(tau_pid_tdf_init(&c, &bad, buf, 64), TAU_ERR_RANGE);
    assert_int_equal(tau_pid_tdf_set_cfg(NULL, &ok), TAU_ERR_NULL);
    assert_int_equal(tau_pid_tdf_set_cfg(&c, NULL), TAU_ERR_NULL);
}

/* A gain change right after saturated steps: the bumpless target is the last output as
 * written, u_max, not the unclamped sum (the step after a saturated one clears its status and
 * runs the kernel; the output it stored must still be the one set_cfg reproduces). Pure P + I,
 * kp = 1: alpha = -2^30 gives u* = 2^30 > u_max = 2^28. With the same gains swapped in, the
 * next step on the same inputs gives exactly u_max again, in range (BUMPLESS, no SAT_OUT);
 * a target taken from the unclamped sum would give 2^30 there, clamped with SAT_OUT. */
static void test_pid_tdf_bumpless_after_saturation_targets_the_clamped_output(void **state)
{
    (void)state;
    tau_pid_tdf_cfg_t cfg = {0};
    cfg.kp = gain(1 << 30, 30);
    cfg.ki = gain(1 << 30, 40);
    cfg.delay = 1;
    cfg.u_min = -(1 << 28);
    cfg.u_max = 1 << 28;
    cfg.d_beta = TAU_Q31_MAX;
    cfg.aw = TAU_PID_TDF_AW_CONDITIONAL;
    int32_t buf[2];
    tau_pid_tdf_t c;
    assert_int_equal(tau_pid_tdf_init(&c, &cfg, buf, 2), TAU_OK);
    for (int n = 0; n < 4; n++) {
        assert_int_equal(tau_pid_tdf_step(&c, 0, -(1 << 30)), 1 << 28);
        if (n > 0) {
            assert_true(c.status & TAU_STATUS_SAT_OUT);
        }
    }
    assert_int_equal(tau_pid_tdf_set_cfg(&c, &cfg), TAU_OK);
    assert_int_equal(tau_pid_tdf_step(&c, 0, -(1 << 30)), 1 << 28);
    assert_int_equal(c.status, TAU_PID_TDF_STATUS_BUMPLESS);
    /* the bit lasts one step (the integral, -ki·alpha > 0 per step, then saturates again) */
    assert_int_equal(tau_pid_tdf_step(&c, 0, -(1 << 30)), 1 << 28);
    assert_int_equal(c.status & TAU_PID_TDF_STATUS_BUMPLESS, 0);
}

/* Turning the derivative filter on with set_cfg restarts it from the current df (bumpless):
 * before, it resumed from the state it had when it was turned off, so df jumped, and when that
 * stale state was large the filter output wrapped around instead of saturating. Here the filter
 * first settles at df = 2^30, is turned off (df then follows d, driven to -2^31), and turned
 * on again with beta = 3/4 on a full-scale rise: df must move from -2^31 by 3/4 of the
 * (saturated) difference, to -2^29 (the stale state would have given 2^30 + 3/4·(2^31 - 1),
 * wrapped to -1.5·2^30). u = -kd·df with kd = 2^-8 per pre-scaled unit (pre-scale 2^8). */
static void test_pid_tdf_filter_turned_on_restarts_from_current_derivative(void **state)
{
    (void)state;
    static int32_t buf[4];
    tau_pid_tdf_cfg_t on = {0};
    on.kp = gain(0, 28);
    on.kd = gain(1 << 24, 20); /* 16 per sample: pre-scale 2^(28 - 20), m_d = -2^24 at s = 28 */
    on.ki = gain(0, 28);
    on.k0 = gain(0, 28);
    on.u_min = INT32_MIN;
    on.u_max = INT32_MAX;
    on.d_beta = 3 << 29; /* 3/4 */
    on.aw = TAU_PID_TDF_AW_CONDITIONAL;
    tau_pid_tdf_cfg_t off = on;
    off.d_beta = TAU_Q31_MAX;
    tau_pid_tdf_t c;
    assert_int_equal(tau_pid_tdf_init(&c, &on, buf, 4), TAU_OK);
    int32_t y = 0, u = 0;
    for (int n = 0; n < 60; n++) { /* d = 2^22, pre-scaled 2^30: df settles at 2^30 */
        u = tau_pid_tdf_step(&c, 0, y);
        y += 1 << 22;
    }
    assert_int_equal(u, -(1 << 26)); /* -df / 16 */
    assert_int_equal(tau_pid_tdf_set_cfg(&c, &off), TAU_OK);
    y -= 1 << 30; /* d = -2^30 + ..., pre-scaled beyond -2^31: saturates */
    u = tau_pid_tdf_step(&c, 0, y);
    assert_int_equal(u, 1 << 27); /* df = -2^31 */
    assert_int_equal(tau_pid_tdf_set_cfg(&c, &on), TAU_OK);
    y += 1 << 30; /* pre-scaled d saturates at 2^31 - 1 */
    u = tau_pid_tdf_step(&c, 0, y);
    /* df = -2^31 + 3/4·(2^31 - 1 + 2^31), the difference saturated to 2^31 - 1 first */
    double df = -2147483648.0 + 0.75 * 2147483647.0;
    assert_true(fabs((double)u - (-df / 16.0)) <= 1.0);
    assert_true(c.status & TAU_STATUS_SAT_ACC);
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_pid_tdf_matches_double_reference_conditional_integration),
        cmocka_unit_test(test_pid_tdf_matches_double_reference_back_calculation),
        cmocka_unit_test(test_pid_tdf_common_shift_gains_and_no_delay),
        cmocka_unit_test(test_pid_tdf_small_ki_integrates_with_full_precision),
        cmocka_unit_test(test_pid_tdf_conditional_integration_limits_windup),
        cmocka_unit_test(test_pid_tdf_back_calculation_limits_windup),
        cmocka_unit_test(test_pid_tdf_integral_range_is_bounded_and_reported),
        cmocka_unit_test(test_pid_tdf_bumpless_gain_switch_keeps_output_continuous),
        cmocka_unit_test(test_pid_tdf_bumpless_matches_reference_through_the_switch),
        cmocka_unit_test(test_pid_tdf_derivative_on_measurement_has_no_setpoint_kick),
        cmocka_unit_test(test_pid_tdf_extreme_inputs_never_overflow),
        cmocka_unit_test(test_pid_tdf_rejects_bad_configs_with_their_error_codes),
        cmocka_unit_test(test_pid_tdf_filter_turned_on_restarts_from_current_derivative),
        cmocka_unit_test(test_pid_tdf_bumpless_after_saturation_targets_the_clamped_output),
    };
    return cmocka_run_group_tests(tests, NULL, NULL);
}
