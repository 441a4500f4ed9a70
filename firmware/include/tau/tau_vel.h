/* tau_vel.h — velocity from encoder position differences, with an optional first-order filter.
 *
 *     d[n]  = count[n] − count[n−1]          (int32, modulo 2^32: a counter wrap is harmless)
 *     v0[n] = scale · d[n]                    (Q31 of the velocity full scale)
 *     v[n]  = v[n−1] + β·(v0[n] − v[n−1])     (β = 1: no filter)
 *
 * The first step after init/reset has no previous count: it returns 0 (or the filter state)
 * and raises TAU_VEL_STATUS_PRIMING.
 *
 * Scaling: count in raw encoder counts (any int32, wrap-safe as long as fewer than 2^31 counts
 * pass between two steps); scale a tau_gain_t in [Q31 velocity per count per sample]
 * (= 2^31·pos_per_count / (vel_fs·T_s)), any valid shift; beta Q31 in (0, 1], TAU_Q31_MAX = none.
 * v0 is round(d·scale) saturated to Q31 (TAU_STATUS_SAT_ACC). The filter state is kept in 64 bits
 * (Q31 with 31 further fraction bits), so the filter adds no dead band: |v − v_exact| <= 1 LSB
 * (0.5 for v0's rounding, 0.5 for the output's) while v0 is not saturated.
 *
 * Status bits (tau_vel_t.status, last step): TAU_STATUS_SAT_ACC, TAU_VEL_STATUS_PRIMING.
 */
#ifndef TAU_VEL_H
#define TAU_VEL_H

#include <stdint.h>

#include "tau/tau_err.h"
#include "tau/tau_fixed.h"

#define TAU_VEL_STATUS_PRIMING (1u << 8) /* no previous count yet: velocity not measured */

typedef struct {
    tau_gain_t scale; /* counts per sample -> Q31 velocity */
    tau_q31_t beta;   /* filter coefficient Q31 in (0, 1]; TAU_Q31_MAX = no filter */
} tau_vel_cfg_t;

/* State. Fields are private; read `status` only. */
typedef struct {
    int64_t vf_b;      /* filter state, Q31 << 31, plus 2^30 (the rounding bias of the output) */
    int64_t acc0;      /* 2^(s-1): the rounding of v0 as the product's start */
    int32_t m;         /* scale mantissa */
    uint32_t mul;      /* 2^(32-s) for s in [1, 32] (the fast narrowing), else 0 */
    tau_q31_t beta;
    tau_q31_t v;       /* last output */
    uint32_t prev;     /* previous count (as unsigned, for the modular difference) */
    int32_t dlo;       /* the filtered fast step's count differences: [dlo, dlo + dwidth), */
    uint32_t dwidth;   /* those whose v0 fits Q31; dwidth is 0 while that step is gated off */
    uint32_t dwidth_run; /* the window's width for the current scale and limit */
    tau_q31_t limit;   /* the window keeps |v0| <= limit (tau_vel_set_limit) */
    uint32_t status;
    int8_t s;          /* scale shift (the full step's tau_gain_mul_flag uses {m, s}) */
    uint8_t have_prev;
    uint8_t gate;      /* the next step's path: 0 full, 1 fast unfiltered, 2 fast filtered */
    uint8_t bound;     /* dlo/dwidth_run hold the window of {m, s} */
} tau_vel_t;

/* Check a config as init would: TAU_OK, TAU_ERR_NULL, TAU_ERR_RANGE (invalid scale, beta <= 0). */
tau_err_t tau_vel_cfg_check(const tau_vel_cfg_t *cfg);

/* TAU_ERR_NULL; TAU_ERR_RANGE (invalid scale shift, beta <= 0). */
tau_err_t tau_vel_init(tau_vel_t *c, const tau_vel_cfg_t *cfg);

/* Forget the previous count and zero the filter. */
void tau_vel_reset(tau_vel_t *c);

/* Swap scale/beta at a step boundary (filter state and previous count kept). Errors as init. */
tau_err_t tau_vel_set_cfg(tau_vel_t *c, const tau_vel_cfg_t *cfg);

/* A caller's range limit on the output, in [0, TAU_Q31_MAX] (TAU_Q31_MAX after init): the filtered
 * fast step then runs only for count differences whose unfiltered velocity v0 has |v0| <= limit,
 * every other step as before, so the outputs are unchanged. Its use: the filtered output lies
 * between the previous output and v0 (rounding included, docs/firmware.md), so after an output
 * with |v| <= limit that step's output has |v| <= limit too, and a caller that range-checks the
 * output needs no test after it. TAU_ERR_NULL; TAU_ERR_RANGE for a negative limit. */
tau_err_t tau_vel_set_limit(tau_vel_t *c, tau_q31_t limit);

/* One period with the latest encoder count; returns the velocity (Q31). Never fails. */
tau_q31_t tau_vel_step(tau_vel_t *c, int32_t count);

/* Count difference count − prev modulo 2^32 as a signed value (no UB on wrap). */
static inline int32_t tau_vel_count_diff(int32_t count, int32_t prev)
{
    return (int32_t)((uint32_t)count - (uint32_t)prev);
}

#endif /* TAU_VEL_H */
