/* tau_pid_tdf.h — PID plus time-delayed feedback (Gupta–Wang–Barry 2020, Eqs. 2–3):
 *
 *     u = −kp·α − kd·α̇ − ki·∫α dt + K0·(α(t−T) − α(t)),    α = y − r (Eq. 4: X − r)
 *
 * Sampled form, one call per period n (N = T·f_s samples):
 *
 *     α[n]  = y[n] − r[n]
 *     d[n]  = y[n] − y[n−1]                       (derivative on the measurement: no kick on a
 *     df[n] = df[n−1] + β·(d[n] − df[n−1])          setpoint step; β = 1 means no filter)
 *     u*[n] = −(kp+K0)·α[n] − kd·df[n] + K0·α[n−N] + I[n]
 *     u[n]  = clamp(u*[n], u_min, u_max)
 *     I[n+1] = I[n] − ki·α[n]                      (forward Euler; I is the integral term)
 *     anti-windup while u* is outside the limits:
 *       CONDITIONAL: the increment is skipped when it would push u* further out;
 *       BACKCALC:    I[n+1] = I[n] − ki·α[n] + kb·(u[n] − u*[n]).
 *
 * Gains are per sample: kd includes 1/T_s, ki includes T_s (the quantizer does this), so every
 * gain maps a Q31 input to Q31 output units.
 *
 * Scaling
 *   y, r, u, u_min, u_max: Q31 (y and r in one position full scale; u in the output full scale).
 *   Proportional path: kp and K0 are aligned at init to one shift s <= TAU_PID_TDF_SHIFT_MAX (that
 *   of the larger, lowered until |kp+K0| + |kd| + |K0| mantissas sum below
 *   TAU_PID_TDF_MANT_SUM_MAX); kp+K0 is formed exactly on that grid.
 *   Derivative: kd keeps its own mantissa when its shift s_d <= s: d is scaled by 2^(s − s_d)
 *   (saturating, TAU_STATUS_SAT_ACC) instead, so a per-sample kd much larger than kp keeps all its
 *   bits (s − s_d <= 30); a kd smaller than the grid is rounded onto it.
 *   Integral: the integrator holds Σα·2^k exactly (int64, never rounded) and the term
 *   ki·Σα is formed exactly from a 96-bit product each step, so ki keeps 31 significant bits
 *   for any per-sample ki in [2^-(s+2), 2^(29−s)) (s_i − s in [2, 32] after exact
 *   normalisation to |m| in [2^30, 2^31)); a ki outside that window is rejected (TAU_ERR_RANGE).
 *   Every nonzero gain must keep >= 24 significant bits (TAU_ERR_RANGE otherwise).
 *   Ranges: the integral term is limited to ±2 output full scales (TAU_STATUS_SAT_INT).
 *   The output is the exact sum rounded half up once and clamped: error <= 0.5 LSB plus the
 *   derivative filter's rounding (see docs/fixed-point-controllers.md for the bound).
 *   d_beta: Q31 in (0, 1]; TAU_Q31_MAX means "no filter" (df = d exactly).
 *   kb: back-calculation gain per sample, Q31 in [0, 1).
 *
 * Bumpless gain change: tau_pid_tdf_set_cfg() swaps gains at a step boundary and rewrites the
 * integral term so that the new gains give, on the last step's inputs, the last output u (the
 * clamped value): the next output starts from where the old law left it. The accumulated
 * integral is carried as a constant part of the integral term; integration continues from
 * there with the new ki.
 *
 * Status bits (tau_pid_tdf_t.status, last step)
 *   TAU_STATUS_SAT_OUT     u was clamped to u_min/u_max
 *   TAU_STATUS_SAT_ACC     d = y[n] − y[n−1] or α saturated to the Q31 range
 *   TAU_STATUS_SAT_INT     anti-windup acted (increment skipped or back-calculated) or the
 *                          integrator reached its range limit
 *   TAU_STATUS_DELAY_FILL  α[n−N] is still pre-fill history (0)
 *   TAU_PID_TDF_STATUS_BUMPLESS  the integrator was rewritten by set_cfg before this step
 */
#ifndef TAU_PID_TDF_H
#define TAU_PID_TDF_H

#include <stdint.h>

#include "tau/tau_delay.h"
#include "tau/tau_err.h"
#include "tau/tau_fixed.h"

#define TAU_PID_TDF_AW_CONDITIONAL 0u /* conditional integration (clamping) */
#define TAU_PID_TDF_AW_BACKCALC 1u    /* back-calculation with gain kb */

#define TAU_PID_TDF_SHIFT_MAX 28 /* common shift of kp, K0: the integral's range needs s <= 28 */
#define TAU_PID_TDF_MANT_SUM_MAX ((uint32_t)1u << 31)
#define TAU_PID_TDF_DSHIFT_MAX 30 /* largest derivative pre-scale s − s_d */

#define TAU_PID_TDF_STATUS_BUMPLESS (1u << 8)

typedef struct {
    tau_gain_t kp;      /* proportional gain */
    tau_gain_t kd;      /* derivative gain per sample (Kd / T_s, normalised) */
    tau_gain_t ki;      /* integral gain per sample (Ki · T_s, normalised) */
    tau_gain_t k0;      /* delayed-feedback gain K0 */
    uint32_t delay;     /* T in samples, <= capacity − 1 */
    tau_q31_t u_min, u_max; /* output limits, u_min <= u_max */
    tau_q31_t d_beta;   /* derivative filter coefficient, Q31 in (0, 1]; TAU_Q31_MAX = none */
    tau_q31_t kb;       /* back-calculation gain, Q31 in [0, 1] (BACKCALC only) */
    uint8_t aw;         /* TAU_PID_TDF_AW_CONDITIONAL or TAU_PID_TDF_AW_BACKCALC */
} tau_pid_tdf_cfg_t;

/* State. Fields are private; read `status` only. The kernels' constants and state come first,
 * laid out for the Cortex-M4 loads (firmware/src/tau_pid_tdf.c, tau_ctl.h): the step pointer and
 * y_prev are the dispatch's one LDRD; df, d_beta and the filter state are LDRD pairs; acc0k
 * through isum_b are one LDM of 8 words, followed by the 5 words span_hi..ihi2 (one LDM from
 * where the first one left its base). */
typedef struct tau_pid_tdf_state {
    /* the step the next call runs (a kernel while its gate is open, else the full step); it
     * receives y_prev as its fourth argument */
    int32_t (*step)(struct tau_pid_tdf_state *c, int32_t r, int32_t y, int32_t y_prev);
    tau_q31_t y_prev;
    tau_q31_t df;          /* filtered, pre-scaled derivative of the last step */
    tau_q31_t d_beta;
    int64_t dfilt_b;       /* derivative filter state, Q31.31 of the pre-scaled d, plus 2^30
                              (the rounding bias, so that df = dfilt_b >> 31) */
    int64_t acc0k;         /* the kernels' accumulator start: acc0 − ihi·m_i (the integrator's
                              bias, see isum_b) */
    int32_t m_p, m_d;      /* −(kp+K0), −kd mantissas */
    int32_t m_0;           /* K0 mantissa */
    uint32_t m_i;          /* |ki| mantissa, normalised to [2^30, 2^31) (or denormalised) */
    int64_t isum_b;        /* Σ α·2^k (exact) + ihi·2^32: the high word is in [0, 2·ihi] while
                              |Σ| is within its bound, so it is an unsigned UMAAL operand */
    uint32_t span_hi;      /* output in range iff acc < span_hi·2^32 + span_lo (unsigned) */
    uint32_t mul;          /* narrowing (s <= 28: no shift) */
    int32_t base;
    int32_t pk;            /* ±2^k: integrator increment factor (sign of −ki) */
    uint32_t ihi2;         /* 2·ihi */
    uint32_t span_lo;
    int32_t ihi;           /* integrator bound, high word */
    int64_t acc0;          /* accumulator start: rounding, clamp offset and the bias part of I */
    uint32_t dsh;          /* derivative pre-scale s − s_d */
    tau_q31_t u_last;      /* output of the last step when it was not a kernel step (the
                              bumpless target, see last_output() in the .c) */
    int64_t t_base, t_lo;  /* slow path */
    int64_t acc0_nb;       /* acc0 without the bias */
    int64_t bias;          /* constant part of the integral term [2^-s output LSB] */
    int64_t bias_lim;
    int64_t isum_lim;
    tau_q31_t kb;
    tau_q31_t u_min, u_max;
    uint32_t status;
    uint32_t pending;      /* bits for the next step: first-step and BUMPLESS/SAT_INT */
    uint8_t s;             /* common shift (<= TAU_PID_TDF_SHIFT_MAX) */
    uint8_t aw;
    tau_delay_t delay;
} tau_pid_tdf_t;

/* Initialise over the caller-owned delay buffer buf[capacity] (power of two). Integrator,
 * filter and history are 0; the first step after init/reset has d = 0.
 * Errors (c unchanged): TAU_ERR_NULL; TAU_ERR_CAPACITY; TAU_ERR_RANGE (delay > capacity − 1,
 * a gain shift out of range, < 24 significant bits, kd more than 2^30 above the grid, ki outside
 * [2^-(s+2), 2^(29−s)), u_min > u_max, d_beta <= 0, kb < 0); TAU_ERR_CONFIG (unknown aw). */
tau_err_t tau_pid_tdf_init(tau_pid_tdf_t *c, const tau_pid_tdf_cfg_t *cfg, int32_t *buf,
                           uint32_t capacity);

/* Zero the integrator, the filter, the history and the status; keep the config. */
void tau_pid_tdf_reset(tau_pid_tdf_t *c);

/* Bumpless gain change at a step boundary (call between two steps). Same checks as init; the
 * delay must be unchanged (TAU_ERR_CONFIG). The integral term is rewritten so that the new gains
 * reproduce the last output u on the last inputs; if that needs an integral beyond its range it
 * is clamped there (TAU_STATUS_SAT_INT at the next step). Before the first step it only swaps.
 * On error the old config stays. */
tau_err_t tau_pid_tdf_set_cfg(tau_pid_tdf_t *c, const tau_pid_tdf_cfg_t *cfg);

/* One period with setpoint r and measurement y; returns u (see the sampled form above).
 * Never fails; never wraps. */
tau_q31_t tau_pid_tdf_step(tau_pid_tdf_t *c, tau_q31_t r, tau_q31_t y);

#endif /* TAU_PID_TDF_H */
