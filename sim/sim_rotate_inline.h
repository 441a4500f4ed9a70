/* sim_rotate_inline.h — sin and cos of an angle advanced by a small step, from those of the
 * base angle: the plants with trigonometric terms carry (sin, cos) across RK4 stages instead of
 * calling libm at every stage. Private to the sim/ sources.
 */
#ifndef SIM_ROTATE_INLINE_H
#define SIM_ROTATE_INLINE_H

#include <math.h>

/* sin and cos of base + e from those of base: e is the small change of an angle between RK4
 * stages (|e| = h |omega|); Taylor to e^9 / e^10 (error < 1e-17 for |e| < 0.05), libm beyond. */
static inline void sim_rotate(double s, double co, double e, double *se, double *ce)
{
    double sn, cs;
    const double e2 = e * e;
    if (e2 < 1e-6) {
        /* |e| < 1e-3 (the usual case: e = h * omega): truncation below 1e-17, short chains */
        sn = e - e * e2 * (1.0 / 6.0);
        cs = 1.0 - 0.5 * e2 + e2 * e2 * (1.0 / 24.0);
    } else if (e2 < 2.5e-3) {
        /* |e| < 0.05: Taylor to e^9 / e^10 in Estrin form, truncation below 1e-17 */
        const double e4 = e2 * e2;
        sn = e * ((1.0 - e2 * (1.0 / 6.0)) + e4 * ((1.0 / 120.0) - e2 * (1.0 / 5040.0)) +
                  e4 * e4 * (1.0 / 362880.0));
        cs = (1.0 - 0.5 * e2) + e4 * ((1.0 / 24.0) - e2 * (1.0 / 720.0)) +
             e4 * e4 * ((1.0 / 40320.0) - e2 * (1.0 / 3628800.0));
    } else {
        sn = sin(e);
        cs = cos(e);
    }
    *se = s * cs + co * sn;
    *ce = co * cs - s * sn;
}

#endif /* SIM_ROTATE_INLINE_H */
