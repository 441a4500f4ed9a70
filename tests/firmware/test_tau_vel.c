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
    assert_int_equal(tau_vel_set_limit(NULL, 5), TAU_ERR_NULL);
    assert_int_equal(tau_vel_set_limit(&c, -1), TAU_ERR_RANGE);
    assert_int_equal(tau_vel_set_limit(&c, 0), TAU_OK);
    assert_int_equal(tau_vel_step(&c, 1000016), 16); /* a limit changes no output */
}

/* Output and status step by step against an exact integer model of the law, for shifts inside
 * and outside the fast path's range [1, 32], filtered and not, with counts that jump (v0 and
 * the filter difference saturate) and resets: v0 = sat(round(d·m / 2^s)) (SAT_ACC when
 * clamped), vf += sat(v0 − v)·β (SAT_ACC when clamped), v = sat(round(vf / 2^31)). */
static void test_vel_output_and_status_match_exact_model_step_by_step(void **state)
{
    (void)state;
    static const int8_t shifts[] = {0, 1, 7, 20, 31, 32, 33, 45};
    for (size_t k = 0; k < sizeof shifts / sizeof shifts[0]; k++) {
        for (int filt = 0; filt < 2; filt++) {
            tau_vel_cfg_t cfg = {{(int32_t)(0x5A3F21C7u >> 1), shifts[k]},
                                 filt ? (int32_t)0x2E147AE1 : TAU_Q31_MAX};
            tau_vel_t c;
            assert_int_equal(tau_vel_init(&c, &cfg), TAU_OK);
            int64_t vf = 0;
            int32_t v = 0, count = 0;
            uint32_t prev = 0;
            int have = 0, n_sat = 0;
            for (int n = 0; n < 5000; n++) {
                if (n % 997 == 996) {
                    tau_vel_reset(&c);
                    vf = 0;
                    v = 0;
                    have = 0;
                }
                uint64_t r = rng();
                int32_t step = (r & 7u) == 0u ? (int32_t)(uint32_t)(r >> 32)
                                              : (int32_t)(r >> 40) % 4096 - 2048;
                count = (int32_t)((uint32_t)count + (uint32_t)step);
                uint32_t st = 0;
                if (!have) {
                    have = 1;
                    st = TAU_VEL_STATUS_PRIMING;
                } else {
                    int32_t d = (int32_t)((uint32_t)count - prev);
                    int64_t p = (int64_t)d * cfg.scale.m;
                    unsigned sh = (unsigned)cfg.scale.s;
                    int64_t q = (sh == 0) ? p : ((p >> 1) + (((int64_t)1 << sh) >> 2)) >> (sh - 1);
                    if (sh == 1) {
                        q = (p >> 1) + (p & 1);
                    }
                    int32_t v0 = (int32_t)q;
                    if (q > INT32_MAX || q < INT32_MIN) {
                        v0 = (q > 0) ? INT32_MAX : INT32_MIN;
                        st |= TAU_STATUS_SAT_ACC;
                    }
                    if (!filt) {
                        v = v0;
                        vf = (int64_t)v0 * ((int64_t)1 << 31);
                    } else {
                        int64_t e = (int64_t)v0 - v;
                        if (e > INT32_MAX || e < INT32_MIN) {
                            e = (e > 0) ? INT32_MAX : INT32_MIN;
                            st |= TAU_STATUS_SAT_ACC;
                        }
                        vf += e * cfg.beta;
                        int64_t o = (vf + ((int64_t)1 << 30)) >> 31;
                        v = (o > INT32_MAX) ? INT32_MAX : (o < INT32_MIN ? INT32_MIN : (int32_t)o);
                    }
                }
                prev = (uint32_t)count;
                assert_int_equal(tau_vel_step(&c, count), v);
                assert_int_equal(c.status, st);
                n_sat += (st & TAU_STATUS_SAT_ACC) != 0u;
            }
            assert_true(n_sat > 100 || cfg.scale.s >= 30); /* |d·m| < 2^61: no saturation */
        }
    }
}

/* v0 = round(d·m / 2^s) before saturation, exact in 128 bits (independent of the firmware). */
static __int128 v0_ref(int32_t d, int32_t m, unsigned s)
{
    __int128 p = (__int128)d * m + ((__int128)1 << (s - 1u));
    return p >> s; /* floor */
}

/* The largest d whose v0 is <= INT32_MAX (m > 0), by bisection on the 128-bit reference. */
static int64_t last_fitting(int32_t m, unsigned s)
{
    int64_t lo = INT32_MIN, hi = INT32_MAX;
    if (v0_ref((int32_t)hi, m, s) <= INT32_MAX) {
        return hi;
    }
    while (hi - lo > 1) {
        int64_t mid = lo + (hi - lo) / 2;
        if (v0_ref((int32_t)mid, m, s) <= INT32_MAX) {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    return lo;
}

/* The filtered fast step decides "v0 fits Q31" by a count-difference window derived at bind:
 * 1.2 M steps whose differences sit on and next to both edges of that window (found here by
 * bisection on a 128-bit reference), for random scales with shifts 1..32 of both signs,
 * changed mid-run by set_cfg (the window is derived again), half of them with a caller's limit
 * (tau_vel_set_limit), against the exact model of the previous test: output and status every
 * step. */
static void test_vel_window_edges_match_exact_model(void **state)
{
    (void)state;
    int n_sat = 0, n_edge_in = 0;
    for (int cfgs = 0; cfgs < 300; cfgs++) {
        uint64_t r = rng();
        unsigned sh = 1u + (unsigned)(r % 32u);
        int32_t m = (int32_t)((r >> 8) & 0x7fffffffu);
        if (m < ((int32_t)1 << 23)) {
            m += (int32_t)1 << 23;
        }
        if ((r >> 40) & 1u) {
            m = -m;
        }
        tau_vel_cfg_t cfg = {{m, (int8_t)sh}, (int32_t)0x2E147AE1};
        tau_vel_t c;
        assert_int_equal(tau_vel_init(&c, &cfg), TAU_OK);
        if (cfgs % 2 == 1) { /* a caller's limit narrows the fast window, never the outputs */
            assert_int_equal(tau_vel_set_limit(&c, (int32_t)(rng() >> (33u + rng() % 24u))),
                             TAU_OK);
        }
        int32_t am = m < 0 ? -m : m;
        int64_t hi_d = last_fitting(am, sh); /* for m < 0 the edges mirror (v0 is odd + 1/2) */
        int64_t edges[6] = {hi_d - 1, hi_d, hi_d + 1, -hi_d - 2, -hi_d - 1, -hi_d};
        int64_t vf = (int64_t)1 << 30;
        int32_t v = 0;
        uint32_t prev = 0;
        int have = 0;
        for (int n = 0; n < 4000; n++) {
            uint64_t q = rng();
            int32_t d;
            if ((q & 3u) == 0u) {
                int64_t e = edges[(q >> 8) % 6u];
                d = (e > INT32_MAX || e < INT32_MIN) ? (int32_t)(q >> 32) : (int32_t)e;
            } else {
                d = (int32_t)(q >> 44) % 64 - 32;
            }
            int32_t count = (int32_t)(prev + (uint32_t)d);
            uint32_t st = 0;
            if (!have) {
                have = 1;
                st = TAU_VEL_STATUS_PRIMING;
            } else {
                __int128 w = v0_ref(d, m, sh);
                int32_t v0 = (int32_t)w;
                if (w > INT32_MAX || w < INT32_MIN) {
                    v0 = (w > 0) ? INT32_MAX : INT32_MIN;
                    st |= TAU_STATUS_SAT_ACC;
                } else if ((q & 3u) == 0u) {
                    n_edge_in++;
                }
                int64_t e = (int64_t)v0 - v;
                if (e > INT32_MAX || e < INT32_MIN) {
                    e = (e > 0) ? INT32_MAX : INT32_MIN;
                    st |= TAU_STATUS_SAT_ACC;
                }
                vf += e * cfg.beta;
                int64_t o = vf >> 31;
                v = (o > INT32_MAX) ? INT32_MAX : (o < INT32_MIN ? INT32_MIN : (int32_t)o);
            }
            prev = (uint32_t)count;
            assert_int_equal(tau_vel_step(&c, count), v);
            assert_int_equal(c.status, st);
            n_sat += (st & TAU_STATUS_SAT_ACC) != 0u;
            if (n == 2000) { /* a new scale of the same sign: the window is derived again */
                int32_t m2 = m / 2 + (m > 0 ? 1 : -1) * (int32_t)(rng() % 4096u);
                cfg.scale.m = m2;
                assert_int_equal(tau_vel_set_cfg(&c, &cfg), TAU_OK);
                m = m2;
                am = m < 0 ? -m : m;
                hi_d = last_fitting(am, sh);
                int64_t e2[6] = {hi_d - 1, hi_d, hi_d + 1, -hi_d - 2, -hi_d - 1, -hi_d};
                for (int k = 0; k < 6; k++) {
                    edges[k] = e2[k];
                }
            }
        }
    }
    assert_true(n_sat > 10000 && n_edge_in > 10000); /* both sides of the edges were hit */
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_vel_count_difference_is_wrap_safe),
        cmocka_unit_test(test_vel_unfiltered_scaling_matches_double),
        cmocka_unit_test(test_vel_filter_matches_double_reference_without_dead_band),
        cmocka_unit_test(test_vel_reset_primes_again_and_config_is_checked),
        cmocka_unit_test(test_vel_output_and_status_match_exact_model_step_by_step),
        cmocka_unit_test(test_vel_window_edges_match_exact_model),
    };
    return cmocka_run_group_tests(tests, NULL, NULL);
}
