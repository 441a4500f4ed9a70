/* main.c — the STM32G474 application: the control loop on the TIM6 interrupt, the CAN command
 * handler in the background.
 *
 *   reset -> tau_hal_init (clocks, pins, peripherals) -> tau_loop_init (disabled, safe defaults)
 *         -> tau_can_init (node BOARD_CAN_NODE) -> TIM6 every BOARD_LOOP_PERIOD_US:
 *   [isr]     TIM6_DAC_IRQHandler -> tau_loop_tick(&board_loop)
 *   [thread]  tau_can_poll (commands, parameters, heartbeat, telemetry), then sleep until the
 *             next interrupt.
 * The loop starts disabled with kind NONE; the host configures and enables it over CAN. If the
 * hardware does not come up, the fault line stays asserted and nothing runs.
 */
#include <stdint.h>

#include "board.h"
#include "m4_core.h"
#include "tau/tau_hal.h"
#include "tau/tau_loop.h"
#include "tau_modules.h" /* generated: which firmware/src modules exist */

#if defined(TAU_HAVE_tau_can)
#include "tau/tau_can.h"
#endif

tau_loop_t board_loop; /* board.h: the TIM6 interrupt ticks it */
static tau_loop_cfg_t loop_cfg;
static int32_t delay_buf[TAU_LOOP_N_DELAY][BOARD_DELAY_CAPACITY];
#if defined(TAU_HAVE_tau_can)
static tau_can_t can;
static tau_can_cfg_t can_cfg;
/* The image identity answered on Version (sections.ld, image_id.sh): the GNU build-id note has a
 * 16-byte header (namesz, descsz, type, "GNU\0") before the 20-byte id. */
extern const uint8_t __build_id_note[];
extern const uint8_t __code_sha256[];
static const tau_can_version_t image_version = { &__build_id_note[16], __code_sha256 };
#endif

static void halt(void)
{
    tau_hal_fault_set(true);
    m4_disable_irq();
    for (;;) {
        m4_wfi();
    }
}

int main(void)
{
    if (tau_hal_init() != TAU_OK) {
        halt();
    }
    tau_loop_cfg_default(&loop_cfg, BOARD_LOOP_PERIOD_US);
    tau_loop_storage_t storage;
    for (uint32_t i = 0; i < TAU_LOOP_N_DELAY; i++) {
        storage.buf[i] = delay_buf[i];
        storage.capacity[i] = BOARD_DELAY_CAPACITY;
    }
    if (tau_loop_init(&board_loop, &loop_cfg, &storage) != TAU_OK) {
        halt();
    }
#if defined(TAU_HAVE_tau_can)
    tau_can_cfg_default(&can_cfg, BOARD_CAN_NODE, BOARD_LOOP_PERIOD_US);
    can_cfg.version = &image_version;
    if (tau_can_init(&can, &can_cfg, &board_loop) != TAU_OK) {
        halt();
    }
#endif
    tau_hal_fault_set(false);
    if (tau_hal_timer_start(BOARD_LOOP_PERIOD_US) != TAU_OK) {
        halt();
    }
    for (;;) {
#if defined(TAU_HAVE_tau_can)
        tau_can_poll(&can);
#endif
        tau_hal_led_set((tau_loop_faults(&board_loop) != 0u) ? 2u : 1u);
        m4_wfi(); /* woken by the next tick or CAN frame */
    }
}

