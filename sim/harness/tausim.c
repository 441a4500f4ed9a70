/* tausim.c — host entry points of the simulator library (see tausim.h). */
#include "tausim.h"

#include <errno.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>
#include <unistd.h>

static double clock_s(clockid_t id)
{
    struct timespec ts;
    clock_gettime(id, &ts);
    return (double)ts.tv_sec + 1e-9 * (double)ts.tv_nsec;
}

int32_t tausim_shape(const tausim_job_t *job, tausim_result_t *res, int64_t *n_rows)
{
    memset(res, 0, sizeof(*res));
    sim_plant_t *pl = malloc(sizeof(*pl));
    if (!pl) {
        return TAU_ERR_CAPACITY;
    }
    tau_err_t err = sim_plant_init(pl, &job->plant, job->q0, job->qd0);
    if (err != TAU_OK) {
        res->err = err;
        res->stage = TAUSIM_STAGE_PLANT;
        free(pl);
        return err;
    }
    res->n_states = pl->n_states;
    res->n_coords = pl->n_coords;
    res->n_cols = sim_run_columns(pl);
    free(pl);
    err = sim_run_check(&job->run);
    if (err != TAU_OK) {
        res->err = err;
        res->stage = TAUSIM_STAGE_RUN;
        return err;
    }
    *n_rows = sim_run_periods(&job->run);
    return TAU_OK;
}

/* Run job with its rows either stored (rows, max_rows) or handed to sink. */
static int32_t run_job(const tausim_job_t *job, double *rows, int64_t max_rows, sim_row_fn sink,
                       void *sink_ctx, tausim_result_t *res)
{
    int64_t n_rows = 0;
    tau_err_t err = tausim_shape(job, res, &n_rows);
    if (err != TAU_OK) {
        return err;
    }
    sim_plant_t *pl = malloc(sizeof(*pl));
    tausim_fw_t *fw = NULL;
    if (!pl) {
        return TAU_ERR_CAPACITY;
    }
    (void)sim_plant_init(pl, &job->plant, job->q0, job->qd0); /* checked by tausim_shape */
    sim_ctrl_fn ctrl = NULL;
    void *ctx = NULL;
    if (job->controller == TAUSIM_CTRL_FIRMWARE) {
        fw = malloc(sizeof(*fw));
        if (!fw) {
            free(pl);
            return TAU_ERR_CAPACITY;
        }
        err = tausim_fw_init(fw, &job->loop, &job->map);
        if (err != TAU_OK) {
            res->err = err;
            res->stage = TAUSIM_STAGE_FW;
            free(fw);
            free(pl);
            return err;
        }
        ctrl = tausim_fw_ctrl;
        ctx = fw;
    } else if (job->controller != TAUSIM_CTRL_ZERO) {
        res->err = TAU_ERR_RANGE;
        res->stage = TAUSIM_STAGE_FW;
        free(pl);
        return TAU_ERR_RANGE;
    }
    const double t0 = clock_s(CLOCK_MONOTONIC), c0 = clock_s(CLOCK_THREAD_CPUTIME_ID);
    if (sink) {
        err = sim_run_sink(pl, &job->run, ctrl, ctx, sink, sink_ctx, &res->run);
    } else {
        err = sim_run(pl, &job->run, ctrl, ctx, rows, max_rows, &res->run);
    }
    res->wall_s = clock_s(CLOCK_MONOTONIC) - t0;
    res->cpu_s = clock_s(CLOCK_THREAD_CPUTIME_ID) - c0;
    if (fw) {
        tausim_fw_free(fw);
        free(fw);
    }
    free(pl);
    if (err != TAU_OK) {
        res->err = err;
        res->stage = TAUSIM_STAGE_RUN;
    }
    return err;
}

int32_t tausim_run(const tausim_job_t *job, double *rows, int64_t max_rows, tausim_result_t *res)
{
    return run_job(job, rows, max_rows, NULL, NULL, res);
}

/* ------------------------------------------------------------------ streamed runs */

typedef struct {
    uint32_t mask;
    const char *name;
} flag_t;

#define SB(prefix, name) {prefix##name, #name}
#define FB(name) {TAU_LOOP_FAULT_##name << TAUSIM_STATUS_FAULT_SHIFT, "FAULT_" #name}
static const flag_t flags[] = {
    SB(TAU_STATUS_, SAT_OUT), SB(TAU_STATUS_, SAT_ACC), SB(TAU_STATUS_, DELAY_FILL),
    SB(TAU_STATUS_, SAT_INT), SB(TAU_LOOP_STATUS_, ENABLED), SB(TAU_LOOP_STATUS_, FAULT),
    SB(TAU_LOOP_STATUS_, SWAPPED), SB(TAU_LOOP_STATUS_, SWAP_PENDING),
    SB(TAU_LOOP_STATUS_, WDG_ARMED), SB(TAU_LOOP_STATUS_, SP_HELD),
    SB(TAU_LOOP_STATUS_, VEL_PRIMING), FB(SENSOR), FB(POS_RANGE), FB(VEL_RANGE),
    FB(ANALOG_RANGE), FB(SETPOINT), FB(WATCHDOG), FB(ESTOP), FB(CONFIG),
};
#undef SB
#undef FB

const char *tausim_status_flag(int32_t bit)
{
    if (bit < 0 || bit > 31) {
        return NULL;
    }
    for (size_t i = 0; i < sizeof(flags) / sizeof(flags[0]); i++) {
        if (flags[i].mask == (1u << bit)) {
            return flags[i].name;
        }
    }
    return NULL;
}

#define CSV_BUF 65536u  /* flushed when less than one row's worth (CSV_ROW_MAX) is left */
#define CSV_ROW_MAX 2048u

typedef struct {
    tausim_stream_t *st;
    double rate;
    char *buf;
    size_t len;
    int64_t rows_in_buf;
} stream_ctx_t;

static int write_all(stream_ctx_t *c)
{
    size_t off = 0;
    while (off < c->len) {
        ssize_t n = write(c->st->fd, c->buf + off, c->len - off);
        if (n < 0) {
            if (errno == EINTR) {
                continue;
            }
            c->st->os_errno = errno;
            c->st->stopped = TAUSIM_STOP_WRITE;
            return -1;
        }
        off += (size_t)n;
    }
    c->len = 0;
    c->rows_in_buf = 0;
    return 0;
}

/* The shortest of %.15g, %.16g, %.17g that reads back as v (%.17g always does). */
static int put_exact(char *out, size_t room, double v)
{
    int n = 0;
    for (int prec = 15; prec <= 17; prec++) {
        n = snprintf(out, room, "%.*g", prec, v);
        if (prec == 17 || strtod(out, NULL) == v) {
            break;
        }
    }
    return n;
}

static int put_num(char *out, size_t room, double v)
{
    if (isnan(v)) {
        return snprintf(out, room, "nan");
    }
    if (isinf(v)) {
        return snprintf(out, room, v > 0 ? "inf" : "-inf");
    }
    return snprintf(out, room, "%.17g", v);
}

static size_t put_flags(char *out, size_t room, uint32_t status)
{
    size_t n = 0;
    for (int b = 0; b < 32; b++) {
        if (!(status & (1u << b))) {
            continue;
        }
        const char *name = tausim_status_flag(b);
        char tmp[16];
        if (!name) {
            snprintf(tmp, sizeof(tmp), "bit%d", b);
            name = tmp;
        }
        int w = snprintf(out + n, room - n, "%s%s", n ? "|" : "", name);
        if (w < 0 || (size_t)w >= room - n) {
            break;
        }
        n += (size_t)w;
    }
    return n;
}

static void trace_push(tausim_stream_t *st, int64_t k, const double *row, int ncol)
{
    const size_t bytes = sizeof(double) * (size_t)ncol;
    if (k % st->trace_stride != 0) {
        return;
    }
    if (st->trace_rows == st->trace_cap) { /* keep periods that are multiples of 2 * stride */
        int64_t j = 0;
        for (int64_t i = 0; i < st->trace_rows; i += 2, j++) {
            memmove(st->trace + (size_t)j * (size_t)ncol, st->trace + (size_t)i * (size_t)ncol,
                    bytes);
        }
        st->trace_rows = j;
        st->trace_stride *= 2;
        if (k % st->trace_stride != 0) {
            return;
        }
    }
    memcpy(st->trace + (size_t)st->trace_rows * (size_t)ncol, row, bytes);
    st->trace_rows++;
}

static int stream_row(void *ctx, int64_t k, const double *row_in, int ncol)
{
    stream_ctx_t *c = ctx;
    tausim_stream_t *st = c->st;
    const double *row = row_in;
    const double u = row[ncol - 3];
    const uint32_t status = (uint32_t)row[ncol - 1];
    if (isfinite(u) && fabs(u) > st->u_cmd_max_abs) {
        st->u_cmd_max_abs = fabs(u);
    }
    st->status_or |= status;
    memcpy(st->last, row, sizeof(double) * (size_t)ncol);
    if (st->trace) {
        trace_push(st, k, row, ncol);
    }
    st->rows_done = k + 1;
    if (c->buf) {
        char *p = c->buf + c->len;
        size_t room = CSV_BUF - c->len;
        int w = put_exact(p, room, (double)k / c->rate); /* row[0] = k Ts may be an ulp off */
        for (int i = 1; i < ncol - 1; i++) {
            p[w++] = ',';
            w += put_num(p + w, room - (size_t)w, row[i]);
        }
        w += snprintf(p + w, room - (size_t)w, ",%u,", status);
        w += (int)put_flags(p + w, room - (size_t)w, status);
        p[w++] = '\n';
        c->len += (size_t)w;
        c->rows_in_buf++;
        if ((CSV_BUF - c->len < CSV_ROW_MAX || c->rows_in_buf >= st->chunk_rows) &&
            write_all(c) != 0) {
            return 1;
        }
    }
    if ((k + 1) % st->chunk_rows == 0 && st->cancel) {
        st->stopped = TAUSIM_STOP_CANCEL;
        return 1;
    }
    return 0;
}

int32_t tausim_run_stream(const tausim_job_t *job, tausim_stream_t *st, tausim_result_t *res)
{
    st->stopped = TAUSIM_STOP_NONE;
    st->rows_done = 0;
    st->trace_rows = 0;
    st->trace_stride = 1;
    st->os_errno = 0;
    st->status_or = 0;
    st->u_cmd_max_abs = 0.0;
    memset(st->last, 0, sizeof(st->last));
    if (st->chunk_rows < 1 || (st->trace && st->trace_cap < 2)) {
        memset(res, 0, sizeof(*res));
        res->err = TAU_ERR_RANGE;
        res->stage = TAUSIM_STAGE_RUN;
        return TAU_ERR_RANGE;
    }
    stream_ctx_t c = {st, job->run.rate_hz, NULL, 0, 0};
    if (st->fd >= 0) {
        c.buf = malloc(CSV_BUF);
        if (!c.buf) {
            memset(res, 0, sizeof(*res));
            return TAU_ERR_CAPACITY;
        }
    }
    int32_t err = run_job(job, NULL, 0, stream_row, &c, res);
    if (err == TAU_OK && c.buf && c.len > 0 && st->stopped == TAUSIM_STOP_NONE) {
        if (write_all(&c) != 0 && res->run.status == SIM_RUN_OK) {
            res->run.status = SIM_RUN_STOPPED;
        }
    }
    free(c.buf);
    return err;
}

/* ------------------------------------------------------------------ layout export */

typedef struct {
    const char *name;
    int64_t offset; /* -1 for a struct size entry */
    int64_t size;
} layout_t;

#define S(T) {#T, -1, (int64_t)sizeof(T)}
#define M(T, m) {#T "." #m, (int64_t)offsetof(T, m), (int64_t)sizeof(((T *)0)->m)}

static const layout_t layout[] = {
    S(tau_gain_t), M(tau_gain_t, m), M(tau_gain_t, s),
    S(tau_pd_cfg_t), M(tau_pd_cfg_t, kp), M(tau_pd_cfg_t, kd), M(tau_pd_cfg_t, q),
    M(tau_pd_cfg_t, delay), M(tau_pd_cfg_t, sat),
    S(tau_pr_delayed_t), M(tau_pr_delayed_t, r), M(tau_pr_delayed_t, src),
    M(tau_pr_delayed_t, delay),
    S(tau_pr_cfg_t), M(tau_pr_cfg_t, n_states), M(tau_pr_cfg_t, n_delayed), M(tau_pr_cfg_t, k),
    M(tau_pr_cfg_t, d), M(tau_pr_cfg_t, u_min), M(tau_pr_cfg_t, u_max),
    S(tau_pid_tdf_cfg_t), M(tau_pid_tdf_cfg_t, kp), M(tau_pid_tdf_cfg_t, kd),
    M(tau_pid_tdf_cfg_t, ki), M(tau_pid_tdf_cfg_t, k0), M(tau_pid_tdf_cfg_t, delay),
    M(tau_pid_tdf_cfg_t, u_min), M(tau_pid_tdf_cfg_t, u_max), M(tau_pid_tdf_cfg_t, d_beta),
    M(tau_pid_tdf_cfg_t, kb), M(tau_pid_tdf_cfg_t, aw),
    S(tau_receptance_cfg_t), M(tau_receptance_cfg_t, n), M(tau_receptance_cfg_t, f),
    M(tau_receptance_cfg_t, g), M(tau_receptance_cfg_t, delay_f),
    M(tau_receptance_cfg_t, delay_g), M(tau_receptance_cfg_t, u_min),
    M(tau_receptance_cfg_t, u_max),
    S(tau_fblin_cfg_t), M(tau_fblin_cfg_t, ang), M(tau_fblin_cfg_t, z3_x3),
    M(tau_fblin_cfg_t, z3_s), M(tau_fblin_cfg_t, z4_x4), M(tau_fblin_cfg_t, z4_cw),
    M(tau_fblin_cfg_t, v_u), M(tau_fblin_cfg_t, v_x2), M(tau_fblin_cfg_t, v_x3),
    M(tau_fblin_cfg_t, v_sw2), M(tau_fblin_cfg_t, v_s), M(tau_fblin_cfg_t, v_sc),
    M(tau_fblin_cfg_t, v_x3c), M(tau_fblin_cfg_t, v_max),
    S(tau_fblin_fs_cfg_t), M(tau_fblin_fs_cfg_t, beta),
    S(tau_loop_ctrl_cfg_t), M(tau_loop_ctrl_cfg_t, pd), M(tau_loop_ctrl_cfg_t, pr),
    M(tau_loop_ctrl_cfg_t, pid), M(tau_loop_ctrl_cfg_t, rec), M(tau_loop_ctrl_cfg_t, fblin),
    M(tau_loop_ctrl_cfg_t, fs),
    S(tau_loop_cfg_t), M(tau_loop_cfg_t, enc_offset), M(tau_loop_cfg_t, enc_scale),
    M(tau_loop_cfg_t, vel_scale), M(tau_loop_cfg_t, vel_alpha), M(tau_loop_cfg_t, pos_limit),
    M(tau_loop_cfg_t, vel_limit), M(tau_loop_cfg_t, n_analog), M(tau_loop_cfg_t, analog_limit),
    M(tau_loop_cfg_t, ref_limit), M(tau_loop_cfg_t, u_ff_limit), M(tau_loop_cfg_t, u_min),
    M(tau_loop_cfg_t, u_max), M(tau_loop_cfg_t, watchdog_ticks), M(tau_loop_cfg_t, kind),
    M(tau_loop_cfg_t, channel), M(tau_loop_cfg_t, ctrl),
    S(sim_two_mass_t), M(sim_two_mass_t, m1), M(sim_two_mass_t, m2), M(sim_two_mass_t, k),
    M(sim_two_mass_t, C), M(sim_two_mass_t, Q),
    S(sim_flexible_joint_t), M(sim_flexible_joint_t, l), M(sim_flexible_joint_t, m),
    M(sim_flexible_joint_t, J1), M(sim_flexible_joint_t, J2), M(sim_flexible_joint_t, ks),
    M(sim_flexible_joint_t, N), M(sim_flexible_joint_t, km), M(sim_flexible_joint_t, Rm),
    M(sim_flexible_joint_t, g), M(sim_flexible_joint_t, V_max),
    S(sim_motion_stage_t), M(sim_motion_stage_t, mt), M(sim_motion_stage_t, sigma0),
    M(sim_motion_stage_t, sigma1), M(sim_motion_stage_t, sigma2), M(sim_motion_stage_t, fc),
    M(sim_motion_stage_t, fs), M(sim_motion_stage_t, a_t), M(sim_motion_stage_t, u_max),
    S(sim_two_link_arm_t), M(sim_two_link_arm_t, ks), M(sim_two_link_arm_t, Jm),
    M(sim_two_link_arm_t, Jd), M(sim_two_link_arm_t, m1), M(sim_two_link_arm_t, m2),
    M(sim_two_link_arm_t, l1), M(sim_two_link_arm_t, l2), M(sim_two_link_arm_t, J1),
    M(sim_two_link_arm_t, J2), M(sim_two_link_arm_t, m_enc), M(sim_two_link_arm_t, m_b),
    M(sim_two_link_arm_t, g), M(sim_two_link_arm_t, c11), M(sim_two_link_arm_t, c12),
    M(sim_two_link_arm_t, c21), M(sim_two_link_arm_t, c22), M(sim_two_link_arm_t, Tm_max),
    S(sim_linear_t), M(sim_linear_t, n), M(sim_linear_t, M), M(sim_linear_t, C),
    M(sim_linear_t, K), M(sim_linear_t, B), M(sim_linear_t, u_max),
    S(sim_plant_params_t), M(sim_plant_params_t, kind), M(sim_plant_params_t, two_mass),
    M(sim_plant_params_t, flexible_joint), M(sim_plant_params_t, motion_stage),
    M(sim_plant_params_t, two_link_arm), M(sim_plant_params_t, linear),
    S(sim_ref_t), M(sim_ref_t, kind), M(sim_ref_t, amplitude), M(sim_ref_t, t0),
    M(sim_ref_t, period), M(sim_ref_t, duration), M(sim_ref_t, hold), M(sim_ref_t, velocity),
    M(sim_ref_t, rise),
    S(sim_run_cfg_t), M(sim_run_cfg_t, rate_hz), M(sim_run_cfg_t, duration),
    M(sim_run_cfg_t, substeps), M(sim_run_cfg_t, computation_delay),
    M(sim_run_cfg_t, sense_delay), M(sim_run_cfg_t, act_delay), M(sim_run_cfg_t, act_limit),
    M(sim_run_cfg_t, encoder_cpr), M(sim_run_cfg_t, encoder_rotary),
    M(sim_run_cfg_t, noise_std), M(sim_run_cfg_t, seed), M(sim_run_cfg_t, bound),
    M(sim_run_cfg_t, ref), M(sim_run_cfg_t, timing),
    S(sim_timing_t), M(sim_timing_t, sense_jitter), M(sim_timing_t, act_jitter),
    M(sim_timing_t, miss_prob), M(sim_timing_t, seed),
    S(sim_run_result_t), M(sim_run_result_t, status), M(sim_run_result_t, n_rows),
    M(sim_run_result_t, t_end), M(sim_run_result_t, n_missed),
    S(tausim_fw_map_t), M(tausim_fw_map_t, enc_coord), M(tausim_fw_map_t, counts_per_unit),
    M(tausim_fw_map_t, n_analog), M(tausim_fw_map_t, analog_coord),
    M(tausim_fw_map_t, analog_fs), M(tausim_fw_map_t, sp_src), M(tausim_fw_map_t, sp_fs),
    M(tausim_fw_map_t, u_ff), M(tausim_fw_map_t, u_fs), M(tausim_fw_map_t, period_us),
    S(tausim_job_t), M(tausim_job_t, plant), M(tausim_job_t, q0), M(tausim_job_t, qd0),
    M(tausim_job_t, run), M(tausim_job_t, controller), M(tausim_job_t, loop),
    M(tausim_job_t, map),
    S(tausim_result_t), M(tausim_result_t, run), M(tausim_result_t, err),
    M(tausim_result_t, stage), M(tausim_result_t, n_states), M(tausim_result_t, n_coords),
    M(tausim_result_t, n_cols), M(tausim_result_t, wall_s), M(tausim_result_t, cpu_s),
    S(tausim_stream_t), M(tausim_stream_t, fd), M(tausim_stream_t, chunk_rows),
    M(tausim_stream_t, trace), M(tausim_stream_t, trace_cap), M(tausim_stream_t, cancel),
    M(tausim_stream_t, stopped), M(tausim_stream_t, rows_done), M(tausim_stream_t, trace_rows),
    M(tausim_stream_t, trace_stride), M(tausim_stream_t, os_errno),
    M(tausim_stream_t, status_or), M(tausim_stream_t, u_cmd_max_abs), M(tausim_stream_t, last),
};

int32_t tausim_layout_count(void)
{
    return (int32_t)(sizeof(layout) / sizeof(layout[0]));
}

const char *tausim_layout_name(int32_t i)
{
    return (i >= 0 && i < tausim_layout_count()) ? layout[i].name : NULL;
}

int64_t tausim_layout_offset(int32_t i)
{
    return (i >= 0 && i < tausim_layout_count()) ? layout[i].offset : -2;
}

int64_t tausim_layout_size(int32_t i)
{
    return (i >= 0 && i < tausim_layout_count()) ? layout[i].size : -1;
}
