/* tau_hal_sim.c — tau_hal.h for the simulator: sensors and actuator are variables the simulator
 * reads and writes (see tau_hal_sim.h). */
#include "tau_hal_sim.h"

#include <string.h>

#if defined(__GNUC__) || defined(__clang__)
#define TLS __thread
#else
#define TLS
#endif

static TLS tau_hal_sim_t hal;

tau_hal_sim_t *tau_hal_sim(void)
{
    return &hal;
}

void tau_hal_sim_reset(void)
{
    memset(&hal, 0, sizeof(hal));
}

void tau_hal_sim_can_attach(tau_socketcan_t *s)
{
    hal.can_sock = s;
}

/* ------------------------------------------------------------------ time */

tau_err_t tau_hal_init(void)
{
    hal.initialised = true;
    return TAU_OK;
}

uint32_t tau_hal_time_us(void)
{
    return hal.time_us;
}

tau_err_t tau_hal_timer_start(uint32_t period_us)
{
    if (period_us == 0u) {
        return TAU_ERR_RANGE;
    }
    hal.timer_period = period_us; /* the simulator calls tau_loop_tick itself, once per period */
    return TAU_OK;
}

void tau_hal_timer_stop(void)
{
    hal.timer_period = 0u;
}

uint32_t tau_hal_critical_enter(void)
{
    return hal.critical++;
}

void tau_hal_critical_exit(uint32_t state)
{
    hal.critical = state;
}

/* ------------------------------------------------------------------ sensors */

tau_err_t tau_hal_encoder_read(uint8_t ch, int32_t *count)
{
    if (ch >= TAU_HAL_N_ENCODERS || count == 0) {
        return TAU_ERR_RANGE;
    }
    if (hal.enc_err[ch] != TAU_OK) {
        return hal.enc_err[ch];
    }
    *count = hal.enc[ch];
    return TAU_OK;
}

uint32_t tau_hal_sense(uint32_t *t_us, int32_t count[TAU_HAL_N_ENCODERS])
{
    return tau_hal_sense_reads(t_us, count);
}

uint8_t tau_hal_analog_count(void)
{
    return hal.n_analog;
}

tau_err_t tau_hal_analog_read(uint8_t ch, tau_q31_t *value)
{
    if (ch >= hal.n_analog || ch >= TAU_HAL_N_ANALOG || value == 0) {
        return TAU_ERR_RANGE;
    }
    if (hal.analog_err[ch] != TAU_OK) {
        return hal.analog_err[ch];
    }
    *value = hal.analog[ch];
    return TAU_OK;
}

/* ------------------------------------------------------------------ actuator */

void tau_hal_actuator_write(tau_q31_t cmd)
{
    hal.act_cmd = cmd;
    hal.act_writes++;
}

void tau_hal_actuator_enable(bool on)
{
    hal.act_enabled = on;
}

/* ------------------------------------------------------------------ CAN */

static tau_err_t frame_check(const tau_hal_can_frame_t *f)
{
    if (f->dlc > 8u) {
        return TAU_ERR_FORMAT;
    }
    const uint32_t max_id = (f->flags & TAU_HAL_CAN_FLAG_EXT) ? 0x1FFFFFFFu : 0x7FFu;
    return (f->id > max_id) ? TAU_ERR_FORMAT : TAU_OK;
}

static tau_err_t q_push(tau_hal_can_frame_t *q, uint32_t *head, uint32_t tail,
                        const tau_hal_can_frame_t *f)
{
    if (*head - tail >= TAU_HAL_SIM_CAN_QUEUE) {
        return TAU_ERR_STATE;
    }
    q[*head & (TAU_HAL_SIM_CAN_QUEUE - 1u)] = *f;
    (*head)++;
    return TAU_OK;
}

static tau_err_t q_pop(const tau_hal_can_frame_t *q, uint32_t head, uint32_t *tail,
                       tau_hal_can_frame_t *f)
{
    if (head == *tail) {
        return TAU_ERR_STATE;
    }
    *f = q[*tail & (TAU_HAL_SIM_CAN_QUEUE - 1u)];
    (*tail)++;
    return TAU_OK;
}

tau_err_t tau_hal_can_send(const tau_hal_can_frame_t *frame)
{
    if (frame == 0) {
        return TAU_ERR_NULL;
    }
    tau_err_t err = frame_check(frame);
    if (err != TAU_OK) {
        return err;
    }
    if (hal.can_sock) {
        return tau_socketcan_send(hal.can_sock, frame);
    }
    return q_push(hal.tx, &hal.tx_head, hal.tx_tail, frame);
}

tau_err_t tau_hal_can_receive(tau_hal_can_frame_t *frame)
{
    if (frame == 0) {
        return TAU_ERR_NULL;
    }
    if (hal.can_sock) {
        return tau_socketcan_recv(hal.can_sock, frame);
    }
    return q_pop(hal.rx, hal.rx_head, &hal.rx_tail, frame);
}

tau_err_t tau_hal_sim_can_inject(const tau_hal_can_frame_t *f)
{
    tau_err_t err = frame_check(f);
    if (err != TAU_OK) {
        return err;
    }
    return q_push(hal.rx, &hal.rx_head, hal.rx_tail, f);
}

tau_err_t tau_hal_sim_can_collect(tau_hal_can_frame_t *f)
{
    return q_pop(hal.tx, hal.tx_head, &hal.tx_tail, f);
}

/* ------------------------------------------------------------------ fault and LED */

void tau_hal_fault_set(bool active)
{
    hal.fault = active;
}

void tau_hal_led_set(uint32_t mask)
{
    hal.leds = mask;
}
