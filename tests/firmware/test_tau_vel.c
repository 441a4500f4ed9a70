/* test_tau_vel.c — velocity from encoder counts: wrap-safe differences, scaling against double,
 * the first-order filter against a float64 reference (no dead band), priming, saturation. */
#include <math.h>
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>

#include <cmocka.h>

#include "tau/tau_vel.h"

static uint64_t rng_state = 0x853C49E6748FEA9Bull;
static uint64_t rng(void)
{
    rng_state ^= rng_state << 13;
    rng_state ^= rng_state >> 7;
    rng_state ^= rng_state << 17;
    return rng_state;
}

static void test_vel_count_difference_is_wrap_safe(void **state)
{
    (void)state;
    assert_int_equal(tau_vel_count_diff(INT32_MIN + 5, INT32_MAX - 4), 10);
    assert_int_equal(tau_vel_count_diff(INT32_MAX - 4, INT32_MIN + 5), -10);
    assert_int_equal(tau_vel_count_diff(7, 3), 4);
    /* through the step: a counter running across the int32 wrap gives a constant velocity */
    tau_vel_cfg_t cfg = {{1 << 30, 30}, TAU_Q31_MAX}; /* 1 Q31 LSB per count per sample */
    tau_vel_t c;
    assert_int_equal(tau_vel_init(&c, &cfg), TAU_OK);
    uint32_t count = (uint32_t)INT32_MAX - 100u;
    assert_int_equal(tau_vel_step(&c, (int32_t)count), 0);
    assert_true(c.status & TAU_VEL_STATUS_PRIMING);
    for (int n = 0; n < 100; n++) {
        count += 7u;
        assert_int_equal(tau_vel_step(&c, (int32_t)count), 7);
        assert_int_equal(c.status, 0u);
    }
    count = 0xFFFFFF00u;
    for (int n = 0; n < 100; n++) { /* and across the unsigned wrap, backwards */
        (void)tau_vel_step(&c, (int32_t)count);
        count -= 3u;
    }
    assert_int_equal(tau_vel_step(&c, (int32_t)count), -3);
}

static void test_vel_unfiltered_scaling_matches_double(void **state)
{
    (void)state;
    /* 4096-count encoder, 1 kHz, vel_fs = 500 rad/s, pos per count 2π/4096:
     * scale = 2^31·(2π/4096)/(500·1e-3) counts/sample -> Q31 */
    tau_gain_t s;
    const double scale = 2147483648.0 * (6.283185307179586 / 4096.0) / (500.0 * 1e-3);
    assert_int_equal(tau_gain_from_double(scale, 0, &s), TAU_OK);
    tau_vel_cfg_t cfg = {s, TAU_Q31_MAX};
    tau_vel_t c;
    assert_int_equal(tau_vel_init(&c, &cfg), TAU_OK);
    int32_t count = 0;
    (void)tau_vel_step(&c, count);
    double sq = tau_gain_to_double(s);
    double worst = 0.0;
    int sat = 0;
    for (int n = 0; n < 100000; n++) {
        int32_t d = (int32_t)(rng() % 81) - 40;
        if (n % 1000 == 0) {
            d = 40000; /* far beyond the full scale: saturates */
        }
        count = tau_vel_count_diff(count, -d); /* count + d, modular */
        int32_t v = tau_vel_step(&c, count);
        double ref = fmin(fmax(sq * d, -2147483648.0), 2147483647.0);
        if (c.status & TAU_STATUS_SAT_ACC) {
            sat++;
            assert_true(v == INT32_MAX || v == INT32_MIN);
        }
        double err = fabs((double)v - ref);
        if (err > worst) {
            worst = err;
        }
    }
    print_message("vel unfiltered: max error %.3f LSB, %d saturated\n", worst, sat);
    assert_int_equal(sat, 100);
    assert_true(worst <= 0.5 + 1e-6);
}

static void test_vel_filter_matches_double_reference_without_dead_band(void **state)
{
    (void)state;
    tau_vel_cfg_t cfg = {{1 << 30, 14}, (int32_t)(0.01 * 2147483648.0)}; /* 2^16 LSB/count */
    tau_vel_t c;
    assert_int_equal(tau_vel_init(&c, &cfg), TAU_OK);
    double beta = (double)cfg.beta / 2147483648.0;
    double vr = 0.0;
    int32_t count = 12345;
    (void)tau_vel_step(&c, count);
    double worst = 0.0;
    for (int n = 0; n < 200000; n++) {
        int32_t d = (n / 5000) % 2 ? 3 : -(int32_t)(rng() % 5);
        count = tau_vel_count_diff(count, -d);
        int32_t v = tau_vel_step(&c, count);
        vr += beta * (65536.0 * d - vr);
        double err = fabs((double)v - vr);
        if (err > worst) {
            worst = err;
        }
    }
    /* a constant input settles on the exact value (no dead band of 0.5/beta LSB) */
    for (int n = 0; n < 5000; n++) {
        count += 1;
        (void)tau_vel_step(&c, count);
    }
    print_message("vel filtered (beta = 0.01): max error %.3f LSB\n", worst);
    assert_int_equal(tau_vel_step(&c, count + 1), 65536);
    assert_true(worst <= 1.0);
}

static void test_vel_reset_primes_again_and_config_is_checked(void **state)
{
    (void)state;
    tau_vel_cfg_t cfg = {{1 << 30, 30}, TAU_Q31_MAX};
    tau_vel_t c;
    assert_int_equal(tau_vel_init(NULL, &cfg), TAU_ERR_NULL);
    assert_int_equal(tau_vel_init(&c, NULL), TAU_ERR_NULL);
    tau_vel_cfg_t bad = cfg;
    bad.beta = 0;
    assert_int_equal(tau_vel_init(&c, &bad), TAU_ERR_RANGE);
    bad = cfg;
    bad.scale.s = 63;
    assert_int_equal(tau_vel_init(&c, &bad), TAU_ERR_RANGE);
    assert_int_equal(tau_vel_init(&c, &cfg), TAU_OK);
    (void)tau_vel_step(&c, 10);
    assert_int_equal(tau_vel_step(&c, 20), 10);
    tau_vel_reset(&c);
    assert_int_equal(tau_vel_step(&c, 1000000), 0);
    assert_true(c.status & TAU_VEL_STATUS_PRIMING);
    assert_int_equal(tau_vel_step(&c, 1000004), 4);
    tau_vel_cfg_t twice = {{1 << 30, 29}, TAU_Q31_MAX};
    assert_int_equal(tau_vel_set_cfg(&c, &twice), TAU_OK);
    assert_int_equal(tau_vel_step(&c, 1000008), 8);
    assert_int_equal(tau_vel_set_cfg(&c, &bad), TAU_ERR_RANGE);
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_vel_count_difference_is_wrap_safe),
        cmocka_unit_test(test_vel_unfiltered_scaling_matches_double),
        cmocka_unit_test(test_vel_filter_matches_double_reference_without_dead_band),
        cmocka_unit_test(test_vel_reset_primes_again_and_config_is_checked),
    };
    return cmocka_run_group_tests(tests, NULL, NULL);
}
