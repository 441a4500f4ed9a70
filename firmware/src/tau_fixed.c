/* tau_fixed.c — out-of-line parts of the fixed-point core: gain checks and the double
 * conversions used by host tools and tests (never by a step function; the linker drops them from
 * the Cortex-M4 image because nothing there references them). No libm: rounding and
 * normalisation are done with exact power-of-two scaling, which is exact in binary floating point.
 */
#include "tau/tau_fixed.h"

tau_err_t tau_gain_check(tau_gain_t g)
{
    return (g.s >= TAU_GAIN_SHIFT_MIN && g.s <= TAU_GAIN_SHIFT_MAX) ? TAU_OK : TAU_ERR_RANGE;
}

tau_err_t tau_gain_check_acc(tau_gain_t g)
{
    return (g.s >= TAU_GAIN_ACC_SHIFT_MIN && g.s <= TAU_GAIN_SHIFT_MAX) ? TAU_OK : TAU_ERR_RANGE;
}

/* Round a finite double to the nearest integer, ties away from zero, for |v| < 2^62. */
static int64_t round_away(double v)
{
    return (v >= 0.0) ? (int64_t)(v + 0.5) : -(int64_t)(-v + 0.5);
}

static double pow2(int e)
{
    double r = 1.0;
    for (; e > 0; e--) {
        r *= 2.0;
    }
    for (; e < 0; e++) {
        r *= 0.5;
    }
    return r;
}

tau_q31_t tau_q31_from_double(double v)
{
    if (v != v) {
        return 0;
    }
    double x = v * 2147483648.0;
    if (x >= 2147483647.0) {
        return INT32_MAX;
    }
    if (x <= -2147483648.0) {
        return INT32_MIN;
    }
    return tau_sat_q31(round_away(x));
}

double tau_q31_to_double(tau_q31_t x)
{
    return (double)x / 2147483648.0;
}

tau_q15_t tau_q15_from_double(double v)
{
    if (v != v) {
        return 0;
    }
    double x = v * 32768.0;
    if (x >= 32767.0) {
        return INT16_MAX;
    }
    if (x <= -32768.0) {
        return INT16_MIN;
    }
    return tau_sat_q15((int32_t)round_away(x));
}

double tau_q15_to_double(tau_q15_t x)
{
    return (double)x / 32768.0;
}

tau_err_t tau_gain_from_double(double v, int s_min, tau_gain_t *g)
{
    if (g == 0) {
        return TAU_ERR_NULL;
    }
    if (s_min < TAU_GAIN_SHIFT_MIN || s_min > TAU_GAIN_SHIFT_MAX) {
        return TAU_ERR_RANGE;
    }
    if (v != v || v - v != 0.0) { /* NaN or infinity */
        return TAU_ERR_RANGE;
    }
    if (v == 0.0) {
        g->m = 0;
        g->s = (int8_t)s_min;
        return TAU_OK;
    }
    double a = (v < 0.0) ? -v : v;
    /* Largest s in [s_min, 62] with |v| * 2^s < 2^31 (so the mantissa is as long as possible). */
    int s = TAU_GAIN_SHIFT_MAX;
    double scaled = a * pow2(s);
    while (s > s_min && scaled >= 2147483647.5) {
        s--;
        scaled *= 0.5;
    }
    if (scaled >= 2147483647.5) {
        return TAU_ERR_RANGE; /* too large for s_min */
    }
    int64_t m = round_away(scaled);
    if (m == 0) {
        return TAU_ERR_RANGE; /* underflow: nonzero value below the format's resolution */
    }
    g->m = (int32_t)((v < 0.0) ? -m : m);
    g->s = (int8_t)s;
    return TAU_OK;
}

double tau_gain_to_double(tau_gain_t g)
{
    return (double)g.m * pow2(-(int)g.s);
}
