/* tau_loop.h — the control loop the MCU timer ISR calls once per period.
 *
 * Each tick (tau_loop_tick, [isr] context):
 *   1. apply pending thread requests at the period boundary: shadow-config swap, setpoint swap,
 *      enable/disable, fault clear, watchdog feed;
 *   2. read both encoders (and the configured analog channels) through tau_hal.h; convert counts
 *      to Q31 positions, estimate velocities; check every input against its configured range;
 *   3. run the configured controller (tau_loop_ctrl_t) on the measurement and the setpoint;
 *   4. add the feed-forward, clamp to [u_min, u_max] (TAU_STATUS_SAT_OUT), write the actuator;
 *   5. publish a telemetry snapshot (tau_loop_telemetry_t) with a sequence number.
 *
 * Fault model: any fault bit latches, forces a zero actuator command, gates the power stage off,
 * raises tau_hal_fault_set(true) and disables the loop. Only tau_loop_clear_faults() clears the
 * latch (at the next tick); the loop then stays disabled until tau_loop_enable(loop, true). A
 * condition still present at that tick latches again.
 *
 * ISR/thread contract (single core; the ISR is never preempted by the thread):
 *   - every function marked [thread] only writes request words that the ISR reads at the start of
 *     the next tick; the ISR never blocks and never waits for the thread;
 *   - configuration is double-buffered: tau_loop_cfg_begin() returns the shadow copy (a copy of
 *     the active config unless a commit is still pending), the thread edits it, then
 *     tau_loop_cfg_commit() validates it and requests the swap; the ISR swaps only between ticks
 *     (at the start of a tick) and never while the thread is between begin and commit/abort, so a
 *     tick always runs on one whole config;
 *   - the setpoint is double-buffered the same way (tau_loop_set_setpoint);
 *   - telemetry is double-buffered with a sequence number: tau_loop_telemetry_read() returns a
 *     consistent snapshot or TAU_ERR_STATE if the ISR overwrote it twice during the copy.
 * In the simulator the same code runs in one thread, where the contract holds trivially.
 *
 * Scaling: positions are Q31 fractions of cfg.pos_fs (rad or m, per axis, set by enc_scale),
 * velocities Q31 of cfg.vel_fs; the actuator command is Q31 of the actuator full scale (see
 * tau_hal_actuator_write). Setpoint components use the scales documented in tau_loop_setpoint_t.
 */
#ifndef TAU_LOOP_H
#define TAU_LOOP_H

#include <stdbool.h>
#include <stdint.h>

#include "tau/tau_delay.h"
#include "tau/tau_err.h"
#include "tau/tau_fblin.h"
#include "tau/tau_fixed.h"

#define TAU_LOOP_N_ENC 2u        /* encoder channels (= TAU_HAL_N_ENCODERS) */
#define TAU_LOOP_N_ANALOG 4u     /* maximum analog channels read per tick */
#define TAU_LOOP_N_DELAY 2u      /* caller-owned delay buffers shared by the controllers */
#define TAU_LOOP_REF_N 5u        /* reference and its first four derivatives */
#define TAU_LOOP_WATCHDOG_DEFAULT_MS 100u

/* Controller selected by tau_loop_cfg_t.kind. */
typedef enum {
    TAU_LOOP_CTRL_NONE = 0,   /* u = feed-forward only (open loop; identification) */
    TAU_LOOP_CTRL_PD = 1,     /* tau_pd on encoder `channel` */
    TAU_LOOP_CTRL_PR = 2,     /* tau_pr on the state error of encoder `channel` */
    TAU_LOOP_CTRL_PID_TDF = 3, /* tau_pid_tdf on encoder `channel` */
    TAU_LOOP_CTRL_FBLIN_PR = 4, /* tau_fblin coordinates, tau_pr law, linearising output */
    TAU_LOOP_CTRL_FBLIN_FS = 5, /* tau_fblin coordinates, full-state law u = -beta.e_z */
    TAU_LOOP_CTRL_RECEPTANCE = 6, /* tau_receptance on both encoders */
    TAU_LOOP_CTRL_COUNT
} tau_loop_ctrl_t;

/* Latched fault bits (tau_loop_faults(), telemetry.faults). */
#define TAU_LOOP_FAULT_SENSOR (1u << 0)    /* an encoder or analog read returned an error */
#define TAU_LOOP_FAULT_POS_RANGE (1u << 1) /* |position| beyond cfg.pos_limit, or count overflow */
#define TAU_LOOP_FAULT_VEL_RANGE (1u << 2) /* |velocity| beyond cfg.vel_limit */
#define TAU_LOOP_FAULT_ANALOG_RANGE (1u << 3) /* |analog| beyond cfg.analog_limit */
#define TAU_LOOP_FAULT_SETPOINT (1u << 4)  /* a setpoint outside cfg.ref_limit was submitted */
#define TAU_LOOP_FAULT_WATCHDOG (1u << 5)  /* no tau_loop_watchdog_feed() for watchdog_ticks */
#define TAU_LOOP_FAULT_ESTOP (1u << 6)     /* tau_loop_estop() */
#define TAU_LOOP_FAULT_CONFIG (1u << 7)    /* a controller failed to (re)initialise at a swap */

/* Status bits (telemetry.status): bits 0..7 are the controller's TAU_STATUS_* of this tick
 * (TAU_STATUS_SAT_OUT also when the loop clamp acted); loop bits from bit 8. */
#define TAU_LOOP_STATUS_ENABLED (1u << 8)   /* output stage enabled and controller running */
#define TAU_LOOP_STATUS_FAULT (1u << 9)     /* at least one fault bit latched */
#define TAU_LOOP_STATUS_SWAPPED (1u << 10)  /* a shadow config was applied at this tick */
#define TAU_LOOP_STATUS_SWAP_PENDING (1u << 11) /* a committed config waits for the next tick */
#define TAU_LOOP_STATUS_WDG_ARMED (1u << 12) /* the command watchdog is counting */
#define TAU_LOOP_STATUS_SP_HELD (1u << 13)  /* no setpoint submitted yet: holding the initial one */

/* Setpoint. Component scales: r[0] reference position [Q31 of pos_fs of the controlled axis],
 * r[1] its velocity [Q31 of vel_fs]; for the fblin controllers r[0..3] are z* = (h*, h*', h*'',
 * h*''') and r[4] = h*'''' in the tau_fblin_cfg_t z scales (feed-forward of the linear part).
 * Unused components must be 0. u_ff [Q31 of actuator full scale] is added to the controller
 * output before the clamp. */
typedef struct {
    tau_q31_t r[TAU_LOOP_REF_N];
    tau_q31_t u_ff;
} tau_loop_setpoint_t;

/* Per-controller configurations, by value so that a shadow config carries every gain. Only the
 * one selected by kind is used. (The tau_pd/tau_pr/tau_pid_tdf/tau_receptance members are added
 * together with those modules.) */
typedef struct {
    tau_fblin_cfg_t fblin; /* FBLIN_PR and FBLIN_FS: coordinates and linearising output */
    tau_fblin_fs_cfg_t fs; /* FBLIN_FS: full-state gains */
} tau_loop_ctrl_cfg_t;

typedef struct {
    /* ---- sensors */
    int32_t enc_offset[TAU_LOOP_N_ENC];   /* count at zero position [counts] */
    tau_gain_t enc_scale[TAU_LOOP_N_ENC]; /* counts -> Q31 position: pos = (count - offset) * scale */
    tau_gain_t vel_scale[TAU_LOOP_N_ENC]; /* Q31 position difference per tick -> Q31 velocity
                                             (= pos_fs / (vel_fs * T)) */
    tau_q31_t vel_alpha; /* velocity low-pass: v += alpha * (v_raw - v), Q31 in (0, 1]; 1 = none */
    tau_q31_t pos_limit[TAU_LOOP_N_ENC]; /* fault when |pos| > limit [Q31 of pos_fs] */
    tau_q31_t vel_limit[TAU_LOOP_N_ENC]; /* fault when |vel| > limit [Q31 of vel_fs] */
    uint8_t n_analog;                    /* analog channels read per tick (0..TAU_LOOP_N_ANALOG) */
    tau_q31_t analog_limit[TAU_LOOP_N_ANALOG]; /* fault when |analog| > limit */
    /* ---- setpoint */
    tau_q31_t ref_limit[TAU_LOOP_REF_N]; /* a submitted |r[i]| > ref_limit[i] faults */
    tau_q31_t u_ff_limit;                /* a submitted |u_ff| > u_ff_limit faults */
    /* ---- actuator */
    tau_q31_t u_min, u_max; /* clamp of the command [Q31 of actuator full scale], u_min <= u_max */
    /* ---- command watchdog */
    uint32_t watchdog_ticks; /* ticks without a feed before the watchdog fault; 0 = off */
    /* ---- controller */
    tau_loop_ctrl_t kind;
    uint8_t channel; /* encoder used by the single-axis controllers (PD, PR, PID_TDF) */
    tau_loop_ctrl_cfg_t ctrl;
} tau_loop_cfg_t;

/* One tick's record, published at the end of tau_loop_tick. */
typedef struct {
    uint32_t seq;                    /* tick number since init (wraps modulo 2^32) */
    uint32_t t_us;                   /* tau_hal_time_us() at the start of the tick [us] */
    tau_loop_setpoint_t sp;          /* setpoint used this tick */
    int32_t count[TAU_LOOP_N_ENC];   /* raw encoder counts */
    tau_q31_t pos[TAU_LOOP_N_ENC];   /* positions [Q31 of pos_fs] */
    tau_q31_t vel[TAU_LOOP_N_ENC];   /* velocities [Q31 of vel_fs] */
    tau_q31_t analog[TAU_LOOP_N_ANALOG]; /* analog readings (first n_analog valid) */
    tau_q31_t z[4];                  /* fblin coordinates (FBLIN_*), else (e, e', 0, 0) */
    tau_q31_t delayed[TAU_LOOP_N_DELAY]; /* delayed signals the controller used this tick */
    tau_q31_t u_raw;                 /* controller output + feed-forward, before the clamp */
    tau_q31_t u;                     /* command written to the actuator (0 when disabled/faulted) */
    uint32_t status;                 /* TAU_STATUS_* | TAU_LOOP_STATUS_* */
    uint32_t faults;                 /* latched TAU_LOOP_FAULT_* */
    uint32_t faults_new;             /* fault bits raised at this tick */
    uint8_t kind;                    /* tau_loop_ctrl_t in use */
} tau_loop_telemetry_t;

/* Caller-owned delay storage: TAU_LOOP_N_DELAY buffers, each a power-of-two capacity. */
typedef struct {
    int32_t *buf[TAU_LOOP_N_DELAY];
    uint32_t capacity[TAU_LOOP_N_DELAY];
} tau_loop_storage_t;

/* The loop object. Fields are private: use the functions below. */
typedef struct {
    tau_loop_cfg_t cfg[2];            /* double buffer: cfg[active] runs, the other is the shadow */
    tau_loop_storage_t storage;
    uint8_t active;                   /* [isr-owned] index of the running config */
    volatile uint8_t editing;         /* [thread-owned] 1 between cfg_begin and commit/abort */
    volatile uint32_t cfg_request;    /* [thread-owned] incremented by a successful commit */
    volatile uint32_t cfg_applied;    /* [isr-owned] cfg_request value last applied */
    tau_loop_setpoint_t sp[2];        /* double buffer */
    volatile uint8_t sp_next;         /* [thread-owned] index of the last submitted setpoint */
    volatile uint32_t sp_request;     /* [thread-owned] incremented by each submission */
    uint32_t sp_applied;              /* [isr-owned] */
    uint8_t sp_active;                /* [isr-owned] */
    volatile uint32_t sp_bad;         /* [thread-owned] incremented by an out-of-range setpoint */
    uint32_t sp_bad_seen;             /* [isr-owned] */
    volatile uint8_t enable_req;      /* [thread-owned] requested enable state */
    volatile uint32_t enable_seq;     /* [thread-owned] incremented by each tau_loop_enable */
    uint32_t enable_seen;             /* [isr-owned] */
    volatile uint32_t clear_req;      /* [thread-owned] incremented by tau_loop_clear_faults */
    uint32_t clear_seen;              /* [isr-owned] */
    volatile uint32_t estop_req;      /* [any] incremented by tau_loop_estop */
    uint32_t estop_seen;              /* [isr-owned] */
    volatile uint32_t wdg_feed;       /* [thread-owned] incremented by tau_loop_watchdog_feed */
    uint32_t wdg_feed_seen;           /* [isr-owned] */
    uint32_t wdg_count;               /* [isr-owned] ticks since the last feed while armed */
    bool enabled;                     /* [isr-owned] */
    bool ctrl_ready;                  /* [isr-owned] controller state initialised for cfg[active] */
    volatile uint32_t faults;         /* [isr-owned] latched fault bits */
    uint32_t seq;                     /* [isr-owned] tick counter */
    tau_q31_t pos_prev[TAU_LOOP_N_ENC];
    tau_q31_t vel[TAU_LOOP_N_ENC];
    bool have_prev;
    union {
        tau_fblin_t fblin;
    } ctrl;                           /* state of the running controller */
    tau_loop_telemetry_t telem[2];    /* double buffer */
    volatile uint32_t telem_seq[2];   /* [isr-owned] seq of telem[i], written after its data */
    volatile uint8_t telem_latest;    /* [isr-owned] index of the newest snapshot */
} tau_loop_t;

/* Fill *cfg with safe defaults: kind NONE, unit scales, limits at full scale, clamp +-1, the
 * watchdog at TAU_LOOP_WATCHDOG_DEFAULT_MS for a loop of period_us. */
void tau_loop_cfg_default(tau_loop_cfg_t *cfg, uint32_t period_us);

/* Check a config without applying it: TAU_OK, or TAU_ERR_RANGE / TAU_ERR_CONFIG naming the first
 * inconsistency (gains, limits, delays vs the storage capacities, kind). */
tau_err_t tau_loop_cfg_check(const tau_loop_t *loop, const tau_loop_cfg_t *cfg);

/* Initialise the loop disabled, fault-free, with *cfg active and both setpoint buffers zero;
 * `storage` buffers stay owned by the caller. Errors as tau_loop_cfg_check, TAU_ERR_NULL. [thread] */
tau_err_t tau_loop_init(tau_loop_t *loop, const tau_loop_cfg_t *cfg,
                        const tau_loop_storage_t *storage);

/* Run one control period. Call from the timer ISR (or the simulator), once per period. [isr] */
void tau_loop_tick(tau_loop_t *loop);

/* Shadow config to edit: a copy of the active config (or the pending one if a commit has not been
 * applied yet). The ISR does not swap until commit or abort. NULL if already editing. [thread] */
tau_loop_cfg_t *tau_loop_cfg_begin(tau_loop_t *loop);

/* Validate the shadow and request the swap at the next tick boundary; on error nothing is
 * requested and the edits are discarded at the next begin. Ends the edit either way. [thread] */
tau_err_t tau_loop_cfg_commit(tau_loop_t *loop);

/* End the edit without requesting a swap (the edits are discarded at the next begin). [thread] */
void tau_loop_cfg_abort(tau_loop_t *loop);

/* True while a committed config waits for the next tick. [thread] */
bool tau_loop_cfg_pending(const tau_loop_t *loop);

/* The active config (read-only; for the thread it may be swapped at any tick). [any] */
const tau_loop_cfg_t *tau_loop_cfg_active(const tau_loop_t *loop);

/* Submit a setpoint, used from the next tick on. A component beyond cfg.ref_limit / u_ff_limit
 * returns TAU_ERR_RANGE, is not used, and latches TAU_LOOP_FAULT_SETPOINT at the next tick. [thread] */
tau_err_t tau_loop_set_setpoint(tau_loop_t *loop, const tau_loop_setpoint_t *sp);

/* Request enable (true) or disable (false) at the next tick. Enabling resets the controller state
 * and arms the watchdog; it has no effect while a fault is latched. [thread] */
void tau_loop_enable(tau_loop_t *loop, bool on);

/* Feed the command watchdog (the CAN handler calls this for every valid command). [thread] */
void tau_loop_watchdog_feed(tau_loop_t *loop);

/* Latch TAU_LOOP_FAULT_ESTOP at the next tick. [any] */
void tau_loop_estop(tau_loop_t *loop);

/* Clear every latched fault at the next tick; the loop stays disabled until enabled. [thread] */
void tau_loop_clear_faults(tau_loop_t *loop);

/* Latched fault bits as of the last tick. [any] */
uint32_t tau_loop_faults(const tau_loop_t *loop);

/* Copy the newest telemetry snapshot: TAU_OK, or TAU_ERR_STATE if no tick has run yet or the copy
 * was torn twice in a row by the ISR. [thread] */
tau_err_t tau_loop_telemetry_read(const tau_loop_t *loop, tau_loop_telemetry_t *out);

/* Watchdog ticks for a timeout in ms at a loop period in us (rounded up, at least 1). [any] */
uint32_t tau_loop_watchdog_ticks(uint32_t timeout_ms, uint32_t period_us);

#endif /* TAU_LOOP_H */
