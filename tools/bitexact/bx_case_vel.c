/* bx_case_vel.c — tau_vel in the bit-exactness harness.
 *
 * params (6): scale (m, s), beta, switch_at (-1 = never), num, den (scale mantissa times
 *             num/den at the switch), beta2 (beta after the switch)
 * in (1):  count
 * out (3): v, status, set_cfg error
 */
#include "tau_modules.h"

#if defined(TAU_HAVE_tau_vel)
#include "bx_case.h"
#include "tau/tau_vel.h"

typedef struct {
    tau_vel_t c;
    tau_vel_cfg_t cfg, cfg2;
    int32_t switch_at, k;
} vel_case_t;

typedef char bx_vel_fits[(sizeof(vel_case_t) <= BX_STATE_BYTES) ? 1 : -1];

static tau_err_t vel_init(void *state, const int32_t *p, uint32_t *state_bytes)
{
    vel_case_t *s = state;
    s->cfg = (tau_vel_cfg_t){.scale = bx_gain(&p[0]), .beta = p[2]};
    s->cfg2 = (tau_vel_cfg_t){.scale = bx_gain_scaled(s->cfg.scale, p[4], p[5]), .beta = p[2]};
    s->switch_at = p[3];
    s->k = 0;
    *state_bytes = (uint32_t)sizeof(tau_vel_t);
    return tau_vel_init(&s->c, &s->cfg);
}

static void vel_step(void *state, const int32_t *in, int32_t *out)
{
    vel_case_t *s = state;
    out[2] = 0;
    if (s->k++ == s->switch_at) {
        out[2] = tau_vel_set_cfg(&s->c, &s->cfg2);
    }
    out[0] = tau_vel_step(&s->c, in[0]);
    out[1] = (int32_t)s->c.status;
}

const bx_case_t bx_case_vel = {"vel", 6, 1, 3, vel_init, vel_step};
#endif
