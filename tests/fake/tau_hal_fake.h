/* tau_hal_fake.h — the one test double of tau_hal.h, shared by the C unit tests and the fuzzer.
 *
 * Every HAL call reads or writes the global tau_hal_fake: a test sets the sensors, time and CAN
 * receive queue before a tick and inspects the actuator, fault line, LEDs and transmitted frames
 * after it. Nothing here simulates physics (the simulator's board is firmware/port/native).
 *
 * Transmitted frames are stored in order in tx[0..n_tx-1]; tx_total counts every accepted send
 * since the last reset, so a caller that consumes frames may set n_tx back to 0. A send is
 * refused with TAU_ERR_STATE while tx_full is set or the store is full, as a full TX mailbox is.
 */
#ifndef TAU_HAL_FAKE_H
#define TAU_HAL_FAKE_H

#include <stdbool.h>
#include <stdint.h>

#include "tau/tau_hal.h"

#define TAU_HAL_FAKE_TX_CAP 4096u /* frames kept until the caller consumes them */
#define TAU_HAL_FAKE_RX_CAP 64u   /* receive queue (power of two) */

typedef struct {
    /* time */
    uint32_t now_us;                         /* tau_hal_time_us() */
    uint32_t timer_period;                   /* last tau_hal_timer_start() [us]; 0 = stopped */
    uint32_t critical;                       /* critical-section nesting depth */
    /* sensors */
    int32_t count[TAU_HAL_N_ENCODERS];       /* encoder counts */
    tau_err_t enc_err[TAU_HAL_N_ENCODERS];   /* non-zero: what tau_hal_encoder_read returns */
    uint8_t n_analog;                        /* tau_hal_analog_count() */
    tau_q31_t analog[TAU_HAL_N_ANALOG];
    tau_err_t analog_err[TAU_HAL_N_ANALOG];
    /* actuator, fault line, LEDs */
    tau_q31_t cmd;                           /* last tau_hal_actuator_write() */
    uint32_t writes;                         /* actuator writes since reset */
    bool act_on;                             /* tau_hal_actuator_enable() state */
    bool fault;                              /* tau_hal_fault_set() state */
    uint32_t leds;
    /* CAN */
    tau_hal_can_frame_t tx[TAU_HAL_FAKE_TX_CAP];
    uint32_t n_tx;                           /* frames in tx[] */
    uint32_t tx_total;                       /* accepted sends since reset */
    bool tx_full;                            /* refuse every send (a full mailbox) */
    tau_hal_can_frame_t rx[TAU_HAL_FAKE_RX_CAP];
    uint32_t rx_head, rx_tail;               /* head = next write, tail = next read */
} tau_hal_fake_t;

extern tau_hal_fake_t tau_hal_fake;

/* Back to power-on: time 0, sensors 0 and healthy, no analog channel, actuator 0 and off, no
 * fault, CAN queues empty. Only counters and scalars are cleared (the frame stores are not
 * touched), so a reset costs the same however many frames were sent. */
void tau_hal_fake_reset(void);

/* Queue a frame for tau_hal_can_receive: TAU_OK, or TAU_ERR_STATE when the queue is full. */
tau_err_t tau_hal_fake_inject(const tau_hal_can_frame_t *f);

#endif /* TAU_HAL_FAKE_H */
