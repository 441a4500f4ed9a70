/* tau_pd_fast.h — the gated kernel of tau_pd_step as an inline function, so that the control
 * loop's tick runs the PD without a call (no argument set-up, no register saves). Private:
 * included by tau_pd.c and tau_loop.c only. See tau_pd.h for the law and tau_pd.c for the gate
 * (span is span_run only while the clamp mode's line is valid and the last status was 0). */
#ifndef TAU_PD_FAST_H
#define TAU_PD_FAST_H

#include <stdbool.h>
#include <stdint.h>

#include "tau/tau_pd.h"
#include "tau_ctl.h"

/* The accumulator of the law for (x, v). Exact: |acc| < 1.875·2^62 by the mantissa-sum rule
 * (firmware/src/tau_ctl.h). */
static inline int64_t tau_pd_acc(const tau_pd_t *c, tau_q31_t x, tau_q31_t v)
{
    int32_t m0, m1;
    int64_t acc;
    TAU_CTL_LD64(acc, c, acc0);
    TAU_CTL_LDRD(m0, m1, c, m[0], m[1]);
    acc += (int64_t)x * m0;
    acc += (int64_t)v * m1;
    return acc;
}

/* The step while the gate is open and the force is in range: *u is the delayed force and the
 * effect on *c is tau_pd_step's (the status stays 0). Returns false, with *c untouched, for
 * every other step (tau_pd_step then does it). */
static inline bool tau_pd_fast(tau_pd_t *c, tau_q31_t x, tau_q31_t v, tau_q31_t *u)
{
    int64_t acc = tau_pd_acc(c, x, v);
    uint64_t span;
    TAU_CTL_LD64(span, c, span);
    if (!tau_ctl_in_range(acc, span)) {
        return false;
    }
    uint32_t mul, sh;
    TAU_CTL_LDRD(mul, sh, c, mul, sh);
    int32_t p = tau_ctl_shift(acc, mul, sh, c->base);
    TAU_CTL_DELAY_STEP_VALID(*u, c, delay, p);
    return true;
}

#endif /* TAU_PD_FAST_H */
