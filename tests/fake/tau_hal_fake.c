/* tau_hal_fake.c — the test double of tau_hal.h (see tau_hal_fake.h). */
#include "tau_hal_fake.h"

#include <stddef.h>

tau_hal_fake_t tau_hal_fake;

void tau_hal_fake_reset(void)
{
    tau_hal_fake_t *h = &tau_hal_fake;
    h->now_us = 0u;
    h->timer_period = 0u;
    h->critical = 0u;
    for (unsigned c = 0; c < TAU_HAL_N_ENCODERS; c++) {
        h->count[c] = 0;
        h->enc_err[c] = TAU_OK;
    }
    h->n_analog = 0u;
    for (unsigned c = 0; c < TAU_HAL_N_ANALOG; c++) {
        h->analog[c] = 0;
        h->analog_err[c] = TAU_OK;
    }
    h->cmd = 0;
    h->writes = 0u;
    h->act_on = false;
    h->fault = false;
    h->leds = 0u;
    h->n_tx = 0u;
    h->tx_total = 0u;
    h->tx_full = false;
    h->rx_head = h->rx_tail = 0u;
}

tau_err_t tau_hal_fake_inject(const tau_hal_can_frame_t *f)
{
    tau_hal_fake_t *h = &tau_hal_fake;
    if (h->rx_head - h->rx_tail >= TAU_HAL_FAKE_RX_CAP) {
        return TAU_ERR_STATE;
    }
    h->rx[h->rx_head++ & (TAU_HAL_FAKE_RX_CAP - 1u)] = *f;
    return TAU_OK;
}

/* ------------------------------------------------------------------ time */

tau_err_t tau_hal_init(void)
{
    return TAU_OK;
}

uint32_t tau_hal_time_us(void)
{
    return tau_hal_fake.now_us;
}

tau_err_t tau_hal_timer_start(uint32_t period_us)
{
    if (period_us == 0u) {
        return TAU_ERR_RANGE;
    }
    tau_hal_fake.timer_period = period_us;
    return TAU_OK;
}

void tau_hal_timer_stop(void)
{
    tau_hal_fake.timer_period = 0u;
}

uint32_t tau_hal_critical_enter(void)
{
    return tau_hal_fake.critical++;
}

void tau_hal_critical_exit(uint32_t state)
{
    tau_hal_fake.critical = state;
}

/* ------------------------------------------------------------------ sensors */

tau_err_t tau_hal_encoder_read(uint8_t ch, int32_t *count)
{
    if (ch >= TAU_HAL_N_ENCODERS || count == NULL) {
        return TAU_ERR_RANGE;
    }
    if (tau_hal_fake.enc_err[ch] != TAU_OK) {
        return tau_hal_fake.enc_err[ch];
    }
    *count = tau_hal_fake.count[ch];
    return TAU_OK;
}

uint32_t tau_hal_sense(uint32_t *t_us, int32_t count[TAU_HAL_N_ENCODERS])
{
    return tau_hal_sense_reads(t_us, count);
}

uint8_t tau_hal_analog_count(void)
{
    return tau_hal_fake.n_analog;
}

tau_err_t tau_hal_analog_read(uint8_t ch, tau_q31_t *value)
{
    if (ch >= TAU_HAL_N_ANALOG || value == NULL) {
        return TAU_ERR_RANGE;
    }
    if (tau_hal_fake.analog_err[ch] != TAU_OK) {
        return tau_hal_fake.analog_err[ch];
    }
    *value = tau_hal_fake.analog[ch];
    return TAU_OK;
}

/* ------------------------------------------------------------------ actuator, fault, LEDs */

void tau_hal_actuator_write(tau_q31_t cmd)
{
    tau_hal_fake.cmd = cmd;
    tau_hal_fake.writes++;
}

void tau_hal_actuator_enable(bool on)
{
    tau_hal_fake.act_on = on;
}

void tau_hal_fault_set(bool active)
{
    tau_hal_fake.fault = active;
}

void tau_hal_led_set(uint32_t mask)
{
    tau_hal_fake.leds = mask;
}

/* ------------------------------------------------------------------ CAN */

tau_err_t tau_hal_can_send(const tau_hal_can_frame_t *frame)
{
    tau_hal_fake_t *h = &tau_hal_fake;
    if (frame == NULL) {
        return TAU_ERR_NULL;
    }
    if (h->tx_full || h->n_tx >= TAU_HAL_FAKE_TX_CAP) {
        return TAU_ERR_STATE;
    }
    h->tx[h->n_tx++] = *frame;
    h->tx_total++;
    return TAU_OK;
}

tau_err_t tau_hal_can_receive(tau_hal_can_frame_t *frame)
{
    tau_hal_fake_t *h = &tau_hal_fake;
    if (frame == NULL) {
        return TAU_ERR_NULL;
    }
    if (h->rx_head == h->rx_tail) {
        return TAU_ERR_STATE;
    }
    *frame = h->rx[h->rx_tail++ & (TAU_HAL_FAKE_RX_CAP - 1u)];
    return TAU_OK;
}
