/* sim_reference.c — reference trajectories (see sim_reference.h). */
#include "sim_reference.h"

#include <math.h>

/* s(u) and its derivatives with respect to u, for u in [0, 1]. */
static void smooth9(double u, double s[5])
{
    if (u <= 0.0) {
        s[0] = s[1] = s[2] = s[3] = s[4] = 0.0;
        return;
    }
    if (u >= 1.0) {
        s[0] = 1.0;
        s[1] = s[2] = s[3] = s[4] = 0.0;
        return;
    }
    /* s = 126u^5 - 420u^6 + 540u^7 - 315u^8 + 70u^9 */
    const double u2 = u * u, u3 = u2 * u, u4 = u3 * u;
    s[0] = u4 * u * (126.0 + u * (-420.0 + u * (540.0 + u * (-315.0 + 70.0 * u))));
    s[1] = u4 * (630.0 + u * (-2520.0 + u * (3780.0 + u * (-2520.0 + 630.0 * u))));
    s[2] = u3 * (2520.0 + u * (-12600.0 + u * (22680.0 + u * (-17640.0 + 5040.0 * u))));
    s[3] = u2 * (7560.0 + u * (-50400.0 + u * (113400.0 + u * (-105840.0 + 35280.0 * u))));
    s[4] = u * (15120.0 + u * (-151200.0 + u * (453600.0 + u * (-529200.0 + 211680.0 * u))));
}

void sim_reference_eval(const sim_ref_t *ref, double t, double r[5])
{
    for (int i = 0; i < 5; i++) {
        r[i] = 0.0;
    }
    const double A = ref->amplitude;
    const double tt = t - ref->t0;
    switch (ref->kind) {
    case SIM_REF_STEP:
        r[0] = (tt >= 0.0) ? A : 0.0;
        break;
    case SIM_REF_SQUARE:
        if (tt >= 0.0 && ref->period > 0.0) {
            const double ph = fmod(tt, ref->period);
            r[0] = (ph < 0.5 * ref->period) ? A : 0.0;
        }
        break;
    case SIM_REF_REST_TO_REST: {
        const double T = ref->duration;
        if (!(T > 0.0)) {
            r[0] = (tt >= 0.0) ? A : 0.0;
            break;
        }
        double s[5], sr[5];
        smooth9(tt / T, s);
        if (ref->hold > 0.0) {
            smooth9((tt - T - ref->hold) / T, sr);
            for (int i = 0; i < 5; i++) {
                s[i] -= sr[i];
            }
        }
        double scale = A;
        for (int i = 0; i < 5; i++) {
            r[i] = scale * s[i];
            scale /= T;
        }
        break;
    }
    case SIM_REF_RAMP:
        if (tt >= 0.0) {
            r[0] = ref->velocity * tt;
            r[1] = ref->velocity;
        }
        if (ref->hold > 0.0 && tt >= ref->hold) {
            /* an offset on top of steady sliding: a linear experiment */
            const double u = tt - ref->hold;
            if (ref->rise > 0.0 && u < ref->rise) {
                r[0] += A * (u / ref->rise); /* the slide speeds up by A / rise */
                r[1] += A / ref->rise;
            } else {
                r[0] += A;
            }
        }
        break;
    default:
        break;
    }
}
