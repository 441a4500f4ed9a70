/* bx_case_pid_tdf.c — tau_pid_tdf in the bit-exactness harness.
 *
 * params (18): kp (m, s), kd (m, s), ki (m, s), k0 (m, s), delay, u_min, u_max, d_beta, kb, aw,
 *              capacity, switch_at (-1 = never), num, den (kp, kd, ki, k0 mantissas times
 *              num/den at the bumpless switch)
 * in (2):  r, y
 * out (3): u, status, set_cfg error
 */
#include "tau_modules.h"

#if defined(TAU_HAVE_tau_pid_tdf)
#include "bx_case.h"
#include "tau/tau_pid_tdf.h"

typedef struct {
    tau_pid_tdf_t c;
    tau_pid_tdf_cfg_t cfg, cfg2;
    int32_t switch_at, k;
} pid_case_t;

typedef char bx_pid_fits[(sizeof(pid_case_t) <= BX_STATE_BYTES) ? 1 : -1];

static tau_err_t pid_init(void *state, const int32_t *p, uint32_t *state_bytes)
{
    pid_case_t *s = state;
    s->cfg = (tau_pid_tdf_cfg_t){.kp = bx_gain(&p[0]), .kd = bx_gain(&p[2]),
                                 .ki = bx_gain(&p[4]), .k0 = bx_gain(&p[6]),
                                 .delay = (uint32_t)p[8], .u_min = p[9], .u_max = p[10],
                                 .d_beta = p[11], .kb = p[12], .aw = (uint8_t)p[13]};
    s->cfg2 = s->cfg;
    s->cfg2.kp = bx_gain_scaled(s->cfg.kp, p[16], p[17]);
    s->cfg2.kd = bx_gain_scaled(s->cfg.kd, p[16], p[17]);
    s->cfg2.ki = bx_gain_scaled(s->cfg.ki, p[16], p[17]);
    s->cfg2.k0 = bx_gain_scaled(s->cfg.k0, p[16], p[17]);
    s->switch_at = p[15];
    s->k = 0;
    *state_bytes = (uint32_t)sizeof(tau_pid_tdf_t);
    uint32_t cap = (uint32_t)p[14];
    return tau_pid_tdf_init(&s->c, &s->cfg, bx_arena_take(cap), cap);
}

static void pid_step(void *state, const int32_t *in, int32_t *out)
{
    pid_case_t *s = state;
    out[2] = 0;
    if (s->k++ == s->switch_at) {
        out[2] = tau_pid_tdf_set_cfg(&s->c, &s->cfg2);
    }
    out[0] = tau_pid_tdf_step(&s->c, in[0], in[1]);
    out[1] = (int32_t)s->c.status;
}

const bx_case_t bx_case_pid_tdf = {"pid_tdf", 18, 2, 3, pid_init, pid_step};
#endif
