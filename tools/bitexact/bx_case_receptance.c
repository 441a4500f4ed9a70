/* bx_case_receptance.c — tau_receptance in the bit-exactness harness.
 *
 * params (42): n, f[8] as (m, s) pairs, g[8] as (m, s) pairs, delay_f, delay_g, u_min, u_max,
 *              cap_f, cap_g, switch_at (-1 = never), num, den
 * in (17): q[0..7], qd[0..7], u_ff
 * out (3): u, status, set_cfg error
 */
#include "tau_modules.h"

#if defined(TAU_HAVE_tau_receptance)
#include "bx_case.h"
#include "tau/tau_receptance.h"

typedef struct {
    tau_receptance_t c;
    tau_receptance_cfg_t cfg, cfg2;
    int32_t switch_at, k;
} rec_case_t;

typedef char bx_rec_fits[(sizeof(rec_case_t) <= BX_STATE_BYTES) ? 1 : -1];

static tau_err_t rec_init(void *state, const int32_t *p, uint32_t *state_bytes)
{
    rec_case_t *s = state;
    tau_receptance_cfg_t *c = &s->cfg;
    c->n = (uint8_t)p[0];
    for (uint32_t i = 0; i < TAU_RECEPTANCE_MAX_COORDS; i++) {
        c->f[i] = bx_gain(&p[1 + 2 * i]);
        c->g[i] = bx_gain(&p[17 + 2 * i]);
    }
    c->delay_f = (uint32_t)p[33];
    c->delay_g = (uint32_t)p[34];
    c->u_min = p[35];
    c->u_max = p[36];
    s->cfg2 = *c;
    for (uint32_t i = 0; i < TAU_RECEPTANCE_MAX_COORDS; i++) {
        s->cfg2.f[i] = bx_gain_scaled(c->f[i], p[40], p[41]);
        s->cfg2.g[i] = bx_gain_scaled(c->g[i], p[40], p[41]);
    }
    s->switch_at = p[39];
    s->k = 0;
    *state_bytes = (uint32_t)sizeof(tau_receptance_t);
    uint32_t cap_f = (uint32_t)p[37], cap_g = (uint32_t)p[38];
    int32_t *bf = bx_arena_take(cap_f);
    int32_t *bg = bx_arena_take(cap_g);
    return tau_receptance_init(&s->c, c, bf, cap_f, bg, cap_g);
}

static void rec_step(void *state, const int32_t *in, int32_t *out)
{
    rec_case_t *s = state;
    out[2] = 0;
    if (s->k++ == s->switch_at) {
        out[2] = tau_receptance_set_cfg(&s->c, &s->cfg2);
    }
    out[0] = tau_receptance_step(&s->c, &in[0], &in[8], in[16]);
    out[1] = (int32_t)s->c.status;
}

const bx_case_t bx_case_receptance = {"receptance", 42, 17, 3, rec_init, rec_step};
#endif
