/* sim_runner.h — the sampled-data closed loop: a continuous plant, a discrete controller.
 *
 * Timeline of control period k (t_k = k Ts, Ts = 1 / rate):
 *   1. Sample. The controller sees the generalized coordinates delayed by the sensing transport
 *      delay, q(t_k - tau_s), with seeded Gaussian noise added and then quantized to encoder
 *      counts; rates q'(t_k - tau_s) are passed unquantized for ports that have a tachometer.
 *      tau_s need not be a multiple of Ts: the plant is integrated up to the exact sampling
 *      instant inside the period and its coordinates are stored in a history ring.
 *   2. Compute. The controller callback (the firmware loop behind the simulator HAL, or a test
 *      law) returns the command u_k and its status bits.
 *   3. Actuate. u_k is clamped to +-act_limit and applied as a zero-order hold from
 *      t_k + d Ts + tau_a to the next command, where d = 1 with the one-period computation delay
 *      (the command computed from sample k goes out at the next timer tick, as on the MCU) and
 *      d = 0 without it. The switching instant is honoured exactly: the period is split there.
 *   4. Integrate the plant over [t_k, t_{k+1}] piecewise (constant input on each piece), with
 *      `substeps` sub-steps per period shared among the pieces in proportion to their length.
 * Before the first command takes effect the actuator holds 0; before t = 0 the sensed history
 * is the initial state (constant past).
 *
 * Timing effects (cfg.timing, sim_timing.h): each sample's sensing instant and each command's
 * arrival are moved later by their own bounded random jitter, and a period's control step may be
 * skipped; the period is split at every sampling and arrival instant that falls inside it. A
 * skipped period writes its row with the held command and the previous sample and status.
 *
 * Divergence: after every period the state must be finite and within +-bound; otherwise the run
 * stops with SIM_RUN_DIVERGED and the rows up to the failing period are kept.
 *
 * Rows: one per period k, columns (see sim_run_columns):
 *   t, x[0..n_states-1] at t_k, q_meas[0..n_coords-1] as sampled at k, r(t_k), u_k (command),
 *   u_applied(t_k) (the held input entering the period, after clamping), status_k.
 */
#ifndef SIM_RUNNER_H
#define SIM_RUNNER_H

#include <stdint.h>

#include "sim_plant.h"
#include "sim_reference.h"
#include "sim_sensor.h"
#include "sim_timing.h"

#define SIM_RUN_OK 0
#define SIM_RUN_DIVERGED 1
#define SIM_RUN_CTRL_FAULT 2 /* the controller returned a non-finite command */
#define SIM_RUN_STOPPED 3    /* the row sink asked to stop (its caller cancelled, or its output failed) */

#define SIM_HIST_MAX 65536u /* longest sensing/actuation delay in periods + 2 */

typedef struct {
    double rate_hz;        /* control loop rate [Hz] */
    double duration;       /* simulated time [s] */
    int substeps;          /* integrator sub-steps per control period (>= 1) */
    int computation_delay; /* 1 = command goes out at the next tick */
    double sense_delay;    /* transport delay on sensing [s] */
    double act_delay;      /* transport delay on actuation [s] */
    double act_limit;      /* actuator saturation [N, N·m or V]; 0 = none */
    double encoder_cpr;    /* counts per revolution (rotary) or per metre (linear); 0 = ideal */
    int encoder_rotary;    /* 1 = rotary (span 2 pi rad), 0 = linear (1 m), -1 = by plant kind */
    double noise_std;      /* measurement noise std [rad or m]; 0 = none */
    uint64_t seed;         /* noise seed */
    double bound;          /* divergence bound on every |state|; 0 = only non-finite */
    sim_ref_t ref;         /* reference trajectory */
    sim_timing_t timing;   /* jitter and missed periods (sim_timing.h); all 0 = none */
} sim_run_cfg_t;

/* What the controller sees at period k. */
typedef struct {
    int64_t k;                         /* period index */
    double t;                          /* t_k [s] */
    int n;                             /* number of coordinates */
    double q[SIM_MAX_COORDS];          /* sampled coordinates (delayed, noisy, quantized) */
    double qd[SIM_MAX_COORDS];         /* sampled rates (delayed, exact) */
    int32_t counts[SIM_MAX_COORDS];    /* encoder counts (only when encoder_cpr > 0) */
    int quantized;                     /* 1 if counts are valid */
    double r[5];                       /* reference and its first four derivatives at t_k */
} sim_sample_t;

/* Controller callback: compute the command *u (plant input units) and *status for sample s. */
typedef void (*sim_ctrl_fn)(void *ctx, const sim_sample_t *s, double *u, uint32_t *status);

typedef struct {
    int status;       /* SIM_RUN_* */
    int64_t n_rows;   /* rows written */
    double t_end;     /* time reached [s] (the failing period's end on divergence) */
    int64_t n_missed; /* periods whose control step was skipped (timing.miss_prob) */
} sim_run_result_t;

/* Number of periods a run of cfg produces: round(duration * rate_hz). */
int64_t sim_run_periods(const sim_run_cfg_t *cfg);

/* Columns per row for plant p: 1 + n_states + n_coords + 4 (at most SIM_MAX_COLS). */
int sim_run_columns(const sim_plant_t *p);

#define SIM_MAX_COLS (1 + SIM_MAX_STATES + SIM_MAX_COORDS + 4)

/* Row sink: receives row k (ncol doubles, valid only during the call) as soon as period k is
 * computed, so a caller can stream a run of any length in constant memory. A nonzero return
 * stops the run after this row (SIM_RUN_STOPPED). */
typedef int (*sim_row_fn)(void *ctx, int64_t k, const double *row, int ncol);

/* Check cfg: TAU_ERR_RANGE for a non-positive rate or duration, substeps < 1, negative delays,
 * limits, cpr or noise, or a delay longer than SIM_HIST_MAX - 2 periods; a negative or
 * non-finite jitter, one longer than SIM_JITTER_MAX_PERIODS periods, or a miss probability
 * outside [0, 1). */
tau_err_t sim_run_check(const sim_run_cfg_t *cfg);

/* Run the loop from plant p's current state. rows: caller storage of max_rows * columns doubles
 * (NULL to log nothing); at most max_rows rows are written. ctrl NULL = zero command.
 * Returns TAU_OK with *res filled, or a sim_run_check error. */
tau_err_t sim_run(sim_plant_t *p, const sim_run_cfg_t *cfg, sim_ctrl_fn ctrl, void *ctx,
                  double *rows, int64_t max_rows, sim_run_result_t *res);

/* The same loop, each row handed to sink (NULL: none) instead of stored; res->n_rows counts the
 * rows handed over. */
tau_err_t sim_run_sink(sim_plant_t *p, const sim_run_cfg_t *cfg, sim_ctrl_fn ctrl, void *ctx,
                       sim_row_fn sink, void *sink_ctx, sim_run_result_t *res);

#endif /* SIM_RUNNER_H */
