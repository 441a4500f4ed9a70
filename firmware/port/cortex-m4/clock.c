/* clock.c — STM32G474 clock tree: HSI16 -> PLL (M = 4, N = 85, R = 2) -> SYSCLK 170 MHz.
 *
 * RM0440 §6.2.7 and §5.1.5: above 150 MHz the core must be in range-1 boost mode, flash needs
 * 4 wait states at 170 MHz, and the switch to the PLL goes through an AHB prescaler of 2 for
 * at least 1 us so the current step stays within the regulator's limits.
 */
#include <stdint.h>

#include "board.h"
#include "g474.h"

#define READY_SPINS 200000u /* bounded waits: a clock that never comes up is an error */

static int32_t wait_set(volatile uint32_t *reg, uint32_t mask, uint32_t value)
{
    for (uint32_t i = 0; i < READY_SPINS; i++) {
        if ((*reg & mask) == value) {
            return 0;
        }
    }
    return -1;
}

static void spin(uint32_t n)
{
    for (volatile uint32_t i = 0; i < n; i++) {
    }
}

int32_t board_clock_init(void)
{
    RCC_APB1ENR1 |= RCC_APB1ENR1_PWR;
    (void)RCC_APB1ENR1;
    PWR_CR5 &= ~PWR_CR5_R1MODE; /* range 1 boost */

    RCC_CR |= RCC_CR_HSION;
    if (wait_set(&RCC_CR, RCC_CR_HSIRDY, RCC_CR_HSIRDY) != 0) {
        return -1;
    }

    FLASH_ACR = (FLASH_ACR & ~FLASH_ACR_LATENCY_MASK) | 4u | FLASH_ACR_PRFTEN | FLASH_ACR_ICEN |
                FLASH_ACR_DCEN;
    if (wait_set(&FLASH_ACR, FLASH_ACR_LATENCY_MASK, 4u) != 0) {
        return -1;
    }

    RCC_CR &= ~RCC_CR_PLLON;
    if (wait_set(&RCC_CR, RCC_CR_PLLRDY, 0u) != 0) {
        return -1;
    }
    /* 16 MHz / 4 = 4 MHz PLL input, x 85 = 340 MHz VCO, / 2 = 170 MHz on R. */
    RCC_PLLCFGR = RCC_PLLCFGR_SRC_HSI16 | RCC_PLLCFGR_M(4) | RCC_PLLCFGR_N(85) |
                  RCC_PLLCFGR_R_DIV2 | RCC_PLLCFGR_REN;
    RCC_CR |= RCC_CR_PLLON;
    if (wait_set(&RCC_CR, RCC_CR_PLLRDY, RCC_CR_PLLRDY) != 0) {
        return -1;
    }

    /* AHB / 2 during the switch, APB1 = APB2 = HCLK. */
    RCC_CFGR = (RCC_CFGR & ~(RCC_CFGR_HPRE_MASK | 3u | (7u << 8) | (7u << 11))) |
               RCC_CFGR_HPRE_DIV2 | RCC_CFGR_SW_PLL;
    if (wait_set(&RCC_CFGR, RCC_CFGR_SWS_MASK, RCC_CFGR_SWS_PLL) != 0) {
        return -1;
    }
    spin(200u); /* > 1 us at 85 MHz */
    RCC_CFGR &= ~RCC_CFGR_HPRE_MASK;
    return 0;
}
