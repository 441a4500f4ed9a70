/* test_tau_trig.c — fixed-point sin/cos against double sin/cos over the whole circle. */
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>

#include <cmocka.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>

#include "tau/tau_trig.h"

static const double PI = 3.14159265358979323846;

/* Exact Q31 reference: round(2^31 * f(raw * pi / 2^31)), saturated like the implementation. */
static int64_t ref_q31(double v)
{
    double r = floor(v * 2147483648.0 + 0.5);
    if (r > 2147483647.0) {
        r = 2147483647.0;
    }
    return (int64_t)r;
}

static double angle_rad(int32_t raw)
{
    return (double)raw * PI / 2147483648.0;
}

typedef struct {
    int64_t max_sin, max_cos;
    int32_t worst_sin, worst_cos;
} err_t;

static void check_angle(int32_t a, err_t *e)
{
    tau_q31_t s, c;
    tau_trig_sincos(a, &s, &c);
    int64_t es = llabs((int64_t)s - ref_q31(sin(angle_rad(a))));
    int64_t ec = llabs((int64_t)c - ref_q31(cos(angle_rad(a))));
    if (es > e->max_sin) {
        e->max_sin = es;
        e->worst_sin = a;
    }
    if (ec > e->max_cos) {
        e->max_cos = ec;
        e->worst_cos = a;
    }
}

static uint64_t rng_state = 0x9E3779B97F4A7C15ull;
static uint32_t rng32(void)
{
    rng_state ^= rng_state << 13;
    rng_state ^= rng_state >> 7;
    rng_state ^= rng_state << 17;
    return (uint32_t)(rng_state >> 16);
}

static void test_trig_error_within_stated_bound_over_whole_circle(void **state)
{
    (void)state;
    err_t e = {0, 0, 0, 0};
    /* every 2^8-th angle: 16 Mi points covering each quadrant and octant uniformly */
    for (uint64_t k = 0; k < (1ull << 32); k += (1u << 8)) {
        check_angle((int32_t)(uint32_t)k, &e);
    }
    /* 1 Mi random angles, so that the low bits are exercised too */
    for (int i = 0; i < (1 << 20); i++) {
        check_angle((int32_t)rng32(), &e);
    }
    /* quadrant and octant edges, +-3 LSB around each */
    for (int32_t q = 0; q < 8; q++) {
        uint32_t base = (uint32_t)q << 29;
        for (int32_t d = -3; d <= 3; d++) {
            check_angle((int32_t)(base + (uint32_t)d), &e);
        }
    }
    printf("# tau_trig max error: sin %lld LSB at %d, cos %lld LSB at %d (bound %d)\n",
           (long long)e.max_sin, e.worst_sin, (long long)e.max_cos, e.worst_cos,
           TAU_TRIG_MAX_ERR_LSB);
    assert_true(e.max_sin <= TAU_TRIG_MAX_ERR_LSB);
    assert_true(e.max_cos <= TAU_TRIG_MAX_ERR_LSB);
}

static void test_trig_exact_at_cardinal_angles(void **state)
{
    (void)state;
    assert_int_equal(tau_trig_sin(0), 0);
    assert_int_equal(tau_trig_cos(0), INT32_MAX);
    assert_int_equal(tau_trig_sin(TAU_TRIG_ANGLE_PI_2), INT32_MAX);
    assert_int_equal(tau_trig_cos(TAU_TRIG_ANGLE_PI_2), 0);
    assert_int_equal(tau_trig_sin(INT32_MIN), 0);           /* -pi */
    assert_int_equal(tau_trig_cos(INT32_MIN), -INT32_MAX);  /* cos(-pi) = -1 (as -(1 - 2^-31)) */
    assert_int_equal(tau_trig_sin(-TAU_TRIG_ANGLE_PI_2), -INT32_MAX);
}

static void test_trig_angle_from_wraps_modulo_one_turn(void **state)
{
    (void)state;
    /* signal full scale 8 rad: g = 8 / pi */
    tau_gain_t g;
    assert_int_equal(tau_gain_from_double(8.0 / PI, 0, &g), TAU_OK);
    /* 1 rad, 3 rad, 7.5 rad, -7.9 rad, and the sum of two full-scale positions (16 rad) */
    const double rad[] = {1.0, 3.0, 7.5, -7.9, 15.99, -16.0};
    for (size_t i = 0; i < sizeof rad / sizeof rad[0]; i++) {
        int64_t x = (int64_t)llround(rad[i] / 8.0 * 2147483648.0);
        tau_q31_t a = tau_trig_angle_from(x, g);
        double wrapped = remainder(rad[i], 2.0 * PI); /* in [-pi, pi] */
        double got = angle_rad(a);
        double d = remainder(got - wrapped, 2.0 * PI);
        assert_true(fabs(d) < 4e-9);
        /* and sin of the angle matches sin of the signal */
        assert_true(fabs((double)tau_trig_sin(a) / 2147483648.0 - sin(rad[i])) < 1e-8);
    }
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_trig_error_within_stated_bound_over_whole_circle),
        cmocka_unit_test(test_trig_exact_at_cardinal_angles),
        cmocka_unit_test(test_trig_angle_from_wraps_modulo_one_turn),
    };
    return cmocka_run_group_tests(tests, NULL, NULL);
}
