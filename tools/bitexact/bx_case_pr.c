/* bx_case_pr.c — tau_pr (general LTI form of Eq. 4 and Eq. 42) in the bit-exactness harness.
 *
 * params (43): n_states, n_delayed,
 *              k[8] as (m, s) pairs (16 words),
 *              d[4] as (r.m, r.s, src, delay) quadruples (16 words),
 *              u_min, u_max, caps[4] (capacity of each line, in line order),
 *              switch_at (-1 = never), num, den (every mantissa times num/den at the switch)
 * in (8):  x[0..7] (the first n_states are used)
 * out (3): u, status, set_cfg error
 */
#include "tau_modules.h"

#if defined(TAU_HAVE_tau_pr)
#include "bx_case.h"
#include "tau/tau_pr.h"

typedef struct {
    tau_pr_t c;
    tau_pr_cfg_t cfg, cfg2;
    int32_t switch_at, k;
} pr_case_t;

typedef char bx_pr_fits[(sizeof(pr_case_t) <= BX_STATE_BYTES) ? 1 : -1];

static tau_err_t pr_init(void *state, const int32_t *p, uint32_t *state_bytes)
{
    pr_case_t *s = state;
    tau_pr_cfg_t *c = &s->cfg;
    c->n_states = (uint8_t)p[0];
    c->n_delayed = (uint8_t)p[1];
    for (uint32_t i = 0; i < TAU_PR_MAX_STATES; i++) {
        c->k[i] = bx_gain(&p[2 + 2 * i]);
    }
    for (uint32_t j = 0; j < TAU_PR_MAX_DELAYED; j++) {
        const int32_t *q = &p[18 + 4 * j];
        c->d[j] = (tau_pr_delayed_t){.r = bx_gain(q), .src = (uint8_t)q[2],
                                     .delay = (uint32_t)q[3]};
    }
    c->u_min = p[34];
    c->u_max = p[35];
    s->cfg2 = *c;
    for (uint32_t i = 0; i < TAU_PR_MAX_STATES; i++) {
        s->cfg2.k[i] = bx_gain_scaled(c->k[i], p[41], p[42]);
    }
    for (uint32_t j = 0; j < TAU_PR_MAX_DELAYED; j++) {
        s->cfg2.d[j].r = bx_gain_scaled(c->d[j].r, p[41], p[42]);
    }
    s->switch_at = p[40];
    s->k = 0;
    *state_bytes = (uint32_t)sizeof(tau_pr_t);

    int32_t *bufs[TAU_PR_MAX_DELAYED] = {0};
    uint32_t caps[TAU_PR_MAX_DELAYED] = {0};
    uint32_t lines = tau_pr_lines(c);
    for (uint32_t l = 0; l < lines && l < TAU_PR_MAX_DELAYED; l++) {
        caps[l] = (uint32_t)p[36 + l];
        bufs[l] = bx_arena_take(caps[l]);
    }
    return tau_pr_init(&s->c, c, bufs, caps);
}

static void pr_step(void *state, const int32_t *in, int32_t *out)
{
    pr_case_t *s = state;
    out[2] = 0;
    if (s->k++ == s->switch_at) {
        out[2] = tau_pr_set_cfg(&s->c, &s->cfg2);
    }
    out[0] = tau_pr_step(&s->c, in);
    out[1] = (int32_t)s->c.status;
}

const bx_case_t bx_case_pr = {"pr", 43, 8, 3, pr_init, pr_step};
#endif
