/* tau_trig.c — fixed-point sine and cosine (see tau_trig.h for the format and error bound). */
#include "tau/tau_trig.h"

#include "tau_trig_impl.h"

void tau_trig_sincos(tau_q31_t angle, tau_q31_t *sin_out, tau_q31_t *cos_out)
{
    tau_trig_sincos_inline(angle, sin_out, cos_out);
}

tau_q31_t tau_trig_sin(tau_q31_t angle)
{
    tau_q31_t s, c;
    tau_trig_sincos(angle, &s, &c);
    return s;
}

tau_q31_t tau_trig_cos(tau_q31_t angle)
{
    tau_q31_t s, c;
    tau_trig_sincos(angle, &s, &c);
    return c;
}

tau_q31_t tau_trig_angle_from(int64_t x, tau_gain_t g)
{
    /* |x| <= 2^32 and |m| <= 2^31 keep the product within int64; the low 32 bits of the rounded
     * result are the angle modulo one turn (2^32 = 2 pi). */
    int64_t p = x * (int64_t)g.m;
    int64_t a = tau_i64_shr_round(p, (unsigned)(uint8_t)g.s);
    return (tau_q31_t)(uint32_t)(uint64_t)a;
}
