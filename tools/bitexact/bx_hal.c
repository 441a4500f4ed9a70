/* bx_hal.c — tau_hal.h fed from bit-exactness vectors, for the control-loop case.
 *
 * The same file is the HAL of the native harness and of the qemu mps2-an386 image: the loop
 * reads the encoder counts, sensor errors and time of the current input row (bx_hal_feed) and
 * its actuator, enable and fault-line writes are recorded (bx_hal_state) for the outputs. There
 * is no concurrency to protect here (the runner triggers each tick itself), so the critical
 * section only nests a counter that must return to zero.
 */
#include "bx_hal.h"

#include "tau/tau_hal.h"

static bx_hal_t hal;

void bx_hal_reset(void)
{
    bx_hal_t z = {0};
    hal = z;
}

void bx_hal_feed(int32_t count0, int32_t count1, uint32_t errs, uint32_t t_us)
{
    hal.count[0] = count0;
    hal.count[1] = count1;
    hal.enc_err = errs;
    hal.t_us = t_us;
}

const bx_hal_t *bx_hal_state(void)
{
    return &hal;
}

tau_err_t tau_hal_init(void)
{
    return TAU_OK;
}

uint32_t tau_hal_time_us(void)
{
    return hal.t_us;
}

tau_err_t tau_hal_timer_start(uint32_t period_us)
{
    if (period_us == 0u) {
        return TAU_ERR_RANGE;
    }
    hal.timer_period_us = period_us;
    return TAU_OK;
}

void tau_hal_timer_stop(void)
{
    hal.timer_period_us = 0;
}

uint32_t tau_hal_critical_enter(void)
{
    return hal.critical++;
}

void tau_hal_critical_exit(uint32_t state)
{
    hal.critical = state;
}

tau_err_t tau_hal_encoder_read(uint8_t ch, int32_t *count)
{
    if (ch >= TAU_HAL_N_ENCODERS) {
        return TAU_ERR_RANGE;
    }
    hal.enc_reads++;
    if ((hal.enc_err >> ch) & 1u) {
        return TAU_ERR_STATE;
    }
    *count = hal.count[ch];
    return TAU_OK;
}

uint32_t tau_hal_sense(uint32_t *t_us, int32_t count[TAU_HAL_N_ENCODERS])
{
    return tau_hal_sense_reads(t_us, count);
}

uint8_t tau_hal_analog_count(void)
{
    return 0;
}

tau_err_t tau_hal_analog_read(uint8_t ch, tau_q31_t *value)
{
    (void)ch;
    (void)value;
    return TAU_ERR_RANGE;
}

void tau_hal_actuator_write(tau_q31_t cmd)
{
    hal.act_cmd = cmd;
    hal.act_writes++;
}

void tau_hal_actuator_enable(bool on)
{
    hal.act_enabled = on;
}

tau_err_t tau_hal_can_send(const tau_hal_can_frame_t *frame)
{
    if (frame->dlc > 8u) {
        return TAU_ERR_FORMAT;
    }
    hal.can_tx++;
    return TAU_OK;
}

tau_err_t tau_hal_can_receive(tau_hal_can_frame_t *frame)
{
    (void)frame;
    return TAU_ERR_STATE;
}

void tau_hal_fault_set(bool active)
{
    hal.fault_line = active;
}

void tau_hal_led_set(uint32_t mask)
{
    hal.leds = mask;
}
