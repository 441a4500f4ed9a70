/* tau_fblin.h — feedback linearisation of the flexible-joint arm (Ochoa-Ortega et al. 2019,
 * Eqs. 35–40) and the full-state law on its coordinates (Eqs. 65–68).
 *
 * Plant (Eqs. 30–34), x = (x1, x2, x3, x4) = (theta1, theta1', theta2, theta2'):
 *     x2' = -k1 x2 + k2 x3 + d V,   x4' = k1 x2 - k3 x3 - k4 sin(x1 + x3) - d V.
 * With c = k2 - k3 (= -ks/J2), phi = x1 + x3, w = x2 + x4, the coordinates are (Eqs. 35–38)
 *     z1 = h = phi                                   [rad]
 *     z2 = h'  = w                                   [rad/s]
 *     z3 = h'' = c x3 - k4 sin(phi)                  [rad/s^2]
 *     z4 = h''' = c x4 - k4 cos(phi) w               [rad/s^3]
 *     Lf4 = c (k1 x2 - k3 x3) + k4 sin(phi) (w^2 - c + k4 cos(phi)) - k4 c x3 cos(phi)  [rad/s^4]
 *     b = Lg Lf3 h = -c d                            [rad/(V s^4)], a constant for this plant
 * and the linearising output (Eq. 40, with the reference's 4th derivative as feed-forward so that
 * e_z1'''' = u as in Eq. 41):  V = (u + ff - Lf4) / b.
 *
 * Fixed point. Every signal is Q31 of a full scale chosen per component (tau_fblin_scales_t),
 * because the components span many orders of magnitude (Section 6.1 plant: |z3| ~ 1e3,
 * |Lf4| ~ 1e7):
 *     x1, x3, z1: P [rad]    x2, x4, z2: W [rad/s]    z3: Z3    z4: Z4    u, ff, Lf4: Z5
 *     V: U [V] (the actuator full scale, so V is directly the actuator command).
 * Since b is constant, the division is folded into the coefficients at design time: every
 * coefficient of Lf4, and 1/b, is premultiplied (in double, by tau_fblin_cfg_design on the host)
 * into a gain that maps its Q31 factor directly to Q31 of U, so the step has no division and no
 * intermediate narrowing of Lf4:
 *     V = g_u (u + ff) + g_x2 x2 + g_x3 x3 + g_sw2 s w^2 + g_s s + g_sc s c + g_x3c x3 c
 * Block scaling: the gains of one sum (z3: 2, z4: 2, V: 7, FS: 4) share one shift s in [1, 32]
 * and their mantissa magnitudes sum to <= TAU_FBLIN_MANT_SUM_MAX = 2^31, so each sum of Q31 x
 * mantissa products is exact in 64 bits (|acc| <= 2^62, one multiply-accumulate per term) and is
 * rounded half up once (>> s). The price is that every coefficient of a group is quantised to
 * 2^-(s+1) absolutely, s being set by the group's largest gains (Section 6.1 plant, default
 * scales: s = 25 for V, 31 for z3, 32 for z4, 26 for FS).
 * sin/cos come from tau_trig (error <= TAU_TRIG_MAX_ERR_LSB); the products c w, w^2, s c, x3 c
 * are rounded high-word multiplies (one SMMULR each on the M4) and so held in Q30, s w^2 in Q29;
 * their gains carry the factors 2 and 4.
 * Error (tests/firmware/test_tau_fblin.c, against a float64 evaluation of Eqs. 35–40 with the
 * exact coefficients on the same Q31 inputs, Section 6.1 plant, default scales, 10^5 random
 * states with |theta1| <= 8 rad, |theta2| <= 1.2 rad, |velocities| <= 64 rad/s, |u + ff| <=
 * 2.2e6 rad/s^4): z1, z2 exact; z3, z4 within TAU_FBLIN_Z_MAX_ERR_LSB (measured 1) and V within
 * TAU_FBLIN_V_MAX_ERR_LSB LSB of their own formats when nothing saturates. V: measured 32 LSB,
 * analytic bound for that domain 54 LSB (the test computes it from the quantised coefficients:
 * block-scaled coefficients are exact to 2^-26 absolute, times full-scale velocities); one LSB
 * of V is 24 V / 2^31 = 1.1e-8 V, so the whole error is below 1 uV.
 * Cost (Cortex-M4, -O2, counted under qemu by `make bench-fw`): tau_fblin_coords 95 (sin/cos
 * inlined) + tau_fblin_output 35 = 130 instructions per step.
 * Overflow: z1 and z2 saturate to Q31 (the angle uses the exact sum, so sin/cos stay right)
 * with TAU_STATUS_SAT_ACC and TAU_FBLIN_STATUS_Z1/Z2; z3, z4 saturate to Q31
 * with TAU_STATUS_SAT_ACC and TAU_FBLIN_STATUS_Z3/Z4; V is clamped to +-v_max with
 * TAU_STATUS_SAT_OUT (also when the sum left Q31; v_raw then holds the saturated value). Only
 * the angle wraps, on purpose (modulo one turn).
 */
#ifndef TAU_FBLIN_H
#define TAU_FBLIN_H

#include <stdint.h>

#include "tau/tau_err.h"
#include "tau/tau_fixed.h"

#define TAU_FBLIN_Z_MAX_ERR_LSB 2  /* stated bound for z3, z4 (LSB of Z3, Z4) */
#define TAU_FBLIN_V_MAX_ERR_LSB 56 /* stated bound for V (LSB of U), see the header comment */
#define TAU_FBLIN_MANT_SUM_MAX ((uint32_t)1u << 31) /* sum of |m| within one gain group */
#define TAU_FBLIN_SHIFT_MAX 32 /* largest group shift (the narrowing uses 32-bit shifts) */

/* Module status bits (bits 8..): which coordinate saturated this step. */
#define TAU_FBLIN_STATUS_Z1 (1u << 8)
#define TAU_FBLIN_STATUS_Z2 (1u << 9)
#define TAU_FBLIN_STATUS_Z3 (1u << 10)
#define TAU_FBLIN_STATUS_Z4 (1u << 11)

/* Gains (value = m 2^-s). ang: shift in [1, 32]. Groups {z3_*}, {z4_*}, {v_*}: one shift per
 * group in [1, TAU_FBLIN_SHIFT_MAX], sum of |m| <= TAU_FBLIN_MANT_SUM_MAX (checked by
 * tau_fblin_cfg_check). */
typedef struct {
    tau_gain_t ang;   /* Q31 of P -> Q31 angle in half-turns: P / pi */
    tau_gain_t z3_x3; /* c P / Z3 */
    tau_gain_t z3_s;  /* -k4 / Z3 */
    tau_gain_t z4_x4; /* c W / Z4 */
    tau_gain_t z4_cw; /* -2 k4 W / Z4, on cos * w (Q30 of W) */
    tau_gain_t v_u;   /* Z5 / (b U), on u + ff */
    tau_gain_t v_x2;  /* -c k1 W / (b U) */
    tau_gain_t v_x3;  /* c k3 P / (b U) */
    tau_gain_t v_sw2; /* -4 k4 W^2 / (b U), on sin * w^2 (Q29 of W^2) */
    tau_gain_t v_s;   /* k4 c / (b U) */
    tau_gain_t v_sc;  /* -2 k4^2 / (b U), on sin * cos (Q30) */
    tau_gain_t v_x3c; /* 2 k4 c P / (b U), on x3 * cos (Q30 of P) */
    tau_q31_t v_max;  /* output clamp [Q31 of U], > 0 */
} tau_fblin_cfg_t;

typedef struct {
    const tau_fblin_cfg_t *cfg;
    tau_q31_t z[4];   /* coordinates of the last tau_fblin_coords() */
    tau_q31_t sin_phi, cos_phi; /* Q31 */
    tau_q31_t x2, x3; /* inputs kept for tau_fblin_output */
    tau_q31_t w2;     /* w^2, Q30 of W^2 */
    uint32_t status;  /* TAU_STATUS_* | TAU_FBLIN_STATUS_* since the last tau_fblin_coords() */
    tau_q31_t v_raw;  /* V before the clamp (saturated to Q31) */
    /* Private, derived from cfg at init (the step reads these, never cfg): per gain group its
     * accumulator start acc0 = 2^(s-1) (64-bit, so that one LDRD gives both words of the
     * accumulator), the group's mantissas in the order they are used (so that the step reads
     * them in pairs), and the narrowing constants mul = 2^(32-s), sh = s - 1. */
    int64_t ang_acc0;
    uint32_t ang_mul;
    int32_t ang_m;
    int64_t z3_acc0;
    int32_t z3_m[2]; /* z3_x3, z3_s */
    uint32_t z3_mul, z3_sh;
    int64_t z4_acc0;
    int32_t z4_m[2]; /* z4_x4, z4_cw */
    uint32_t z4_mul, z4_sh;
    int64_t v_acc0;
    int32_t v_m[7];  /* v_u, v_x2, v_x3, v_sw2, v_s, v_sc, v_x3c */
    tau_q31_t v_max;
    uint32_t v_mul, v_sh;
} tau_fblin_t;

/* Full-state law on the linearised coordinates (Eq. 65): u = -sum_i beta_i e_zi, in Z5. */
typedef struct {
    tau_gain_t beta[4]; /* beta_i Z_i / Z5 (Z_1 = P, Z_2 = W, Z_3, Z_4); one group (one shift in
                           [1, 32], sum of |m| <= TAU_FBLIN_MANT_SUM_MAX) */
} tau_fblin_fs_cfg_t;

/* TAU_OK, TAU_ERR_NULL, TAU_ERR_CONFIG (gains of one group with different shifts), or
 * TAU_ERR_RANGE (a group shift outside [1, 32], a group's mantissa sum above
 * TAU_FBLIN_MANT_SUM_MAX, an angle gain shift outside [1, 32], v_max <= 0). */
tau_err_t tau_fblin_cfg_check(const tau_fblin_cfg_t *cfg);

/* Bind f to cfg (checked) and reset it. On error *f is unchanged. The group shifts are taken
 * from cfg here: after changing cfg, call tau_fblin_init again (tau_loop rebinds on every config
 * swap). */
tau_err_t tau_fblin_init(tau_fblin_t *f, const tau_fblin_cfg_t *cfg);

/* Clear the cached coordinates and status. */
void tau_fblin_reset(tau_fblin_t *f);

/* f->z = (h, h', h'', h''') from x (Q31 in P, W, P, W); z in (P, W, Z3, Z4). Clears f->status
 * first. The coordinates are left in the state only (no out-parameter: a pointer kept live
 * across the sin/cos evaluation costs a spill); callers read f->z, in pairs where they can. */
void tau_fblin_coords(tau_fblin_t *f, const tau_q31_t x[4]);

/* Linearising output V = (u + ff - Lf4(x)) / b for the x of the last tau_fblin_coords(); u and
 * ff in Q31 of Z5; returns Q31 of U clamped to +-v_max (TAU_STATUS_SAT_OUT). */
tau_q31_t tau_fblin_output(tau_fblin_t *f, tau_q31_t u, tau_q31_t ff);

/* TAU_OK, TAU_ERR_NULL, TAU_ERR_CONFIG or TAU_ERR_RANGE (the group rule above). */
tau_err_t tau_fblin_fs_check(const tau_fblin_fs_cfg_t *cfg);

/* u = -sum beta_i e_i for e = z - z* (Q31 in P, W, Z3, Z4); Q31 of Z5: exact 64-bit sum,
 * rounded half up once, saturated with TAU_STATUS_SAT_ACC ORed into *status. */
tau_q31_t tau_fblin_fs_law(const tau_fblin_fs_cfg_t *cfg, const tau_q31_t e[4], uint32_t *status);

/* ------------------------------------------------------------------ host/test design (double)
 * Not for the step path (the Cortex-M4 image must not call these). */

typedef struct {
    double k1; /* kappa1 = km^2 N^2 / (J1 Rm) [1/s] */
    double k2; /* kappa2 = ks / J1 [1/s^2] */
    double k3; /* kappa3 = ks (J1 + J2) / (J1 J2) [1/s^2] */
    double k4; /* kappa4 = m g l / (2 J2) [1/s^2] */
    double d;  /* delta = km N / (J1 Rm) [rad/(V s^2)] */
} tau_fblin_plant_t;

typedef struct {
    double pos; /* P: full scale of x1, x3, z1 [rad] */
    double vel; /* W: full scale of x2, x4, z2 [rad/s] */
    double z3;  /* Z3 [rad/s^2] */
    double z4;  /* Z4 [rad/s^3] */
    double u;   /* Z5: full scale of u, ff and Lf4 [rad/s^4] */
    double out; /* U: actuator full scale [V] */
} tau_fblin_scales_t;

/* Eq. (32) from the physical parameters: inertias J1, J2 [kg m^2], arm mass m [kg], length l [m],
 * gravity g [m/s^2], spring ks [N m/rad], pulley ratio N, torque constant km [N m/A], armature
 * resistance Rm [ohm]. TAU_ERR_RANGE for a non-positive inertia, ks, km or Rm. */
tau_err_t tau_fblin_plant_from_physical(double J1, double J2, double m, double l, double g,
                                        double ks, double N, double km, double Rm,
                                        tau_fblin_plant_t *p);

/* The Section 6.1 plant (l = 0.5 m, m = 0.1633 kg, J1 = 0.0136, J2 = 0.002405 kg m^2,
 * ks = 4 N m/rad, N = 16, km = 0.0724 N m/A, Rm = 2.983 ohm, g = 9.81 m/s^2). */
void tau_fblin_plant_default(tau_fblin_plant_t *p);

/* Default scales for that plant: P = 8 rad, W = 64 rad/s, Z3 = 2^14, Z4 = 2^18, Z5 = 2^25, U = 24 V. */
void tau_fblin_scales_default(tau_fblin_scales_t *s);

/* Quantise the coefficients for plant p at scales s (block scaling per group, the largest shift
 * the group rule allows), clamp |V| <= v_max [V] (0 < v_max <= U). TAU_ERR_RANGE if b = 0 or a
 * group's gains sum above 2^30 (choose larger scales). */
tau_err_t tau_fblin_cfg_design(const tau_fblin_plant_t *p, const tau_fblin_scales_t *s,
                               double v_max, tau_fblin_cfg_t *cfg);

/* FS gains from beta (Eq. 65, physical units 1/s^4, 1/s^3, 1/s^2, 1/s) at scales s. */
tau_err_t tau_fblin_fs_design(const double beta[4], const tau_fblin_scales_t *s,
                              tau_fblin_fs_cfg_t *cfg);

/* Eq. (68): beta for (s^2 + 2 zeta omega s + omega^2)^2, omega [rad/s]. */
void tau_fblin_fs_beta(double zeta, double omega, double beta[4]);

#endif /* TAU_FBLIN_H */
