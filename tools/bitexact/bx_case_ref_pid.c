/* bx_case_ref_pid.c — two plain Q31 PIDs, for scale in `make bench` (they are not firmware).
 *
 * variant 0, "cmsis-like": the three-coefficient difference form used by CMSIS-DSP's
 *   arm_pid_q31 (written here from the equation, not copied):
 *     y[n] = y[n-1] + A0·x[n] + A1·x[n-1] + A2·x[n-2],  A0 = Kp+Ki+Kd, A1 = -(Kp+2Kd), A2 = Kd,
 *   products accumulated exactly in 2.62, truncated to 1.31, y[n-1] added with wrap-around.
 *   No saturation, no limits, no anti-windup: it is the floor a PID step can reach.
 * variant 1, "clamped": e = x; i = clamp(i + Ki·e, ±i_max); u = clamp(Kp·e + i + Kd·(e - e_prev),
 *   ±u_max), Q31 gains (|gain| < 1), rounded products, saturating adds. A plain PID with the
 *   limits a drive needs, for comparison with tau_pid_tdf.
 * Their step functions sit in the counted code range (.text.counted), like firmware code.
 *
 * params: variant, kp, ki, kd, i_max, u_max (Q31)
 * in:  x (error, Q31)
 * out: u, status
 */
#include <stdint.h>

#include "bx_case.h"
#include "tau/tau_fixed.h"

#define COUNTED __attribute__((section(".text.counted.ref_pid"), noinline))

typedef struct {
    tau_q31_t a0, a1, a2;
    tau_q31_t x1, x2, y1;
} ref_cmsis_t;

typedef struct {
    tau_q31_t kp, ki, kd, i_max, u_max;
    tau_q31_t integ, e_prev;
    uint32_t status;
} ref_clamped_t;

typedef struct {
    int32_t variant;
    ref_cmsis_t c;
    ref_clamped_t p;
} ref_pid_t;

typedef char bx_ref_pid_fits[(sizeof(ref_pid_t) <= BX_STATE_BYTES) ? 1 : -1];

tau_q31_t ref_pid_cmsis_step(ref_cmsis_t *s, tau_q31_t x);
tau_q31_t ref_pid_clamped_step(ref_clamped_t *s, tau_q31_t e);

COUNTED tau_q31_t ref_pid_cmsis_step(ref_cmsis_t *s, tau_q31_t x)
{
    int64_t acc = (int64_t)s->a0 * x;
    acc += (int64_t)s->a1 * s->x1;
    acc += (int64_t)s->a2 * s->x2;
    tau_q31_t y = (tau_q31_t)((uint32_t)(int32_t)(acc >> 31) + (uint32_t)s->y1);
    s->x2 = s->x1;
    s->x1 = x;
    s->y1 = y;
    return y;
}

COUNTED tau_q31_t ref_pid_clamped_step(ref_clamped_t *s, tau_q31_t e)
{
    tau_q31_t i = tau_q31_add(s->integ, tau_q31_mul(s->ki, e));
    i = tau_clamp_flag(i, -s->i_max, s->i_max, &s->status, TAU_STATUS_SAT_INT);
    s->integ = i;
    tau_q31_t d = tau_q31_mul(s->kd, tau_q31_sub(e, s->e_prev));
    s->e_prev = e;
    tau_q31_t u = tau_q31_add(tau_q31_add(tau_q31_mul(s->kp, e), i), d);
    return tau_clamp_flag(u, -s->u_max, s->u_max, &s->status, TAU_STATUS_SAT_OUT);
}

static tau_err_t ref_init(void *state, const int32_t *p, uint32_t *state_bytes)
{
    ref_pid_t *r = state;
    r->variant = p[0];
    if (p[0] == 0) {
        /* A0..A2 from Kp, Ki, Kd, saturated like the coefficients a user would load. */
        r->c.a0 = tau_q31_add(tau_q31_add(p[1], p[2]), p[3]);
        r->c.a1 = tau_q31_neg(tau_q31_add(tau_q31_add(p[1], p[3]), p[3]));
        r->c.a2 = p[3];
        r->c.x1 = r->c.x2 = r->c.y1 = 0;
        *state_bytes = (uint32_t)sizeof(ref_cmsis_t);
        return TAU_OK;
    }
    if (p[0] == 1) {
        if (p[4] < 0 || p[5] < 0) {
            return TAU_ERR_RANGE;
        }
        r->p = (ref_clamped_t){.kp = p[1], .ki = p[2], .kd = p[3], .i_max = p[4], .u_max = p[5]};
        *state_bytes = (uint32_t)sizeof(ref_clamped_t);
        return TAU_OK;
    }
    return TAU_ERR_CONFIG;
}

static void ref_step(void *state, const int32_t *in, int32_t *out)
{
    ref_pid_t *r = state;
    if (r->variant == 0) {
        out[0] = ref_pid_cmsis_step(&r->c, in[0]);
        out[1] = 0;
    } else {
        out[0] = ref_pid_clamped_step(&r->p, in[0]);
        out[1] = (int32_t)r->p.status;
    }
}

const bx_case_t bx_case_ref_pid = {"ref_pid", 6, 1, 2, ref_init, ref_step};
