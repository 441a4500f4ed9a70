/* bx_hal.h — the vector-fed HAL of the bit-exactness harness (bx_hal.c). */
#ifndef TAU_BX_HAL_H
#define TAU_BX_HAL_H

#include <stdbool.h>
#include <stdint.h>

typedef struct {
    int32_t count[2];    /* encoder counts of this tick */
    uint32_t enc_err;    /* bit ch: encoder ch reports a sensor fault */
    uint32_t t_us;       /* time of this tick [us] */
    int32_t act_cmd;     /* last actuator command written */
    uint32_t act_writes; /* actuator writes since reset */
    bool act_enabled;    /* power stage gate */
    bool fault_line;     /* hardware fault output */
    uint32_t leds;
    uint32_t enc_reads;
    uint32_t can_tx;
    uint32_t timer_period_us;
    uint32_t critical;   /* nesting depth of critical sections (0 between calls) */
} bx_hal_t;

void bx_hal_reset(void);
void bx_hal_feed(int32_t count0, int32_t count1, uint32_t errs, uint32_t t_us);
const bx_hal_t *bx_hal_state(void);

#endif /* TAU_BX_HAL_H */
