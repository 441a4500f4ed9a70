/* test_tau_pd.c — tau_pd against a float64 reference of Szaksz–Stepan Eq. (3), the fixed-point
 * tanh against tanh(), delay latency across the ring wrap, and config rejection. */
#include <math.h>
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <stdio.h>
#include <string.h>

#include <cmocka.h>

#define TEST_RNG_SEED 0x9E3779B97F4A7C15ull
#include "test_support.h"

#include "tau/tau_pd.h"

/* ------------------------------------------------------------------ tanh */

static void test_pd_tanh_within_stated_error_over_full_range(void **state)
{
    (void)state;
    double worst = 0.0;
    double worst_at = 0.0;
    /* dense sweep over [-13, 13] (beyond the table end at 12) */
    for (int64_t i = -13LL * 65536; i <= 13LL * 65536; i++) {
        int64_t a = i * 32768; /* step 2^-16 in Q31 */
        double ref = tanh((double)a * LSB) * 2147483648.0;
        double err = fabs((double)tau_pd_tanh(a) - ref);
        if (err > worst) {
            worst = err;
            worst_at = (double)a * LSB;
        }
    }
    /* random arguments, including ones between the sweep points and huge ones */
    for (int i = 0; i < 1000000; i++) {
        int64_t a = (int64_t)(rng() >> (i % 3 == 0 ? 1 : 28)) * ((rng() & 1u) ? 1 : -1);
        double ref = tanh((double)a * LSB) * 2147483648.0;
        double err = fabs((double)tau_pd_tanh(a) - ref);
        if (err > worst) {
            worst = err;
            worst_at = (double)a * LSB;
        }
    }
    /* extremes */
    assert_int_equal(tau_pd_tanh(INT64_MAX), INT32_MAX);
    assert_int_equal(tau_pd_tanh(INT64_MIN), -INT32_MAX);
    assert_int_equal(tau_pd_tanh(0), 0);
    print_message("tanh: max |error| = %.3f LSB at a = %.6f (stated bound %.2f LSB)\n", worst,
                  worst_at, TAU_PD_TANH_MAX_ERR_LSB);
    assert_true(worst <= TAU_PD_TANH_MAX_ERR_LSB);
}

static void test_pd_tanh_is_odd_and_monotone_to_one_lsb(void **state)
{
    (void)state;
    int32_t prev = tau_pd_tanh(-((int64_t)13 << 31));
    for (int64_t a = -((int64_t)13 << 31); a <= ((int64_t)13 << 31); a += 40009) {
        int32_t t = tau_pd_tanh(a);
        assert_true((int64_t)t >= (int64_t)prev - 1);
        assert_int_equal(tau_pd_tanh(-a), -t);
        prev = t;
    }
}

/* ------------------------------------------------------------------ float64 reference */

typedef struct {
    double kp, kd, q;
    unsigned sat;
    size_t n, head;
    double hist[4096];
} ref_pd_t;

static double ref_step(ref_pd_t *r, double x, double v, uint32_t delay)
{
    double p = -r->kp * x - r->kd * v; /* output units */
    double f = (r->sat == TAU_PD_SAT_CLAMP) ? fmin(fmax(p / r->q, -1.0), 1.0) : tanh(p / r->q);
    r->head = (r->head + 1) % 4096;
    r->hist[r->head] = r->q * f;
    return r->hist[(r->head + 4096 - delay) % 4096];
}

/* Run `steps` random-walk inputs through tau_pd and the reference; returns the max error in
 * LSB and counts saturated steps. */
static double run_vs_ref(const tau_pd_cfg_t *cfg, uint32_t cap, int steps, int *n_sat,
                         int *n_lin)
{
    static int32_t buf[4096];
    tau_pd_t c;
    assert_int_equal(tau_pd_init(&c, cfg, buf, cap), TAU_OK);
    ref_pd_t r = {0};
    r.kp = tau_gain_to_double(cfg->kp);
    r.kd = tau_gain_to_double(cfg->kd);
    r.q = q2d(cfg->q);
    r.sat = cfg->sat;
    double worst = 0.0;
    int64_t x = 0, v = 0;
    *n_sat = 0;
    *n_lin = 0;
    for (int n = 0; n < steps; n++) {
        /* random walk spanning the whole Q31 range, with occasional full-scale jumps */
        x += (int64_t)(rq31() / 64);
        v += (int64_t)(rq31() / 16);
        if (n % 997 == 0) {
            x = (rng() & 1u) ? INT32_MAX : INT32_MIN;
        }
        if (x > INT32_MAX || x < INT32_MIN) {
            x = x / 2;
        }
        if (v > INT32_MAX || v < INT32_MIN) {
            v = -v / 2;
        }
        int32_t u = tau_pd_step(&c, (int32_t)x, (int32_t)v);
        double ur = ref_step(&r, q2d((int32_t)x), q2d((int32_t)v), cfg->delay);
        double err = fabs((double)u - ur * 2147483648.0);
        if (err > worst) {
            worst = err;
        }
        if ((uint32_t)n < cfg->delay) {
            assert_true(c.status & TAU_STATUS_DELAY_FILL);
            assert_int_equal(u, 0);
        } else {
            assert_false(c.status & TAU_STATUS_DELAY_FILL);
        }
        if (c.status & TAU_STATUS_SAT_OUT) {
            (*n_sat)++;
        } else {
            (*n_lin)++;
        }
    }
    return worst;
}

static void test_pd_clamp_matches_double_reference_across_saturation_and_wrap(void **state)
{
    (void)state;
    tau_pd_cfg_t cfg = {0};
    /* kp = 0.9, kd = 0.45 on one shift (exact), Q = 0.6 of full scale */
    cfg.kp = gain((int32_t)(0.9 * (1 << 29)), 29);
    cfg.kd = gain((int32_t)(0.45 * (1 << 29)), 29);
    cfg.q = (int32_t)(0.6 * 2147483648.0);
    cfg.delay = 37;
    cfg.sat = TAU_PD_SAT_CLAMP;
    int n_sat, n_lin;
    double worst = run_vs_ref(&cfg, 64, 20000, &n_sat, &n_lin); /* 312 wraps of the ring */
    print_message("pd clamp: max |u - u_ref| = %.3f LSB (%d saturated, %d linear steps)\n", worst,
                  n_sat, n_lin);
    assert_true(n_sat > 1000 && n_lin > 1000);
    assert_true(worst <= 0.5 + 1e-6); /* one rounding half up */
}

static void test_pd_clamp_small_gains_use_the_high_word_path(void **state)
{
    (void)state;
    /* shifts above 32 (gains below 1/2): the narrowing takes hi >> (s - 32) */
    tau_pd_cfg_t cfg = {0};
    cfg.kp = gain(-1100000001, 40); /* ~ -0.001; mantissa sum below 3·2^29: used exactly */
    cfg.kd = gain(987654322, 41); /* even: aligns exactly onto s = 40 */
    cfg.q = (int32_t)(0.0004 * 2147483648.0);
    cfg.delay = 5;
    cfg.sat = TAU_PD_SAT_CLAMP;
    int n_sat, n_lin;
    double worst = run_vs_ref(&cfg, 8, 5000, &n_sat, &n_lin);
    print_message("pd clamp, s = 40: max error %.9f LSB (%d saturated, %d linear)\n", worst, n_sat,
                  n_lin);
    assert_true(n_sat > 100 && n_lin > 100);
    assert_true(worst <= 0.5 + 1e-6);
}

static void test_pd_tanh_step_matches_double_reference(void **state)
{
    (void)state;
    tau_pd_cfg_t cfg = {0};
    cfg.kp = gain((int32_t)(2.5 * (1 << 28)), 28);
    cfg.kd = gain((int32_t)(-1.25 * (1 << 28)), 28);
    cfg.q = (int32_t)(0.35 * 2147483648.0);
    cfg.delay = 100;
    cfg.sat = TAU_PD_SAT_TANH;
    int n_sat, n_lin;
    double worst = run_vs_ref(&cfg, 128, 20000, &n_sat, &n_lin);
    print_message("pd tanh: max |u - u_ref| = %.3f LSB (stated %.2f; %d steps |p/Q| >= 1)\n", worst,
                  TAU_PD_STEP_TANH_MAX_ERR_LSB, n_sat);
    assert_true(n_sat > 1000 && n_lin > 1000);
    assert_true(worst <= TAU_PD_STEP_TANH_MAX_ERR_LSB);
}

static void test_pd_tanh_full_scale_q(void **state)
{
    (void)state;
    tau_pd_cfg_t cfg = {0};
    cfg.kp = gain(1 << 30, 30);
    cfg.kd = gain(0, 30);
    cfg.q = INT32_MAX;
    cfg.delay = 0;
    cfg.sat = TAU_PD_SAT_TANH;
    int n_sat, n_lin;
    double worst = run_vs_ref(&cfg, 1, 5000, &n_sat, &n_lin);
    print_message("pd tanh, Q = 1: max error %.3f LSB\n", worst);
    assert_true(worst <= TAU_PD_STEP_TANH_MAX_ERR_LSB);
}

/* ------------------------------------------------------------------ delay, extremes */

static void test_pd_impulse_comes_out_exactly_n_steps_later_after_wrap(void **state)
{
    (void)state;
    int32_t buf[16];
    for (uint32_t N = 0; N < 16; N += 5) {
        tau_pd_cfg_t cfg = {0};
        cfg.kp = gain(-(1 << 29), 30); /* p = +0.5·x */
        cfg.kd = gain(0, 30);
        cfg.q = INT32_MAX;
        cfg.delay = N;
        cfg.sat = TAU_PD_SAT_CLAMP;
        tau_pd_t c;
        assert_int_equal(tau_pd_init(&c, &cfg, buf, 16), TAU_OK);
        for (int n = 0; n < 200; n++) { /* run past several wraps, then the impulse */
            (void)tau_pd_step(&c, 0, 0);
        }
        int32_t first = tau_pd_step(&c, 1 << 30, 0);
        if (N == 0) {
            assert_int_equal(first, 1 << 29);
            continue;
        }
        assert_int_equal(first, 0);
        for (uint32_t k = 1; k < N; k++) {
            assert_int_equal(tau_pd_step(&c, 0, 0), 0);
        }
        assert_int_equal(tau_pd_step(&c, 0, 0), 1 << 29);
        assert_int_equal(tau_pd_step(&c, 0, 0), 0);
    }
}

static void test_pd_extreme_inputs_saturate_without_overflow(void **state)
{
    (void)state;
    int32_t buf[2];
    const int32_t xs[] = {INT32_MIN, INT32_MAX, 0, -1};
    tau_pd_cfg_t cfg = {0};
    /* the largest gains the mantissa-sum rule allows */
    cfg.kp = gain((3 << 28) - 1, 5);
    cfg.kd = gain(-(3 << 28), 5);
    cfg.q = INT32_MAX;
    cfg.delay = 0;
    for (unsigned sat = 0; sat < 2; sat++) {
        cfg.sat = (uint8_t)sat;
        tau_pd_t c;
        assert_int_equal(tau_pd_init(&c, &cfg, buf, 2), TAU_OK);
        for (unsigned i = 0; i < 4; i++) {
            for (unsigned j = 0; j < 4; j++) {
                double p = -tau_gain_to_double(cfg.kp) * q2d(xs[i]) -
                           tau_gain_to_double(cfg.kd) * q2d(xs[j]);
                double ref = sat ? tanh(p / q2d(INT32_MAX)) * q2d(INT32_MAX)
                                 : fmin(fmax(p, -q2d(INT32_MAX)), q2d(INT32_MAX));
                int32_t u = tau_pd_step(&c, xs[i], xs[j]);
                assert_true(fabs((double)u - ref * 2147483648.0) <= 4.0);
            }
        }
    }
}

/* ------------------------------------------------------------------ config */

static void test_pd_aligns_gains_of_different_shifts(void **state)
{
    (void)state;
    int32_t b1[8], b2[8];
    tau_pd_cfg_t a = {0}, b = {0};
    /* the same gains, once on one shift and once normalised separately */
    a.kp = gain(1500000000, 30);
    a.kd = gain(1500000000 / 64, 30); /* exact: 1500000000 is divisible by 64? no -> rounded */
    b.kp = gain(1500000000, 30);
    b.kd = gain(1500000000, 36); /* kd = kp / 64 */
    a.q = b.q = INT32_MAX;
    a.sat = b.sat = TAU_PD_SAT_CLAMP;
    tau_pd_t ca, cb;
    assert_int_equal(tau_pd_init(&ca, &a, b1, 8), TAU_OK);
    assert_int_equal(tau_pd_init(&cb, &b, b2, 8), TAU_OK);
    /* 1500000000/64 = 23437500 exactly, so both grids hold the same kd */
    for (int n = 0; n < 2000; n++) {
        int32_t x = rq31() / 4, v = rq31();
        assert_int_equal(tau_pd_step(&ca, x, v), tau_pd_step(&cb, x, v));
    }
}

static void test_pd_rejects_bad_configs_with_their_error_codes(void **state)
{
    (void)state;
    int32_t buf[8];
    tau_pd_t c;
    tau_pd_cfg_t ok = {0};
    ok.kp = gain(1 << 30, 30);
    ok.kd = gain(1 << 29, 30);
    ok.q = 1 << 30;
    ok.delay = 7;
    ok.sat = TAU_PD_SAT_CLAMP;
    assert_int_equal(tau_pd_init(&c, &ok, buf, 8), TAU_OK);
    assert_int_equal(tau_pd_init(NULL, &ok, buf, 8), TAU_ERR_NULL);
    assert_int_equal(tau_pd_init(&c, NULL, buf, 8), TAU_ERR_NULL);
    assert_int_equal(tau_pd_init(&c, &ok, NULL, 8), TAU_ERR_NULL);
    assert_int_equal(tau_pd_init(&c, &ok, buf, 6), TAU_ERR_CAPACITY);
    tau_pd_cfg_t bad = ok;
    bad.delay = 8; /* > capacity - 1 */
    assert_int_equal(tau_pd_init(&c, &bad, buf, 8), TAU_ERR_RANGE);
    bad = ok;
    bad.kp.s = 4; /* below TAU_GAIN_ACC_SHIFT_MIN: overflows the accumulator format */
    assert_int_equal(tau_pd_init(&c, &bad, buf, 8), TAU_ERR_RANGE);
    bad = ok;
    bad.kp.s = 63; /* invalid shift */
    assert_int_equal(tau_pd_init(&c, &bad, buf, 8), TAU_ERR_RANGE);
    bad = ok;
    bad.kp.m = INT32_MIN;
    assert_int_equal(tau_pd_init(&c, &bad, buf, 8), TAU_ERR_RANGE);
    bad = ok;
    bad.kd = gain(1 << 30, 39); /* 2^9 below kp: 22 bits left on kp's grid */
    assert_int_equal(tau_pd_init(&c, &bad, buf, 8), TAU_ERR_RANGE);
    bad.kd = gain(1 << 30, 37); /* 2^7 below: 24 bits, accepted */
    assert_int_equal(tau_pd_init(&c, &bad, buf, 8), TAU_OK);
    bad = ok;
    bad.q = 0;
    assert_int_equal(tau_pd_init(&c, &bad, buf, 8), TAU_ERR_RANGE);
    bad = ok;
    bad.sat = 2;
    assert_int_equal(tau_pd_init(&c, &bad, buf, 8), TAU_ERR_CONFIG);
    /* a failed init leaves the controller as it was */
    assert_int_equal(tau_pd_init(&c, &ok, buf, 8), TAU_OK);
    (void)tau_pd_step(&c, 1 << 20, 0);
    tau_pd_t before = c;
    assert_int_equal(tau_pd_init(&c, &bad, buf, 8), TAU_ERR_CONFIG);
    assert_memory_equal(&before, &c, sizeof c);
}

static void test_pd_set_cfg_swaps_gains_and_keeps_history(void **state)
{
    (void)state;
    int32_t buf[8];
    tau_pd_cfg_t a = {0};
    a.kp = gain(-(1 << 30), 30); /* p = x */
    a.kd = gain(0, 30);
    a.q = INT32_MAX;
    a.delay = 2;
    a.sat = TAU_PD_SAT_CLAMP;
    tau_pd_cfg_t b = a;
    b.kp = gain(-(1 << 30), 31); /* p = x / 2 */
    tau_pd_t c;
    assert_int_equal(tau_pd_init(&c, &a, buf, 8), TAU_OK);
    (void)tau_pd_step(&c, 1000, 0);
    (void)tau_pd_step(&c, 2000, 0);
    assert_int_equal(tau_pd_set_cfg(&c, &b), TAU_OK);
    assert_int_equal(tau_pd_step(&c, 4000, 0), 1000); /* history of the old gains */
    assert_int_equal(tau_pd_step(&c, 4000, 0), 2000);
    assert_int_equal(tau_pd_step(&c, 4000, 0), 2000); /* 4000 / 2 with the new gains */
    tau_pd_cfg_t d = b;
    d.delay = 3;
    assert_int_equal(tau_pd_set_cfg(&c, &d), TAU_ERR_CONFIG);
    d = b;
    d.q = -5;
    assert_int_equal(tau_pd_set_cfg(&c, &d), TAU_ERR_RANGE);
    tau_pd_reset(&c);
    assert_int_equal(tau_pd_step(&c, 4000, 0), 0);
    assert_true(c.status & TAU_STATUS_DELAY_FILL);
}

/* An input that switches between regimes: small, full-scale random, the extremes, a hold. */
/* Clamp mode against an exact integer model of the sampled law, step by step, output AND status
 * bits: p = round_half_up((m_p·x + m_d·v) / 2^s) clamped to ±Q (SAT_OUT when clamped), delayed N
 * steps (DELAY_FILL for the first N), with resets and gain swaps in the run. This pins the
 * fast/slow split of tau_pd_step: status bits must appear and clear on exactly the right step. */
static void test_pd_clamp_output_and_status_match_exact_model_step_by_step(void **state)
{
    (void)state;
    static int32_t buf[64];
    enum { N = 11 };
    tau_pd_cfg_t cfg[2];
    memset(cfg, 0, sizeof cfg);
    cfg[0].kp = gain(858993459, 31); /* 0.4 and -0.2 on one grid, used exactly */
    cfg[0].kd = gain(-429496730, 31);
    cfg[0].q = 1 << 29;
    cfg[0].delay = N;
    cfg[0].sat = TAU_PD_SAT_CLAMP;
    cfg[1] = cfg[0];
    cfg[1].kp = gain(644245094, 31);
    cfg[1].q = INT32_MAX;
    tau_pd_t c;
    assert_int_equal(tau_pd_init(&c, &cfg[0], buf, 16), TAU_OK);
    int32_t hist_p[N + 1] = {0};
    uint32_t hist_st[N + 1] = {0};
    uint32_t since_reset = 0, head = 0, which = 0, rx = 0, rv = 0;
    int32_t x = 0, v = 0;
    uint32_t n_sat = 0, n_clear = 0;
    for (int n = 0; n < 60000; n++) {
        if (n % 4999 == 4998) {
            tau_pd_reset(&c);
            for (int k = 0; k <= N; k++) {
                hist_p[k] = 0;
            }
            since_reset = 0;
        }
        if (n % 1733 == 1732) {
            which ^= 1u;
            assert_int_equal(tau_pd_set_cfg(&c, &cfg[which]), TAU_OK);
        }
        x = regime_input(&rx, x);
        v = regime_input(&rv, v);
        const tau_pd_cfg_t *k = &cfg[which];
        int64_t acc = -(int64_t)k->kp.m * x - (int64_t)k->kd.m * v + ((int64_t)1 << 30);
        int64_t p = acc >> 31; /* floor: round half up of the exact sum */
        uint32_t st = 0;
        if (p > k->q || p < -k->q) {
            p = (p > 0) ? k->q : -k->q;
            st = TAU_STATUS_SAT_OUT;
        }
        head = (head + 1u) % (N + 1u);
        hist_p[head] = (int32_t)p;
        hist_st[head] = st;
        int32_t want = hist_p[(head + 1u) % (N + 1u)]; /* N steps ago (0 while filling) */
        since_reset++;
        if (since_reset <= N) {
            st |= TAU_STATUS_DELAY_FILL;
        }
        int32_t u = tau_pd_step(&c, x, v);
        assert_int_equal(u, want);
        assert_int_equal(c.status, st);
        n_sat += (st & TAU_STATUS_SAT_OUT) != 0u;
        n_clear += (n > 0 && st == 0u && hist_st[(head + N) % (N + 1u)] != 0u);
    }
    print_message("pd exact model: %u clamped steps, %u clears right after a clamp\n", n_sat,
                  n_clear);
    assert_true(n_sat > 5000 && n_clear > 500);
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_pd_tanh_within_stated_error_over_full_range),
        cmocka_unit_test(test_pd_tanh_is_odd_and_monotone_to_one_lsb),
        cmocka_unit_test(test_pd_clamp_matches_double_reference_across_saturation_and_wrap),
        cmocka_unit_test(test_pd_clamp_small_gains_use_the_high_word_path),
        cmocka_unit_test(test_pd_tanh_step_matches_double_reference),
        cmocka_unit_test(test_pd_tanh_full_scale_q),
        cmocka_unit_test(test_pd_impulse_comes_out_exactly_n_steps_later_after_wrap),
        cmocka_unit_test(test_pd_extreme_inputs_saturate_without_overflow),
        cmocka_unit_test(test_pd_aligns_gains_of_different_shifts),
        cmocka_unit_test(test_pd_rejects_bad_configs_with_their_error_codes),
        cmocka_unit_test(test_pd_set_cfg_swaps_gains_and_keeps_history),
        cmocka_unit_test(test_pd_clamp_output_and_status_match_exact_model_step_by_step),
    };
    return cmocka_run_group_tests(tests, NULL, NULL);
}
