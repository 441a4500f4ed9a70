/* sim_rk4_inline.h — the classical RK4 step as a macro over a fixed state size, for plant files
 * whose derivative function is a static inline of the same file (so the compiler sees through
 * the stages: no indirect calls, loops of constant length). Private to the sim/ sources.
 *
 * SIM_RK4_STEP(N, DERIV, P, X, U, H, OUT): OUT = X advanced by H under constant U, where
 * DERIV(P, const double *x, double u, double *dx) writes N derivatives. OUT may alias X.
 */
#ifndef SIM_RK4_INLINE_H
#define SIM_RK4_INLINE_H

#define SIM_RK4_STEP(N, DERIV, P, X, U, H, OUT)                                                  \
    do {                                                                                         \
        double k1_[N], k2_[N], k3_[N], k4_[N], y_[N];                                            \
        const double h2_ = 0.5 * (H), h6_ = (H) / 6.0;                                           \
        DERIV((P), (X), (U), k1_);                                                               \
        for (int i_ = 0; i_ < (N); i_++) {                                                       \
            y_[i_] = (X)[i_] + h2_ * k1_[i_];                                                    \
        }                                                                                        \
        DERIV((P), y_, (U), k2_);                                                                \
        for (int i_ = 0; i_ < (N); i_++) {                                                       \
            y_[i_] = (X)[i_] + h2_ * k2_[i_];                                                    \
        }                                                                                        \
        DERIV((P), y_, (U), k3_);                                                                \
        for (int i_ = 0; i_ < (N); i_++) {                                                       \
            y_[i_] = (X)[i_] + (H) * k3_[i_];                                                    \
        }                                                                                        \
        DERIV((P), y_, (U), k4_);                                                                \
        for (int i_ = 0; i_ < (N); i_++) {                                                       \
            (OUT)[i_] = (X)[i_] + h6_ * (k1_[i_] + 2.0 * (k2_[i_] + k3_[i_]) + k4_[i_]);         \
        }                                                                                        \
    } while (0)

#endif /* SIM_RK4_INLINE_H */
