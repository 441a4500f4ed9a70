/* tau_loop.c — the control loop (see tau_loop.h for the tick, the fault model and the ISR/thread
 * contract). */
#include "tau/tau_loop.h"

#include <stddef.h>

#include "tau/tau_hal.h"
#include "tau_ctl.h"
#include "tau_pd_fast.h"
#include "tau_vel_fast.h"

/* Compiler barrier: the ISR/thread hand-over relies on volatile flags being written after (and
 * read before) the plain data they guard. Single core: the hardware keeps program order for
 * an interrupt on the same core, so only the compiler has to be stopped from reordering. */
#if defined(__GNUC__)
#define BARRIER() __asm__ __volatile__("" ::: "memory")
#else
#define BARRIER() ((void)0)
#endif

/* The value of p without what the compiler knows of it: the common path's snapshot pointer is
 * then one base register for every field, not L plus a scaled slot index per access. */
#if defined(__GNUC__)
#define OPAQUE(p) __asm__("" : "+r"(p))
#else
#define OPAQUE(p) ((void)0)
#endif

#define SENSE_FAULTS 0xffu /* a sensing result's fault bits; status bits above (VEL_PRIMING) */
#define CTRL_STATUS_MASK 0xffu /* controller bits copied into the loop status */
#define SWAP_NEW_ENTRIES (1u << 31) /* requests(): the swap changed the kind's snapshot entries */

/* Branch hint for the rare paths of the tick (faults, requests, sensor errors). */
#if defined(__GNUC__)
#define TAU_UNLIKELY(x) __builtin_expect(!!(x), 0)
#define TAU_LIKELY(x) __builtin_expect(!!(x), 1)
#else
#define TAU_UNLIKELY(x) (x)
#define TAU_LIKELY(x) (x)
#endif

/* ------------------------------------------------------------------ helpers */

static void zero_bytes(void *p, size_t n)
{
    unsigned char *b = p;
    for (size_t i = 0; i < n; i++) {
        b[i] = 0;
    }
}

static tau_gain_t unit_gain(void)
{
    tau_gain_t g = {(int32_t)1 << 30, 30};
    return g;
}

static bool storage_ok(const tau_loop_storage_t *st, unsigned line, uint32_t delay)
{
    return st->buf[line] != NULL && delay < st->capacity[line];
}

/* Line index of each delayed term of a PR config (l-th distinct src, in order of first
 * appearance), as tau_pr numbers its lines. Returns the number of lines. */
static uint32_t pr_line_map(const tau_pr_cfg_t *c, uint8_t line_of[TAU_PR_MAX_DELAYED])
{
    uint8_t srcs[TAU_PR_MAX_DELAYED];
    uint32_t n = 0;
    for (uint32_t j = 0; j < c->n_delayed && j < TAU_PR_MAX_DELAYED; j++) {
        uint32_t l = 0;
        while (l < n && srcs[l] != c->d[j].src) {
            l++;
        }
        if (l == n) {
            srcs[n++] = c->d[j].src;
        }
        line_of[j] = (uint8_t)l;
    }
    return n;
}

/* Validate a controller config as its init would, without touching the live delay buffers: the
 * delays are checked against the loop's storage here, then init runs on a scratch state with
 * the delays zeroed over one-sample scratch lines. */
static tau_err_t check_pd(const tau_loop_storage_t *st, const tau_pd_cfg_t *cfg)
{
    if (!storage_ok(st, 0, cfg->delay)) {
        return TAU_ERR_RANGE;
    }
    tau_pd_cfg_t c = *cfg;
    c.delay = 0;
    int32_t scratch[1];
    tau_pd_t tmp;
    return tau_pd_init(&tmp, &c, scratch, 1);
}

static tau_err_t check_pid(const tau_loop_storage_t *st, const tau_pid_tdf_cfg_t *cfg)
{
    if (!storage_ok(st, 0, cfg->delay)) {
        return TAU_ERR_RANGE;
    }
    tau_pid_tdf_cfg_t c = *cfg;
    c.delay = 0;
    int32_t scratch[1];
    tau_pid_tdf_t tmp;
    return tau_pid_tdf_init(&tmp, &c, scratch, 1);
}

static tau_err_t check_pr(const tau_loop_storage_t *st, const tau_pr_cfg_t *cfg)
{
    if (cfg->n_states == 0 || cfg->n_states > TAU_LOOP_N_STATES ||
        cfg->n_delayed > TAU_PR_MAX_DELAYED) {
        return TAU_ERR_CONFIG;
    }
    uint8_t line_of[TAU_PR_MAX_DELAYED];
    uint32_t n_lines = pr_line_map(cfg, line_of);
    if (n_lines > TAU_LOOP_N_DELAY) {
        return TAU_ERR_CONFIG;
    }
    tau_pr_cfg_t c = *cfg;
    for (uint32_t j = 0; j < cfg->n_delayed; j++) {
        if (!storage_ok(st, line_of[j], cfg->d[j].delay)) {
            return TAU_ERR_RANGE;
        }
        c.d[j].delay = 0;
    }
    int32_t scratch[TAU_PR_MAX_DELAYED][1];
    int32_t *const bufs[TAU_PR_MAX_DELAYED] = {scratch[0], scratch[1], scratch[2], scratch[3]};
    const uint32_t caps[TAU_PR_MAX_DELAYED] = {1, 1, 1, 1};
    tau_pr_t tmp;
    return tau_pr_init(&tmp, &c, bufs, caps);
}

static tau_err_t check_rec(const tau_loop_storage_t *st, const tau_receptance_cfg_t *cfg)
{
    if (cfg->n == 0 || cfg->n > TAU_LOOP_N_ENC) {
        return TAU_ERR_CONFIG;
    }
    if (!storage_ok(st, 0, cfg->delay_f) || !storage_ok(st, 1, cfg->delay_g)) {
        return TAU_ERR_RANGE;
    }
    tau_receptance_cfg_t c = *cfg;
    c.delay_f = 0;
    c.delay_g = 0;
    int32_t sf[1], sg[1];
    tau_receptance_t tmp;
    return tau_receptance_init(&tmp, &c, sf, 1, sg, 1);
}

static bool limit_ok(tau_q31_t lim)
{
    return lim >= 0;
}

static void vel_cfg_of(const tau_loop_cfg_t *cfg, tau_vel_cfg_t v[TAU_LOOP_N_ENC])
{
    for (unsigned i = 0; i < TAU_LOOP_N_ENC; i++) {
        v[i].scale = cfg->vel_scale[i];
        v[i].beta = cfg->vel_alpha;
    }
}

/* ------------------------------------------------------------------ config */

void tau_loop_cfg_default(tau_loop_cfg_t *cfg, uint32_t period_us)
{
    zero_bytes(cfg, sizeof *cfg);
    for (unsigned i = 0; i < TAU_LOOP_N_ENC; i++) {
        cfg->enc_offset[i] = 0;
        cfg->enc_scale[i] = unit_gain();
        cfg->vel_scale[i] = unit_gain();
        cfg->pos_limit[i] = TAU_Q31_MAX;
        cfg->vel_limit[i] = TAU_Q31_MAX;
    }
    cfg->vel_alpha = TAU_Q31_MAX;
    cfg->n_analog = 0;
    for (unsigned i = 0; i < TAU_LOOP_N_ANALOG; i++) {
        cfg->analog_limit[i] = TAU_Q31_MAX;
    }
    for (unsigned i = 0; i < TAU_LOOP_REF_N; i++) {
        cfg->ref_limit[i] = TAU_Q31_MAX;
    }
    cfg->u_ff_limit = TAU_Q31_MAX;
    cfg->u_min = -TAU_Q31_MAX;
    cfg->u_max = TAU_Q31_MAX;
    cfg->watchdog_ticks = tau_loop_watchdog_ticks(TAU_LOOP_WATCHDOG_DEFAULT_MS, period_us);
    cfg->kind = TAU_LOOP_CTRL_NONE;
    cfg->channel = 0;
}

uint32_t tau_loop_watchdog_ticks(uint32_t timeout_ms, uint32_t period_us)
{
    if (timeout_ms == 0 || period_us == 0) {
        return 0;
    }
    uint64_t us = (uint64_t)timeout_ms * 1000u;
    uint64_t t = (us + period_us - 1u) / period_us;
    if (t > UINT32_MAX) {
        t = UINT32_MAX;
    }
    return (uint32_t)t;
}

static tau_err_t check_cfg(const tau_loop_storage_t *st, const tau_loop_cfg_t *cfg)
{
    if ((uint32_t)cfg->kind >= (uint32_t)TAU_LOOP_CTRL_COUNT) {
        return TAU_ERR_CONFIG;
    }
    if (cfg->channel >= TAU_LOOP_N_ENC || cfg->n_analog > TAU_LOOP_N_ANALOG ||
        cfg->u_min > cfg->u_max || !limit_ok(cfg->u_ff_limit)) {
        return TAU_ERR_RANGE;
    }
    tau_vel_cfg_t vc[TAU_LOOP_N_ENC];
    vel_cfg_of(cfg, vc);
    for (unsigned i = 0; i < TAU_LOOP_N_ENC; i++) {
        if (tau_gain_check(cfg->enc_scale[i]) != TAU_OK || tau_vel_cfg_check(&vc[i]) != TAU_OK ||
            !limit_ok(cfg->pos_limit[i]) || !limit_ok(cfg->vel_limit[i])) {
            return TAU_ERR_RANGE;
        }
    }
    for (unsigned i = 0; i < cfg->n_analog; i++) {
        if (!limit_ok(cfg->analog_limit[i])) {
            return TAU_ERR_RANGE;
        }
    }
    for (unsigned i = 0; i < TAU_LOOP_REF_N; i++) {
        if (!limit_ok(cfg->ref_limit[i])) {
            return TAU_ERR_RANGE;
        }
    }
    const tau_loop_ctrl_cfg_t *c = &cfg->ctrl;
    tau_err_t e;
    switch (cfg->kind) {
    case TAU_LOOP_CTRL_PD:
        return check_pd(st, &c->pd);
    case TAU_LOOP_CTRL_PR:
        return check_pr(st, &c->pr);
    case TAU_LOOP_CTRL_PID_TDF:
        return check_pid(st, &c->pid);
    case TAU_LOOP_CTRL_FBLIN_PR:
        e = tau_fblin_cfg_check(&c->fblin);
        return (e != TAU_OK) ? e : check_pr(st, &c->pr);
    case TAU_LOOP_CTRL_FBLIN_FS:
        e = tau_fblin_cfg_check(&c->fblin);
        return (e != TAU_OK) ? e : tau_fblin_fs_check(&c->fs);
    case TAU_LOOP_CTRL_RECEPTANCE:
        return check_rec(st, &c->rec);
    case TAU_LOOP_CTRL_NONE:
    default:
        return TAU_OK;
    }
}

tau_err_t tau_loop_cfg_check(const tau_loop_t *loop, const tau_loop_cfg_t *cfg)
{
    if (loop == NULL || cfg == NULL) {
        return TAU_ERR_NULL;
    }
    return check_cfg(&loop->storage, cfg);
}

/* Bind the controller state(s) to cfg nc. With the same kind as oc, gains are swapped by the
 * controller's set_cfg (history kept); otherwise, or if set_cfg refuses (structure changed), the
 * controller is re-initialised over the storage (history 0). [isr or init] */
static tau_err_t ctrl_bind(tau_loop_t *L, const tau_loop_cfg_t *nc, const tau_loop_cfg_t *oc)
{
    const tau_loop_storage_t *st = &L->storage;
    const tau_loop_ctrl_cfg_t *c = &nc->ctrl;
    bool same = (oc != NULL) && (oc->kind == nc->kind);
    tau_err_t e = TAU_OK;
    switch (nc->kind) {
    case TAU_LOOP_CTRL_PD:
        if (!same || tau_pd_set_cfg(&L->ctrl.pd, &c->pd) != TAU_OK) {
            e = tau_pd_init(&L->ctrl.pd, &c->pd, st->buf[0], st->capacity[0]);
        }
        break;
    case TAU_LOOP_CTRL_PR:
    case TAU_LOOP_CTRL_FBLIN_PR:
        if (!same || tau_pr_set_cfg(&L->ctrl.pr, &c->pr) != TAU_OK) {
            e = tau_pr_init(&L->ctrl.pr, &c->pr, st->buf, st->capacity);
        }
        if (e == TAU_OK && nc->kind == TAU_LOOP_CTRL_FBLIN_PR) {
            e = tau_fblin_init(&L->ctrl.fblin, &c->fblin);
        }
        break;
    case TAU_LOOP_CTRL_PID_TDF:
        if (!same || tau_pid_tdf_set_cfg(&L->ctrl.pid, &c->pid) != TAU_OK) {
            e = tau_pid_tdf_init(&L->ctrl.pid, &c->pid, st->buf[0], st->capacity[0]);
        }
        break;
    case TAU_LOOP_CTRL_RECEPTANCE:
        if (!same || tau_receptance_set_cfg(&L->ctrl.rec, &c->rec) != TAU_OK) {
            e = tau_receptance_init(&L->ctrl.rec, &c->rec, st->buf[0], st->capacity[0],
                                    st->buf[1], st->capacity[1]);
        }
        break;
    case TAU_LOOP_CTRL_FBLIN_FS:
        e = tau_fblin_init(&L->ctrl.fblin, &c->fblin);
        break;
    case TAU_LOOP_CTRL_NONE:
    default:
        break;
    }
    return e;
}

static void ctrl_reset(tau_loop_t *L, tau_loop_ctrl_t kind)
{
    switch (kind) {
    case TAU_LOOP_CTRL_PD:
        tau_pd_reset(&L->ctrl.pd);
        break;
    case TAU_LOOP_CTRL_PR:
        tau_pr_reset(&L->ctrl.pr);
        break;
    case TAU_LOOP_CTRL_FBLIN_PR:
        tau_pr_reset(&L->ctrl.pr);
        tau_fblin_reset(&L->ctrl.fblin);
        break;
    case TAU_LOOP_CTRL_PID_TDF:
        tau_pid_tdf_reset(&L->ctrl.pid);
        break;
    case TAU_LOOP_CTRL_RECEPTANCE:
        tau_receptance_reset(&L->ctrl.rec);
        break;
    case TAU_LOOP_CTRL_FBLIN_FS:
        tau_fblin_reset(&L->ctrl.fblin);
        break;
    case TAU_LOOP_CTRL_NONE:
    default:
        break;
    }
}

/* Exact position of count cnt (unsaturated): round((cnt - offset) * m / 2^s), half up. */
static int64_t pos_exact(int32_t off, tau_gain_t g, int64_t cnt)
{
    return tau_i64_shr_round((cnt - off) * (int64_t)g.m, (unsigned)(uint8_t)g.s);
}

/* The position, made non-decreasing in the count (negated for a negative scale). */
static int64_t pos_rising(int32_t off, tau_gain_t g, int64_t cnt)
{
    int64_t p = pos_exact(off, g, cnt);
    return (g.m < 0) ? -p : p;
}

/* The counts whose exact position lies within +-lim, as [clo, clo + cwidth): an interval, since
 * the position is monotonic in the count; two bisections over the int32 counts with the exact
 * formula. The window is empty (cwidth 0) unless s is in [1, 32] (the fast narrowing); a window
 * of all 2^32 counts is cut to 2^32 - 1 (the one count left out takes the exact path). */
static void enc_window(tau_loop_enc_fast_t *e, int32_t off, tau_gain_t g, int32_t lim)
{
    e->cwidth = 0;
    e->clo = 0;
    unsigned sh = (unsigned)(uint8_t)g.s;
    if (sh < 1u || sh > 32u) {
        return;
    }
    int64_t lo = INT32_MIN, hi = (int64_t)INT32_MAX + 1; /* first count with p >= -lim */
    while (lo < hi) {
        int64_t mid = lo + (hi - lo) / 2;
        if (pos_rising(off, g, mid) >= -(int64_t)lim) {
            hi = mid;
        } else {
            lo = mid + 1;
        }
    }
    int64_t a = lo;
    lo = INT32_MIN;
    hi = (int64_t)INT32_MAX + 1; /* first count with p > lim */
    while (lo < hi) {
        int64_t mid = lo + (hi - lo) / 2;
        if (pos_rising(off, g, mid) > (int64_t)lim) {
            hi = mid;
        } else {
            lo = mid + 1;
        }
    }
    int64_t b = lo - 1; /* last count with p <= lim */
    if (b < a) {
        return;
    }
    uint64_t w = (uint64_t)(b - a) + 1u;
    e->clo = (int32_t)a;
    e->cwidth = (w > UINT32_MAX) ? UINT32_MAX : (uint32_t)w;
    uint64_t bias = ((uint64_t)1 << (sh - 1u)) - (uint64_t)((int64_t)off * g.m);
    e->bias_lo = (uint32_t)bias;
    e->bias_hi = (uint32_t)(bias >> 32);
    e->m = g.m;
    e->mul = (uint32_t)(((uint64_t)1 << 32) >> sh);
}

/* Bind the active config: its position rounding (2^(s-1) for enc_scale shift s >= 1, else 0),
 * the common path's windows (recomputed only when their inputs changed), the watchdog bound. */
static void enc_bind(tau_loop_t *L, const tau_loop_cfg_t *cfg)
{
    L->active = cfg;
    for (unsigned i = 0; i < TAU_LOOP_N_ENC; i++) {
        unsigned sh = (unsigned)(uint8_t)cfg->enc_scale[i].s; /* [0, 62], checked */
        L->enc_bias[i] = (sh == 0u) ? 0 : (int64_t)((uint64_t)1 << (sh - 1u));
        L->enc_mul[i] = (sh >= 1u && sh <= 32u) ? (uint32_t)(((uint64_t)1 << 32) >> sh) : 0u;
        L->enc_hshift[i] = (sh >= 1u && sh <= 32u) ? (uint8_t)(sh - 1u)
                           : (sh > 32u)             ? (uint8_t)(sh - 32u)
                                                    : 0xffu;
        tau_loop_enc_fast_t *e = &L->encf[i];
        tau_gain_t g = cfg->enc_scale[i];
        if (e->key_off != cfg->enc_offset[i] || e->key_g.m != g.m || e->key_g.s != g.s ||
            e->key_lim != cfg->pos_limit[i]) {
            enc_window(e, cfg->enc_offset[i], g, cfg->pos_limit[i]);
            e->key_off = cfg->enc_offset[i];
            e->key_g = g;
            e->key_lim = cfg->pos_limit[i];
        }
        /* the estimator's filtered fast step keeps |v0| <= vel_limit: its output is then within
         * the limit, given the last one was (vel_fast) */
        (void)tau_vel_set_limit(&L->vest[i], cfg->vel_limit[i]); /* >= 0: checked */
    }
    L->wdg_lim = cfg->watchdog_ticks - 1u; /* 0 (off) wraps to "never" */
    L->u_min = cfg->u_min;
    L->u_span = (uint32_t)cfg->u_max - (uint32_t)cfg->u_min;
    L->kind = (uint8_t)cfg->kind;
    L->channel = cfg->channel;
}

/* ------------------------------------------------------------------ init */

tau_err_t tau_loop_init(tau_loop_t *loop, const tau_loop_cfg_t *cfg,
                        const tau_loop_storage_t *storage)
{
    if (loop == NULL || cfg == NULL || storage == NULL) {
        return TAU_ERR_NULL;
    }
    for (unsigned i = 0; i < TAU_LOOP_N_DELAY; i++) {
        uint32_t cap = storage->capacity[i];
        if (cap == 0) {
            continue;
        }
        if (storage->buf[i] == NULL) {
            return TAU_ERR_NULL;
        }
        if ((cap & (cap - 1u)) != 0 || cap > TAU_DELAY_MAX_CAPACITY) {
            return TAU_ERR_CAPACITY;
        }
    }
    tau_err_t e = check_cfg(storage, cfg);
    if (e != TAU_OK) {
        return e;
    }
    zero_bytes(loop, sizeof *loop);
    loop->storage = *storage;
    loop->slot_active = 0;
    loop->slot_shadow = 1;
    loop->slot_edit = 2;
    loop->cfg[0] = *cfg;
    loop->cfg[1] = *cfg;
    loop->cfg[2] = *cfg;
    loop->sp_held = true;
    loop->telem_latest = 1; /* the first snapshot goes to telem[0] */
    loop->req_ack = loop->req_seen + 0x80000000u; /* the first tick takes the full path */
    loop->sp_cur = &loop->sp[0];
    for (unsigned i = 0; i < TAU_LOOP_N_ENC; i++) {
        loop->encf[i].key_lim = -1; /* no valid config has it: the windows are derived */
    }
    vel_cfg_of(&loop->cfg[0], loop->vcfg[0]);
    for (unsigned i = 0; i < TAU_LOOP_N_ENC; i++) {
        e = tau_vel_init(&loop->vest[i], &loop->vcfg[0][i]);
        if (e != TAU_OK) {
            return e;
        }
    }
    enc_bind(loop, &loop->cfg[0]);
    e = ctrl_bind(loop, &loop->cfg[0], NULL);
    if (e != TAU_OK) {
        return e;
    }
    tau_hal_actuator_write(0);
    tau_hal_actuator_enable(false);
    tau_hal_fault_set(false);
    return TAU_OK;
}

/* ------------------------------------------------------------------ tick */

#if defined(__GNUC__)
#define TAU_ALWAYS_INLINE inline __attribute__((always_inline))
#else
#define TAU_ALWAYS_INLINE inline
#endif

/* a - b and a + b saturated to Q31, TAU_STATUS_SAT_ACC in *st when clamped (the int64 forms'
 * results, from the overflow flag: SUBS/ADDS and one branch on the M4). */
static inline tau_q31_t sub_flag(tau_q31_t a, tau_q31_t b, uint32_t *st)
{
    int32_t r;
    if (tau_ctl_sub_ovf(a, b, &r)) {
        *st |= TAU_STATUS_SAT_ACC;
        return (a < 0) ? INT32_MIN : INT32_MAX;
    }
    return r;
}

static inline tau_q31_t add_flag(tau_q31_t a, tau_q31_t b, uint32_t *st)
{
    int32_t r;
    if (tau_ctl_add_ovf(a, b, &r)) {
        *st |= TAU_STATUS_SAT_ACC;
        return (a < 0) ? INT32_MIN : INT32_MAX;
    }
    return r;
}

/* State x_src[n - N_j] of PR delayed term j, read from the controller's line after its step. */
static tau_q31_t pr_delayed(const tau_pr_t *pr, const tau_pr_cfg_t *cfg, uint32_t j)
{
    uint8_t line_of[TAU_PR_MAX_DELAYED];
    (void)pr_line_map(cfg, line_of);
    return tau_delay_tap(&pr->line[line_of[j]], cfg->d[j].delay);
}

/* Run the controller of cfg: returns the output before the feed-forward/clamp stage; fills the
 * telemetry's z and delayed fields; ORs controller status into *cst. *ff_done is set when the
 * controller consumed u_ff itself. */
static TAU_ALWAYS_INLINE tau_q31_t run_ctrl(tau_loop_t *L, const tau_loop_cfg_t *cfg, const tau_loop_setpoint_t *sp,
                          tau_loop_telemetry_t *t, uint32_t *cst, bool *ff_done)
{
    const tau_q31_t *r = sp->r;
    const unsigned ch = cfg->channel;
    tau_q31_t x[TAU_LOOP_N_STATES];
    tau_q31_t u = 0;
    *ff_done = false;
    switch (cfg->kind) {
    case TAU_LOOP_CTRL_PD: {
        tau_q31_t e0 = sub_flag(t->pos[ch], r[0], cst);
        tau_q31_t e1 = sub_flag(t->vel[ch], r[1], cst);
        u = tau_pd_step(&L->ctrl.pd, e0, e1);
        *cst |= L->ctrl.pd.status;
        t->z[0] = e0;
        t->z[1] = e1;
        t->delayed[0] = u; /* tau_pd_step returns the delayed force: the line's oldest entry */
        break;
    }
    case TAU_LOOP_CTRL_PID_TDF: {
        u = tau_pid_tdf_step(&L->ctrl.pid, r[0], t->pos[ch]);
        *cst |= L->ctrl.pid.status;
        t->z[0] = sub_flag(t->pos[ch], r[0], cst);
        t->z[1] = sub_flag(t->vel[ch], r[1], cst);
        t->delayed[0] = tau_delay_read(&L->ctrl.pid.delay);
        break;
    }
    case TAU_LOOP_CTRL_PR:
    case TAU_LOOP_CTRL_RECEPTANCE: {
        x[0] = sub_flag(t->pos[0], r[0], cst);
        x[1] = sub_flag(t->vel[0], r[1], cst);
        x[2] = sub_flag(t->pos[1], r[2], cst);
        x[3] = sub_flag(t->vel[1], r[3], cst);
        for (unsigned i = 0; i < TAU_LOOP_N_STATES; i++) {
            t->z[i] = x[i];
        }
        if (cfg->kind == TAU_LOOP_CTRL_PR) {
            u = tau_pr_step(&L->ctrl.pr, x);
            *cst |= L->ctrl.pr.status;
            for (uint32_t j = 0; j < cfg->ctrl.pr.n_delayed; j++) {
                t->delayed[j] = pr_delayed(&L->ctrl.pr, &cfg->ctrl.pr, j);
            }
        } else {
            const tau_q31_t q[2] = {x[0], x[2]};
            const tau_q31_t qd[2] = {x[1], x[3]};
            u = tau_receptance_step(&L->ctrl.rec, q, qd, sp->u_ff);
            *cst |= L->ctrl.rec.status;
            t->delayed[0] = tau_delay_read(&L->ctrl.rec.line_f);
            t->delayed[1] = tau_delay_read(&L->ctrl.rec.line_g);
            *ff_done = true;
        }
        break;
    }
    case TAU_LOOP_CTRL_FBLIN_PR:
    case TAU_LOOP_CTRL_FBLIN_FS: {
        const tau_q31_t xs[4] = {t->pos[0], t->vel[0], t->pos[1], t->vel[1]};
        tau_fblin_t *fb = &L->ctrl.fblin;
        tau_fblin_coords(fb, xs);
        uint32_t est = 0;
        tau_q31_t za, zb; /* z into the snapshot and e = z - z*, in pairs */
        TAU_CTL_LDRD_IDX(za, zb, fb->z, 0);
        TAU_CTL_STRD(za, zb, t, z[0], z[1]);
        x[0] = sub_flag(za, r[0], &est);
        x[1] = sub_flag(zb, r[1], &est);
        TAU_CTL_LDRD_IDX(za, zb, fb->z, 2);
        TAU_CTL_STRD(za, zb, t, z[2], z[3]);
        x[2] = sub_flag(za, r[2], &est);
        x[3] = sub_flag(zb, r[3], &est);
        tau_q31_t v;
        if (cfg->kind == TAU_LOOP_CTRL_FBLIN_PR) {
            v = tau_pr_step(&L->ctrl.pr, x);
            est |= L->ctrl.pr.status;
            for (uint32_t j = 0; j < cfg->ctrl.pr.n_delayed; j++) {
                t->delayed[j] = pr_delayed(&L->ctrl.pr, &cfg->ctrl.pr, j);
            }
        } else {
            v = tau_fblin_fs_law(&cfg->ctrl.fs, x, &est);
        }
        u = tau_fblin_output(fb, v, r[4]);
        /* a clamp of the virtual input v is an intermediate saturation here; the fblin output
         * clamp (+-v_max) is the controller's output saturation */
        if (est & TAU_STATUS_SAT_OUT) {
            est = (est & ~TAU_STATUS_SAT_OUT) | TAU_STATUS_SAT_ACC;
        }
        *cst |= est | fb->status;
        break;
    }
    case TAU_LOOP_CTRL_NONE:
    default:
        break;
    }
    return u;
}

/* Position of count cnt: round((cnt - offset) * m / 2^s), half up, exact in 64 bits; sets
 * TAU_LOOP_FAULT_POS_RANGE in *nf beyond +-lim and saturates to Q31. While cnt - offset fits in
 * int32 (always, unless the offset is beyond the counter range) the product is one SMULL and
 * |product| <= 2^62 leaves room for the rounding bias; otherwise tau_i64_shr_round. */

static TAU_ALWAYS_INLINE tau_q31_t enc_position(const tau_loop_t *L, const tau_loop_cfg_t *cfg,
                                                unsigned i, int32_t cnt, uint32_t *nf)
{
    const tau_gain_t g = cfg->enc_scale[i];
    const int32_t lim = cfg->pos_limit[i];
    const unsigned hs = L->enc_hshift[i];
    int32_t d32;
    if (!tau_ctl_sub_ovf(cnt, cfg->enc_offset[i], &d32)) {
        int64_t acc = tau_ctl_smlal(L->enc_bias[i], d32, g.m);
        const uint32_t mul = L->enc_mul[i];
        if (mul != 0u) {
            /* s in [1, 32]: p = acc >> s in its low word, hi·2^(32-s) + floor(lo·2^(32-s) /
             * 2^32) (as tau_vel narrows); it fits int32 iff hi >> (s - 1) is its sign */
            uint32_t lo = (uint32_t)(uint64_t)acc;
            int32_t hi = (int32_t)(uint32_t)((uint64_t)acc >> 32);
            int32_t p = (int32_t)((uint32_t)hi * mul + (uint32_t)(((uint64_t)lo * mul) >> 32));
            if (TAU_UNLIKELY((hi >> hs) != (p >> 31))) {
                *nf |= TAU_LOOP_FAULT_POS_RANGE;
                return (hi < 0) ? INT32_MIN : INT32_MAX;
            }
            if (p > lim || p < -lim) {
                *nf |= TAU_LOOP_FAULT_POS_RANGE;
            }
            return p;
        }
        if (hs != 0xffu) {
            /* s >= 32: |acc| < 2^62 + 2^61, so p = acc >> s is its high word >> (s - 32) and
             * fits int32 */
            int32_t p = (int32_t)(uint32_t)((uint64_t)acc >> 32) >> hs;
            if (p > lim || p < -lim) {
                *nf |= TAU_LOOP_FAULT_POS_RANGE;
            }
            return p;
        }
        int64_t p = acc >> (unsigned)(uint8_t)g.s;
        if (p > lim || p < -(int64_t)lim) {
            *nf |= TAU_LOOP_FAULT_POS_RANGE;
            return tau_sat_q31(p);
        }
        return (tau_q31_t)p;
    }
    int64_t p = tau_i64_shr_round(((int64_t)cnt - cfg->enc_offset[i]) * (int64_t)g.m,
                                  (unsigned)(uint8_t)g.s);
    if (p > lim || p < -(int64_t)lim) {
        *nf |= TAU_LOOP_FAULT_POS_RANGE;
        return tau_sat_q31(p);
    }
    return (tau_q31_t)p;
}

/* Both encoders into the snapshot t, exactly (prev: the last published snapshot), for the read
 * results `failed` (bit i: encoder i's read failed, as tau_hal_sense returns them): count,
 * position (range-checked), velocity (range-checked) of each. A read error keeps the last good
 * measurement (the previous snapshot's) and raises SENSOR. Returns the fault bits raised
 * (SENSE_FAULTS) and TAU_LOOP_STATUS_VEL_PRIMING. This is the reference the common path's
 * inline arithmetic (pos_fast, vel_fast) reproduces. */
static __attribute__((noinline)) uint32_t sense_exact(tau_loop_t *L, tau_loop_telemetry_t *t,
                                                      uint32_t failed)
{
    uint32_t bits = 0;
    const tau_loop_cfg_t *cfg = L->active;
    const tau_loop_telemetry_t *prev = &L->telem[(unsigned)(t - L->telem) ^ 1u];
    for (unsigned i = 0; i < TAU_LOOP_N_ENC; i++) {
        if (((failed >> i) & 1u) != 0u) {
            bits |= TAU_LOOP_FAULT_SENSOR;
            t->count[i] = prev->count[i];
            t->pos[i] = prev->pos[i];
            t->vel[i] = prev->vel[i];
            continue;
        }
        int32_t cnt = t->count[i];
        t->pos[i] = enc_position(L, cfg, i, cnt, &bits);
        tau_q31_t v = tau_vel_step(&L->vest[i], cnt);
        uint32_t vs = L->vest[i].status;
        if ((vs & TAU_STATUS_SAT_ACC) != 0 || tau_q31_abs(v) > cfg->vel_limit[i]) {
            bits |= TAU_LOOP_FAULT_VEL_RANGE;
        }
        if ((vs & TAU_VEL_STATUS_PRIMING) != 0) {
            bits |= TAU_LOOP_STATUS_VEL_PRIMING;
        }
        t->vel[i] = v;
    }
    return bits;
}

/* The out-of-line paths below return a value in the low word and bits in the high word (fault
 * bits 0..7, TAU_LOOP_STATUS_VEL_PRIMING), so that the common path keeps its flags in registers. */
static inline uint64_t pack(int32_t v, uint32_t bits)
{
    return ((uint64_t)bits << 32) | (uint32_t)v;
}

/* The exact position (enc_position) for a count outside the active window. */
static __attribute__((noinline)) uint64_t position_slow(const tau_loop_t *L, unsigned i,
                                                       int32_t cnt)
{
    uint32_t nf = 0;
    tau_q31_t p = enc_position(L, L->active, i, cnt, &nf);
    return pack(p, nf);
}

/* The full velocity step (tau_vel_step) with its status and range checks. */
static __attribute__((noinline)) uint64_t vel_slow(tau_loop_t *L, unsigned i, int32_t cnt)
{
    tau_q31_t v = tau_vel_step(&L->vest[i], cnt);
    uint32_t vs = L->vest[i].status, bits = 0;
    if ((vs & TAU_STATUS_SAT_ACC) != 0 || tau_q31_abs(v) > L->active->vel_limit[i]) {
        bits |= TAU_LOOP_FAULT_VEL_RANGE;
    }
    if ((vs & TAU_VEL_STATUS_PRIMING) != 0) {
        bits |= TAU_LOOP_STATUS_VEL_PRIMING;
    }
    return pack(v, bits);
}

/* Position of count cnt through the active window: inside it, |position| <= pos_limit and the
 * low word of (bias + cnt·m) >> s is the exact position (UMULL + MLA); outside, enc_position. */
static TAU_ALWAYS_INLINE tau_q31_t pos_fast(const tau_loop_t *L, unsigned i, int32_t cnt,
                                            uint32_t *bits)
{
    const tau_loop_enc_fast_t *e = &L->encf[i];
    int32_t clo;
    uint32_t cw;
    TAU_CTL_LDRD(clo, cw, e, clo, cwidth);
    if (TAU_UNLIKELY((uint32_t)cnt - (uint32_t)clo >= cw)) {
        uint64_t r = position_slow(L, i, cnt);
        *bits |= (uint32_t)(r >> 32);
        return (int32_t)(uint32_t)r;
    }
    uint32_t lo, hi, mul;
    int32_t m;
    TAU_CTL_LDRD(lo, hi, e, bias_lo, bias_hi);
    TAU_CTL_LDRD(m, mul, e, m, mul);
    tau_ctl_smlal_w(&lo, &hi, cnt, m);
    return (int32_t)(hi * mul + (uint32_t)(((uint64_t)lo * mul) >> 32));
}

/* Velocity of channel i: tau_vel's filtered fast step inline (the common case), else the full
 * step with its exact range test. The fast step needs none: its window keeps |v0| <= vel_limit
 * (enc_bind), and the common path runs only after a tick whose velocities were within the limit
 * (a VEL_RANGE fault latches and leaves it), so the output, which lies between the previous one
 * and v0 (tau_vel_set_limit), is within the limit too. */
static TAU_ALWAYS_INLINE tau_q31_t vel_fast(tau_loop_t *L, unsigned i, int32_t cnt,
                                            uint32_t *bits)
{
    tau_vel_t *c = &L->vest[i];
    tau_q31_t v;
    if (TAU_UNLIKELY(!tau_vel_fast(c, cnt, &v))) {
        uint64_t r = vel_slow(L, i, cnt);
        *bits |= (uint32_t)(r >> 32);
        return (int32_t)(uint32_t)r;
    }
    return v;
}

/* The cfg.n_analog analog channels into a[]; returns the faults they raise. */
static __attribute__((noinline)) uint32_t analog(const tau_loop_cfg_t *cfg, tau_q31_t *a)
{
    uint32_t nf = 0;
    for (unsigned i = 0; i < cfg->n_analog; i++) {
        tau_q31_t v = 0;
        if (tau_hal_analog_read((uint8_t)i, &v) != TAU_OK) {
            nf |= TAU_LOOP_FAULT_SENSOR;
        } else if (v == INT32_MIN || tau_q31_abs(v) > cfg->analog_limit[i]) {
            nf |= TAU_LOOP_FAULT_ANALOG_RANGE;
        }
        a[i] = v;
    }
    return nf;
}

/* Step 1 of the tick: the thread's requests, at the period boundary, in the documented order.
 * Runs only when req_seq moved (or a committed config still waits for an open edit). */
static __attribute__((noinline)) uint32_t requests(tau_loop_t *L, uint32_t *nf, bool *wdg_fed,
                                                   uint32_t *faults_before)
{
    uint32_t st = 0;
    uint32_t seq = L->req_seq;
    BARRIER();
    bool retry = false;
    if (!L->editing && L->cfg_request != L->cfg_applied) {
        uint32_t req = L->cfg_request;
        uint8_t old = L->slot_active;
        L->slot_active = L->slot_shadow;
        L->slot_shadow = old;
        L->cfg_applied = req;
        const tau_loop_cfg_t *nc = &L->cfg[L->slot_active];
        vel_cfg_of(nc, L->vcfg[L->slot_active]);
        for (unsigned i = 0; i < TAU_LOOP_N_ENC; i++) {
            if (tau_vel_set_cfg(&L->vest[i], &L->vcfg[L->slot_active][i]) != TAU_OK) {
                *nf |= TAU_LOOP_FAULT_CONFIG;
            }
        }
        enc_bind(L, nc);
        for (unsigned k = 0; k < 2; k++) { /* fields the new config may leave unwritten */
            for (unsigned i = 0; i < 4; i++) {
                L->telem[k].analog[i] = 0;
                L->telem[k].z[i] = 0;
                L->telem[k].delayed[i] = 0;
            }
        }
        if (ctrl_bind(L, nc, &L->cfg[old]) != TAU_OK) {
            *nf |= TAU_LOOP_FAULT_CONFIG;
        }
        st |= TAU_LOOP_STATUS_SWAPPED;
        /* A swap that keeps the kind (and PR's delayed terms) keeps the set of snapshot entries
         * the controller writes: the common path may run on the next tick. */
        const tau_loop_cfg_t *ocfg = &L->cfg[old];
        bool pr_kind = nc->kind == TAU_LOOP_CTRL_PR || nc->kind == TAU_LOOP_CTRL_FBLIN_PR;
        if (ocfg->kind != nc->kind ||
            (pr_kind && ocfg->ctrl.pr.n_delayed != nc->ctrl.pr.n_delayed)) {
            st |= SWAP_NEW_ENTRIES;
        }
    } else if (L->cfg_request != L->cfg_applied) {
        st |= TAU_LOOP_STATUS_SWAP_PENDING;
        retry = true; /* the edit blocks the swap: look again next tick */
    }
    const tau_loop_cfg_t *cfg = &L->cfg[L->slot_active];

    if (!L->sp_lock && L->sp_request != L->sp_applied) {
        L->sp_applied = L->sp_request;
        L->sp_active ^= 1u;
        L->sp_cur = &L->sp[L->sp_active];
        L->sp_held = false;
        L->sp_gen++;
    }
    if (L->clear_req != L->clear_seen) {
        L->clear_seen = L->clear_req;
        L->faults = 0;
        *faults_before = 0;
        for (unsigned i = 0; i < TAU_LOOP_N_ENC; i++) {
            tau_vel_reset(&L->vest[i]);
        }
        tau_hal_fault_set(false);
    }
    if (L->estop_req != L->estop_seen) {
        L->estop_seen = L->estop_req;
        *nf |= TAU_LOOP_FAULT_ESTOP;
    }
    if (L->sp_bad != L->sp_bad_seen) {
        L->sp_bad_seen = L->sp_bad;
        *nf |= TAU_LOOP_FAULT_SETPOINT;
    }
    if (L->enable_seq != L->enable_seen) {
        L->enable_seen = L->enable_seq;
        bool want = L->enable_req != 0;
        if (want && !L->enabled && L->faults == 0 && *nf == 0) {
            ctrl_reset(L, cfg->kind);
            L->enabled = true;
            *wdg_fed = true; /* enabling counts as a feed */
            tau_hal_actuator_enable(true);
        } else if (!want && L->enabled) {
            L->enabled = false;
            tau_hal_actuator_write(0);
            tau_hal_actuator_enable(false);
        }
    }
    if (!retry) {
        L->req_seen = seq;
    }
    return st;
}

/* The rare ends of a tick: a fault raised or latched (gate off, fault line). */
static __attribute__((noinline)) void fault_outputs(tau_loop_t *L, uint32_t faults_before)
{
    if (L->enabled) {
        L->enabled = false;
        tau_hal_actuator_enable(false);
    }
    if (faults_before == 0) {
        tau_hal_fault_set(true);
    }
}

#define FF_DONE (1u << 31) /* run_ctrl_call's high word: the controller consumed u_ff */

/* run_ctrl for the kinds the common path does not specialise: the output, and its status bits
 * (| FF_DONE) in the high word. */
static __attribute__((noinline)) uint64_t run_ctrl_call(tau_loop_t *L,
                                                       const tau_loop_setpoint_t *sp,
                                                       tau_loop_telemetry_t *t)
{
    uint32_t cst = 0;
    bool ff_done;
    tau_q31_t u = run_ctrl(L, L->active, sp, t, &cst, &ff_done);
    return pack(u, cst | (ff_done ? FF_DONE : 0u));
}

/* The output clamp when u_raw is outside [u_min, u_max] (tau_clamp_flag): the clamped value
 * and TAU_STATUS_SAT_OUT in the high word. */
static __attribute__((noinline)) uint64_t clamp_out(const tau_loop_t *L, tau_q31_t u_raw)
{
    uint32_t cst = 0;
    tau_q31_t u = tau_clamp_flag(u_raw, L->active->u_min, L->active->u_max, &cst,
                                 TAU_STATUS_SAT_OUT);
    return pack(u, cst);
}

/* Steps 3-7 of a tick on every path but the common one: watchdog, fault latch, controller,
 * actuator and the whole snapshot; then whether the next tick may take the common path. */
static __attribute__((noinline)) void tick_rest(tau_loop_t *L, tau_loop_telemetry_t *t,
                                                uint32_t seq, uint32_t t_us, uint32_t st,
                                                uint32_t nf, uint32_t faults_before,
                                                bool changed)
{
    const tau_loop_cfg_t *cfg = L->active;
    const tau_loop_setpoint_t *sp = &L->sp[L->sp_active];
    uint32_t cst = 0; /* controller status bits */

    /* ---- 3. watchdog: counts the ticks after the last feed (or enable) while enabled; it fires
     * at the watchdog_ticks-th one, i.e. between timeout and timeout + one period after a feed */
    bool enabled = L->enabled; /* [isr-owned]: read once, written back where it changes */
    if (enabled && cfg->watchdog_ticks != 0) {
        st |= TAU_LOOP_STATUS_WDG_ARMED;
        if (seq - L->wdg_start > L->wdg_lim) {
            nf |= TAU_LOOP_FAULT_WATCHDOG;
        }
    }

    /* ---- 4. faults latch and disable */
    uint32_t faults = L->faults | nf;
    L->faults = faults;
    if (faults != 0 && (enabled || faults_before == 0)) {
        fault_outputs(L, faults_before);
        enabled = false;
    }

    /* ---- 5. controller, feed-forward, clamp, actuator */
    /* z and delayed: the controller writes those of its kind, and the others stay 0 (zeroed at
     * init and at each swap, the only points where the kind or its structure changes) */
    tau_q31_t u_raw = 0, u = 0;
    if (!enabled) {
        for (unsigned i = 0; i < 4; i++) {
            t->z[i] = 0;
            t->delayed[i] = 0;
        }
    } else {
        bool ff_done;
        tau_q31_t uc = run_ctrl(L, cfg, sp, t, &cst, &ff_done);
        u_raw = ff_done ? uc : add_flag(uc, sp->u_ff, &cst);
        u = tau_clamp_flag(u_raw, cfg->u_min, cfg->u_max, &cst, TAU_STATUS_SAT_OUT);
        st |= TAU_LOOP_STATUS_ENABLED;
    }
    tau_hal_actuator_write(u);

    /* ---- 6. telemetry: every field (the common path writes only those that change) */
    if (faults != 0) {
        st |= TAU_LOOP_STATUS_FAULT;
    }
    if (L->sp_held) {
        st |= TAU_LOOP_STATUS_SP_HELD;
    }
    t->t_us = t_us;
    unsigned slot = (unsigned)(t - L->telem);
    if (L->telem_sp_gen[slot] != L->sp_gen) { /* this slot holds an older setpoint */
        t->sp = *sp;
        L->telem_sp_gen[slot] = L->sp_gen;
    }
    t->u_raw = u_raw;
    t->u = u;
    t->status = (cst & CTRL_STATUS_MASK) | st;
    t->faults = faults;
    t->faults_new = nf;
    t->kind = (uint8_t)cfg->kind;

    /* ---- 7. the common path next? Only while both slots hold what it does not write: the
     * setpoint, the kind, the zeroed entries and no fault bits (so no swap, setpoint change or
     * fault at this tick, none in the last snapshot); enabled, without analog channels. */
    bool fast = enabled && !changed && faults == 0 && !L->faulted_prev && cfg->n_analog == 0u;
    L->faulted_prev = (faults != 0);
    L->st_fast = TAU_LOOP_STATUS_ENABLED | (L->sp_held ? TAU_LOOP_STATUS_SP_HELD : 0u) |
                 (cfg->watchdog_ticks != 0 ? TAU_LOOP_STATUS_WDG_ARMED : 0u);
    L->req_ack = fast ? L->req_seen : L->req_seen + 0x80000000u;
    BARRIER();
    t->seq = seq;
    BARRIER();
    L->telem_latest = (uint8_t)slot;
    L->telem_valid = 1;
}

/* Every tick that the common path does not take: requests, estop, the first tick, any tick
 * after a fault, a swap or a setpoint change, or with analog channels. */
static __attribute__((noinline)) void tick_full(tau_loop_t *L, uint32_t seq)
{
    uint32_t t_us = tau_hal_time_us();
    uint32_t st = 0; /* loop status bits */
    uint32_t nf = 0; /* faults raised at this tick */
    uint32_t faults_before = L->faults;
    bool wdg_fed = false;
    uint32_t gen = L->sp_gen;

    /* ---- 1. requests, at the period boundary (and estop, which any context may raise) */
    if (L->req_seq != L->req_seen) {
        st = requests(L, &nf, &wdg_fed, &faults_before);
    }
    if (L->estop_req != L->estop_seen) {
        L->estop_seen = L->estop_req;
        nf |= TAU_LOOP_FAULT_ESTOP;
    }
    bool changed = (st & SWAP_NEW_ENTRIES) != 0u || L->sp_gen != gen;
    st &= ~SWAP_NEW_ENTRIES;
    const tau_loop_cfg_t *cfg = L->active;

    /* ---- 2. sensors. Every field of the snapshot is written (none is cleared first). */
    tau_loop_telemetry_t *t = &L->telem[L->telem_latest ^ 1u];
    uint32_t t_sense; /* the snapshot keeps t_us, read at the tick's start */
    const uint32_t sensed = sense_exact(L, t, tau_hal_sense(&t_sense, t->count));
    nf |= sensed & SENSE_FAULTS;
    st |= sensed & ~SENSE_FAULTS;
    if (cfg->n_analog != 0u) { /* else analog[] stays 0 (zeroed at init and at each swap) */
        nf |= analog(cfg, t->analog);
    }
    if (wdg_fed) {
        L->wdg_start = seq; /* enabling counts as a feed */
    }
    tick_rest(L, t, seq, t_us, st, nf, faults_before, changed);
}

/* tick_rest for a common-path tick that raised a fault or reached the watchdog bound: bits as
 * the common path collects them (fault bits 0..7, status above). */
static __attribute__((noinline)) void tick_rest_common(tau_loop_t *L, tau_loop_telemetry_t *t,
                                                       uint32_t seq, uint32_t bits)
{
    tick_rest(L, t, seq, t->t_us, bits & ~SENSE_FAULTS, bits & SENSE_FAULTS, 0u, false);
}

/* The single-axis laws' input (PD, PID_TDF): the position xp of encoder `channel` (read back
 * from the snapshot just written, rather than keeping all four measurements live in registers
 * across the watchdog test), the reference r0 and the errors (pos - r[0], vel - r[1]). */
static TAU_ALWAYS_INLINE void axis_errors(const tau_loop_t *L, const tau_loop_telemetry_t *t,
                                          const tau_loop_setpoint_t *sp, tau_q31_t *xp,
                                          tau_q31_t *r0, tau_q31_t *z0, tau_q31_t *z1,
                                          uint32_t *cst)
{
    const unsigned ch = L->channel;
    int32_t r1;
    TAU_CTL_LDRD(*r0, r1, sp, r[0], r[1]);
    *xp = t->pos[ch];
    *z0 = sub_flag(*xp, *r0, cst);
    *z1 = sub_flag(t->vel[ch], r1, cst);
}

/* The common path: no request, no fault latched or raised, the watchdog not expiring, both
 * snapshots holding the setpoint, kind and zeroed entries of the running config. It writes
 * what changes from tick to tick and nothing else; every rare event inside it (a read error, a
 * count outside its window, a closed velocity gate, a saturation) takes an exact out-of-line
 * path, and a new fault hands the rest of the tick to tick_rest. Both encoders are read first,
 * so that the arithmetic of the two channels runs without a call in between. */
void tau_loop_tick(tau_loop_t *L)
{
    uint32_t seq = L->seq + 1u;
    L->seq = seq;
    uint32_t rq, ra, eq, es;
    TAU_CTL_LDRD(eq, es, L, estop_req, estop_seen);
    TAU_CTL_LDRD(rq, ra, L, req_seq, req_ack);
    if (TAU_UNLIKELY(rq != ra || eq != es)) {
        tick_full(L, seq);
        return;
    }
    const unsigned slot = L->telem_latest ^ 1u;
    tau_loop_telemetry_t *t = &L->telem[slot];
    OPAQUE(t);
    const uint32_t failed = tau_hal_sense(&t->t_us, t->count);
    uint32_t bits = 0; /* fault bits (SENSE_FAULTS) and TAU_LOOP_STATUS_VEL_PRIMING */
    tau_q31_t p0, p1, v0, v1;
    if (TAU_UNLIKELY(failed != 0u)) {
        bits = sense_exact(L, t, failed);
        TAU_CTL_LDRD(p0, p1, t, pos[0], pos[1]);
        TAU_CTL_LDRD(v0, v1, t, vel[0], vel[1]);
    } else {
        int32_t c0, c1;
        TAU_CTL_LDRD(c0, c1, t, count[0], count[1]);
        p0 = pos_fast(L, 0, c0, &bits);
        p1 = pos_fast(L, 1, c1, &bits);
        TAU_CTL_STRD(p0, p1, t, pos[0], pos[1]);
        v0 = vel_fast(L, 0, c0, &bits);
        v1 = vel_fast(L, 1, c1, &bits);
        TAU_CTL_STRD(v0, v1, t, vel[0], vel[1]);
    }
    uint32_t ws, wl;
    TAU_CTL_LDRD(ws, wl, L, wdg_start, wdg_lim);
    uint32_t nf = bits & SENSE_FAULTS;
    if (TAU_UNLIKELY(nf != 0u || seq - ws > wl)) {
        tick_rest_common(L, t, seq, bits);
        return;
    }
    const tau_loop_setpoint_t *sp = L->sp_cur;
    uint32_t cst = 0;
    tau_q31_t uc;
    const unsigned kind = L->kind;
    if (kind == TAU_LOOP_CTRL_PD || kind == TAU_LOOP_CTRL_PID_TDF) {
        tau_q31_t xp, r0, z0, z1;
        axis_errors(L, t, sp, &xp, &r0, &z0, &z1, &cst);
        TAU_CTL_STRD(z0, z1, t, z[0], z[1]);
        if (kind == TAU_LOOP_CTRL_PD) {
            /* the PD kernel inline (its gate keeps the status at 0), else the whole step */
            if (TAU_UNLIKELY(!tau_pd_fast(&L->ctrl.pd, z0, z1, &uc))) {
                uc = tau_pd_step(&L->ctrl.pd, z0, z1);
                cst |= L->ctrl.pd.status & CTRL_STATUS_MASK;
            }
            t->delayed[0] = uc; /* tau_pd_step returns the delayed force */
        } else {
            uc = tau_pid_tdf_step(&L->ctrl.pid, r0, xp);
            cst |= L->ctrl.pid.status & CTRL_STATUS_MASK;
            t->delayed[0] = tau_delay_read(&L->ctrl.pid.delay);
        }
        uc = add_flag(uc, sp->u_ff, &cst);
    } else {
        uint64_t r = run_ctrl_call(L, sp, t);
        uint32_t hw = (uint32_t)(r >> 32);
        uc = (int32_t)(uint32_t)r;
        cst = hw & CTRL_STATUS_MASK; /* FF_DONE above it */
        if ((hw & FF_DONE) == 0u) {
            uc = add_flag(uc, sp->u_ff, &cst);
        }
    }
    tau_q31_t u_raw = uc, u = uc;
    int32_t umin;
    uint32_t uspan;
    TAU_CTL_LDRD(umin, uspan, L, u_min, u_span);
    if (TAU_UNLIKELY((uint32_t)u_raw - (uint32_t)umin > uspan)) {
        uint64_t r = clamp_out(L, u_raw);
        u = (int32_t)(uint32_t)r;
        cst |= (uint32_t)(r >> 32);
    }
    TAU_CTL_STRD(u_raw, u, t, u_raw, u);
    tau_hal_actuator_write(u);
    t->status = cst | bits | L->st_fast; /* cst within CTRL_STATUS_MASK on every branch */
    BARRIER();
    t->seq = seq;
    BARRIER();
    L->telem_latest = (uint8_t)slot;
}

/* ------------------------------------------------------------------ thread side */

tau_loop_cfg_t *tau_loop_cfg_begin(tau_loop_t *loop)
{
    if (loop == NULL || loop->editing) {
        return NULL;
    }
    loop->editing = 1;
    BARRIER();
    uint8_t src = (loop->cfg_request != loop->cfg_applied) ? loop->slot_shadow : loop->slot_active;
    tau_loop_cfg_t *ed = &loop->cfg[loop->slot_edit];
    *ed = loop->cfg[src];
    return ed;
}

tau_err_t tau_loop_cfg_commit(tau_loop_t *loop)
{
    if (loop == NULL) {
        return TAU_ERR_NULL;
    }
    if (!loop->editing) {
        return TAU_ERR_STATE;
    }
    tau_err_t e = check_cfg(&loop->storage, &loop->cfg[loop->slot_edit]);
    if (e == TAU_OK) {
        uint8_t s = loop->slot_shadow;
        loop->slot_shadow = loop->slot_edit;
        loop->slot_edit = s;
        BARRIER();
        loop->cfg_request++;
    }
    BARRIER();
    loop->editing = 0;
    BARRIER();
    loop->req_seq++;
    return e;
}

void tau_loop_cfg_abort(tau_loop_t *loop)
{
    if (loop != NULL) {
        BARRIER();
        loop->editing = 0;
        BARRIER();
        loop->req_seq++; /* a committed config the edit held back may now be applied */
    }
}

bool tau_loop_cfg_pending(const tau_loop_t *loop)
{
    return loop != NULL && loop->cfg_request != loop->cfg_applied;
}

const tau_loop_cfg_t *tau_loop_cfg_active(const tau_loop_t *loop)
{
    return &loop->cfg[loop->slot_active];
}

static bool component_ok(tau_q31_t v, tau_q31_t lim)
{
    return v != INT32_MIN && tau_q31_abs(v) <= lim;
}

tau_err_t tau_loop_set_setpoint(tau_loop_t *loop, const tau_loop_setpoint_t *sp)
{
    if (loop == NULL || sp == NULL) {
        return TAU_ERR_NULL;
    }
    const tau_loop_cfg_t *cfg = &loop->cfg[loop->slot_active];
    bool ok = component_ok(sp->u_ff, cfg->u_ff_limit);
    for (unsigned i = 0; i < TAU_LOOP_REF_N; i++) {
        ok = ok && component_ok(sp->r[i], cfg->ref_limit[i]);
    }
    if (!ok) {
        loop->sp_bad++;
        BARRIER();
        loop->req_seq++;
        return TAU_ERR_RANGE;
    }
    loop->sp_lock = 1;
    BARRIER();
    loop->sp[loop->sp_active ^ 1u] = *sp;
    BARRIER();
    loop->sp_request++;
    BARRIER();
    loop->sp_lock = 0;
    BARRIER();
    loop->req_seq++;
    return TAU_OK;
}

void tau_loop_enable(tau_loop_t *loop, bool on)
{
    loop->enable_req = on ? 1u : 0u;
    BARRIER();
    loop->enable_seq++;
    BARRIER();
    loop->req_seq++;
}

void tau_loop_watchdog_feed(tau_loop_t *loop)
{
    /* The next tick is seq + 1 only if no tick runs between the read and the write: the
     * interrupt is masked for them (the tick that applies an enable also writes wdg_start, so
     * the later of the two counts, as the order of events has it). No request word: the common
     * path reads wdg_start with the bound it compares against. */
    uint32_t irq = tau_hal_critical_enter();
    BARRIER();
    loop->wdg_start = loop->seq + 1u;
    BARRIER();
    tau_hal_critical_exit(irq);
}

void tau_loop_estop(tau_loop_t *loop)
{
    loop->estop_req++;
}

void tau_loop_clear_faults(tau_loop_t *loop)
{
    loop->clear_req++;
    BARRIER();
    loop->req_seq++;
}

uint32_t tau_loop_faults(const tau_loop_t *loop)
{
    return loop->faults;
}

bool tau_loop_enabled(const tau_loop_t *loop)
{
    return loop->enabled;
}

tau_err_t tau_loop_telemetry_read(const tau_loop_t *loop, tau_loop_telemetry_t *out)
{
    if (loop == NULL || out == NULL) {
        return TAU_ERR_NULL;
    }
    for (int attempt = 0; attempt < 2; attempt++) {
        if (!loop->telem_valid) {
            return TAU_ERR_STATE;
        }
        uint8_t i = loop->telem_latest;
        const volatile uint32_t *sq = &loop->telem[i].seq; /* written after the snapshot */
        uint32_t s1 = *sq;
        BARRIER();
        *out = loop->telem[i];
        BARRIER();
        uint32_t s2 = *sq;
        if (s1 == s2 && out->seq == s1) {
            return TAU_OK;
        }
    }
    return TAU_ERR_STATE;
}
