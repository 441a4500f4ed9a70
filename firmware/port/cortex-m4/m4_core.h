/* m4_core.h — Cortex-M4 core registers (SCB, NVIC, SysTick, DWT) and intrinsics used by the
 * port. Architecture addresses from the ARMv7-M Architecture Reference Manual (System Control
 * Space at 0xE000E000); they are the same on every Cortex-M4, in silicon and in qemu. */
#ifndef TAU_M4_CORE_H
#define TAU_M4_CORE_H

#include <stdint.h>

#define M4_REG(addr) (*(volatile uint32_t *)(uintptr_t)(addr))

/* System control block */
#define M4_SCB_ICSR M4_REG(0xE000ED04u)  /* interrupt control and state */
#define M4_SCB_VTOR M4_REG(0xE000ED08u)  /* vector table offset */
#define M4_SCB_AIRCR M4_REG(0xE000ED0Cu) /* application interrupt and reset control */
#define M4_SCB_SCR M4_REG(0xE000ED10u)   /* system control (sleep) */
#define M4_SCB_CCR M4_REG(0xE000ED14u)   /* configuration and control */
#define M4_SCB_SHPR3 M4_REG(0xE000ED20u) /* priorities of PendSV (bits 23:16) and SysTick (31:24) */
#define M4_SCB_CPACR M4_REG(0xE000ED88u) /* coprocessor access control (FPU = CP10, CP11) */
#define M4_FPU_FPCCR M4_REG(0xE000EF34u) /* FP context control (lazy stacking) */

#define M4_ICSR_PENDSTSET (1u << 26) /* set SysTick pending */
#define M4_ICSR_PENDSVSET (1u << 28) /* set PendSV pending */
#define M4_AIRCR_VECTKEY (0x05FAu << 16)
#define M4_CCR_DIV_0_TRP (1u << 4) /* trap on integer divide by zero */
#define M4_CCR_UNALIGN_TRP (1u << 3)

/* SysTick */
#define M4_SYST_CSR M4_REG(0xE000E010u)
#define M4_SYST_RVR M4_REG(0xE000E014u)
#define M4_SYST_CVR M4_REG(0xE000E018u)
#define M4_SYST_CSR_ENABLE (1u << 0)
#define M4_SYST_CSR_TICKINT (1u << 1)
#define M4_SYST_CSR_CLKSOURCE (1u << 2) /* 1: processor clock */

/* NVIC: n-th external interrupt (IRQ number n >= 0) */
#define M4_NVIC_ISER(n) M4_REG(0xE000E100u + 4u * ((uint32_t)(n) >> 5))
#define M4_NVIC_ICER(n) M4_REG(0xE000E180u + 4u * ((uint32_t)(n) >> 5))
#define M4_NVIC_ICPR(n) M4_REG(0xE000E280u + 4u * ((uint32_t)(n) >> 5))
#define M4_NVIC_IPR_BYTE(n) (*(volatile uint8_t *)(uintptr_t)(0xE000E400u + (uint32_t)(n)))

/* DWT cycle counter (present on silicon; qemu does not model it) */
#define M4_DEMCR M4_REG(0xE000EDFCu)
#define M4_DWT_CTRL M4_REG(0xE0001000u)
#define M4_DWT_CYCCNT M4_REG(0xE0001004u)

static inline void m4_nvic_enable(unsigned irq, uint8_t prio)
{
    M4_NVIC_IPR_BYTE(irq) = prio;
    M4_NVIC_ICPR(irq) = 1u << (irq & 31u);
    M4_NVIC_ISER(irq) = 1u << (irq & 31u);
}

static inline void m4_dsb(void)
{
    __asm__ volatile("dsb" ::: "memory");
}

static inline void m4_isb(void)
{
    __asm__ volatile("isb" ::: "memory");
}

static inline void m4_wfi(void)
{
    __asm__ volatile("wfi");
}

static inline void m4_disable_irq(void)
{
    __asm__ volatile("cpsid i" ::: "memory");
}

static inline void m4_enable_irq(void)
{
    __asm__ volatile("cpsie i" ::: "memory");
}

/* PRIMASK save/restore for short critical sections. */
static inline uint32_t m4_irq_save(void)
{
    uint32_t primask;
    __asm__ volatile("mrs %0, primask\n\tcpsid i" : "=r"(primask)::"memory");
    return primask;
}

static inline void m4_irq_restore(uint32_t primask)
{
    __asm__ volatile("msr primask, %0" ::"r"(primask) : "memory");
}

/* Exception handlers (startup.c provides weak defaults). */
void Reset_Handler(void);
void Default_Handler(void);
void NMI_Handler(void);
void HardFault_Handler(void);
void MemManage_Handler(void);
void BusFault_Handler(void);
void UsageFault_Handler(void);
void SVC_Handler(void);
void DebugMon_Handler(void);
void PendSV_Handler(void);
void SysTick_Handler(void);
void board_early_init(void);

/* Linker-script symbol: top of the main stack. */
extern uint32_t __stack_top[];

#endif /* TAU_M4_CORE_H */
