/* tausim_fw.h — the firmware in the simulator's loop: tau_loop behind the simulated HAL.
 *
 * tausim_fw_ctrl() is a sim_ctrl_fn (sim/sim_runner.h). Each control period it plays the board:
 *   1. encoders: channel c reads plant coordinate enc_coord[c] as a count. With a real encoder
 *      (scenario encoder_cpr > 0) that is the runner's quantized count; with an ideal sensor it is
 *      round(q * counts_per_unit[c]), a virtual encoder fine enough not to matter (the host
 *      chooses counts_per_unit and the loop's enc_scale together). A non-finite coordinate makes
 *      the read fail with TAU_ERR_RANGE (the loop latches a sensor fault);
 *   2. analog channels (optional): channel i reads the rate of coordinate analog_coord[i] as Q31
 *      of analog_fs[i] (a tachometer), saturated;
 *   3. the setpoint: r[i] = ref[sp_src[i]] / sp_fs[i] in Q31 (sp_src[i] < 0: 0), and u_ff =
 *      u_ff / u_fs, submitted with tau_loop_set_setpoint() when it changes (the loop applies it
 *      at the start of the tick, as a setpoint sent from the thread just before the tick);
 *      skipped when sp_external is set (a driver whose setpoint arrives over CAN);
 *   4. tau_loop_tick();
 *   5. the command is act_cmd / 2^31 * u_fs while the HAL's power stage is enabled, else 0; the
 *      status is telemetry.status | (telemetry.faults << 16).
 * The simulated time (tau_hal_time_us) is k * period_us.
 */
#ifndef TAUSIM_FW_H
#define TAUSIM_FW_H

#include <stdint.h>

#include "sim_runner.h"
#include "tau/tau_loop.h"

#define TAUSIM_STATUS_FAULT_SHIFT 16 /* faults ride in bits 16..23 of the status column */

typedef struct {
    int32_t enc_coord[TAU_LOOP_N_ENC];    /* plant coordinate per encoder channel; -1 = none */
    double counts_per_unit[TAU_LOOP_N_ENC]; /* virtual encoder resolution [counts per rad or m] */
    int32_t n_analog;                     /* analog channels provided (0..TAU_LOOP_N_ANALOG) */
    int32_t analog_coord[TAU_LOOP_N_ANALOG]; /* coordinate whose rate channel i reads */
    double analog_fs[TAU_LOOP_N_ANALOG];  /* full scale of channel i [rad/s or m/s] */
    int32_t sp_src[TAU_LOOP_REF_N];       /* reference derivative feeding r[i]; -1 = zero */
    double sp_fs[TAU_LOOP_REF_N];         /* full scale of r[i] (units of that derivative) */
    double u_ff;                          /* constant feed-forward [plant input units] */
    double u_fs;                          /* actuator full scale [N, N·m or V] */
    uint32_t period_us;                   /* loop period [us] (time stamps) */
} tausim_fw_map_t;

typedef struct {
    tau_loop_t loop;
    tausim_fw_map_t map;
    int32_t *buf[TAU_LOOP_N_DELAY];
    tau_loop_setpoint_t sp_last;
    int sp_valid;
    int sp_external; /* 1: the setpoint comes from elsewhere (CAN); never submit one (init: 0) */
} tausim_fw_t;

/* Reset the HAL, size the delay storage for every delay in cfg (each line gets the smallest
 * power of two above the longest delay), initialise the loop with cfg and request enable.
 * Errors: TAU_ERR_CAPACITY (allocation failed), TAU_ERR_RANGE (a map entry out of range), or
 * tau_loop_init's error. On error nothing stays allocated. */
tau_err_t tausim_fw_init(tausim_fw_t *f, const tau_loop_cfg_t *cfg, const tausim_fw_map_t *map);

/* Release the delay storage. */
void tausim_fw_free(tausim_fw_t *f);

/* The sim_ctrl_fn; ctx is a tausim_fw_t. */
void tausim_fw_ctrl(void *ctx, const sim_sample_t *s, double *u, uint32_t *status);

#endif /* TAUSIM_FW_H */
