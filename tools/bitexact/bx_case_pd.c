/* bx_case_pd.c — tau_pd in the bit-exactness harness.
 *
 * params (12): kp.m, kp.s, kd.m, kd.s, q, delay, sat, capacity,
 *              switch_at (step index before which tau_pd_set_cfg runs; -1 = never),
 *              num, den (the switched config has both gain mantissas times num/den), q2 (its Q)
 * in (2):  x, v
 * out (3): u, status, set_cfg error (0 except at the switch step)
 */
#include "tau_modules.h"

#if defined(TAU_HAVE_tau_pd)
#include "bx_case.h"
#include "tau/tau_pd.h"

typedef struct {
    tau_pd_t c;
    tau_pd_cfg_t cfg, cfg2;
    int32_t switch_at, k;
} pd_case_t;

typedef char bx_pd_fits[(sizeof(pd_case_t) <= BX_STATE_BYTES) ? 1 : -1];

static tau_err_t pd_init(void *state, const int32_t *p, uint32_t *state_bytes)
{
    pd_case_t *s = state;
    s->cfg = (tau_pd_cfg_t){.kp = bx_gain(&p[0]), .kd = bx_gain(&p[2]), .q = p[4],
                            .delay = (uint32_t)p[5], .sat = (uint8_t)p[6]};
    s->cfg2 = s->cfg;
    s->cfg2.kp = bx_gain_scaled(s->cfg.kp, p[9], p[10]);
    s->cfg2.kd = bx_gain_scaled(s->cfg.kd, p[9], p[10]);
    s->cfg2.q = p[11];
    s->switch_at = p[8];
    s->k = 0;
    *state_bytes = (uint32_t)sizeof(tau_pd_t);
    uint32_t cap = (uint32_t)p[7];
    return tau_pd_init(&s->c, &s->cfg, bx_arena_take(cap), cap);
}

static void pd_step(void *state, const int32_t *in, int32_t *out)
{
    pd_case_t *s = state;
    out[2] = 0;
    if (s->k++ == s->switch_at) {
        out[2] = tau_pd_set_cfg(&s->c, &s->cfg2);
    }
    out[0] = tau_pd_step(&s->c, in[0], in[1]);
    out[1] = (int32_t)s->c.status;
}

const bx_case_t bx_case_pd = {"pd", 12, 2, 3, pd_init, pd_step};
#endif
