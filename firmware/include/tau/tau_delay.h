/* tau_delay.h — caller-owned ring-buffer delay line, O(1) per sample whatever the delay.
 *
 * The buffer has a power-of-two capacity C; indices wrap with a mask. A line of delay N samples
 * (0 <= N <= C - 1, checked at init) returns, after each push of x[n], the sample x[n - N].
 * Before N + 1 samples have been pushed, reads return the pre-fill value given at init/reset and
 * `valid` is false; it becomes true with the (N+1)-th push and stays true until reset.
 *
 * Samples are raw int32 (any Q format); reads return them bit-exactly. The fractional read
 * interpolates linearly between two taps in 64-bit arithmetic and cannot overflow.
 */
#ifndef TAU_DELAY_H
#define TAU_DELAY_H

#include <stdbool.h>
#include <stdint.h>

#include "tau/tau_err.h"
#include "tau/tau_fixed.h"

#define TAU_DELAY_MAX_CAPACITY (1u << 16) /* 65536 samples: 65 s at 1 kHz */

typedef struct {
    int32_t *buf;   /* caller-owned storage of `mask + 1` samples */
    uint32_t mask;  /* capacity - 1 */
    uint32_t head;  /* index of the newest sample */
    uint32_t delay; /* N, in samples */
    uint32_t count; /* samples pushed since init/reset, saturating at delay + 1 */
    bool valid;     /* true once x[n - N] is a pushed sample rather than pre-fill */
} tau_delay_t;

/* Initialise a line over buf[capacity] with delay `delay` samples, pre-filled with `fill`.
 * Errors: TAU_ERR_NULL (d or buf NULL), TAU_ERR_CAPACITY (capacity not a power of two, or 0, or
 * above TAU_DELAY_MAX_CAPACITY), TAU_ERR_RANGE (delay > capacity - 1). On error *d is unchanged. */
tau_err_t tau_delay_init(tau_delay_t *d, int32_t *buf, uint32_t capacity, uint32_t delay,
                         int32_t fill);

/* Refill the history with `fill` and clear `valid`; the delay and buffer are kept. */
void tau_delay_reset(tau_delay_t *d, int32_t fill);

/* Push the newest sample x[n]. */
static inline void tau_delay_push(tau_delay_t *d, int32_t x)
{
    d->head = (d->head + 1u) & d->mask;
    d->buf[d->head] = x;
    if (d->count <= d->delay) {
        d->count++;
        d->valid = (d->count > d->delay);
    }
}

/* x[n - N], the sample delayed by the configured delay. */
static inline int32_t tau_delay_read(const tau_delay_t *d)
{
    return d->buf[(d->head - d->delay) & d->mask];
}

/* Push x[n] and return x[n - N] (N = 0 returns x). */
static inline int32_t tau_delay_step(tau_delay_t *d, int32_t x)
{
    tau_delay_push(d, x);
    return tau_delay_read(d);
}

/* x[n - k] for any tap k; k is reduced modulo the capacity (k <= capacity - 1 is meaningful). */
static inline int32_t tau_delay_tap(const tau_delay_t *d, uint32_t k)
{
    return d->buf[(d->head - k) & d->mask];
}

/* Sample at the fractional delay k + f, f = frac / 2^31 in [0, 1) (frac a non-negative Q31):
 * y = x[n-k] + f * (x[n-k-1] - x[n-k]), rounded half up. Exact at f = 0; k + 1 must be
 * <= capacity - 1 for the result to be meaningful (k is reduced modulo the capacity). A negative
 * frac is treated as 0. The result lies between the two taps, so it cannot overflow. */
int32_t tau_delay_read_frac(const tau_delay_t *d, uint32_t k, tau_q31_t frac);

/* Capacity in samples. */
static inline uint32_t tau_delay_capacity(const tau_delay_t *d)
{
    return d->mask + 1u;
}

#endif /* TAU_DELAY_H */
