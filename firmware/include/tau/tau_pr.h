/* tau_pr.h — proportional-retarded (PR) control, Ochoa-Ortega 2019.
 *
 * Eq. (42) on the feedback-linearised error coordinates e = (e1, e2, e3, e4):
 *
 *     u = −kp·e1 + kr·e1(t−τ) − α1·e3 − α2·e4
 *
 * and the general LTI form of Eq. (4) it specialises: n states x[0..n−1] with one instantaneous
 * gain each, plus up to TAU_PR_MAX_DELAYED delayed terms, each a gain on one state delayed by its
 * own number of samples:
 *
 *     u[n] = Σ_i k_i·x_i[n] + Σ_j r_j·x_{src_j}[n − N_j],   clamped to [u_min, u_max].
 *
 * Gains carry their sign (Eq. 42 is k = (−kp, 0, −α1, −α2), r_0 = +kr on e1; Eq. 4 is
 * k = (kp, 0, α1, …), r_0 = −kr: use the sign of the law you mean). tau_pr_cfg_eq42() fills the
 * Eq. (42) form.
 *
 * Delay lines: one caller-owned line per distinct delayed state (terms on the same state share
 * a line and read it at their own tap), numbered in order of first appearance in d[]. The line's
 * capacity must exceed the largest delay read from it.
 *
 * Scaling: x[i], u, u_min, u_max are Q31 (each state has its own full scale, chosen by the
 * quantizer). Init aligns every gain (k_i and r_j) to one shift s (that of the largest gain,
 * capped at TAU_PR_SHIFT_MAX, lowered until the mantissa magnitudes sum below
 * TAU_PR_MANT_SUM_MAX, so the 64-bit accumulator cannot overflow); smaller gains are rounded onto
 * that grid and must keep >= 24 significant bits (|m| >= 2^23), else TAU_ERR_RANGE. Gains given
 * at the common shift are used exactly. The sum is exact, rounded half up once and clamped:
 * |u − u_exact| <= 0.5 LSB.
 *
 * Status bits (tau_pr_t.status, last step): TAU_STATUS_SAT_OUT (u clamped),
 * TAU_STATUS_DELAY_FILL (a delayed term still reads pre-fill history, 0).
 */
#ifndef TAU_PR_H
#define TAU_PR_H

#include <stdint.h>

#include "tau/tau_delay.h"
#include "tau/tau_err.h"
#include "tau/tau_fixed.h"

#define TAU_PR_MAX_STATES 8u  /* n: states with an instantaneous gain */
#define TAU_PR_MAX_DELAYED 4u /* delayed terms (and delay lines) */
#define TAU_PR_SHIFT_MAX 59
#define TAU_PR_MANT_SUM_MAX ((uint32_t)3u << 29) /* Σ|m| over every gain, at the common shift */

typedef struct {
    tau_gain_t r;   /* gain on the delayed state */
    uint8_t src;    /* index of the delayed state, < n_states */
    uint32_t delay; /* samples */
} tau_pr_delayed_t;

typedef struct {
    uint8_t n_states;                      /* 1..TAU_PR_MAX_STATES */
    uint8_t n_delayed;                     /* 0..TAU_PR_MAX_DELAYED */
    tau_gain_t k[TAU_PR_MAX_STATES];       /* instantaneous gains (zero = unused) */
    tau_pr_delayed_t d[TAU_PR_MAX_DELAYED];
    tau_q31_t u_min, u_max;                /* output clamp, u_min <= u_max */
} tau_pr_cfg_t;

/* State. Fields are private; read `status` only. The Eq. (42) kernel's constants come first,
 * in LDRD pairs for the Cortex-M4 (firmware/src/tau_ctl.h). */
typedef struct {
    int64_t acc0;                      /* accumulator start (rounding and clamp offset) */
    uint64_t span;                     /* in range iff acc < span (unsigned) */
    int64_t t_base, t_lo;              /* slow path: true accumulator and lower threshold */
    uint32_t mul, sh;                  /* narrowing */
    int32_t base;
    int32_t r0;                        /* d_m[0], next to k_m[0] for the kernel's LDRD */
    int32_t k_m[TAU_PR_MAX_STATES];    /* instantaneous mantissas at the common shift */
    int32_t d_m[TAU_PR_MAX_DELAYED];   /* delayed-term mantissas */
    uint32_t d_tap[TAU_PR_MAX_DELAYED];
    tau_q31_t u_min, u_max;
    uint32_t status;
    uint8_t gate;                      /* 1: the next step may take the Eq. (42) kernel (see
                                          tau_pr.c); 0: the generic step */
    uint8_t fast;                      /* 1: the Eq. (42) shape (see tau_pr.c) */
    uint8_t n_states, n_del, n_lines;
    uint8_t d_line[TAU_PR_MAX_DELAYED];
    uint8_t line_src[TAU_PR_MAX_DELAYED];
    tau_delay_t line[TAU_PR_MAX_DELAYED];
} tau_pr_t;

/* Number of delay lines cfg needs (distinct delayed states), or 0 for an invalid cfg. */
uint32_t tau_pr_lines(const tau_pr_cfg_t *cfg);

/* Initialise; bufs[l]/caps[l] for l < tau_pr_lines(cfg) are the caller-owned line storages
 * (power-of-two capacities); both may be NULL when no term is delayed. History is 0.
 * Errors (c unchanged): TAU_ERR_NULL; TAU_ERR_CAPACITY; TAU_ERR_RANGE (a delay >= its line's
 * capacity, a gain shift out of range, < 24 significant bits at the common shift, src >=
 * n_states, u_min > u_max); TAU_ERR_CONFIG (n_states 0 or > 8, n_delayed > 4). */
tau_err_t tau_pr_init(tau_pr_t *c, const tau_pr_cfg_t *cfg, int32_t *const bufs[],
                      const uint32_t caps[]);

/* Clear every line's history (to 0) and the status. */
void tau_pr_reset(tau_pr_t *c);

/* Swap in new gains/limits at a step boundary: same checks as init; the delayed-term structure
 * (n_states, n_delayed, src, delay) must be unchanged (TAU_ERR_CONFIG otherwise). History kept. */
tau_err_t tau_pr_set_cfg(tau_pr_t *c, const tau_pr_cfg_t *cfg);

/* One period on the states x[0..n_states−1]: push the delayed states, return u (see Scaling:
 * exact 64-bit sum, one rounding, clamp; never wraps). */
tau_q31_t tau_pr_step(tau_pr_t *c, const tau_q31_t *x);

/* Fill *cfg with Eq. (42): states (e1, e2, e3, e4), k = (−kp, 0, −alpha1, −alpha2), one delayed
 * term +kr on e1 delayed `delay` samples. Gains are given with the paper's sign (kp, kr, alpha1,
 * alpha2 as printed). TAU_ERR_NULL, or TAU_ERR_RANGE when a gain
 * mantissa is INT32_MIN (cannot be negated). Validity is checked by init. */
tau_err_t tau_pr_cfg_eq42(tau_pr_cfg_t *cfg, tau_gain_t kp, tau_gain_t kr, tau_gain_t alpha1,
                          tau_gain_t alpha2, uint32_t delay, tau_q31_t u_min, tau_q31_t u_max);

#endif /* TAU_PR_H */
