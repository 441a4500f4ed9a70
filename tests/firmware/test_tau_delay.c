/* test_tau_delay.c — ring-buffer delay line: exact delays, wrap, validity, init checks, fractional read. */
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>

#include <cmocka.h>

#include "tau/tau_delay.h"

#define CAP 64u

/* Push an impulse at n = 0 (after `pre` zero samples) and return the index at which it comes out. */
static long impulse_latency(uint32_t delay, uint32_t pre)
{
    static int32_t buf[CAP];
    tau_delay_t d;
    assert_int_equal(tau_delay_init(&d, buf, CAP, delay, 0), TAU_OK);
    for (uint32_t i = 0; i < pre; i++) {
        assert_int_equal(tau_delay_step(&d, 0), 0);
    }
    long seen = -1;
    for (long n = 0; n < (long)(3 * CAP); n++) {
        int32_t y = tau_delay_step(&d, n == 0 ? 12345 : 0);
        if (y == 12345) {
            assert_int_equal(seen, -1); /* exactly once */
            seen = n;
        } else {
            assert_int_equal(y, 0);
        }
    }
    return seen;
}

static void test_delay_impulse_comes_out_exactly_n_samples_later(void **state)
{
    (void)state;
    const uint32_t delays[] = {0, 1, 2, 17, CAP - 2, CAP - 1};
    for (size_t i = 0; i < sizeof delays / sizeof delays[0]; i++) {
        assert_int_equal(impulse_latency(delays[i], 0), (long)delays[i]);
    }
}

static void test_delay_impulse_latency_holds_across_the_wrap(void **state)
{
    (void)state;
    /* Start the impulse at every position of the ring, so it crosses the wrap point. */
    for (uint32_t pre = 0; pre < 2 * CAP; pre += 5) {
        assert_int_equal(impulse_latency(CAP - 1, pre), (long)(CAP - 1));
        assert_int_equal(impulse_latency(1, pre), 1);
        assert_int_equal(impulse_latency(0, pre), 0);
        assert_int_equal(impulse_latency(33, pre), 33);
    }
}

static void test_delay_returns_oldest_sample_after_wrap(void **state)
{
    (void)state;
    int32_t buf[8];
    tau_delay_t d;
    assert_int_equal(tau_delay_init(&d, buf, 8, 7, -1), TAU_OK);
    for (int32_t n = 0; n < 100; n++) {
        int32_t y = tau_delay_step(&d, n);
        assert_int_equal(y, n >= 7 ? n - 7 : -1);
        for (uint32_t k = 0; k < 8; k++) {
            assert_int_equal(tau_delay_tap(&d, k), (int32_t)k <= n ? n - (int32_t)k : -1);
        }
    }
    assert_int_equal(tau_delay_capacity(&d), 8);
}

static void test_delay_init_rejects_delay_at_or_above_capacity(void **state)
{
    (void)state;
    int32_t buf[16];
    tau_delay_t d = {0};
    tau_delay_t before = d;
    assert_int_equal(tau_delay_init(&d, buf, 16, 16, 0), TAU_ERR_RANGE);
    assert_int_equal(tau_delay_init(&d, buf, 16, 1000, 0), TAU_ERR_RANGE);
    assert_int_equal(tau_delay_init(&d, buf, 16, UINT32_MAX, 0), TAU_ERR_RANGE);
    assert_memory_equal(&d, &before, sizeof d); /* untouched on error */
    assert_int_equal(tau_delay_init(&d, buf, 16, 15, 0), TAU_OK);
}

static void test_delay_init_rejects_capacity_not_power_of_two(void **state)
{
    (void)state;
    int32_t buf[100];
    tau_delay_t d;
    assert_int_equal(tau_delay_init(&d, buf, 0, 0, 0), TAU_ERR_CAPACITY);
    assert_int_equal(tau_delay_init(&d, buf, 3, 1, 0), TAU_ERR_CAPACITY);
    assert_int_equal(tau_delay_init(&d, buf, 100, 1, 0), TAU_ERR_CAPACITY);
    assert_int_equal(tau_delay_init(&d, buf, 1, 0, 0), TAU_OK); /* capacity 1: delay 0 only */
    assert_int_equal(tau_delay_init(&d, buf, 1, 1, 0), TAU_ERR_RANGE);
    assert_int_equal(tau_delay_init(&d, buf, TAU_DELAY_MAX_CAPACITY * 2u, 1, 0), TAU_ERR_CAPACITY);
    assert_int_equal(tau_delay_init(NULL, buf, 4, 1, 0), TAU_ERR_NULL);
    assert_int_equal(tau_delay_init(&d, NULL, 4, 1, 0), TAU_ERR_NULL);
}

static void test_delay_valid_flag_stays_false_until_line_has_filled(void **state)
{
    (void)state;
    int32_t buf[16];
    tau_delay_t d;
    assert_int_equal(tau_delay_init(&d, buf, 16, 5, 777), TAU_OK);
    assert_false(d.valid);
    for (int32_t n = 0; n < 5; n++) {
        assert_int_equal(tau_delay_step(&d, 1000 + n), 777); /* pre-fill value */
        assert_false(d.valid);
    }
    assert_int_equal(tau_delay_step(&d, 1005), 1000); /* the 6th push reads the 1st sample */
    assert_true(d.valid);
    for (int32_t n = 6; n < 200; n++) {
        tau_delay_push(&d, 1000 + n);
        assert_true(d.valid);
        assert_int_equal(tau_delay_read(&d), 1000 + n - 5);
    }
    tau_delay_reset(&d, -3);
    assert_false(d.valid);
    assert_int_equal(tau_delay_read(&d), -3);
    assert_int_equal(d.delay, 5);
    /* delay 0: valid after the first push */
    assert_int_equal(tau_delay_init(&d, buf, 16, 0, 9), TAU_OK);
    assert_false(d.valid);
    assert_int_equal(tau_delay_step(&d, 4), 4);
    assert_true(d.valid);
}

static void test_delay_fractional_read_is_exact_at_integers_and_linear_between(void **state)
{
    (void)state;
    int32_t buf[32];
    tau_delay_t d;
    assert_int_equal(tau_delay_init(&d, buf, 32, 3, 0), TAU_OK);
    /* A ramp with extreme values so the interpolation spans the full int32 range. */
    const int32_t seq[] = {INT32_MIN, INT32_MAX, 0, -1000, 1000, INT32_MIN, INT32_MIN, 5};
    for (size_t i = 0; i < sizeof seq / sizeof seq[0]; i++) {
        tau_delay_push(&d, seq[i]);
    }
    size_t last = sizeof seq / sizeof seq[0] - 1;
    for (uint32_t k = 0; k + 1 <= last; k++) {
        int32_t a = seq[last - k], b = seq[last - k - 1];
        assert_int_equal(tau_delay_read_frac(&d, k, 0), a);
        assert_int_equal(tau_delay_read_frac(&d, k, -5), a); /* negative fraction -> 0 */
        /* f = j/16: exact linear value round(a + (b - a) * j / 16), ties up */
        for (int j = 0; j < 16; j++) {
            tau_q31_t f = (tau_q31_t)((uint32_t)j << 27);
            int64_t num = (int64_t)a * 16 + ((int64_t)b - a) * j; /* exact 16 * y */
            int64_t want = (num + 8) >= 0 ? (num + 8) / 16 : -((-(num + 8) + 15) / 16);
            assert_int_equal(tau_delay_read_frac(&d, k, f), (int32_t)want);
        }
        /* f -> 1 approaches the next tap without passing it */
        int32_t y = tau_delay_read_frac(&d, k, INT32_MAX);
        assert_true((y >= a && y <= b) || (y <= a && y >= b));
        int64_t gap = (int64_t)y - b;
        assert_true(gap >= -2 && gap <= 2); /* (b - a) * 2^-31 < 2 */
    }
}

static void test_delay_cost_does_not_depend_on_delay_length(void **state)
{
    (void)state;
    /* Behavioural check of O(1): a 4096-sample line works with one push and one read per step
     * (no shifting); its result matches a direct index into the history. */
    static int32_t buf[4096];
    tau_delay_t d;
    assert_int_equal(tau_delay_init(&d, buf, 4096, 4095, 0), TAU_OK);
    for (int32_t n = 0; n < 10000; n++) {
        int32_t y = tau_delay_step(&d, n + 1);
        assert_int_equal(y, n >= 4095 ? n + 1 - 4095 : 0);
    }
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_delay_impulse_comes_out_exactly_n_samples_later),
        cmocka_unit_test(test_delay_impulse_latency_holds_across_the_wrap),
        cmocka_unit_test(test_delay_returns_oldest_sample_after_wrap),
        cmocka_unit_test(test_delay_init_rejects_delay_at_or_above_capacity),
        cmocka_unit_test(test_delay_init_rejects_capacity_not_power_of_two),
        cmocka_unit_test(test_delay_valid_flag_stays_false_until_line_has_filled),
        cmocka_unit_test(test_delay_fractional_read_is_exact_at_integers_and_linear_between),
        cmocka_unit_test(test_delay_cost_does_not_depend_on_delay_length),
    };
    return cmocka_run_group_tests(tests, NULL, NULL);
}
