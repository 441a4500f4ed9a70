/* tausim.h — the simulator library's entry points for the host (loaded by tauctl through ctypes
 * from build/native/libtausim.so).
 *
 * A job is one plain struct: the plant, its initial state, the loop/run settings, and either no
 * controller (zero command) or the firmware loop with its tau_loop_cfg_t and the board map.
 * The host fills it from a scenario (host/tauctl/simulate.py), calls tausim_run(), and gets the
 * rows of sim_runner.h back. The host mirrors these structs with ctypes; tausim_layout_*() export
 * every member's offset and every struct's size so the mirror is checked against the compiler at
 * load time, not trusted.
 */
#ifndef TAUSIM_H
#define TAUSIM_H

#include <stddef.h>
#include <stdint.h>

#include "sim_plant.h"
#include "sim_runner.h"
#include "tau/tau_loop.h"
#include "tausim_fw.h"

#define TAUSIM_CTRL_ZERO 0     /* no controller: the command is 0 */
#define TAUSIM_CTRL_FIRMWARE 1 /* tau_loop with `loop` behind the simulated HAL */

/* Where tausim_run failed (tausim_result_t.stage). */
#define TAUSIM_STAGE_NONE 0
#define TAUSIM_STAGE_PLANT 1  /* sim_plant_init rejected the plant parameters */
#define TAUSIM_STAGE_RUN 2    /* sim_run_check rejected the run settings */
#define TAUSIM_STAGE_FW 3     /* tausim_fw_init / tau_loop_init rejected the firmware config */

typedef struct {
    sim_plant_params_t plant;
    double q0[SIM_MAX_COORDS];  /* initial coordinates [rad or m] */
    double qd0[SIM_MAX_COORDS]; /* initial rates [rad/s or m/s] */
    sim_run_cfg_t run;
    int32_t controller;         /* TAUSIM_CTRL_* */
    tau_loop_cfg_t loop;
    tausim_fw_map_t map;
} tausim_job_t;

typedef struct {
    sim_run_result_t run;
    int32_t err;   /* tau_err_t of the failing stage, TAU_OK otherwise */
    int32_t stage; /* TAUSIM_STAGE_* */
    int32_t n_states;
    int32_t n_coords;
    int32_t n_cols;
    double wall_s; /* wall-clock time spent in the loop [s] (CLOCK_MONOTONIC) */
    double cpu_s;  /* CPU time of the calling thread in the loop [s] (CLOCK_THREAD_CPUTIME_ID) */
} tausim_result_t;

/* Why tausim_run_stream stopped before the end (tausim_stream_t.stopped). */
#define TAUSIM_STOP_NONE 0
#define TAUSIM_STOP_CANCEL 1 /* tausim_stream_t.cancel was set */
#define TAUSIM_STOP_WRITE 2  /* writing the CSV failed (os_errno tells why) */

/* Where the rows of a streamed run go, and what the run leaves behind. Memory is bounded
 * whatever the duration: rows are written to fd in chunks as they are computed, and the
 * in-memory trace keeps at most trace_cap rows, uniformly decimated (when it fills up, every
 * other row is dropped and the stride doubles, so it always holds periods 0, s, 2s, ...).
 *
 * CSV rows (the header line is the caller's): t = k / rate printed exactly (the shortest
 * decimal that reads back as that double), every other value with %.17g (nan, inf, -inf as
 * such), status as an unsigned integer, then status_flags: the names of the bits set
 * (tausim_status_flag), joined by '|', empty for none. The trace and `last` hold the rows as
 * the runner computed them (t = k * Ts, the instant it used, which can differ from k / rate by
 * an ulp; every other column equals the CSV's bit for bit). */
typedef struct {
    int32_t fd;                /* CSV rows go here with write(2); -1 = no CSV */
    int32_t chunk_rows;        /* rows per write(2) and between checks of cancel (>= 1) */
    double *trace;             /* trace_cap * n_cols doubles; NULL = no trace */
    int64_t trace_cap;         /* rows the trace can hold (>= 2 with a trace) */
    volatile int32_t cancel;   /* set nonzero from another thread: stop at the next chunk */
    int32_t stopped;           /* out: TAUSIM_STOP_* */
    volatile int64_t rows_done; /* out: rows computed so far (readable during the run) */
    int64_t trace_rows;        /* out: rows in the trace */
    int64_t trace_stride;      /* out: trace row i is period i * trace_stride */
    int32_t os_errno;          /* out: errno of the failed write (TAUSIM_STOP_WRITE) */
    uint32_t status_or;        /* out: OR of the status column over every row */
    double u_cmd_max_abs;      /* out: largest finite |u_cmd| over every row (0 if none) */
    double last[SIM_MAX_COLS]; /* out: the last row */
} tausim_stream_t;

/* Plant shape and row count of a job (no run): TAU_OK or the plant/run check error. */
int32_t tausim_shape(const tausim_job_t *job, tausim_result_t *res, int64_t *n_rows);

/* Run the job; rows: max_rows * n_cols doubles (see sim_runner.h for the columns). Returns
 * TAU_OK when the run happened (res->run.status tells OK / DIVERGED / CTRL_FAULT), else the
 * error with res->stage set. */
int32_t tausim_run(const tausim_job_t *job, double *rows, int64_t max_rows, tausim_result_t *res);

/* Run the job, streaming its rows as tausim_stream_t describes. Returns as tausim_run; when
 * the stream stops early (cancel, a failed write) res->run.status is SIM_RUN_STOPPED and
 * st->stopped says why. */
int32_t tausim_run_stream(const tausim_job_t *job, tausim_stream_t *st, tausim_result_t *res);

/* Name of status bit `bit` (0..31) as the CSV's status_flags column prints it: the controller
 * and loop bits (TAU_STATUS_*, TAU_LOOP_STATUS_* without the prefix) and the latched faults in
 * bits 16..23 (TAU_LOOP_FAULT_* as FAULT_*); NULL for a bit nothing sets. */
const char *tausim_status_flag(int32_t bit);

/* Layout export: entry i (0 <= i < tausim_layout_count()) is "struct.member" with its offset, or
 * "struct" with its size (offset = -1). */
int32_t tausim_layout_count(void);
const char *tausim_layout_name(int32_t i);
int64_t tausim_layout_offset(int32_t i);
int64_t tausim_layout_size(int32_t i);

#endif /* TAUSIM_H */
