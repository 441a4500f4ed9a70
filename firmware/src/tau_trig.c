/* tau_trig.c — fixed-point sine and cosine (see tau_trig.h for the format and error bound). */
#include "tau/tau_trig.h"

/* Polynomials in t in [-1, 1], the angle within the nearest quadrant as a fraction of pi/4:
 *   sin(pi/4 t) ~ t (S0 + S1 u + S2 u^2 + S3 u^3 + S4 u^4),   u = t^2
 *   cos(pi/4 t) ~ 1 + u (C1 + C2 u + C3 u^2 + C4 u^3)
 * Coefficients: minimax (Lawson-weighted least squares on 20000 Chebyshev nodes) of the odd
 * degree-9 and even degree-8 polynomials, fitted by the project in float64; truncation error
 * 0.004 LSB (sin) and 0.10 LSB (cos, including the constant term's 4.7e-11 deviation from 1).
 * Each is stored scaled by 2^k (k = 31, 34, 39, 45, 52 for sin; 32, 36, 42, 48 for cos) so that
 * it carries 30-31 significant bits; every Horner partial sum stays below 0.8 * 2^31 (checked
 * over u in [0, 1] when fitting), and each step shifts from one scale to the next. */
#define S0 ((int32_t)1686629713)  /*  7.85398163e-01 * 2^31 (pi/4) */
#define S1 ((int32_t)-1387197330) /* -8.07455118e-02 * 2^34 */
#define S2 ((int32_t)1369107744)  /*  2.49039248e-03 * 2^39 */
#define S3 ((int32_t)-1286742367) /* -3.65714177e-05 * 2^45 */
#define S4 ((int32_t)1389646084)  /*  3.08563416e-07 * 2^52 */
#define C1 ((int32_t)-1324675869) /* -3.08425135e-01 * 2^32 */
#define C2 ((int32_t)1089500935)  /*  1.58543252e-02 * 2^36 */
#define C3 ((int32_t)-1433493186) /* -3.25938614e-04 * 2^42 */
#define C4 ((int32_t)993553565)   /*  3.52981134e-06 * 2^48 */

/* round(a * b * 2^-n) for products that the callers keep in range (no saturation needed:
 * |a|, |b| <= 2^31 and the result fits by construction of the coefficient scaling). */
static inline int32_t mul_shr(int32_t a, int32_t b, unsigned n)
{
    int64_t p = (int64_t)a * b;
    return (int32_t)((p + ((int64_t)1 << (n - 1))) >> n);
}

void tau_trig_sincos(tau_q31_t angle, tau_q31_t *sin_out, tau_q31_t *cos_out)
{
    /* Nearest quadrant q and the remainder r in [-2^29, 2^29) half-turns/2^31 = [-pi/4, pi/4). */
    uint32_t ua = (uint32_t)angle;
    uint32_t q = ((ua + 0x20000000u) >> 30) & 3u;
    int32_t r = (int32_t)(ua - (q << 30));
    int32_t t = (int32_t)((uint32_t)r << 2); /* Q31, t in [-1, 1) */
    int32_t u = tau_q31_mul(t, t);           /* Q31 t^2; t = -1 saturates to 1 - 2^-31 */

    /* sin: each Horner value keeps the scale of the coefficient it is added to. */
    int32_t ps = mul_shr(u, S4, 38) + S3;  /* 2^45 */
    ps = mul_shr(u, ps, 37) + S2;          /* 2^39 */
    ps = mul_shr(u, ps, 36) + S1;          /* 2^34 */
    ps = mul_shr(u, ps, 34) + S0;          /* 2^31 */
    int32_t s = mul_shr(t, ps, 31);        /* Q31, |s| <= sin(pi/4) */

    int32_t pc = mul_shr(u, C4, 37) + C3;  /* 2^42 */
    pc = mul_shr(u, pc, 37) + C2;          /* 2^36 */
    pc = mul_shr(u, pc, 35) + C1;          /* 2^32 */
    /* c = 1 + u * pc: in [cos(pi/4), 1]; 1 itself saturates to INT32_MAX. */
    int64_t cw = ((int64_t)1 << 31) + (((int64_t)u * pc + ((int64_t)1 << 31)) >> 32);
    int32_t c = tau_sat_q31(cw);

    /* Rotate by q quarter-turns; |s| < 1 and c > 0, so no negation overflows. */
    int32_t so, co;
    switch (q) {
    case 0:
        so = s;
        co = c;
        break;
    case 1:
        so = c;
        co = -s;
        break;
    case 2:
        so = -s;
        co = -c;
        break;
    default:
        so = -c;
        co = s;
        break;
    }
    if (sin_out != 0) {
        *sin_out = so;
    }
    if (cos_out != 0) {
        *cos_out = co;
    }
}

tau_q31_t tau_trig_sin(tau_q31_t angle)
{
    tau_q31_t s;
    tau_trig_sincos(angle, &s, 0);
    return s;
}

tau_q31_t tau_trig_cos(tau_q31_t angle)
{
    tau_q31_t c;
    tau_trig_sincos(angle, 0, &c);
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
