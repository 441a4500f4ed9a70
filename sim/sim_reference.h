/* sim_reference.h — reference trajectories r(t) with their first four derivatives.
 *
 *   none          r = 0
 *   step          r = A for t >= t0
 *   square        r = A on the first half of each period from t0, 0 on the second half
 *                 (a pick-and-place cycle between 0 and A, as in Araujo et al. 2021, Sec. 4.3.1)
 *   rest_to_rest  from 0 at t0 to A at t0 + T with the C^4 polynomial
 *                     s(u) = u^5 (126 - 420 u + 540 u^2 - 315 u^3 + 70 u^4),  u = (t - t0) / T
 *                 whose derivatives up to the 4th vanish at both ends (the linearising controller
 *                 of Ochoa-Ortega et al. 2019 needs h*, h*', ..., h*''''); if hold > 0 it returns
 *                 to 0 the same way starting at t0 + T + hold (Sec. 6.3: T = 0.6 s, hold = 8 s)
 *   ramp          r = v (t - t0) for t >= t0 (constant reference velocity, Gupta et al. 2020);
 *                 if hold > 0, plus an offset of A from t0 + hold: a step, or with rise > 0 a
 *                 linear rise over `rise` seconds (the slide speeds up by A / rise for that
 *                 long). Small perturbations of the steady slide: the linear experiments
 *                 `tauctl verify` runs on a friction stage
 */
#ifndef SIM_REFERENCE_H
#define SIM_REFERENCE_H

typedef enum {
    SIM_REF_NONE = 0,
    SIM_REF_STEP = 1,
    SIM_REF_SQUARE = 2,
    SIM_REF_REST_TO_REST = 3,
    SIM_REF_RAMP = 4,
} sim_ref_kind_t;

typedef struct {
    int kind;         /* sim_ref_kind_t */
    double amplitude; /* A [rad or m] */
    double t0;        /* start [s] */
    double period;    /* square wave period [s] */
    double duration;  /* rest-to-rest transfer time T [s] */
    double hold;      /* rest-to-rest dwell before the return; ramp: time of the step A [s] */
    double velocity;  /* ramp rate v [rad/s or m/s] */
    double rise;      /* ramp: the offset A rises linearly over this long [s]; 0 = a step */
} sim_ref_t;

/* r[0..4] = r, r', r'', r''', r'''' at time t [s]. */
void sim_reference_eval(const sim_ref_t *ref, double t, double r[5]);

#endif /* SIM_REFERENCE_H */
