/* tau_delay.c — ring-buffer delay line (see tau_delay.h). */
#include "tau/tau_delay.h"

#include <stddef.h>

tau_err_t tau_delay_init(tau_delay_t *d, int32_t *buf, uint32_t capacity, uint32_t delay,
                         int32_t fill)
{
    if (d == NULL || buf == NULL) {
        return TAU_ERR_NULL;
    }
    if (capacity == 0u || (capacity & (capacity - 1u)) != 0u ||
        capacity > TAU_DELAY_MAX_CAPACITY) {
        return TAU_ERR_CAPACITY;
    }
    if (delay > capacity - 1u) {
        return TAU_ERR_RANGE;
    }
    d->buf = buf;
    d->mask = capacity - 1u;
    d->delay = delay;
    tau_delay_reset(d, fill);
    return TAU_OK;
}

void tau_delay_reset(tau_delay_t *d, int32_t fill)
{
    for (uint32_t i = 0; i <= d->mask; i++) {
        d->buf[i] = fill;
    }
    d->head = 0;
    d->count = 0;
    d->valid = false;
}

int32_t tau_delay_read_frac(const tau_delay_t *d, uint32_t k, tau_q31_t frac)
{
    int32_t a = tau_delay_tap(d, k);
    if (frac <= 0) {
        return a;
    }
    int32_t b = tau_delay_tap(d, k + 1u);
    int64_t diff = (int64_t)b - a; /* |diff| < 2^32 */
    int64_t p = diff * frac;       /* |p| < 2^63 */
    return (int32_t)(a + tau_i64_shr_round(p, 31));
}
