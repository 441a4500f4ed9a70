/* test_support.h — helpers shared by the controller tests: a seeded xorshift64 generator, uniform
 * Q31 draws, Q31 -> double and a scaled-gain literal. Each test file picks its own seed by
 * defining TEST_RNG_SEED before including this header, so its random sequence is its own. */
#ifndef TEST_SUPPORT_H
#define TEST_SUPPORT_H

#include <stdint.h>

#include "tau/tau_fixed.h"

#ifndef TEST_RNG_SEED
#define TEST_RNG_SEED 0x9E3779B97F4A7C15ull
#endif

#define LSB (1.0 / 2147483648.0)

static uint64_t rng_state = TEST_RNG_SEED;

static inline uint64_t rng(void)
{
    rng_state ^= rng_state << 13;
    rng_state ^= rng_state >> 7;
    rng_state ^= rng_state << 17;
    return rng_state;
}

/* uniform in [-1, 1) as Q31 */
static inline int32_t rq31(void)
{
    return (int32_t)(uint32_t)(rng() >> 32);
}

static inline double q2d(int32_t x)
{
    return (double)x * LSB;
}

static inline tau_gain_t gain(int32_t m, int8_t s)
{
    tau_gain_t g = {m, s};
    return g;
}

/* An input sequence that switches at random (1 in 64 steps) between regimes: small values, full
 * range, the two rails, and holding the last value, so step-by-step comparisons cross every
 * saturation and fast/slow-path boundary. */
static inline int32_t regime_input(uint32_t *regime, int32_t last)
{
    if ((rng() & 63u) == 0u) {
        *regime = (uint32_t)(rng() >> 40) % 4u;
    }
    switch (*regime) {
    case 0:
        return rq31() / 4096;
    case 1:
        return rq31();
    case 2:
        return (rng() & 1u) ? INT32_MAX : INT32_MIN;
    default:
        return last;
    }
}

#endif /* TEST_SUPPORT_H */
