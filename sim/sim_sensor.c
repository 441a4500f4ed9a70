/* sim_sensor.c — encoder quantization and the seeded noise generator (see sim_sensor.h). */
#include "sim_sensor.h"

#include <math.h>

static uint64_t splitmix64(uint64_t *x)
{
    uint64_t z = (*x += 0x9E3779B97F4A7C15ull);
    z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ull;
    z = (z ^ (z >> 27)) * 0x94D049BB133111EBull;
    return z ^ (z >> 31);
}

static uint64_t rotl(uint64_t x, int k)
{
    return (x << k) | (x >> (64 - k));
}

void sim_rng_seed(sim_rng_t *r, uint64_t seed)
{
    uint64_t x = seed;
    for (int i = 0; i < 4; i++) {
        r->s[i] = splitmix64(&x);
    }
    r->has_spare = 0;
    r->spare = 0.0;
}

uint64_t sim_rng_next(sim_rng_t *r)
{
    uint64_t *s = r->s;
    const uint64_t result = rotl(s[1] * 5u, 7) * 9u;
    const uint64_t t = s[1] << 17;
    s[2] ^= s[0];
    s[3] ^= s[1];
    s[1] ^= s[2];
    s[0] ^= s[3];
    s[2] ^= t;
    s[3] = rotl(s[3], 45);
    return result;
}

double sim_rng_uniform(sim_rng_t *r)
{
    /* 53 random bits, offset by half an ulp so the result lies in (0, 1). */
    return ((double)(sim_rng_next(r) >> 11) + 0.5) * (1.0 / 9007199254740992.0);
}

double sim_rng_normal(sim_rng_t *r)
{
    if (r->has_spare) {
        r->has_spare = 0;
        return r->spare;
    }
    const double u1 = sim_rng_uniform(r), u2 = sim_rng_uniform(r);
    const double rad = sqrt(-2.0 * log(u1));
    r->spare = rad * sin(SIM_TWO_PI * u2);
    r->has_spare = 1;
    return rad * cos(SIM_TWO_PI * u2);
}

int32_t sim_encoder_count(double q, double cpr, double span)
{
    const double c = floor(q * cpr / span);
    if (!(c < 2147483647.0)) {
        return (c != c) ? 0 : INT32_MAX;
    }
    if (c < -2147483648.0) {
        return INT32_MIN;
    }
    return (int32_t)c;
}

double sim_encoder_position(int32_t count, double cpr, double span)
{
    return (double)count * span / cpr;
}
