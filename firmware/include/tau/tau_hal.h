/* tau_hal.h — the hardware abstraction layer: everything the portable firmware asks of a target.
 *
 * One implementation per target lives in firmware/port/<target>/ (native = simulator HAL,
 * cortex-m4 = board HAL); the portable code in firmware/src/ calls only these functions, and
 * libtau.a contains none of them, so every image or test links exactly one implementation.
 * Unit tests in tests/firmware/ provide their own test double.
 *
 * Context: functions marked [isr] are called from the control-loop timer interrupt (tau_loop_tick)
 * and must not block; [thread] ones from the background/main context; [any] from both.
 * Channel arguments out of range return TAU_ERR_RANGE (or are ignored for void functions).
 *
 * Units: positions are raw encoder counts; analog values and the actuator command are Q31
 * fractions of the channel's full scale (the port documents the full scale in physical units).
 */
#ifndef TAU_HAL_H
#define TAU_HAL_H

#include <stdbool.h>
#include <stdint.h>

#include "tau/tau_err.h"
#include "tau/tau_fixed.h"

#define TAU_HAL_N_ENCODERS 2u /* quadrature encoder channels the loop reads */
#define TAU_HAL_N_ANALOG 4u   /* maximum optional analog channels */

/* ------------------------------------------------------------------ time */

/* Initialise clocks, pins and peripherals used below; called once before anything else. [thread] */
tau_err_t tau_hal_init(void);

/* Free-running microsecond counter, wraps modulo 2^32 (simulator: simulated time). [any] */
uint32_t tau_hal_time_us(void);

/* Start the periodic timer that calls tau_loop_tick() every period_us microseconds. [thread] */
tau_err_t tau_hal_timer_start(uint32_t period_us);

/* Stop the periodic timer; no tick runs after this returns. [thread] */
void tau_hal_timer_stop(void);

/* Enter a critical section (ISR masked); returns the state for tau_hal_critical_exit. [thread] */
uint32_t tau_hal_critical_enter(void);

/* Leave a critical section, restoring the state returned by tau_hal_critical_enter. [thread] */
void tau_hal_critical_exit(uint32_t state);

/* ------------------------------------------------------------------ sensors */

/* Latched count of quadrature encoder ch (0..TAU_HAL_N_ENCODERS-1), sign-extended to 32 bits
 * (4 counts per line); TAU_ERR_STATE on a sensor fault (illegal A/B transition, lost index,
 * disconnected), TAU_ERR_RANGE if the reading is invalid (simulator: non-finite plant state). [isr] */
tau_err_t tau_hal_encoder_read(uint8_t ch, int32_t *count);

/* The period's sample in one call, as the control loop's common path takes it: *t_us =
 * tau_hal_time_us(), then count[ch] as tau_hal_encoder_read(ch, &count[ch]) for ch = 0, 1 in
 * that order, with the same effects (a failed read leaves its count[ch] unwritten and clears
 * the port's error latch as that read would). Returns a mask: bit ch set where the read of
 * encoder ch did not return TAU_OK; 0 when both were read. A port reads the time base and both
 * counters here without a call per channel. [isr] */
uint32_t tau_hal_sense(uint32_t *t_us, int32_t count[TAU_HAL_N_ENCODERS]);

/* tau_hal_sense from the functions above, one call per channel: for a port with no faster way
 * (libtau provides it; tau_hal_sense may return it). [isr] */
uint32_t tau_hal_sense_reads(uint32_t *t_us, int32_t count[TAU_HAL_N_ENCODERS]);

/* Number of analog channels this port provides (0..TAU_HAL_N_ANALOG). [any] */
uint8_t tau_hal_analog_count(void);

/* Analog channel ch as a Q31 fraction of its full scale; TAU_ERR_RANGE for a missing channel or
 * an invalid (non-finite, over-range) reading, TAU_ERR_STATE on a converter fault. [isr] */
tau_err_t tau_hal_analog_read(uint8_t ch, tau_q31_t *value);

/* ------------------------------------------------------------------ actuator */

/* Command the actuator: Q31 fraction of full scale, torque command or PWM duty per port
 * (-1..1 maps to -full..+full); takes effect at the port's next update (one-period ZOH). [isr] */
void tau_hal_actuator_write(tau_q31_t cmd);

/* Gate the power stage: false forces zero torque / PWM outputs off whatever was written. [any] */
void tau_hal_actuator_enable(bool on);

/* ------------------------------------------------------------------ CAN */

#define TAU_HAL_CAN_FLAG_EXT (1u << 0) /* 29-bit identifier (else 11-bit) */
#define TAU_HAL_CAN_FLAG_RTR (1u << 1) /* remote transmission request */
#define TAU_HAL_CAN_FLAG_ERR (1u << 2) /* error frame (SocketCAN CAN_ERR_FLAG semantics) */

typedef struct {
    uint32_t id;     /* identifier: 11 bits, or 29 bits with TAU_HAL_CAN_FLAG_EXT */
    uint8_t dlc;     /* data length code, 0..8 (classic CAN) */
    uint8_t flags;   /* TAU_HAL_CAN_FLAG_* */
    uint8_t data[8]; /* payload; bytes beyond dlc are unspecified */
} tau_hal_can_frame_t;

/* Queue one frame for transmission; TAU_ERR_STATE if the TX queue is full, TAU_ERR_FORMAT for
 * dlc > 8 or an id too wide for its format. [any] */
tau_err_t tau_hal_can_send(const tau_hal_can_frame_t *frame);

/* Take one received frame without blocking: TAU_OK and *frame filled, or TAU_ERR_STATE when the
 * RX queue is empty. [thread] */
tau_err_t tau_hal_can_receive(tau_hal_can_frame_t *frame);

/* ------------------------------------------------------------------ fault and LED */

/* Drive the hardware fault output (brake / driver disable line / fault LED): true = fault. [any] */
void tau_hal_fault_set(bool active);

/* Set the status LEDs: bit i lights LED i (ports ignore bits they do not have). [any] */
void tau_hal_led_set(uint32_t mask);

#endif /* TAU_HAL_H */
