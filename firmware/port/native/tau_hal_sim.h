/* tau_hal_sim.h — the simulator's side of the native HAL (firmware/port/native/tau_hal_sim.c).
 *
 * The firmware calls tau_hal.h; the simulator (or a native driver process) sets what the sensors
 * read and collects what the firmware wrote through the functions here. All HAL state is one
 * instance per thread (GCC/Clang __thread), so independent simulations may run in parallel
 * threads; within a thread there is one "board".
 *
 * Full scales of this port: encoders are raw counts (the loop's enc_scale maps them to Q31); the
 * actuator command and the analog channels are Q31 fractions of full scales that the simulator
 * chooses per run (tausim_fw_t in tausim_fw.h holds them).
 *
 * CAN: by default an in-memory loopback pair of queues (TX frames are collected for the
 * simulator, RX frames are injected by it); tau_hal_sim_can_attach() routes both to a SocketCAN
 * socket instead (tau_socketcan.h), for the native driver on vcan/can.
 */
#ifndef TAU_HAL_SIM_H
#define TAU_HAL_SIM_H

#include <stdbool.h>
#include <stdint.h>

#include "tau/tau_hal.h"
#include "tau_socketcan.h"

#define TAU_HAL_SIM_CAN_QUEUE 64u /* frames per direction (power of two) */

typedef struct {
    /* time */
    uint32_t time_us;       /* tau_hal_time_us() */
    uint32_t timer_period;  /* last tau_hal_timer_start() period [us]; 0 = stopped */
    uint32_t critical;      /* critical-section nesting depth */
    bool initialised;
    /* sensors (set by the simulator before each tick) */
    int32_t enc[TAU_HAL_N_ENCODERS];
    tau_err_t enc_err[TAU_HAL_N_ENCODERS]; /* what tau_hal_encoder_read returns */
    uint8_t n_analog;
    tau_q31_t analog[TAU_HAL_N_ANALOG];
    tau_err_t analog_err[TAU_HAL_N_ANALOG];
    /* actuator (read by the simulator after each tick) */
    tau_q31_t act_cmd;     /* last tau_hal_actuator_write() */
    bool act_enabled;      /* tau_hal_actuator_enable() state */
    uint32_t act_writes;   /* number of writes since reset */
    /* fault and LEDs */
    bool fault;
    uint32_t leds;
    /* CAN */
    tau_socketcan_t *can_sock; /* non-NULL: frames go through SocketCAN */
    tau_hal_can_frame_t tx[TAU_HAL_SIM_CAN_QUEUE], rx[TAU_HAL_SIM_CAN_QUEUE];
    uint32_t tx_head, tx_tail, rx_head, rx_tail; /* head = next write, tail = next read */
} tau_hal_sim_t;

/* This thread's HAL state. */
tau_hal_sim_t *tau_hal_sim(void);

/* Reset the HAL state: time 0, sensors 0 and healthy, no analog channel, actuator 0 and gated
 * off, CAN queues empty and detached. */
void tau_hal_sim_reset(void);

/* Route CAN through a SocketCAN socket (NULL: back to the in-memory queues). */
void tau_hal_sim_can_attach(tau_socketcan_t *s);

/* Inject a frame that the firmware will receive: TAU_OK, or TAU_ERR_STATE if the RX queue is
 * full, TAU_ERR_FORMAT for dlc > 8. */
tau_err_t tau_hal_sim_can_inject(const tau_hal_can_frame_t *f);

/* Take a frame the firmware sent: TAU_OK, or TAU_ERR_STATE if none. */
tau_err_t tau_hal_sim_can_collect(tau_hal_can_frame_t *f);

#endif /* TAU_HAL_SIM_H */
