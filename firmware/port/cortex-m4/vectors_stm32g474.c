/* vectors_stm32g474.c — vector table of the STM32G474 target: the 16 Cortex-M4 core entries and
 * the device's 102 interrupt lines (RM0440 table 97). The port handles two of them: TIM6 (the
 * control-loop period, tau_loop_tick) and FDCAN1 line 0 (CAN reception); every other line
 * lands in Default_Handler. */
#include <stdint.h>

#include "g474.h"
#include "m4_core.h"

typedef void (*vector_t)(void);

/* Device handlers the port implements (board_hal.c). */
void TIM6_DAC_IRQHandler(void);
void FDCAN1_IT0_IRQHandler(void);

__attribute__((section(".isr_vector"), used)) const vector_t g474_vectors[16 + G474_N_IRQ] = {
    (vector_t)(uintptr_t)__stack_top,
    Reset_Handler,
    NMI_Handler,
    HardFault_Handler,
    MemManage_Handler,
    BusFault_Handler,
    UsageFault_Handler,
    0,
    0,
    0,
    0,
    SVC_Handler,
    DebugMon_Handler,
    0,
    PendSV_Handler,
    SysTick_Handler,
    [16 ... 16 + G474_IRQ_FDCAN1_IT0 - 1] = Default_Handler,
    [16 + G474_IRQ_FDCAN1_IT0] = FDCAN1_IT0_IRQHandler,
    [16 + G474_IRQ_FDCAN1_IT0 + 1 ... 16 + G474_IRQ_TIM6_DAC - 1] = Default_Handler,
    [16 + G474_IRQ_TIM6_DAC] = TIM6_DAC_IRQHandler,
    [16 + G474_IRQ_TIM6_DAC + 1 ... 16 + G474_N_IRQ - 1] = Default_Handler,
};
