/* board_hal.c — tau_hal.h for the STM32G474 motor-driver board (board.h): clocks, the
 * control-period timer, two quadrature encoders, the actuator (H-bridge PWM or analog torque
 * command), FDCAN1, fault line and LEDs. Register-level code stays in this file; the portable
 * firmware sees only tau_hal.h.
 *
 * Interrupts: TIM6 (control period) at priority 0x20 preempts FDCAN1 reception at 0x80, so
 * reception never delays a control tick by more than the entry of one ISR.
 */
#include <stdbool.h>
#include <stdint.h>

#include "board.h"
#include "g474.h"
#include "m4_core.h"
#include "tau/tau_hal.h"

void TIM6_DAC_IRQHandler(void);
void FDCAN1_IT0_IRQHandler(void);

const uint8_t board_actuator_mode = BOARD_ACT_PWM;

#define PRIO_CONTROL 0x20u
#define PRIO_CAN 0x80u
#define TIMER_HZ 1000000u /* TIM5 (time base) and TIM6 (period) count microseconds */
#define PWM_ARR (BOARD_SYSCLK_HZ / (2u * BOARD_PWM_HZ)) /* centre-aligned: up + down */
#define PWM_DTG ((BOARD_PWM_DEADTIME_NS * (BOARD_SYSCLK_HZ / 1000000u) + 999u) / 1000u)
#define CAN_RX_RING 32u /* power of two */
#define CAN_INIT_SPINS 1000000u

typedef char board_pwm_fits[(PWM_ARR <= 0xFFFFu && PWM_DTG <= 127u) ? 1 : -1];
/* 170 MHz / 10 = 17 MHz = 17 time quanta per bit at 1 Mbit/s: 1 + 13 + 3, sample point 82 %. */
typedef char board_can_timing_ok[(BOARD_SYSCLK_HZ / 10u / 17u == BOARD_CAN_BITRATE) ? 1 : -1];

/* ------------------------------------------------------------------ state */
static struct {
    uint32_t enc1_ext;   /* TIM4 extended to 32 bits; its low 16 bits are the raw count at the
                            last read */
    bool enabled;        /* power stage gate */
} hal;

static struct {
    tau_hal_can_frame_t ring[CAN_RX_RING];
    volatile uint32_t head; /* written by the FDCAN ISR */
    volatile uint32_t tail; /* written by the thread */
    volatile uint32_t dropped;
} can_rx;

/* ------------------------------------------------------------------ GPIO */
static void gpio_mode(uint32_t port, uint32_t pin, uint32_t mode, uint32_t af)
{
    GPIO_MODER(port) = (GPIO_MODER(port) & ~(3u << (2u * pin))) | (mode << (2u * pin));
    GPIO_OSPEEDR(port) |= 2u << (2u * pin); /* high speed for PWM and CAN edges */
    if (mode == GPIO_MODE_AF) {
        uint32_t i = pin >> 3, sh = 4u * (pin & 7u);
        GPIO_AFR(port, i) = (GPIO_AFR(port, i) & ~(0xFu << sh)) | (af << sh);
    }
}

static void gpio_write(uint32_t port, uint32_t pin, bool high)
{
    GPIO_BSRR(port) = high ? (1u << pin) : (1u << (pin + 16u));
}

/* ------------------------------------------------------------------ peripherals */
static void encoders_init(void)
{
    static const uint32_t tims[2] = {TIM2_BASE, TIM4_BASE};
    for (uint32_t i = 0; i < 2; i++) {
        uint32_t t = tims[i];
        TIM_CR1(t) = 0;
        /* Both inputs on their own pins, filter 3 (8 samples at f_CK_INT) against edge noise. */
        TIM_CCMR1(t) = TIM_CCMR1_CC1S_TI1 | TIM_CCMR1_CC2S_TI2 | TIM_CCMR1_IC1F(3) |
                       TIM_CCMR1_IC2F(3);
        TIM_CCER(t) = 0;
        TIM_SMCR(t) = TIM_SMCR_SMS_ENC3;
        TIM_ARR(t) = (t == TIM2_BASE) ? 0xFFFFFFFFu : 0xFFFFu;
        TIM_CNT(t) = 0;
        TIM_SR(t) = 0;
        TIM_CR1(t) = TIM_CR1_CEN;
    }
    hal.enc1_ext = 0;
}

static void pwm_init(void)
{
    TIM_CR1(TIM1_BASE) = 0;
    TIM_PSC(TIM1_BASE) = 0;
    TIM_ARR(TIM1_BASE) = PWM_ARR;
    TIM_RCR(TIM1_BASE) = 0;
    TIM_CCMR1(TIM1_BASE) = TIM_CCMR1_OC1M_PWM1 | TIM_CCMR1_OC1PE | TIM_CCMR1_OC2M_PWM1 |
                           TIM_CCMR1_OC2PE;
    TIM_CCR1(TIM1_BASE) = PWM_ARR / 2u; /* 50 % on both legs: zero average voltage */
    TIM_CCR2(TIM1_BASE) = PWM_ARR / 2u;
    TIM_CCER(TIM1_BASE) = TIM_CCER_CC1E | TIM_CCER_CC1NE | TIM_CCER_CC2E | TIM_CCER_CC2NE;
    /* MOE stays 0 until tau_hal_actuator_enable(true); OSSI/OSSR hold the idle levels. */
    TIM_BDTR(TIM1_BASE) = TIM_BDTR_DTG(PWM_DTG) | TIM_BDTR_OSSR | TIM_BDTR_OSSI;
    TIM_EGR(TIM1_BASE) = TIM_EGR_UG;
    TIM_CR1(TIM1_BASE) = TIM_CR1_CMS_CENTER1 | TIM_CR1_ARPE | TIM_CR1_CEN;
}

static void dac_init(void)
{
    DAC_MCR = DAC_MCR_HFSEL_160MHZ; /* normal mode, buffered output to the pin */
    DAC_CR = DAC_CR_EN1;
    DAC_DHR12R1 = 2048u; /* mid-code = zero torque */
}

static void timebase_init(void)
{
    TIM_CR1(TIM5_BASE) = 0;
    TIM_PSC(TIM5_BASE) = BOARD_SYSCLK_HZ / TIMER_HZ - 1u;
    TIM_ARR(TIM5_BASE) = 0xFFFFFFFFu; /* 32 bits of microseconds: wraps modulo 2^32 */
    TIM_EGR(TIM5_BASE) = TIM_EGR_UG;  /* load the prescaler */
    TIM_SR(TIM5_BASE) = 0;
    TIM_CR1(TIM5_BASE) = TIM_CR1_CEN;
}

static tau_err_t can_init(void)
{
    RCC_CCIPR = (RCC_CCIPR & ~RCC_CCIPR_FDCAN_MASK) | RCC_CCIPR_FDCAN_PCLK1;
    FDCAN_CCCR |= FDCAN_CCCR_INIT;
    uint32_t i = 0;
    while ((FDCAN_CCCR & FDCAN_CCCR_INIT) == 0u) {
        if (++i == CAN_INIT_SPINS) {
            return TAU_ERR_STATE;
        }
    }
    FDCAN_CCCR |= FDCAN_CCCR_CCE;
    FDCAN_CCCR &= ~(FDCAN_CCCR_FDOE | FDCAN_CCCR_DAR); /* classic CAN, automatic retransmission */
    FDCAN_NBTP = FDCAN_NBTP_VAL(3, 10, 13, 3);
    for (uint32_t off = 0; off < SRAMCAN_SIZE; off += 4u) {
        SRAMCAN_WORD(off) = 0;
    }
    /* No filters: every frame goes to RX FIFO 0 (the handler decides what is for us). */
    FDCAN_RXGFC = FDCAN_RXGFC_ANFS_FIFO0 | FDCAN_RXGFC_ANFE_FIFO0;
    FDCAN_TXBC = 0; /* TX FIFO mode */
    FDCAN_IR = 0xFFFFFFFFu;
    FDCAN_IE = FDCAN_IE_RF0NE;
    FDCAN_ILS = 0;
    FDCAN_ILE = FDCAN_ILE_EINT0;
    can_rx.head = can_rx.tail = can_rx.dropped = 0;
    FDCAN_CCCR &= ~FDCAN_CCCR_INIT;
    i = 0;
    while ((FDCAN_CCCR & FDCAN_CCCR_INIT) != 0u) {
        if (++i == CAN_INIT_SPINS) {
            return TAU_ERR_STATE;
        }
    }
    m4_nvic_enable(G474_IRQ_FDCAN1_IT0, PRIO_CAN);
    return TAU_OK;
}

/* ------------------------------------------------------------------ time */
tau_err_t tau_hal_init(void)
{
    if (board_clock_init() != 0) {
        return TAU_ERR_STATE;
    }
    RCC_AHB2ENR |= RCC_AHB2ENR_GPIOA | RCC_AHB2ENR_GPIOB | RCC_AHB2ENR_GPIOC | RCC_AHB2ENR_DAC1;
    RCC_APB1ENR1 |= RCC_APB1ENR1_TIM2 | RCC_APB1ENR1_TIM4 | RCC_APB1ENR1_TIM5 |
                    RCC_APB1ENR1_TIM6 | RCC_APB1ENR1_FDCAN;
    RCC_APB2ENR |= RCC_APB2ENR_TIM1 | RCC_APB2ENR_SYSCFG;
    (void)RCC_APB2ENR; /* read back: the enables take effect before the first access */

    /* Safe levels first: power stage off, fault line asserted until the loop clears it. */
    gpio_write(GPIO_PORT_B, 12, false);
    gpio_write(GPIO_PORT_B, 13, true);
    gpio_mode(GPIO_PORT_B, 12, GPIO_MODE_OUT, 0);
    gpio_mode(GPIO_PORT_B, 13, GPIO_MODE_OUT, 0);
    gpio_mode(GPIO_PORT_C, 6, GPIO_MODE_OUT, 0);
    gpio_mode(GPIO_PORT_C, 7, GPIO_MODE_OUT, 0);

    gpio_mode(GPIO_PORT_A, 0, GPIO_MODE_AF, 1);
    gpio_mode(GPIO_PORT_A, 1, GPIO_MODE_AF, 1);
    gpio_mode(GPIO_PORT_B, 6, GPIO_MODE_AF, 2);
    gpio_mode(GPIO_PORT_B, 7, GPIO_MODE_AF, 2);
    encoders_init();

    gpio_mode(GPIO_PORT_A, 8, GPIO_MODE_AF, 6);
    gpio_mode(GPIO_PORT_A, 9, GPIO_MODE_AF, 6);
    gpio_mode(GPIO_PORT_A, 7, GPIO_MODE_AF, 6);
    gpio_mode(GPIO_PORT_B, 0, GPIO_MODE_AF, 6);
    pwm_init();

    gpio_mode(GPIO_PORT_A, 4, GPIO_MODE_ANALOG, 0);
    dac_init();

    timebase_init();
    hal.enabled = false;

    gpio_mode(GPIO_PORT_A, 11, GPIO_MODE_AF, 9);
    gpio_mode(GPIO_PORT_A, 12, GPIO_MODE_AF, 9);
    return can_init();
}

uint32_t tau_hal_time_us(void)
{
    return TIM_CNT(TIM5_BASE);
}

tau_err_t tau_hal_timer_start(uint32_t period_us)
{
    if (period_us == 0u || period_us > 0x10000u) {
        return TAU_ERR_RANGE; /* 16-bit auto-reload at 1 MHz: 1 us .. 65.536 ms */
    }
    TIM_CR1(TIM6_BASE) = 0;
    TIM_PSC(TIM6_BASE) = BOARD_SYSCLK_HZ / TIMER_HZ - 1u;
    TIM_ARR(TIM6_BASE) = period_us - 1u;
    TIM_CR1(TIM6_BASE) = TIM_CR1_URS; /* the UG below loads PSC without an interrupt */
    TIM_EGR(TIM6_BASE) = TIM_EGR_UG;
    TIM_SR(TIM6_BASE) = 0;
    TIM_DIER(TIM6_BASE) = TIM_DIER_UIE;
    m4_nvic_enable(G474_IRQ_TIM6_DAC, PRIO_CONTROL);
    TIM_CR1(TIM6_BASE) = TIM_CR1_URS | TIM_CR1_CEN;
    return TAU_OK;
}

void tau_hal_timer_stop(void)
{
    TIM_CR1(TIM6_BASE) = 0;
    TIM_DIER(TIM6_BASE) = 0;
    M4_NVIC_ICER(G474_IRQ_TIM6_DAC) = 1u << (G474_IRQ_TIM6_DAC & 31u);
    m4_dsb();
    m4_isb();
    TIM_SR(TIM6_BASE) = 0;
    M4_NVIC_ICPR(G474_IRQ_TIM6_DAC) = 1u << (G474_IRQ_TIM6_DAC & 31u);
}

void TIM6_DAC_IRQHandler(void)
{
    if ((TIM_SR(TIM6_BASE) & TIM_SR_UIF) != 0u) {
        TIM_SR(TIM6_BASE) = ~TIM_SR_UIF; /* rc_w0: write 0 clears, 1 leaves */
        tau_loop_tick(&board_loop);
    }
}

uint32_t tau_hal_critical_enter(void)
{
    return m4_irq_save();
}

void tau_hal_critical_exit(uint32_t state)
{
    m4_irq_restore(state);
}

/* ------------------------------------------------------------------ sensors */
tau_err_t tau_hal_encoder_read(uint8_t ch, int32_t *count)
{
    uint32_t t;
    if (ch == 0u) {
        t = TIM2_BASE;
    } else if (ch == 1u) {
        t = TIM4_BASE;
    } else {
        return TAU_ERR_RANGE;
    }
    /* An illegal A/B sequence (both inputs changed at once) means lost counts: a sensor fault. */
    uint32_t sr = TIM_SR(t);
    if ((sr & (TIM_SR_TERRF | TIM_SR_IERRF)) != 0u) {
        TIM_SR(t) = ~(TIM_SR_TERRF | TIM_SR_IERRF);
        return TAU_ERR_STATE;
    }
    if (ch == 0u) {
        *count = (int32_t)TIM_CNT(t);
    } else {
        /* Extend the 16-bit counter: read every period, so |change| < 2^15 counts per read; the
         * change is the raw count minus the low half of the extended one (SUB + SXTAH). */
        uint32_t ext = hal.enc1_ext;
        ext += (uint32_t)(int32_t)(int16_t)(uint16_t)(TIM_CNT(t) - ext);
        hal.enc1_ext = ext;
        *count = (int32_t)ext;
    }
    return TAU_OK;
}

/* The time base and both counters in one pass over APB1 (TIM2, TIM4 and TIM5 share its base):
 * both status registers are tested with one branch, and only a latched error flag takes the
 * per-channel reads (each clears its flag and reports its channel). */
uint32_t tau_hal_sense(uint32_t *t_us, int32_t count[TAU_HAL_N_ENCODERS])
{
    *t_us = TIM_CNT(TIM5_BASE);
    if (((TIM_SR(TIM2_BASE) | TIM_SR(TIM4_BASE)) & (TIM_SR_TERRF | TIM_SR_IERRF)) != 0u) {
        return tau_hal_sense_reads(t_us, count); /* reads the time base again: a later sample */
    }
    count[0] = (int32_t)TIM_CNT(TIM2_BASE);
    uint32_t ext = hal.enc1_ext; /* as tau_hal_encoder_read(1, ...) */
    ext += (uint32_t)(int32_t)(int16_t)(uint16_t)(TIM_CNT(TIM4_BASE) - ext);
    hal.enc1_ext = ext;
    count[1] = (int32_t)ext;
    return 0;
}

uint8_t tau_hal_analog_count(void)
{
    return 0; /* this board feeds no analog channel to the loop */
}

tau_err_t tau_hal_analog_read(uint8_t ch, tau_q31_t *value)
{
    (void)ch;
    (void)value;
    return TAU_ERR_RANGE;
}

/* ------------------------------------------------------------------ actuator */
static void actuator_apply(tau_q31_t cmd)
{
    if (board_actuator_mode == BOARD_ACT_PWM) {
        /* Bipolar H-bridge: duty of leg 1 = (1 + cmd) / 2, leg 2 the complement, so the average
         * bridge voltage is cmd x V_bus. Offset binary of cmd times ARR, top 32 bits. */
        uint32_t d = (uint32_t)(((uint64_t)((uint32_t)cmd ^ 0x80000000u) * PWM_ARR) >> 32);
        TIM_CCR1(TIM1_BASE) = d;
        TIM_CCR2(TIM1_BASE) = PWM_ARR - d;
    } else {
        /* 12-bit DAC around mid-code: -1 -> 0, 0 -> 2048, 1 - 2^-31 -> 4095. */
        DAC_DHR12R1 = (uint32_t)(2048 + (cmd >> 20));
    }
}

void tau_hal_actuator_write(tau_q31_t cmd)
{
    actuator_apply(hal.enabled ? cmd : 0);
}

void tau_hal_actuator_enable(bool on)
{
    uint32_t s = m4_irq_save();
    hal.enabled = on;
    if (!on) {
        actuator_apply(0);
    }
    if (board_actuator_mode == BOARD_ACT_PWM) {
        if (on) {
            TIM_BDTR(TIM1_BASE) |= TIM_BDTR_MOE;
        } else {
            TIM_BDTR(TIM1_BASE) &= ~TIM_BDTR_MOE;
        }
    }
    gpio_write(GPIO_PORT_B, 12, on);
    m4_irq_restore(s);
}

/* ------------------------------------------------------------------ CAN */
tau_err_t tau_hal_can_send(const tau_hal_can_frame_t *frame)
{
    bool ext = (frame->flags & TAU_HAL_CAN_FLAG_EXT) != 0u;
    if (frame->dlc > 8u || (frame->flags & TAU_HAL_CAN_FLAG_ERR) != 0u ||
        frame->id > (ext ? 0x1FFFFFFFu : 0x7FFu)) {
        return TAU_ERR_FORMAT;
    }
    uint32_t s = m4_irq_save();
    uint32_t fqs = FDCAN_TXFQS;
    if (FDCAN_TXFQS_FREE(fqs) == 0u) {
        m4_irq_restore(s);
        return TAU_ERR_STATE;
    }
    uint32_t pi = FDCAN_TXFQS_PI(fqs);
    uint32_t e = SRAMCAN_TXB + pi * SRAMCAN_ELEM;
    uint32_t t0 = ext ? (frame->id | FDCAN_E0_XTD) : (frame->id << FDCAN_E0_STDID_SHIFT);
    if ((frame->flags & TAU_HAL_CAN_FLAG_RTR) != 0u) {
        t0 |= FDCAN_E0_RTR;
    }
    SRAMCAN_WORD(e) = t0;
    SRAMCAN_WORD(e + 4u) = (uint32_t)frame->dlc << FDCAN_E1_DLC_SHIFT;
    SRAMCAN_WORD(e + 8u) = (uint32_t)frame->data[0] | ((uint32_t)frame->data[1] << 8) |
                           ((uint32_t)frame->data[2] << 16) | ((uint32_t)frame->data[3] << 24);
    SRAMCAN_WORD(e + 12u) = (uint32_t)frame->data[4] | ((uint32_t)frame->data[5] << 8) |
                            ((uint32_t)frame->data[6] << 16) | ((uint32_t)frame->data[7] << 24);
    FDCAN_TXBAR = 1u << pi;
    m4_irq_restore(s);
    return TAU_OK;
}

void FDCAN1_IT0_IRQHandler(void)
{
    FDCAN_IR = FDCAN_IR_RF0N | FDCAN_IR_RF0L; /* write 1 to clear */
    uint32_t fs;
    while (FDCAN_RXF0S_FL(fs = FDCAN_RXF0S) != 0u) {
        uint32_t gi = FDCAN_RXF0S_GI(fs);
        uint32_t e = SRAMCAN_RF0 + gi * SRAMCAN_ELEM;
        uint32_t r0 = SRAMCAN_WORD(e), r1 = SRAMCAN_WORD(e + 4u);
        uint32_t d0 = SRAMCAN_WORD(e + 8u), d1 = SRAMCAN_WORD(e + 12u);
        FDCAN_RXF0A = gi;
        uint32_t head = can_rx.head;
        if (head - can_rx.tail >= CAN_RX_RING) {
            can_rx.dropped++;
            continue;
        }
        tau_hal_can_frame_t *f = &can_rx.ring[head & (CAN_RX_RING - 1u)];
        bool ext = (r0 & FDCAN_E0_XTD) != 0u;
        f->id = ext ? (r0 & 0x1FFFFFFFu) : ((r0 >> FDCAN_E0_STDID_SHIFT) & 0x7FFu);
        f->flags = (uint8_t)((ext ? TAU_HAL_CAN_FLAG_EXT : 0u) |
                             ((r0 & FDCAN_E0_RTR) != 0u ? TAU_HAL_CAN_FLAG_RTR : 0u));
        uint32_t dlc = (r1 >> FDCAN_E1_DLC_SHIFT) & 0xFu;
        f->dlc = (uint8_t)(dlc > 8u ? 8u : dlc); /* classic CAN: DLC 9..15 mean 8 bytes */
        for (uint32_t i = 0; i < 4; i++) {
            f->data[i] = (uint8_t)(d0 >> (8u * i));
            f->data[4 + i] = (uint8_t)(d1 >> (8u * i));
        }
        m4_dsb(); /* the frame is complete before the thread can see the new head */
        can_rx.head = head + 1u;
    }
}

tau_err_t tau_hal_can_receive(tau_hal_can_frame_t *frame)
{
    uint32_t tail = can_rx.tail;
    if (tail == can_rx.head) {
        return TAU_ERR_STATE;
    }
    *frame = can_rx.ring[tail & (CAN_RX_RING - 1u)];
    can_rx.tail = tail + 1u;
    return TAU_OK;
}

/* ------------------------------------------------------------------ fault and LED */
void tau_hal_fault_set(bool active)
{
    gpio_write(GPIO_PORT_B, 13, active);
}

void tau_hal_led_set(uint32_t mask)
{
    gpio_write(GPIO_PORT_C, 6, (mask & 1u) != 0u);
    gpio_write(GPIO_PORT_C, 7, (mask & 2u) != 0u);
}
