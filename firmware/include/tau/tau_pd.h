/* tau_pd.h — collocated PD with a saturated, delayed force (Szaksz–Stepan 2021, Eq. 3):
 *
 *     F(t) = Q · sat( (−Kp·x1(t−τ) − Kd·ẋ1(t−τ)) / Q ),   sat = clamp to [−1, 1] or tanh.
 *
 * Sampled form, one call per loop period n (N = τ·f_s samples, an integer):
 *
 *     p[n] = −kp·x[n] − kd·v[n]            (output units)
 *     u[n] = Q · sat(p[n−N] / Q)
 *
 * The nonlinearity is memoryless and the delay pure, so the firmware applies sat before the delay
 * line and delays the finished force: u[n] = (Q·sat(p/Q))[n−N]. One delay line of N samples.
 *
 * Scaling
 *   x, v   Q31 fractions of the position and velocity full scales chosen by the quantizer.
 *   u, Q   Q31 fractions of the output (actuator) full scale; 0 < Q <= 1.
 *   kp, kd scaled gains (tau_gain_t) in output-units per input-unit: kp = Kp·x_fs/u_fs,
 *          kd = Kd·v_fs/u_fs. Init aligns them to one shift s (that of the larger gain, capped
 *          at TAU_PD_SHIFT_MAX, lowered until |m_kp| + |m_kd| < TAU_PD_MANT_SUM_MAX); the smaller
 *          gain is rounded onto that grid. Init rejects (TAU_ERR_RANGE) a nonzero gain left with
 *          fewer than 24 significant bits (|m| < 2^23 at s), i.e. gains more than ~2^7 apart:
 *          the quantizer scales x_fs and v_fs to keep them closer. A gain given already at the
 *          common shift is used exactly. See docs/fixed-point-controllers.md.
 *
 * Status bits (tau_pd_t.status, those of the last step only)
 *   TAU_STATUS_SAT_OUT    clamp: the force entering the delay line was clamped at ±Q this step
 *                         (it reaches the output N steps later); tanh: |p/Q| >= 1 this step.
 *   TAU_STATUS_DELAY_FILL the output is still pre-fill history (0), fewer than N+1 steps since reset.
 */
#ifndef TAU_PD_H
#define TAU_PD_H

#include <stdint.h>

#include "tau/tau_delay.h"
#include "tau/tau_err.h"
#include "tau/tau_fixed.h"

#define TAU_PD_SAT_CLAMP 0u /* sat(a) = min(max(a, −1), 1) */
#define TAU_PD_SAT_TANH 1u  /* sat(a) = tanh(a), fixed-point, see tau_pd_tanh() */

#define TAU_PD_SHIFT_MAX 59                      /* largest common gain shift */
#define TAU_PD_MANT_SUM_MAX ((uint32_t)3u << 29) /* |kp.m| + |kd.m| at the common shift */

/* Maximum error of tau_pd_tanh() against tanh() in double over the whole input range, in Q31
 * LSB (2^-31): 0.5 (knot rounding) + 0.003 (interpolation) + 0.5 (final rounding), and 0.84 for
 * |a| >= 12 where the result is INT32_MAX; measured 1.02 by tests/firmware/test_tau_pd.c. */
#define TAU_PD_TANH_MAX_ERR_LSB 1.1

typedef struct {
    tau_gain_t kp;  /* position gain [output per position unit], see Scaling */
    tau_gain_t kd;  /* velocity gain [output per velocity unit] */
    tau_q31_t q;    /* saturation level Q [Q31 of output full scale], 0 < Q */
    uint32_t delay; /* τ in samples, <= delay capacity − 1 */
    uint8_t sat;    /* TAU_PD_SAT_CLAMP or TAU_PD_SAT_TANH */
} tau_pd_cfg_t;

/* State. Fields are private (derived from cfg at init/set_cfg); read `status` only. The step
 * constants are laid out in pairs for LDRD on the Cortex-M4 (firmware/src/tau_ctl.h). */
typedef struct {
    int64_t acc0;      /* accumulator start: rounding and clamp offset (firmware/src/tau_ctl.h) */
    int32_t m[2];      /* −kp.m, −kd.m at the common shift s */
    uint64_t span;     /* the gate: span_run while the fast path may run (clamp mode, line
                          valid, last status 0), else 0 (every step takes the slow path) */
    uint32_t mul;      /* narrowing multiplier */
    uint32_t sh;       /* narrowing shift */
    int32_t base;      /* narrowing offset */
    tau_q31_t q;       /* Q */
    uint64_t span_run; /* clamp: in range iff acc < span_run (unsigned); 0 in tanh mode */
    int64_t t_base;    /* slow path: true accumulator = accb + t_base */
    int64_t t_lo;      /* slow path: below −Q iff accumulator < t_lo */
    uint32_t recip;    /* tanh: 2^(31+r)/Q, in [2^31, 2^32) */
    uint32_t recip_sh; /* tanh: s + r */
    uint32_t status;   /* TAU_STATUS_* of the last step */
    uint8_t sat;
    tau_delay_t delay;
} tau_pd_t;

/* Initialise over the caller-owned delay buffer buf[capacity] (power of two). History is 0.
 * Errors (c unchanged on error): TAU_ERR_NULL (c, cfg or buf NULL); TAU_ERR_CAPACITY (capacity
 * not a power of two or too large); TAU_ERR_RANGE (delay > capacity − 1, gain shift outside
 * [TAU_GAIN_ACC_SHIFT_MIN, TAU_PD_SHIFT_MAX], mantissa sum >= TAU_PD_MANT_SUM_MAX, a nonzero gain
 * with < 24 significant bits, Q <= 0); TAU_ERR_CONFIG (kp and kd with different shifts, unknown
 * sat, a tanh gain set whose argument gains kp/Q, kd/Q cannot be represented). */
tau_err_t tau_pd_init(tau_pd_t *c, const tau_pd_cfg_t *cfg, int32_t *buf, uint32_t capacity);

/* Clear the history (to 0) and the status; keep the config. */
void tau_pd_reset(tau_pd_t *c);

/* Swap in new gains/Q/sat at a step boundary (same checks as init; the delay must be unchanged,
 * otherwise TAU_ERR_CONFIG). The history already in the line (forces computed with the old
 * gains) is emitted unchanged. On error the old config stays. */
tau_err_t tau_pd_set_cfg(tau_pd_t *c, const tau_pd_cfg_t *cfg);

/* One period: push the force for (x, v) and return the force of N steps ago.
 * Scaling: p = −kp·x − kd·v is accumulated exactly in 64 bits (x·m products, 2.62-style, sum
 * bounded by the mantissa-sum rule so it cannot overflow), rounded half up once to Q31.
 * Clamp: u = clamp(p, −Q, Q), exact to 0.5 LSB (the clamp is done on the exact accumulator).
 * Tanh: a = p/Q is the exact accumulator times a 32-bit reciprocal of Q (relative error
 * <= 2^-32, so a cancelling sum stays accurate), held as a 64-bit Q31 (no intermediate
 * saturation); u = Q·tanh(a); error <= TAU_PD_STEP_TANH_MAX_ERR_LSB.
 * Never fails; never wraps. */
tau_q31_t tau_pd_step(tau_pd_t *c, tau_q31_t x, tau_q31_t v);

/* Max |u − u_ref| in LSB of the tanh path against double arithmetic on the same quantized
 * gains: Q·(tanh error 1.1) + argument rounding and reciprocal (<= 0.73·sech² term) + the final
 * product's rounding (0.5); measured 1.85 (Q = 1). The clamp path is within 0.5 LSB. */
#define TAU_PD_STEP_TANH_MAX_ERR_LSB 2.5

/* tanh(a) for a 64-bit Q31 argument a (value = a / 2^31, any int64), returned in Q31:
 * odd, |result| <= INT32_MAX, |error| <= TAU_PD_TANH_MAX_ERR_LSB against tanh in double.
 * Quintic Hermite interpolation on a table of tanh at knots 1/32 apart over [0, 12) (386 words),
 * with the derivatives taken from the knot values; |a| >= 12 returns ±INT32_MAX
 * (1 − tanh(12) < 2^-32). No libm, no division. */
tau_q31_t tau_pd_tanh(int64_t a);

#endif /* TAU_PD_H */
