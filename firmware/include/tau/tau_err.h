/* tau_err.h — error codes and common status bits shared by every firmware module.
 *
 * Errors are values: init/set functions return a tau_err_t (0 or a negative code); step
 * functions never fail, they saturate and raise a status bit instead.
 */
#ifndef TAU_ERR_H
#define TAU_ERR_H

#include <stdint.h>

typedef int32_t tau_err_t;

#define TAU_OK 0
#define TAU_ERR_NULL (-1)     /* a required pointer was NULL */
#define TAU_ERR_RANGE (-2)    /* a value lies outside its documented range */
#define TAU_ERR_CAPACITY (-3) /* a buffer capacity is not a power of two, or is too small */
#define TAU_ERR_CONFIG (-4)   /* a configuration is inconsistent (e.g. wrong mode, too many terms) */
#define TAU_ERR_STATE (-5)    /* the operation is not allowed in the current state */
#define TAU_ERR_FORMAT (-6)   /* a message or frame is malformed (length, id, encoding) */

/* Status bits common to all controllers (bits 0..7). Module-specific bits start at bit 8. */
#define TAU_STATUS_SAT_OUT (1u << 0)   /* the output was clamped to its limit */
#define TAU_STATUS_SAT_ACC (1u << 1)   /* an intermediate result saturated (accumulator, state) */
#define TAU_STATUS_DELAY_FILL (1u << 2) /* a delay line still holds pre-fill history */
#define TAU_STATUS_SAT_INT (1u << 3)   /* an integrator hit its limit (anti-windup active) */

/* A short constant string naming an error code, e.g. "TAU_ERR_RANGE". */
const char *tau_err_str(tau_err_t err);

#endif /* TAU_ERR_H */
