/* tau_trig.h — fixed-point sine and cosine without libm.
 *
 * Angle format (tau_q31_t used as an angle): Q31 in units of pi rad (half-turns),
 *     angle [rad] = raw * pi / 2^31,   raw in [-2^31, 2^31)  <->  [-pi, pi).
 * These are the same 32 bits as a binary angle of 2^32 counts per turn, so two's-complement
 * wrap-around of the raw value IS the reduction modulo 2*pi: adding angles with unsigned
 * (modular) arithmetic is exact and correct. This is the one place in the firmware where
 * wrap-around is intended rather than saturated.
 *
 * Results are Q31 in [-INT32_MAX, INT32_MAX] (+-1 is returned as +-INT32_MAX, never INT32_MIN,
 * so a result can be multiplied by any Q31 without the (-1) * (-1) overflow).
 *
 * Accuracy: |result - round(2^31 * sin(raw * pi / 2^31))| <= TAU_TRIG_MAX_ERR_LSB for every raw
 * (same for cos). Verified exhaustively once over all 2^32 angles against double sin/cos (max
 * 1 LSB for both, 93 s on the development machine); tests/firmware/test_tau_trig.c re-checks
 * every 2^8-th angle, 2^20 random angles and the quadrant/octant edges on every run. Method: round the angle
 * to the nearest quadrant, evaluate minimax-fitted odd (degree 9) and even (degree 8) polynomials
 * on [-pi/4, pi/4] by Horner steps that are each one rounded high-word multiply (SMMULR on the
 * M4, the same integer formula elsewhere) and one add, and rotate by the quadrant.
 * Cost: one call computes both: 8 high-word multiplies, 3 full 32x32->64 products, ~50
 * Cortex-M4 instructions.
 */
#ifndef TAU_TRIG_H
#define TAU_TRIG_H

#include <stdint.h>

#include "tau/tau_fixed.h"

#define TAU_TRIG_MAX_ERR_LSB 1 /* stated bound in Q31 LSB (2^-31) */

/* Angles in Q31 half-turns (see above). */
#define TAU_TRIG_ANGLE_PI_2 ((tau_q31_t)0x40000000) /* pi/2 */
#define TAU_TRIG_ANGLE_PI_4 ((tau_q31_t)0x20000000) /* pi/4 */

/* sin(angle) and cos(angle) together (both pointers required). */
void tau_trig_sincos(tau_q31_t angle, tau_q31_t *sin_out, tau_q31_t *cos_out);

/* sin(angle), Q31. */
tau_q31_t tau_trig_sin(tau_q31_t angle);

/* cos(angle), Q31. */
tau_q31_t tau_trig_cos(tau_q31_t angle);

/* Angle from a scaled signal: round(x * g) reduced modulo one turn (wraps, never saturates).
 * x is any int64 with |x| <= 2^32 (e.g. the sum of two Q31 positions), g = (signal full scale in
 * rad) / pi as a tau_gain_t, so that g converts the signal's units to half-turns. */
tau_q31_t tau_trig_angle_from(int64_t x, tau_gain_t g);

#endif /* TAU_TRIG_H */
