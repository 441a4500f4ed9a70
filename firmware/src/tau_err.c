/* tau_err.c — names of the error codes. */
#include "tau/tau_err.h"

const char *tau_err_str(tau_err_t err)
{
    switch (err) {
    case TAU_OK:
        return "TAU_OK";
    case TAU_ERR_NULL:
        return "TAU_ERR_NULL";
    case TAU_ERR_RANGE:
        return "TAU_ERR_RANGE";
    case TAU_ERR_CAPACITY:
        return "TAU_ERR_CAPACITY";
    case TAU_ERR_CONFIG:
        return "TAU_ERR_CONFIG";
    case TAU_ERR_STATE:
        return "TAU_ERR_STATE";
    case TAU_ERR_FORMAT:
        return "TAU_ERR_FORMAT";
    default:
        return "TAU_ERR_UNKNOWN";
    }
}
