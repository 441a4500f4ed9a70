/* tau_vel_fast.h — the fast step of tau_vel_step as an inline function, so that the control
 * loop's tick keeps the count and the velocity in registers (no call, no reload). Private:
 * included by tau_vel.c and tau_loop.c only. See tau_vel.h for the law and tau_vel.c for the
 * gate that selects this path. */
#ifndef TAU_VEL_FAST_H
#define TAU_VEL_FAST_H

#include <stdbool.h>
#include <stdint.h>

#include "tau/tau_vel.h"
#include "tau_ctl.h"

/* round(vf / 2^31) = vf_b >> 31 saturated to Q31, from its two words (as in tau_pid_tdf). */
static inline int32_t tau_vel_filt_out(int64_t vf_b)
{
    int32_t hi = (int32_t)(uint32_t)((uint64_t)vf_b >> 32);
    uint32_t lo = (uint32_t)(uint64_t)vf_b;
    return tau_ctl_qadd(hi, (int32_t)((uint32_t)hi + (lo >> 31)));
}

/* The filtered step while its gate is open (a previous count, the last status 0, the scale
 * shift s in [1, 32], a filter): the count difference d in the window [dlo, dlo + dwidth) (0
 * wide while the gate is closed), where v0 = floor((2^(s-1) + d·m) / 2^s) fits Q31; v0 is the
 * low word hi·2^(32-s) + floor(lo·2^(32-s) / 2^32) (UMULL + MLA). Returns false, with *c
 * untouched, outside the window or when the filter difference v0 − v overflows (tau_vel_step
 * then takes the full step, which saturates and raises TAU_STATUS_SAT_ACC); otherwise the step's
 * effect on *c is the full step's (the status stays 0) and *v is its output. */
static inline bool tau_vel_fast(tau_vel_t *c, int32_t count, int32_t *v)
{
    int32_t d = tau_vel_count_diff(count, (int32_t)c->prev);
    int32_t dlo;
    uint32_t dw;
    TAU_CTL_LDRD(dlo, dw, c, dlo, dwidth);
    if ((uint32_t)d - (uint32_t)dlo >= dw) {
        return false;
    }
    uint32_t lo, hi, mul;
    int32_t m;
    TAU_CTL_LD64W(lo, hi, c, acc0);
    TAU_CTL_LDRD(m, mul, c, m, mul);
    tau_ctl_smlal_w(&lo, &hi, d, m);
    int32_t v0 = (int32_t)(hi * mul + (uint32_t)(((uint64_t)lo * mul) >> 32));
    int32_t beta, vprev, e;
    TAU_CTL_LDRD(beta, vprev, c, beta, v);
    if (tau_ctl_sub_ovf(v0, vprev, &e)) {
        return false;
    }
    uint32_t flo, fhi;
    TAU_CTL_LD64W(flo, fhi, c, vf_b);
    tau_ctl_smlal_w(&flo, &fhi, e, beta);
    TAU_CTL_ST64W(flo, fhi, c, vf_b);
    int32_t out = tau_ctl_qadd((int32_t)fhi, (int32_t)(fhi + (flo >> 31)));
    TAU_CTL_STRD(out, (int32_t)count, c, v, prev);
    *v = out;
    return true;
}

/* The unfiltered step while its gate is open: v0 as above, where it fits Q31 iff hi >> (s-1)
 * (s - 1 = CLZ(mul)) equals its sign; false (nothing written) otherwise. */
static inline bool tau_vel_fast_nofilter(tau_vel_t *c, int32_t count, int32_t *v)
{
    if (c->gate != 1u) {
        return false;
    }
    int32_t d = tau_vel_count_diff(count, (int32_t)c->prev);
    uint32_t lo, hi, mul;
    int32_t m;
    TAU_CTL_LD64W(lo, hi, c, acc0);
    TAU_CTL_LDRD(m, mul, c, m, mul);
    tau_ctl_smlal_w(&lo, &hi, d, m);
    int32_t v0 = (int32_t)(hi * mul + (uint32_t)(((uint64_t)lo * mul) >> 32));
    if (((int32_t)hi >> tau_ctl_clz(mul)) != (v0 >> 31)) {
        return false;
    }
    /* the state of a filter restarted at v0: (v0 << 31) + 2^30, whose low word has no carry */
    TAU_CTL_ST64W(((uint32_t)v0 << 31) | 0x40000000u, (uint32_t)(v0 >> 1), c, vf_b);
    TAU_CTL_STRD(v0, (int32_t)count, c, v, prev);
    *v = v0;
    return true;
}

#endif /* TAU_VEL_FAST_H */
