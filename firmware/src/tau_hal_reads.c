/* tau_hal_reads.c — tau_hal_sense through the HAL's per-channel functions (tau_hal.h), for the
 * ports that have no faster way to take the period's sample. */
#include "tau/tau_hal.h"

uint32_t tau_hal_sense_reads(uint32_t *t_us, int32_t count[TAU_HAL_N_ENCODERS])
{
    *t_us = tau_hal_time_us();
    uint32_t failed = 0;
    for (uint8_t ch = 0; ch < TAU_HAL_N_ENCODERS; ch++) {
        if (tau_hal_encoder_read(ch, &count[ch]) != TAU_OK) {
            failed |= 1u << ch;
        }
    }
    return failed;
}
