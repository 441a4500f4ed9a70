/* tausim_fw.c — tau_loop in the simulator's loop (see tausim_fw.h). */
#include "tausim_fw.h"

#include <math.h>
#include <stdlib.h>
#include <string.h>

#include "tau_hal_sim.h"

static uint32_t max_delay(const tau_loop_cfg_t *cfg)
{
    const tau_loop_ctrl_cfg_t *c = &cfg->ctrl;
    uint32_t d = c->pd.delay;
    d = (c->pid.delay > d) ? c->pid.delay : d;
    for (unsigned i = 0; i < TAU_PR_MAX_DELAYED; i++) {
        d = (c->pr.d[i].delay > d) ? c->pr.d[i].delay : d;
    }
    d = (c->rec.delay_f > d) ? c->rec.delay_f : d;
    d = (c->rec.delay_g > d) ? c->rec.delay_g : d;
    return d;
}

void tausim_fw_free(tausim_fw_t *f)
{
    for (unsigned i = 0; i < TAU_LOOP_N_DELAY; i++) {
        free(f->buf[i]);
        f->buf[i] = NULL;
    }
}

tau_err_t tausim_fw_init(tausim_fw_t *f, const tau_loop_cfg_t *cfg, const tausim_fw_map_t *map)
{
    memset(f, 0, sizeof(*f));
    if (map->n_analog < 0 || map->n_analog > (int32_t)TAU_LOOP_N_ANALOG || !(map->u_fs > 0.0)) {
        return TAU_ERR_RANGE;
    }
    for (unsigned c = 0; c < TAU_LOOP_N_ENC; c++) {
        if (map->enc_coord[c] >= SIM_MAX_COORDS || !(map->counts_per_unit[c] >= 0.0)) {
            return TAU_ERR_RANGE;
        }
    }
    for (unsigned i = 0; i < TAU_LOOP_REF_N; i++) {
        if (map->sp_src[i] > 4 || (map->sp_src[i] >= 0 && !(map->sp_fs[i] > 0.0))) {
            return TAU_ERR_RANGE;
        }
    }
    f->map = *map;
    tau_hal_sim_reset();
    tau_hal_sim()->n_analog = (uint8_t)map->n_analog;

    uint32_t cap = 2u;
    const uint32_t need = max_delay(cfg) + 1u;
    while (cap < need && cap < TAU_DELAY_MAX_CAPACITY) {
        cap <<= 1;
    }
    tau_loop_storage_t st;
    for (unsigned i = 0; i < TAU_LOOP_N_DELAY; i++) {
        f->buf[i] = calloc(cap, sizeof(int32_t));
        if (!f->buf[i]) {
            tausim_fw_free(f);
            return TAU_ERR_CAPACITY;
        }
        st.buf[i] = f->buf[i];
        st.capacity[i] = cap;
    }
    tau_err_t err = tau_hal_init();
    if (err == TAU_OK) {
        err = tau_loop_init(&f->loop, cfg, &st);
    }
    if (err != TAU_OK) {
        tausim_fw_free(f);
        return err;
    }
    tau_loop_enable(&f->loop, true);
    return TAU_OK;
}

static int32_t sat_i32(double v)
{
    if (!(v < 2147483647.0)) {
        return (v != v) ? 0 : INT32_MAX;
    }
    if (v < -2147483648.0) {
        return INT32_MIN;
    }
    return (int32_t)llround(v);
}

/* v / fs as Q31, saturated; INT32_MIN is the NaN code, so the negative end is -INT32_MAX. */
static tau_q31_t to_q31(double v, double fs)
{
    const int32_t q = sat_i32(v / fs * 2147483648.0);
    return (q == INT32_MIN) ? -INT32_MAX : q;
}

void tausim_fw_ctrl(void *ctx, const sim_sample_t *s, double *u, uint32_t *status)
{
    tausim_fw_t *f = ctx;
    const tausim_fw_map_t *m = &f->map;
    tau_hal_sim_t *h = tau_hal_sim();
    h->time_us = (uint32_t)((uint64_t)s->k * m->period_us);
    for (unsigned c = 0; c < TAU_LOOP_N_ENC; c++) {
        const int32_t j = m->enc_coord[c];
        h->enc_err[c] = TAU_OK;
        if (j < 0 || j >= s->n) {
            h->enc[c] = 0;
        } else if (!isfinite(s->q[j])) {
            h->enc_err[c] = TAU_ERR_RANGE;
        } else if (s->quantized) {
            h->enc[c] = s->counts[j];
        } else {
            h->enc[c] = sat_i32(s->q[j] * m->counts_per_unit[c]);
        }
    }
    for (int32_t i = 0; i < m->n_analog; i++) {
        const int32_t j = m->analog_coord[i];
        h->analog_err[i] = TAU_OK;
        if (j < 0 || j >= s->n || !isfinite(s->qd[j])) {
            h->analog_err[i] = TAU_ERR_RANGE;
            h->analog[i] = 0;
        } else {
            h->analog[i] = to_q31(s->qd[j], m->analog_fs[i]);
        }
    }
    if (!f->sp_external) {
        tau_loop_setpoint_t sp;
        for (unsigned i = 0; i < TAU_LOOP_REF_N; i++) {
            sp.r[i] = (m->sp_src[i] >= 0) ? to_q31(s->r[m->sp_src[i]], m->sp_fs[i]) : 0;
        }
        sp.u_ff = to_q31(m->u_ff, m->u_fs);
        if (!f->sp_valid || memcmp(&sp, &f->sp_last, sizeof(sp)) != 0) {
            (void)tau_loop_set_setpoint(&f->loop, &sp); /* a rejected one latches a fault */
            f->sp_last = sp;
            f->sp_valid = 1;
        }
    }
    tau_loop_tick(&f->loop);
    *u = h->act_enabled ? (double)h->act_cmd / 2147483648.0 * m->u_fs : 0.0;
    tau_loop_telemetry_t tl;
    if (tau_loop_telemetry_read(&f->loop, &tl) == TAU_OK) {
        *status = tl.status | ((tl.faults & 0xFFu) << TAUSIM_STATUS_FAULT_SHIFT);
    } else {
        *status = 0;
    }
}
