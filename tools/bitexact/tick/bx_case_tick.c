/* bx_case_tick.c — the whole control interrupt as the STM32G474 board runs it, under qemu.
 *
 * The image (tauctl-tick.elf, make bench-tick) links the board's HAL (board_hal.c, clock.c) with
 * its peripheral buses moved into RAM (g474_ram.h), the firmware library and this case. Each
 * step is one control period; the harness first writes what the hardware would hold (encoder
 * counters, the time base, the TIM6 update flag), then measures three windows, each between two
 * bx_mark() calls:
 *   1. the thread's requests of the row: enable, setpoint, watchdog feed, and the gain swap
 *      (tau_loop_cfg_begin ... tau_loop_cfg_commit; the edit in between is harness code, not
 *      counted);
 *   2. the interrupt: TIM6_DAC_IRQHandler -> tau_loop_tick(&board_loop), reading the
 *      encoders and writing the PWM compare registers through board_hal.c;
 *   3. the thread's telemetry read (tau_loop_telemetry_read).
 *
 * params: the loop layout of bx_loop_cfg.h.
 * in (10): count0, count1, events (bx_case_loop.c's bits: 1 enable, 2 disable, 16 gain swap,
 *          32 watchdog feed, 64 setpoint), r[0..4], u_ff, t_us
 * out (5): telemetry u, status, faults, seq, telemetry read error (-err)
 */
#include "board.h"
#include "bx_case.h"
#include "bx_loop_cfg.h"
#include "g474.h"
#include "tau/tau_loop.h"

void TIM6_DAC_IRQHandler(void);

typedef struct {
    tau_loop_cfg_t cfg;
    int32_t num, den;
} tick_case_t;

typedef char bx_tick_fits[(sizeof(tick_case_t) <= BX_STATE_BYTES) ? 1 : -1];

/* main.c's loop object (board.h), which the board's TIM6 handler ticks: this case's loop. */
tau_loop_t board_loop;

static tau_err_t tick_init(void *state, const int32_t *p, uint32_t *state_bytes)
{
    tick_case_t *s = state;
    tau_loop_cfg_default(&s->cfg, BOARD_LOOP_PERIOD_US);
    uint32_t cap = bx_loop_cfg_from(&s->cfg, p);
    s->num = p[38];
    s->den = p[39];
    tau_loop_storage_t st;
    for (uint32_t i = 0; i < TAU_LOOP_N_DELAY; i++) {
        st.buf[i] = bx_arena_take(cap);
        st.capacity[i] = cap;
    }
    *state_bytes = (uint32_t)sizeof(tau_loop_t);
    return tau_loop_init(&board_loop, &s->cfg, &st);
}

static void tick_step(void *state, const int32_t *in, int32_t *out)
{
    tick_case_t *s = state;
    uint32_t ev = (uint32_t)in[2];
    /* the hardware's state at this period's update event */
    TIM_SR(TIM2_BASE) = 0;
    TIM_SR(TIM4_BASE) = 0;
    TIM_CNT(TIM2_BASE) = (uint32_t)in[0];
    TIM_CNT(TIM4_BASE) = (uint32_t)(uint16_t)in[1];
    TIM_CNT(TIM5_BASE) = (uint32_t)in[9];
    TIM_SR(TIM6_BASE) = TIM_SR_UIF;

    bx_mark();
    if (ev & 1u) {
        tau_loop_enable(&board_loop, true);
    }
    if (ev & 2u) {
        tau_loop_enable(&board_loop, false);
    }
    if (ev & 16u) {
        tau_loop_cfg_t *sh = tau_loop_cfg_begin(&board_loop);
        if (sh != NULL) {
            bx_loop_cfg_scale(sh, s->num, s->den);
            (void)tau_loop_cfg_commit(&board_loop);
        }
    }
    if (ev & 32u) {
        tau_loop_watchdog_feed(&board_loop);
    }
    if (ev & 64u) {
        tau_loop_setpoint_t sp = {.r = {in[3], in[4], in[5], in[6], in[7]}, .u_ff = in[8]};
        (void)tau_loop_set_setpoint(&board_loop, &sp);
    }
    bx_mark();

    bx_mark();
    TIM6_DAC_IRQHandler();
    bx_mark();

    tau_loop_telemetry_t t;
    bx_mark();
    tau_err_t err = tau_loop_telemetry_read(&board_loop, &t);
    bx_mark();
    out[0] = t.u;
    out[1] = (int32_t)t.status;
    out[2] = (int32_t)t.faults;
    out[3] = (int32_t)t.seq;
    out[4] = -err;
}

const bx_case_t bx_case_tick = {"tick", BX_LOOP_N_PARAMS, 10, 5, tick_init, tick_step};

/* The case table of this image: the tick case only (bx_cases.c's table is compiled out). */
const bx_case_t *const bx_case_list[] = {&bx_case_tick, NULL};
