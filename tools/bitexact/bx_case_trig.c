/* bx_case_trig.c — tau_trig in the bit-exactness harness.
 *
 * params: none
 * in (5):  angle, x_mag, x_flags, g.m, g.s: x = (x_flags & 2 ? 2^32 : (uint32_t)x_mag), negated
 *          when x_flags & 1 (so |x| <= 2^32, the documented range); the shift is taken mod 63
 * out (5): sin, cos (from tau_trig_sincos), tau_trig_sin, tau_trig_cos, tau_trig_angle_from(x, g)
 */
#include "tau_modules.h"

#if defined(TAU_HAVE_tau_trig)
#include "bx_case.h"
#include "tau/tau_trig.h"

static tau_err_t trig_init(void *state, const int32_t *p, uint32_t *state_bytes)
{
    (void)state;
    (void)p;
    *state_bytes = 0;
    return TAU_OK;
}

static void trig_step(void *state, const int32_t *in, int32_t *out)
{
    (void)state;
    tau_q31_t s, c;
    tau_trig_sincos(in[0], &s, &c);
    out[0] = s;
    out[1] = c;
    out[2] = tau_trig_sin(in[0]);
    out[3] = tau_trig_cos(in[0]);
    int64_t x = (((uint32_t)in[2] & 2u) != 0u) ? ((int64_t)1 << 32) : (int64_t)(uint32_t)in[1];
    if (((uint32_t)in[2] & 1u) != 0u) {
        x = -x;
    }
    tau_gain_t g = {.m = in[3], .s = (int8_t)((uint32_t)in[4] % 63u)};
    out[4] = tau_trig_angle_from(x, g);
}

const bx_case_t bx_case_trig = {"trig", 0, 5, 5, trig_init, trig_step};
#endif
