/* tau_receptance.h — rank-one delayed state feedback designed by the receptance method
 * (Araujo et al. 2021, Eq. 2), with a feed-forward input:
 *
 *     u(t) = fᵀ·q̇(t−τf) + gᵀ·q(t−τg) + u_ff(t)
 *
 * Sampled: u[n] = clamp( (fᵀq̇)[n−Nf] + (gᵀq)[n−Ng] + u_ff[n], u_min, u_max ), the sum of the
 * three Q31 terms exact (no intermediate saturation).
 * The gains are constant, so each path delays its scalar partial sum (one line per path,
 * whatever the number of coordinates): two caller-owned lines of capacity > Nf and > Ng.
 *
 * Scaling: q[i], q̇[i] Q31 (per coordinate full scales chosen by the quantizer); u, u_ff, u_min,
 * u_max Q31 of the output full scale. Init aligns every gain (f and g together) to one shift s
 * (that of the largest gain, capped at TAU_RECEPTANCE_SHIFT_MAX, lowered until Σ|f.m| and Σ|g.m|
 * are each below TAU_RECEPTANCE_MANT_SUM_MAX); a smaller gain is rounded onto that grid and must
 * keep >= 24 significant bits (|m| >= 2^23), else TAU_ERR_RANGE. Each path's sum is exact in
 * 64 bits, rounded half up once to Q31 and saturated (TAU_STATUS_SAT_ACC) before its delay line;
 * the output is the exact sum of the two delayed partial sums and u_ff, clamped.
 * Error against the exact law: <= 1 LSB (two 0.5 LSB roundings) while no path saturates.
 *
 * Status bits (tau_receptance_t.status, last step): TAU_STATUS_SAT_OUT (u clamped),
 * TAU_STATUS_SAT_ACC (a path sum saturated to Q31), TAU_STATUS_DELAY_FILL (a path
 * still reads pre-fill history, 0).
 */
#ifndef TAU_RECEPTANCE_H
#define TAU_RECEPTANCE_H

#include <stdint.h>

#include "tau/tau_delay.h"
#include "tau/tau_err.h"
#include "tau/tau_fixed.h"

#define TAU_RECEPTANCE_MAX_COORDS 8u
#define TAU_RECEPTANCE_SHIFT_MAX 59
#define TAU_RECEPTANCE_MANT_SUM_MAX ((uint32_t)3u << 29) /* per path, at the common shift */

typedef struct {
    uint8_t n;                               /* coordinates, 1..TAU_RECEPTANCE_MAX_COORDS */
    tau_gain_t f[TAU_RECEPTANCE_MAX_COORDS]; /* velocity gains */
    tau_gain_t g[TAU_RECEPTANCE_MAX_COORDS]; /* displacement gains */
    uint32_t delay_f;                        /* τf in samples */
    uint32_t delay_g;                        /* τg in samples */
    tau_q31_t u_min, u_max;                  /* output clamp, u_min <= u_max */
} tau_receptance_cfg_t;

/* State. Fields are private; read `status` only. The two-coordinate kernel's constants come
 * first, in LDRD pairs for the Cortex-M4 (firmware/src/tau_ctl.h). */
typedef struct tau_receptance_state {
    /* the step the next call runs (a kernel while its gate is open, else the generic step) */
    int32_t (*step)(struct tau_receptance_state *c, const int32_t *q, const int32_t *qd,
                    int32_t u_ff);
    int64_t acc0;    /* path accumulator start (rounding and Q31-saturation offset) */
    uint64_t span;   /* path sum in the Q31 range iff acc < span (unsigned) */
    int64_t t_base, t_lo;
    int64_t acc_g;   /* the g path sum handed to the generic step */
    uint32_t mul, sh;
    int32_t base;
    uint32_t tsh;    /* path sums in Q31 iff (acc >> 32) >> tsh == 0 for both (see the .c) */
    tau_q31_t u_min;
    uint32_t u_range; /* u_max − u_min */
    int32_t mf[TAU_RECEPTANCE_MAX_COORDS];
    int32_t mg[TAU_RECEPTANCE_MAX_COORDS];
    tau_q31_t u_max;
    uint32_t status;
    uint8_t n;
    uint8_t nosat;   /* 1: no input can saturate a path sum (see the .c) */
    tau_delay_t line_f, line_g;
} tau_receptance_t;

/* Initialise over two caller-owned lines (power-of-two capacities). History is 0.
 * Errors (c unchanged): TAU_ERR_NULL; TAU_ERR_CAPACITY; TAU_ERR_RANGE (a delay >= its capacity,
 * a gain shift out of range, < 24 significant bits at the common shift, u_min > u_max);
 * TAU_ERR_CONFIG (n == 0 or n > 8). */
tau_err_t tau_receptance_init(tau_receptance_t *c, const tau_receptance_cfg_t *cfg,
                              int32_t *buf_f, uint32_t cap_f, int32_t *buf_g, uint32_t cap_g);

/* Clear both histories (to 0) and the status. */
void tau_receptance_reset(tau_receptance_t *c);

/* Swap in new gains/limits at a step boundary: same checks as init; n and both delays must be
 * unchanged (TAU_ERR_CONFIG). History (partial sums of the old gains) is kept. */
tau_err_t tau_receptance_set_cfg(tau_receptance_t *c, const tau_receptance_cfg_t *cfg);

/* One period on q[0..n−1], qd[0..n−1] and the feed-forward u_ff; returns u. Never fails. */
tau_q31_t tau_receptance_step(tau_receptance_t *c, const tau_q31_t *q, const tau_q31_t *qd,
                              tau_q31_t u_ff);

#endif /* TAU_RECEPTANCE_H */
