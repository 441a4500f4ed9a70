/* board.h — the generic motor-driver board this port targets (STM32G474, 170 MHz): pin map,
 * actuator mode and full scales. One place to edit for another board of the same MCU.
 *
 * Pins (STM32G474 alternate functions, RM0440 / datasheet DS12288 table 13):
 *   encoder 0   TIM2 CH1/CH2  PA0/PA1 (AF1)   32-bit counter, quadrature x4
 *   encoder 1   TIM4 CH1/CH2  PB6/PB7 (AF2)   16-bit counter, extended to 32 bits in software
 *   PWM         TIM1 CH1/CH1N PA8/PA7, CH2/CH2N PA9/PB0 (AF6): full H-bridge, 20 kHz
 *               centre-aligned, complementary with dead time
 *   torque cmd  DAC1 OUT1 PA4 (analog): +-full scale around mid-code, for a current-mode amplifier
 *   CAN         FDCAN1 RX/TX  PA11/PA12 (AF9), classic CAN 1 Mbit/s
 *   enable      PB12 output, high = power stage enabled
 *   fault       PB13 output, high = fault (brake / driver disable line)
 *   LEDs        PC6 (bit 0), PC7 (bit 1)
 */
#ifndef TAU_BOARD_H
#define TAU_BOARD_H

#include <stdint.h>

#include "tau/tau_loop.h"

#define BOARD_SYSCLK_HZ 170000000u /* SYSCLK = HCLK = PCLK1 = PCLK2 [Hz] */
#define BOARD_PWM_HZ 20000u        /* PWM carrier [Hz] */
#define BOARD_PWM_DEADTIME_NS 200u /* bridge dead time [ns] */
#define BOARD_CAN_BITRATE 1000000u /* [bit/s] */

/* The actuator command (tau_hal_actuator_write, Q31 of full scale) drives either the bridge
 * duty (full scale = the DC bus voltage) or the analog torque command (full scale = the
 * amplifier's rated torque at DAC full scale). */
#define BOARD_ACT_PWM 0u
#define BOARD_ACT_TORQUE_DAC 1u
extern const uint8_t board_actuator_mode;

/* Control loop: period, node, delay storage (two lines of BOARD_DELAY_CAPACITY samples: 4.1 s at 1 kHz). */
#define BOARD_LOOP_PERIOD_US 1000u
#define BOARD_CAN_NODE 1u
#define BOARD_DELAY_CAPACITY 4096u /* per buffer; TAU_LOOP_N_DELAY buffers */

/* The control loop: main.c owns and initialises it; the TIM6 interrupt calls tau_loop_tick on it
 * once per control period (the handler ticks it directly: no call in between). */
extern tau_loop_t board_loop;

/* Clock tree: HSI16 -> PLL -> 170 MHz in range-1 boost mode, flash wait states set first.
 * Returns 0, or -1 if an oscillator or the PLL did not become ready. */
int32_t board_clock_init(void);

#endif /* TAU_BOARD_H */
