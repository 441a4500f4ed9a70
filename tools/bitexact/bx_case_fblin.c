/* bx_case_fblin.c — tau_fblin (coordinates, linearising output, full-state law) and the
 * tau_fblin + tau_pr chain in the bit-exactness harness.
 *
 * "fblin"
 *   params (33): the 12 tau_fblin_cfg_t gains in declaration order (ang, z3_x3, z3_s, z4_x4,
 *                z4_cw, v_u, v_x2, v_x3, v_sw2, v_s, v_sc, v_x3c) as (m, s) pairs, v_max,
 *                beta[4] of tau_fblin_fs_cfg_t as (m, s) pairs
 *   in (10):  x[4], u, ff, zref[4]
 *   out (8):  z[4], V = tau_fblin_output(u, ff), fblin status, u_fs = tau_fblin_fs_law(z - zref),
 *             fs status
 * "fblin_pr" (Eq. 42 on the linearised error, then Eq. 40)
 *   params (37): the 25 fblin words as above, kp, kr, alpha1, alpha2 as (m, s) pairs, delay,
 *                u_min, u_max, capacity
 *   in (9):   x[4], zref[4], ff
 *   out (4):  V, fblin status, pr status, u (the PR output)
 *   One step is fblin_pr_chain(): z = coords(x), e = z - zref (saturating), u = pr(e),
 *   V = output(u, ff). The chain glue sits in the counted range, so `make bench` counts the whole
 *   law as the control loop runs it.
 */
#include "tau_modules.h"

#if defined(TAU_HAVE_tau_fblin)
#include "bx_case.h"
#include "tau/tau_fblin.h"

static void fblin_cfg_from(tau_fblin_cfg_t *c, const int32_t *p)
{
    tau_gain_t *g[12] = {&c->ang,  &c->z3_x3, &c->z3_s, &c->z4_x4, &c->z4_cw, &c->v_u,
                         &c->v_x2, &c->v_x3,  &c->v_sw2, &c->v_s,  &c->v_sc,  &c->v_x3c};
    for (uint32_t i = 0; i < 12; i++) {
        *g[i] = bx_gain(&p[2 * i]);
    }
    c->v_max = p[24];
}

typedef struct {
    tau_fblin_t f;
    tau_fblin_cfg_t cfg;
    tau_fblin_fs_cfg_t fs;
    tau_err_t fs_err;
} fblin_case_t;

typedef char bx_fblin_fits[(sizeof(fblin_case_t) <= BX_STATE_BYTES) ? 1 : -1];

static tau_err_t fblin_init(void *state, const int32_t *p, uint32_t *state_bytes)
{
    fblin_case_t *s = state;
    fblin_cfg_from(&s->cfg, p);
    for (uint32_t i = 0; i < 4; i++) {
        s->fs.beta[i] = bx_gain(&p[25 + 2 * i]);
    }
    *state_bytes = (uint32_t)sizeof(tau_fblin_t);
    tau_err_t err = tau_fblin_fs_check(&s->fs);
    if (err != TAU_OK) {
        return err;
    }
    return tau_fblin_init(&s->f, &s->cfg);
}

static void fblin_step(void *state, const int32_t *in, int32_t *out)
{
    fblin_case_t *s = state;
    tau_q31_t e[4];
    tau_fblin_coords(&s->f, &in[0]);
    out[4] = tau_fblin_output(&s->f, in[4], in[5]);
    out[5] = (int32_t)s->f.status;
    for (uint32_t i = 0; i < 4; i++) {
        out[i] = s->f.z[i];
        e[i] = tau_q31_sub(s->f.z[i], in[6 + i]);
    }
    uint32_t st = 0;
    out[6] = tau_fblin_fs_law(&s->fs, e, &st);
    out[7] = (int32_t)st;
}

const bx_case_t bx_case_fblin = {"fblin", 33, 10, 8, fblin_init, fblin_step};

#if defined(TAU_HAVE_tau_pr)
#include "tau/tau_pr.h"

#if defined(__ARM_FEATURE_DSP)
#include <arm_acle.h>
#endif

/* z - z*, saturated: one QSUB on the M4 (as the control loop's glue would use), the portable
 * tau_fixed form elsewhere; the results are identical. */
static inline tau_q31_t glue_sub(tau_q31_t a, tau_q31_t b)
{
#if defined(__ARM_FEATURE_DSP)
    return __qsub(a, b);
#else
    return tau_q31_sub(a, b);
#endif
}

/* a = arr[i], b = arr[i + 1] (a constant i): one LDRD addressed from arr on Thumb-2 (GCC
 * seldom pairs the two loads itself), two plain loads elsewhere; the same values. */
#if defined(__GNUC__) && defined(__thumb2__)
#define PAIR_LOAD(a, b, arr, i)                                                                 \
    __asm__("ldrd %0, %1, [%2, %3]"                                                            \
            : "=r"(a), "=r"(b)                                                                 \
            : "r"(arr), "i"((i) * 4), "m"(*(const int32_t(*)[(i) + 2])(const void *)(arr)))
#else
#define PAIR_LOAD(a, b, arr, i)                                                                 \
    do {                                                                                       \
        (a) = (arr)[i];                                                                        \
        (b) = (arr)[(i) + 1];                                                                  \
    } while (0)
#endif

typedef struct {
    tau_fblin_t f;
    tau_fblin_cfg_t cfg;
    tau_pr_t pr;
    tau_pr_cfg_t pr_cfg;
    tau_q31_t u;
} fblin_pr_case_t;

typedef char bx_fblin_pr_fits[(sizeof(fblin_pr_case_t) <= BX_STATE_BYTES) ? 1 : -1];

static tau_err_t fblin_pr_init(void *state, const int32_t *p, uint32_t *state_bytes)
{
    fblin_pr_case_t *s = state;
    fblin_cfg_from(&s->cfg, p);
    *state_bytes = (uint32_t)(sizeof(tau_fblin_t) + sizeof(tau_pr_t));
    tau_err_t err = tau_pr_cfg_eq42(&s->pr_cfg, bx_gain(&p[25]), bx_gain(&p[27]),
                                    bx_gain(&p[29]), bx_gain(&p[31]), (uint32_t)p[33], p[34],
                                    p[35]);
    if (err != TAU_OK) {
        return err;
    }
    err = tau_fblin_init(&s->f, &s->cfg);
    if (err != TAU_OK) {
        return err;
    }
    uint32_t cap = (uint32_t)p[36];
    int32_t *bufs[1] = {bx_arena_take(cap)};
    uint32_t caps[1] = {cap};
    return tau_pr_init(&s->pr, &s->pr_cfg, bufs, caps);
}

BX_COUNTED("fblin_pr")
static tau_q31_t fblin_pr_chain(fblin_pr_case_t *s, const tau_q31_t *x, const tau_q31_t *zref,
                                tau_q31_t ff)
{
    tau_q31_t e[4], za, zb, ra, rb;
    tau_fblin_coords(&s->f, x);
    /* e = z - z*, z read from the state in pairs (LDRD), as tau_loop reads it */
    PAIR_LOAD(za, zb, s->f.z, 0);
    PAIR_LOAD(ra, rb, zref, 0);
    e[0] = glue_sub(za, ra);
    e[1] = glue_sub(zb, rb);
    PAIR_LOAD(za, zb, s->f.z, 2);
    PAIR_LOAD(ra, rb, zref, 2);
    e[2] = glue_sub(za, ra);
    e[3] = glue_sub(zb, rb);
    s->u = tau_pr_step(&s->pr, e);
    return tau_fblin_output(&s->f, s->u, ff);
}

static void fblin_pr_step(void *state, const int32_t *in, int32_t *out)
{
    fblin_pr_case_t *s = state;
    out[0] = fblin_pr_chain(s, &in[0], &in[4], in[8]);
    out[1] = (int32_t)s->f.status;
    out[2] = (int32_t)s->pr.status;
    out[3] = s->u;
}

const bx_case_t bx_case_fblin_pr = {"fblin_pr", 37, 9, 4, fblin_pr_init, fblin_pr_step};
#endif
#endif
