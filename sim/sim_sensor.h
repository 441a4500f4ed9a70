/* sim_sensor.h — sensor effects: incremental-encoder quantization and seeded Gaussian noise.
 *
 * An incremental encoder reports an integer count that changes at evenly spaced edges, so the
 * count is floor(q * cpr / span) where span is 2*pi rad for a rotary axis and 1 m for a linear
 * one, and the position the controller can reconstruct is count * span / cpr (a bias of up to
 * one count below the true position, as on the rig). cpr = 0 means an ideal sensor.
 *
 * The noise generator is xoshiro256** (Blackman & Vigna) seeded through splitmix64, with the
 * Box–Muller transform for normal deviates, so a seed gives the same sequence on every machine
 * with IEEE-754 double and a correctly rounded libm log/sqrt/cos.
 */
#ifndef SIM_SENSOR_H
#define SIM_SENSOR_H

#include <stdint.h>

#define SIM_TWO_PI 6.283185307179586476925286766559

typedef struct {
    uint64_t s[4];
    double spare; /* second Box–Muller deviate */
    int has_spare;
} sim_rng_t;

/* Seed the generator (any seed, 0 included). */
void sim_rng_seed(sim_rng_t *r, uint64_t seed);

/* Next raw 64-bit output. */
uint64_t sim_rng_next(sim_rng_t *r);

/* Uniform deviate in (0, 1) (never 0, so log() is finite). */
double sim_rng_uniform(sim_rng_t *r);

/* Standard normal deviate. */
double sim_rng_normal(sim_rng_t *r);

/* Encoder count for position q: floor(q * cpr / span), saturated to the int32 range.
 * span = SIM_TWO_PI for rotary axes, 1.0 for linear ones. cpr must be > 0. */
int32_t sim_encoder_count(double q, double cpr, double span);

/* Position represented by a count: count * span / cpr. */
double sim_encoder_position(int32_t count, double cpr, double span);

#endif /* SIM_SENSOR_H */
