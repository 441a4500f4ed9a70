/* test_tau_pr.c — tau_pr against a float64 reference of Ochoa-Ortega Eq. (42) and of the
 * general Eq. (4) form (several delayed terms, shared and separate lines), across the output
 * clamp and the ring wrap; config rejection. */
#include <math.h>
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>

#include <cmocka.h>

#define TEST_RNG_SEED 0x2545F4914F6CDD1Dull
#include "test_support.h"

#include "tau/tau_pr.h"

/* history of every state for the reference: hist[k][i] = x_i[n - k] */
#define H 1024
static double hist[H][TAU_PR_MAX_STATES];

/* Random-walk states in Q31 with occasional full-scale jumps. */
static void next_states(int64_t *x, unsigned n, int step)
{
    for (unsigned i = 0; i < n; i++) {
        x[i] += rq31() / 32;
        if ((step + (int)i) % 613 == 0) {
            x[i] = (rng() & 1u) ? INT32_MAX : INT32_MIN;
        }
        if (x[i] > INT32_MAX || x[i] < INT32_MIN) {
            x[i] /= 2;
        }
    }
}

/* Runs cfg against the reference; returns the max error in LSB. */
static double run_vs_ref(const tau_pr_cfg_t *cfg, int32_t *const bufs[], const uint32_t caps[],
                         int steps, int *n_sat, int *n_lin, int *n_fill)
{
    tau_pr_t c;
    assert_int_equal(tau_pr_init(&c, cfg, bufs, caps), TAU_OK);
    double k[TAU_PR_MAX_STATES], r[TAU_PR_MAX_DELAYED];
    uint32_t longest = 0;
    for (unsigned i = 0; i < cfg->n_states; i++) {
        k[i] = tau_gain_to_double(cfg->k[i]);
    }
    for (unsigned j = 0; j < cfg->n_delayed; j++) {
        r[j] = tau_gain_to_double(cfg->d[j].r);
        if (cfg->d[j].delay > longest) {
            longest = cfg->d[j].delay;
        }
    }
    for (unsigned kk = 0; kk < H; kk++) {
        for (unsigned i = 0; i < TAU_PR_MAX_STATES; i++) {
            hist[kk][i] = 0.0; /* pre-fill history is 0 */
        }
    }
    int64_t x[TAU_PR_MAX_STATES] = {0};
    double worst = 0.0;
    *n_sat = *n_lin = *n_fill = 0;
    for (int n = 0; n < steps; n++) {
        next_states(x, cfg->n_states, n);
        int32_t xs[TAU_PR_MAX_STATES];
        unsigned head = (unsigned)n % H;
        for (unsigned i = 0; i < cfg->n_states; i++) {
            xs[i] = (int32_t)x[i];
            hist[head][i] = q2d(xs[i]);
        }
        double u = 0.0;
        for (unsigned i = 0; i < cfg->n_states; i++) {
            u += k[i] * hist[head][i];
        }
        for (unsigned j = 0; j < cfg->n_delayed; j++) {
            unsigned at = (head + H - cfg->d[j].delay) % H;
            double xd = ((uint32_t)n >= cfg->d[j].delay) ? hist[at][cfg->d[j].src] : 0.0;
            u += r[j] * xd;
        }
        u = fmin(fmax(u, q2d(cfg->u_min)), q2d(cfg->u_max));
        int32_t uf = tau_pr_step(&c, xs);
        double err = fabs((double)uf - u * 2147483648.0);
        if (err > worst) {
            worst = err;
        }
        assert_int_equal((c.status & TAU_STATUS_DELAY_FILL) != 0, (uint32_t)n < longest);
        *n_fill += (c.status & TAU_STATUS_DELAY_FILL) != 0;
        if (c.status & TAU_STATUS_SAT_OUT) {
            (*n_sat)++;
        } else {
            (*n_lin)++;
        }
    }
    return worst;
}

static void test_pr_eq42_matches_double_reference_across_clamp_and_wrap(void **state)
{
    (void)state;
    /* kp, kr, alpha1, alpha2 as printed in Eq. (42), on one shift so they are used exactly */
    tau_pr_cfg_t cfg;
    assert_int_equal(tau_pr_cfg_eq42(&cfg, gain(700000000, 28), gain(600000000, 28),
                                     gain(150000000, 28), gain(-80000000, 28), 50,
                                     (int32_t)(-0.4 * 2147483648.0), (int32_t)(0.7 * 2147483648.0)),
                     TAU_OK);
    int32_t buf[64];
    int32_t *bufs[1] = {buf};
    uint32_t caps[1] = {64};
    assert_int_equal(tau_pr_lines(&cfg), 1u);
    int n_sat, n_lin, n_fill;
    double worst = run_vs_ref(&cfg, bufs, caps, 30000, &n_sat, &n_lin, &n_fill);
    print_message("pr eq42: max |u - u_ref| = %.3f LSB (%d clamped, %d linear, %d fill)\n", worst,
                  n_sat, n_lin, n_fill);
    assert_true(n_sat > 1000 && n_lin > 1000);
    assert_int_equal(n_fill, 50);
    assert_true(worst <= 0.5 + 1e-6);
}

static void test_pr_general_form_with_shared_and_separate_lines(void **state)
{
    (void)state;
    tau_pr_cfg_t cfg = {0};
    cfg.n_states = 6;
    const int32_t km[6] = {-400000000, 0, 120000000, -90000000, 50000000, 30000000};
    for (unsigned i = 0; i < 6; i++) {
        cfg.k[i] = gain(km[i], 29);
    }
    cfg.n_delayed = 4;
    cfg.d[0].r = gain(300000000, 29);
    cfg.d[0].src = 0;
    cfg.d[0].delay = 3;
    cfg.d[1].r = gain(-200000000, 29);
    cfg.d[1].src = 4;
    cfg.d[1].delay = 100;
    cfg.d[2].r = gain(100000000, 29);
    cfg.d[2].src = 0;
    cfg.d[2].delay = 31; /* same state as d[0]: shares line 0, read at its own tap */
    cfg.d[3].r = gain(-60000000, 29);
    cfg.d[3].src = 4;
    cfg.d[3].delay = 0;
    cfg.u_min = INT32_MIN;
    cfg.u_max = (int32_t)(0.25 * 2147483648.0);
    assert_int_equal(tau_pr_lines(&cfg), 2u);
    int32_t b0[32], b1[128];
    int32_t *bufs[2] = {b0, b1};
    uint32_t caps[2] = {32, 128};
    int n_sat, n_lin, n_fill;
    double worst = run_vs_ref(&cfg, bufs, caps, 20000, &n_sat, &n_lin, &n_fill);
    print_message("pr general: max |u - u_ref| = %.3f LSB (%d clamped, %d linear)\n", worst,
                  n_sat, n_lin);
    assert_true(n_sat > 500 && n_lin > 500);
    assert_true(worst <= 0.5 + 1e-6);
}

static void test_pr_without_delayed_terms_is_plain_state_feedback(void **state)
{
    (void)state;
    tau_pr_cfg_t cfg = {0};
    cfg.n_states = 3;
    cfg.k[0] = gain(-(1 << 30), 30);
    cfg.k[1] = gain(1 << 29, 30);
    cfg.k[2] = gain(0, 0); /* a zero gain may carry any shift */
    cfg.u_min = INT32_MIN;
    cfg.u_max = INT32_MAX;
    tau_pr_t c;
    assert_int_equal(tau_pr_init(&c, &cfg, NULL, NULL), TAU_OK);
    const int32_t x[3] = {1000, 4000, 123};
    assert_int_equal(tau_pr_step(&c, x), -1000 + 2000);
    assert_int_equal(c.status, 0u);
}

static void test_pr_extreme_states_clamp_without_overflow(void **state)
{
    (void)state;
    tau_pr_cfg_t cfg;
    /* the largest mantissas the sum rule allows at the smallest shift */
    assert_int_equal(tau_pr_cfg_eq42(&cfg, gain(400000000, 5), gain(-400000000, 5),
                                     gain(400000000, 5), gain(-400000000, 5), 1, INT32_MIN,
                                     INT32_MAX),
                     TAU_OK);
    int32_t buf[2];
    int32_t *bufs[1] = {buf};
    uint32_t caps[1] = {2};
    tau_pr_t c;
    assert_int_equal(tau_pr_init(&c, &cfg, bufs, caps), TAU_OK);
    const int32_t ext[3] = {INT32_MIN, INT32_MAX, 0};
    for (unsigned a = 0; a < 27; a++) {
        int32_t x[4] = {ext[a % 3], ext[(a / 3) % 3], ext[(a / 9) % 3], ext[a % 2]};
        int32_t u = tau_pr_step(&c, x);
        assert_true(u == INT32_MIN || u == INT32_MAX || u == 0 ||
                    (c.status & TAU_STATUS_SAT_OUT) == 0);
    }
}

static void test_pr_eq42_helper_applies_the_paper_signs(void **state)
{
    (void)state;
    tau_pr_cfg_t cfg;
    assert_int_equal(tau_pr_cfg_eq42(&cfg, gain(5, 30), gain(6, 30), gain(7, 30), gain(8, 30), 9,
                                     -1, 1),
                     TAU_OK);
    assert_int_equal(cfg.n_states, 4);
    assert_int_equal(cfg.k[0].m, -5);
    assert_int_equal(cfg.k[1].m, 0);
    assert_int_equal(cfg.k[2].m, -7);
    assert_int_equal(cfg.k[3].m, -8);
    assert_int_equal(cfg.n_delayed, 1);
    assert_int_equal(cfg.d[0].r.m, 6);
    assert_int_equal(cfg.d[0].src, 0);
    assert_int_equal(cfg.d[0].delay, 9u);
    assert_int_equal(tau_pr_cfg_eq42(&cfg, gain(INT32_MIN, 30), gain(6, 30), gain(7, 30),
                                     gain(8, 30), 9, -1, 1),
                     TAU_ERR_RANGE);
    assert_int_equal(tau_pr_cfg_eq42(NULL, gain(5, 30), gain(6, 30), gain(7, 30), gain(8, 30), 9,
                                     -1, 1),
                     TAU_ERR_NULL);
}

static void test_pr_rejects_bad_configs_with_their_error_codes(void **state)
{
    (void)state;
    tau_pr_cfg_t ok;
    assert_int_equal(tau_pr_cfg_eq42(&ok, gain(1 << 30, 30), gain(1 << 29, 30),
                                     gain(1 << 28, 30), gain(1 << 28, 30), 7, -1000, 1000),
                     TAU_OK);
    int32_t buf[8];
    int32_t *bufs[1] = {buf};
    uint32_t caps[1] = {8};
    tau_pr_t c;
    assert_int_equal(tau_pr_init(&c, &ok, bufs, caps), TAU_OK);
    assert_int_equal(tau_pr_init(NULL, &ok, bufs, caps), TAU_ERR_NULL);
    assert_int_equal(tau_pr_init(&c, NULL, bufs, caps), TAU_ERR_NULL);
    assert_int_equal(tau_pr_init(&c, &ok, NULL, caps), TAU_ERR_NULL);
    int32_t *nullbuf[1] = {NULL};
    assert_int_equal(tau_pr_init(&c, &ok, nullbuf, caps), TAU_ERR_NULL);
    uint32_t badcap[1] = {12};
    assert_int_equal(tau_pr_init(&c, &ok, bufs, badcap), TAU_ERR_CAPACITY);
    tau_pr_cfg_t bad = ok;
    bad.d[0].delay = 8;
    assert_int_equal(tau_pr_init(&c, &bad, bufs, caps), TAU_ERR_RANGE);
    bad = ok;
    bad.n_states = 0;
    assert_int_equal(tau_pr_init(&c, &bad, bufs, caps), TAU_ERR_CONFIG);
    bad.n_states = TAU_PR_MAX_STATES + 1;
    assert_int_equal(tau_pr_init(&c, &bad, bufs, caps), TAU_ERR_CONFIG);
    assert_int_equal(tau_pr_lines(&bad), 0u);
    bad = ok;
    bad.n_delayed = TAU_PR_MAX_DELAYED + 1;
    assert_int_equal(tau_pr_init(&c, &bad, bufs, caps), TAU_ERR_CONFIG);
    bad = ok;
    bad.d[0].src = 4;
    assert_int_equal(tau_pr_init(&c, &bad, bufs, caps), TAU_ERR_RANGE);
    bad = ok;
    bad.u_min = 1001;
    assert_int_equal(tau_pr_init(&c, &bad, bufs, caps), TAU_ERR_RANGE);
    bad = ok;
    bad.k[2].s = 3; /* overflows the accumulator format */
    assert_int_equal(tau_pr_init(&c, &bad, bufs, caps), TAU_ERR_RANGE);
    bad = ok;
    bad.d[0].r = gain(1 << 30, 40); /* 2^10 below kp: fewer than 24 bits on the grid */
    assert_int_equal(tau_pr_init(&c, &bad, bufs, caps), TAU_ERR_RANGE);
}

static void test_pr_set_cfg_swaps_gains_and_rejects_shape_changes(void **state)
{
    (void)state;
    tau_pr_cfg_t a, b;
    assert_int_equal(tau_pr_cfg_eq42(&a, gain(1 << 30, 30), gain(0, 30), gain(0, 30),
                                     gain(0, 30), 2, INT32_MIN, INT32_MAX),
                     TAU_OK);
    assert_int_equal(tau_pr_cfg_eq42(&b, gain(1 << 30, 31), gain(1 << 30, 30), gain(0, 30),
                                     gain(0, 30), 2, INT32_MIN, INT32_MAX),
                     TAU_OK);
    int32_t buf[4];
    int32_t *bufs[1] = {buf};
    uint32_t caps[1] = {4};
    tau_pr_t c;
    assert_int_equal(tau_pr_init(&c, &a, bufs, caps), TAU_OK);
    int32_t x[4] = {1000, 0, 0, 0};
    assert_int_equal(tau_pr_step(&c, x), -1000);
    assert_int_equal(tau_pr_set_cfg(&c, &b), TAU_OK);
    x[0] = 2000;
    assert_int_equal(tau_pr_step(&c, x), -1000); /* -2000/2 + kr·0 (history still fill) */
    assert_int_equal(tau_pr_step(&c, x), -1000 + 1000); /* kr·e1(n-2) = 1000 */
    tau_pr_cfg_t d = b;
    d.d[0].delay = 3;
    assert_int_equal(tau_pr_set_cfg(&c, &d), TAU_ERR_CONFIG);
    d = b;
    d.n_states = 5;
    assert_int_equal(tau_pr_set_cfg(&c, &d), TAU_ERR_CONFIG);
    tau_pr_reset(&c);
    x[0] = 0;
    assert_int_equal(tau_pr_step(&c, x), 0);
    assert_true(c.status & TAU_STATUS_DELAY_FILL);
}

/* The Eq. (42) shape runs a straight-line kernel while its gate is open; every other shape runs
 * the generic loops. The same law written with a fifth, zero-gain state is generic: outputs and
 * status bits must agree step by step, through clamps, the fill after resets, and gain swaps,
 * including one that puts a gain on e2 (which leaves the Eq. (42) shape: before the fix the
 * kernel, chosen once at init, kept ignoring e2). */
static void test_pr_eq42_kernel_matches_generic_step_by_step(void **state)
{
    (void)state;
    tau_pr_cfg_t a[3];
    assert_int_equal(tau_pr_cfg_eq42(&a[0], gain(1 << 30, 31), gain(3 << 28, 31),
                                     gain(-(1 << 29), 31), gain(1 << 28, 31), 23, -(1 << 29),
                                     (1 << 30)),
                     TAU_OK);
    a[1] = a[0];
    a[1].k[0] = gain(-(3 << 28), 31);
    a[1].u_min = INT32_MIN;
    a[2] = a[0];
    a[2].k[1] = gain(1 << 29, 31); /* a gain on e2: no longer the Eq. (42) shape */
    tau_pr_cfg_t b[3];
    for (int i = 0; i < 3; i++) {
        b[i] = a[i];
        b[i].n_states = 5;
        b[i].k[4] = gain(0, 31);
    }
    static int32_t buf_a[32], buf_b[32];
    int32_t *ba[1] = {buf_a}, *bb[1] = {buf_b};
    uint32_t caps[1] = {32};
    tau_pr_t ca, cb;
    assert_int_equal(tau_pr_init(&ca, &a[0], ba, caps), TAU_OK);
    assert_int_equal(tau_pr_init(&cb, &b[0], bb, caps), TAU_OK);
    int64_t x[5] = {0};
    int n_sat = 0, n_e2 = 0;
    unsigned which = 0;
    for (int n = 0; n < 40000; n++) {
        if (n % 3001 == 3000) {
            tau_pr_reset(&ca);
            tau_pr_reset(&cb);
        }
        if (n % 1201 == 1200) {
            which = (which + 1u) % 3u;
            assert_int_equal(tau_pr_set_cfg(&ca, &a[which]), TAU_OK);
            assert_int_equal(tau_pr_set_cfg(&cb, &b[which]), TAU_OK);
        }
        next_states(x, 5, n);
        int32_t xs[5];
        for (int i = 0; i < 5; i++) {
            xs[i] = (int32_t)x[i];
        }
        int32_t ua = tau_pr_step(&ca, xs);
        int32_t ub = tau_pr_step(&cb, xs);
        assert_int_equal(ua, ub);
        assert_int_equal(ca.status, cb.status);
        n_sat += (ca.status & TAU_STATUS_SAT_OUT) != 0u;
        n_e2 += (which == 2u);
    }
    print_message("pr kernel vs generic: 40000 steps equal (%d clamped, %d with a gain on e2)\n",
                  n_sat, n_e2);
    assert_true(n_sat > 2000 && n_e2 > 5000);
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_pr_eq42_matches_double_reference_across_clamp_and_wrap),
        cmocka_unit_test(test_pr_general_form_with_shared_and_separate_lines),
        cmocka_unit_test(test_pr_without_delayed_terms_is_plain_state_feedback),
        cmocka_unit_test(test_pr_extreme_states_clamp_without_overflow),
        cmocka_unit_test(test_pr_eq42_helper_applies_the_paper_signs),
        cmocka_unit_test(test_pr_rejects_bad_configs_with_their_error_codes),
        cmocka_unit_test(test_pr_set_cfg_swaps_gains_and_rejects_shape_changes),
        cmocka_unit_test(test_pr_eq42_kernel_matches_generic_step_by_step),
    };
    return cmocka_run_group_tests(tests, NULL, NULL);
}
