/* tau_loop.h — the control loop the MCU timer ISR calls once per period.
 *
 * Each tick (tau_loop_tick, [isr] context):
 *   1. apply the thread's requests at the period boundary, in this order: config swap, setpoint
 *      swap, fault clear, estop, rejected-setpoint fault, enable/disable, watchdog feed;
 *   2. read both encoders (and cfg.n_analog analog channels) through tau_hal.h; convert counts to
 *      Q31 positions, estimate velocities (tau_vel); check every input against its range;
 *   3. if enabled and fault-free, run the configured controller (tau_loop_ctrl_t) on the
 *      measurement and the setpoint, add the feed-forward, clamp to [u_min, u_max]
 *      (TAU_STATUS_SAT_OUT); otherwise the command is 0;
 *   4. write the actuator; publish a telemetry snapshot (tau_loop_telemetry_t).
 *
 * Fault model: every fault bit latches, forces a zero actuator command, gates the power stage off
 * (tau_hal_actuator_enable(false)), raises tau_hal_fault_set(true) and disables the loop. Faults
 * are detected whether or not the loop is enabled (the watchdog only counts while enabled). Only
 * tau_loop_clear_faults() clears the latch (at the next tick); the loop then stays disabled until
 * tau_loop_enable(loop, true). A condition still present at that tick latches again.
 *
 * ISR/thread contract (single core; the ISR preempts the thread, never the reverse):
 *   - every [thread] function only writes request words that the ISR reads at the start of the
 *     next tick; the ISR never blocks and never waits for the thread;
 *   - configuration is double-buffered (active + shadow) with a request flag, plus a third slot
 *     for editing so that a rejected edit can never disturb a committed one:
 *     tau_loop_cfg_begin() returns the edit slot holding a copy of the newest config (the
 *     committed-but-not-yet-applied one if any, else the active one); the thread edits it;
 *     tau_loop_cfg_commit() validates it and, if valid, makes it the shadow and raises the
 *     request. The ISR swaps shadow and active only at the start of a tick, and never while the
 *     thread is between begin and commit/abort, so every tick runs on one whole config.
 *     Controllers whose structure is unchanged take the new gains through their set_cfg (history
 *     kept; PID bumpless); a new kind or a changed delay re-initialises the controller (history
 *     reset to 0, which costs one pass over its delay buffers in that tick);
 *   - the setpoint is double-buffered the same way (tau_loop_set_setpoint);
 *   - telemetry is double-buffered with a sequence number: tau_loop_telemetry_read() returns a
 *     consistent snapshot or TAU_ERR_STATE if the ISR overwrote it during the copy twice in a row;
 *   - the watchdog feed is a counter of its own (no request word): the next tick sees it.
 * In the simulator the same code runs in one thread, where the contract holds trivially.
 *
 * Scaling: positions are Q31 of a position full scale set by enc_scale, velocities Q31 of a
 * velocity full scale set by vel_scale; the actuator command is Q31 of the actuator full scale
 * (tau_hal_actuator_write). Setpoint components use the scales in tau_loop_setpoint_t.
 * Timing: the watchdog counts ticks, so its timeout is exact in periods (see docs/firmware.md).
 */
#ifndef TAU_LOOP_H
#define TAU_LOOP_H

#include <stdbool.h>
#include <stdint.h>

#include "tau/tau_delay.h"
#include "tau/tau_err.h"
#include "tau/tau_fblin.h"
#include "tau/tau_fixed.h"
#include "tau/tau_pd.h"
#include "tau/tau_pid_tdf.h"
#include "tau/tau_pr.h"
#include "tau/tau_receptance.h"
#include "tau/tau_vel.h"

#define TAU_LOOP_N_ENC 2u        /* encoder channels (= TAU_HAL_N_ENCODERS) */
#define TAU_LOOP_N_ANALOG 4u     /* maximum analog channels read per tick */
#define TAU_LOOP_N_DELAY 4u      /* caller-owned delay buffers shared by the controllers */
#define TAU_LOOP_REF_N 5u        /* reference and its first four derivatives */
#define TAU_LOOP_N_STATES 4u     /* states offered to PR: (pos0, vel0, pos1, vel1) errors */
#define TAU_LOOP_WATCHDOG_DEFAULT_MS 100u

/* Controller selected by tau_loop_cfg_t.kind. */
typedef enum {
    TAU_LOOP_CTRL_NONE = 0,       /* u = feed-forward only (open loop; identification) */
    TAU_LOOP_CTRL_PD = 1,         /* tau_pd on encoder `channel` */
    TAU_LOOP_CTRL_PR = 2,         /* tau_pr on the state error (pos0, vel0, pos1, vel1) */
    TAU_LOOP_CTRL_PID_TDF = 3,    /* tau_pid_tdf on encoder `channel` */
    TAU_LOOP_CTRL_FBLIN_PR = 4,   /* tau_fblin coordinates, tau_pr law, linearising output */
    TAU_LOOP_CTRL_FBLIN_FS = 5,   /* tau_fblin coordinates, full-state law u = -beta.e_z */
    TAU_LOOP_CTRL_RECEPTANCE = 6, /* tau_receptance on both encoders */
    TAU_LOOP_CTRL_COUNT
} tau_loop_ctrl_t;

/* Latched fault bits (tau_loop_faults(), telemetry.faults). */
#define TAU_LOOP_FAULT_SENSOR (1u << 0)    /* an encoder or analog read returned an error */
#define TAU_LOOP_FAULT_POS_RANGE (1u << 1) /* |position| beyond cfg.pos_limit */
#define TAU_LOOP_FAULT_VEL_RANGE (1u << 2) /* |velocity| beyond cfg.vel_limit, or saturated */
#define TAU_LOOP_FAULT_ANALOG_RANGE (1u << 3) /* |analog| beyond cfg.analog_limit, or NaN code */
#define TAU_LOOP_FAULT_SETPOINT (1u << 4)  /* a setpoint out of range or NaN was submitted */
#define TAU_LOOP_FAULT_WATCHDOG (1u << 5)  /* no tau_loop_watchdog_feed() for watchdog_ticks */
#define TAU_LOOP_FAULT_ESTOP (1u << 6)     /* tau_loop_estop() */
#define TAU_LOOP_FAULT_CONFIG (1u << 7)    /* a controller failed to (re)initialise at a swap */

/* Status bits (telemetry.status): bits 0..7 are the controller's TAU_STATUS_* of this tick
 * (TAU_STATUS_SAT_OUT also when the loop clamp acted); loop bits from bit 8. */
#define TAU_LOOP_STATUS_ENABLED (1u << 8)      /* output stage enabled, controller running */
#define TAU_LOOP_STATUS_FAULT (1u << 9)        /* at least one fault bit latched */
#define TAU_LOOP_STATUS_SWAPPED (1u << 10)     /* a committed config was applied at this tick */
#define TAU_LOOP_STATUS_SWAP_PENDING (1u << 11) /* a committed config waits (edit open) */
#define TAU_LOOP_STATUS_WDG_ARMED (1u << 12)   /* the command watchdog is counting */
#define TAU_LOOP_STATUS_SP_HELD (1u << 13)     /* no setpoint submitted yet: all zero */
#define TAU_LOOP_STATUS_VEL_PRIMING (1u << 14) /* velocity not measured yet (first tick) */

/* Setpoint. The meaning of r[] depends on the controller kind:
 *   PD, PID_TDF:    r[0] position, r[1] velocity of encoder `channel` (the PD acts on
 *                   (pos - r[0], vel - r[1]); the PID's alpha = pos - r[0]);
 *   PR, RECEPTANCE: the reference state (pos0*, vel0*, pos1*, vel1*) = r[0..3]; the controller
 *                   acts on x = (pos0 - r[0], vel0 - r[1], pos1 - r[2], vel1 - r[3])
 *                   (receptance: q = (x[0], x[2]), q' = (x[1], x[3]));
 *   FBLIN_*:        z* = (h*, h*', h*'', h*''') = r[0..3] in the tau_fblin z scales (P, W, Z3,
 *                   Z4) and r[4] = h*'''' in Z5, the feed-forward that makes e_z4' = u (Eq. 41);
 *   NONE:           unused.
 * Positions are Q31 of the position full scale, velocities Q31 of the velocity full scale.
 * Unused components should be 0. u_ff [Q31 of the actuator full scale] is added to the
 * controller output before the clamp (RECEPTANCE: through its own u_ff input).
 * A component equal to INT32_MIN is the NaN code (as on the CAN bus) and is rejected. */
typedef struct {
    tau_q31_t r[TAU_LOOP_REF_N];
    tau_q31_t u_ff;
} tau_loop_setpoint_t;

/* Per-controller configurations, by value so that a shadow config carries every gain. Only the
 * one(s) selected by kind are used and checked. Delay buffers: PD and PID_TDF use storage buffer
 * 0; PR and FBLIN_PR use buffers 0..tau_pr_lines()-1 (line l = l-th distinct delayed state);
 * RECEPTANCE uses buffer 0 for the velocity path and 1 for the displacement path. */
typedef struct {
    tau_pd_cfg_t pd;          /* PD */
    tau_pr_cfg_t pr;          /* PR (n_states <= 4, states as in tau_loop_setpoint_t) and
                                 FBLIN_PR (states e_z = z - z*, output in Z5) */
    tau_pid_tdf_cfg_t pid;    /* PID_TDF */
    tau_receptance_cfg_t rec; /* RECEPTANCE (n <= 2) */
    tau_fblin_cfg_t fblin;    /* FBLIN_PR and FBLIN_FS: coordinates and linearising output */
    tau_fblin_fs_cfg_t fs;    /* FBLIN_FS: full-state gains */
} tau_loop_ctrl_cfg_t;

typedef struct {
    /* ---- sensors */
    int32_t enc_offset[TAU_LOOP_N_ENC];   /* count at zero position [counts] */
    tau_gain_t enc_scale[TAU_LOOP_N_ENC]; /* counts -> Q31 position: pos = (count - offset) * scale
                                             (= 2^31 * rad_per_count / pos_fs), any valid shift */
    tau_gain_t vel_scale[TAU_LOOP_N_ENC]; /* counts per tick -> Q31 velocity (tau_vel scale:
                                             = 2^31 * rad_per_count / (vel_fs * T)) */
    tau_q31_t vel_alpha; /* velocity low-pass coefficient (tau_vel beta), Q31 in (0, 1];
                            TAU_Q31_MAX = no filter */
    tau_q31_t pos_limit[TAU_LOOP_N_ENC]; /* fault when |pos| > limit [Q31 of pos_fs]; checked on
                                            the exact (unsaturated) position */
    tau_q31_t vel_limit[TAU_LOOP_N_ENC]; /* fault when |vel| > limit [Q31 of vel_fs] */
    uint8_t n_analog;                    /* analog channels read per tick (0..TAU_LOOP_N_ANALOG) */
    tau_q31_t analog_limit[TAU_LOOP_N_ANALOG]; /* fault when |analog| > limit */
    /* ---- setpoint */
    tau_q31_t ref_limit[TAU_LOOP_REF_N]; /* a submitted |r[i]| > ref_limit[i] is rejected */
    tau_q31_t u_ff_limit;                /* a submitted |u_ff| > u_ff_limit is rejected */
    /* ---- actuator */
    tau_q31_t u_min, u_max; /* clamp of the command [Q31 of actuator full scale], u_min <= u_max */
    /* ---- command watchdog */
    uint32_t watchdog_ticks; /* ticks without a feed before the watchdog fault; 0 = off */
    /* ---- controller */
    tau_loop_ctrl_t kind;
    uint8_t channel; /* encoder used by the single-axis controllers (PD, PID_TDF) */
    tau_loop_ctrl_cfg_t ctrl;
} tau_loop_cfg_t;

/* One tick's record, published at the end of tau_loop_tick. */
typedef struct {
    uint32_t seq;                        /* tick number since init, first tick = 1 (wraps) */
    uint32_t t_us;                       /* tau_hal_time_us() at the start of the tick [us] */
    tau_loop_setpoint_t sp;              /* setpoint used this tick */
    int32_t count[TAU_LOOP_N_ENC];       /* raw encoder counts */
    tau_q31_t pos[TAU_LOOP_N_ENC];       /* positions [Q31 of pos_fs] */
    tau_q31_t vel[TAU_LOOP_N_ENC];       /* velocities [Q31 of vel_fs] */
    tau_q31_t analog[TAU_LOOP_N_ANALOG]; /* analog readings (first n_analog valid) */
    tau_q31_t z[4];                      /* controller input state: FBLIN_* z = (h, h', h'',
                                            h'''), PR/RECEPTANCE the error x, PD/PID (e, e', 0, 0) */
    tau_q31_t delayed[TAU_LOOP_N_DELAY]; /* delayed signals used this tick: PD the delayed force;
                                            PID alpha[n-N]; PR/FBLIN_PR each delayed term's
                                            state x_src[n-N_j]; RECEPTANCE the two delayed
                                            partial sums; 0 otherwise */
    tau_q31_t u_raw;                     /* controller output + feed-forward, before the clamp */
    tau_q31_t u;                         /* command written (0 when disabled or faulted) */
    uint32_t status;                     /* TAU_STATUS_* | TAU_LOOP_STATUS_* */
    uint32_t faults;                     /* latched TAU_LOOP_FAULT_* */
    uint32_t faults_new;                 /* fault bits raised at this tick */
    uint8_t kind;                        /* tau_loop_ctrl_t in use */
} tau_loop_telemetry_t;

/* Caller-owned delay storage: TAU_LOOP_N_DELAY buffers, each a power-of-two capacity (a NULL
 * buffer with capacity 0 is allowed for unused lines). */
typedef struct {
    int32_t *buf[TAU_LOOP_N_DELAY];
    uint32_t capacity[TAU_LOOP_N_DELAY];
} tau_loop_storage_t;

/* The active config's per-encoder constants of the tick's common path (derived at init and at
 * each config swap; see tau_loop.c). Private. */
typedef struct {
    int32_t clo;     /* smallest count whose exact position is within +-pos_limit */
    uint32_t cwidth; /* counts from clo on that are (0: no fast position for this config) */
    uint32_t bias_lo; /* bias = 2^(s-1) - enc_offset * m (two words): the position is the low */
    uint32_t bias_hi; /* word of (bias + count * m) >> s */
    int32_t m;       /* enc_scale mantissa */
    uint32_t mul;    /* 2^(32-s) */
    int32_t key_off; /* the enc_offset, enc_scale and pos_limit the window was derived from */
    tau_gain_t key_g;
    int32_t key_lim;
} tau_loop_enc_fast_t;

/* The loop object. Fields are private: use the functions below. [isr-owned] fields are written
 * only by tau_loop_tick, [thread-owned] ones only by the [thread] functions. The snapshots and
 * the words the tick's common path reads come first, within reach of one LDRD offset. */
typedef struct {
    tau_loop_telemetry_t telem[2];    /* double buffer; telem[i].seq is written after the rest
                                         of the snapshot (the reader's check word) */
    uint32_t seq;                     /* [isr-owned] tick counter */
    volatile uint32_t estop_req;      /* [any] incremented by tau_loop_estop */
    uint32_t estop_seen;              /* [isr-owned] */
    volatile uint32_t req_seq;        /* [thread-owned] incremented after every thread request
                                         but the watchdog feed (not estop, which any context
                                         may call) */
    uint32_t req_ack;                 /* [isr-owned] req_seen while the next tick may take the
                                         common path, else req_seen + 2^31 (see tau_loop.c) */
    volatile uint32_t wdg_start;      /* the tick the watchdog counts from: the tick that applies
                                         an enable writes its seq, tau_loop_watchdog_feed seq + 1
                                         (the next tick) in a critical section */
    uint32_t wdg_lim;                 /* [isr-owned] watchdog_ticks - 1 of the active config (0
                                         ticks: UINT32_MAX, never) */
    const tau_loop_setpoint_t *sp_cur; /* [isr-owned] &sp[sp_active] */
    int32_t u_min;                    /* [isr-owned] the active clamp: u_min and */
    uint32_t u_span;                  /* u_max - u_min */
    uint32_t st_fast;                 /* [isr-owned] the loop status bits of a common-path tick */
    const tau_loop_cfg_t *active;     /* [isr-owned] &cfg[slot_active] */
    volatile uint8_t telem_latest;    /* [isr-owned] index of the newest snapshot (1 before the
                                         first, so that one goes to telem[0]) */
    volatile uint8_t telem_valid;     /* [isr-owned] a snapshot has been published */
    uint8_t kind;                     /* [isr-owned] the active config's kind and channel */
    uint8_t channel;
    tau_loop_enc_fast_t encf[TAU_LOOP_N_ENC]; /* [isr-owned] the active config's fast constants */
    tau_vel_t vest[TAU_LOOP_N_ENC];   /* velocity estimators */
    tau_loop_setpoint_t sp[2];        /* double buffer */
    volatile bool enabled;            /* [isr-owned] */
    bool faulted_prev;                /* [isr-owned] the last snapshot carries fault bits */
    volatile uint32_t faults;         /* [isr-owned] latched fault bits */
    uint32_t req_seen;                /* [isr-owned] req_seq when every request was handled */
    struct {
        tau_pd_t pd;
        tau_pr_t pr;
        tau_pid_tdf_t pid;
        tau_receptance_t rec;
        tau_fblin_t fblin;
    } ctrl;                           /* [isr-owned] controller states (the active kind's) */
    volatile uint8_t slot_active;     /* swapped with slot_shadow by the ISR at a tick start */
    volatile uint8_t slot_shadow;     /* swapped with slot_edit by a successful commit */
    volatile uint8_t slot_edit;
    volatile uint8_t editing;         /* [thread-owned] 1 between cfg_begin and commit/abort */
    volatile uint32_t cfg_request;    /* [thread-owned] incremented by a successful commit */
    volatile uint32_t cfg_applied;    /* [isr-owned] cfg_request value last applied */
    volatile uint8_t sp_lock;         /* [thread-owned] 1 while writing the pending setpoint */
    volatile uint32_t sp_request;     /* [thread-owned] incremented by each submission */
    volatile uint8_t sp_active;       /* [isr-owned] */
    uint32_t sp_applied;              /* [isr-owned] */
    volatile uint32_t sp_bad;         /* [thread-owned] incremented by a rejected setpoint */
    uint32_t sp_bad_seen;             /* [isr-owned] */
    bool sp_held;                     /* [isr-owned] no setpoint applied since init */
    volatile uint8_t enable_req;      /* [thread-owned] requested enable state */
    volatile uint32_t enable_seq;     /* [thread-owned] incremented by each tau_loop_enable */
    uint32_t enable_seen;             /* [isr-owned] */
    volatile uint32_t clear_req;      /* [thread-owned] incremented by tau_loop_clear_faults */
    uint32_t clear_seen;              /* [isr-owned] */
    int64_t enc_bias[TAU_LOOP_N_ENC];  /* [isr-owned] 2^(s-1) of the active enc_scale (s >= 1) */
    uint32_t sp_gen;                  /* [isr-owned] setpoint swaps applied since init */
    uint32_t telem_sp_gen[2];         /* [isr-owned] sp_gen whose setpoint telem[i].sp holds */
    uint32_t enc_mul[TAU_LOOP_N_ENC];  /* [isr-owned] 2^(32-s) for s in [1, 32] (the position is
                                          then the rounded product narrowed by UMULL + MLA),
                                          else 0 */
    uint8_t enc_hshift[TAU_LOOP_N_ENC]; /* [isr-owned] s - 1 for s in [1, 32] (the fit check),
                                          s - 32 for s > 32 (the high word shifted), else 0xff */
    tau_vel_cfg_t vcfg[3][TAU_LOOP_N_ENC]; /* tau_vel configs derived from each cfg slot */
    tau_loop_storage_t storage;
    tau_loop_cfg_t cfg[3];            /* slots: active, shadow (pending), edit */
} tau_loop_t;

/* Fill *cfg with safe defaults: kind NONE, unit scales (1 count = 1 LSB of position, velocity in
 * counts per tick), no velocity filter, limits at full scale, clamp +-1, the watchdog at
 * TAU_LOOP_WATCHDOG_DEFAULT_MS for a loop of period_us; controller configs zeroed. */
void tau_loop_cfg_default(tau_loop_cfg_t *cfg, uint32_t period_us);

/* Check a config without applying it: TAU_OK, TAU_ERR_NULL, or the first error found
 * (TAU_ERR_RANGE / TAU_ERR_CONFIG / TAU_ERR_CAPACITY: kind, channel, limits, scales, the selected
 * controller's gains as its init would check them, its delays vs loop's storage capacities). */
tau_err_t tau_loop_cfg_check(const tau_loop_t *loop, const tau_loop_cfg_t *cfg);

/* Initialise the loop disabled, fault-free, with *cfg active and a zero setpoint; `storage`
 * buffers stay owned by the caller. Commands the actuator to 0 and gates it off. Errors:
 * TAU_ERR_NULL, TAU_ERR_CAPACITY (a storage capacity not a power of two), or those of
 * tau_loop_cfg_check. [thread] */
tau_err_t tau_loop_init(tau_loop_t *loop, const tau_loop_cfg_t *cfg,
                        const tau_loop_storage_t *storage);

/* Run one control period. Call from the timer ISR (or the simulator), once per period. [isr] */
void tau_loop_tick(tau_loop_t *loop);

/* Config to edit: a copy of the newest config (the committed one if not applied yet, else the
 * active one). The pointer is valid until commit/abort; the ISR does not swap meanwhile (keep
 * edits short: a committed config waits). NULL if already editing or loop is NULL. [thread] */
tau_loop_cfg_t *tau_loop_cfg_begin(tau_loop_t *loop);

/* Validate the edited config and request the swap at the next tick boundary; on error nothing is
 * requested (an earlier committed config stays pending) and the edits are discarded. Ends the
 * edit either way; TAU_ERR_STATE if no edit was open. [thread] */
tau_err_t tau_loop_cfg_commit(tau_loop_t *loop);

/* End the edit without requesting a swap (the edits are discarded). [thread] */
void tau_loop_cfg_abort(tau_loop_t *loop);

/* True while a committed config waits for the next tick. [thread] */
bool tau_loop_cfg_pending(const tau_loop_t *loop);

/* The active config (read-only; seen from the thread it may be swapped at any tick). [any] */
const tau_loop_cfg_t *tau_loop_cfg_active(const tau_loop_t *loop);

/* Submit a setpoint, used from the next tick on (the latest submission before a tick wins). A
 * component beyond the active cfg.ref_limit / u_ff_limit, or equal to INT32_MIN (NaN code),
 * returns TAU_ERR_RANGE, is not used, and latches TAU_LOOP_FAULT_SETPOINT at the next tick.
 * TAU_ERR_NULL for NULL arguments. [thread] */
tau_err_t tau_loop_set_setpoint(tau_loop_t *loop, const tau_loop_setpoint_t *sp);

/* Request enable (true) or disable (false) at the next tick. Enabling resets the controller state
 * and arms the watchdog; it has no effect while a fault is latched. [thread] */
void tau_loop_enable(tau_loop_t *loop, bool on);

/* Feed the command watchdog (the CAN handler calls this for every valid command): the count
 * restarts at the next tick. Masks the control interrupt for a few instructions. [thread] */
void tau_loop_watchdog_feed(tau_loop_t *loop);

/* Latch TAU_LOOP_FAULT_ESTOP at the next tick. [any] */
void tau_loop_estop(tau_loop_t *loop);

/* Clear every latched fault at the next tick; the loop stays disabled until enabled. [thread] */
void tau_loop_clear_faults(tau_loop_t *loop);

/* Latched fault bits as of the last tick. [any] */
uint32_t tau_loop_faults(const tau_loop_t *loop);

/* True if the loop is enabled as of the last tick. [any] */
bool tau_loop_enabled(const tau_loop_t *loop);

/* Copy the newest telemetry snapshot: TAU_OK, or TAU_ERR_STATE if no tick has run yet or the copy
 * was torn twice in a row by the ISR; TAU_ERR_NULL for NULL arguments. [thread] */
tau_err_t tau_loop_telemetry_read(const tau_loop_t *loop, tau_loop_telemetry_t *out);

/* Watchdog ticks for a timeout in ms at a loop period in us (rounded up, at least 1; 0 ms gives
 * 0 = off; period_us 0 gives 0). [any] */
uint32_t tau_loop_watchdog_ticks(uint32_t timeout_ms, uint32_t period_us);

#endif /* TAU_LOOP_H */
