/* tau_ctl.h — private helpers shared by the controllers (tau_pd, tau_pr, tau_pid_tdf,
 * tau_receptance). Not API: nothing outside firmware/src includes this file.
 *
 * Common-shift accumulation. A controller's gains are brought to one shift S at init
 * (tau_ctl_align), so that a step is a chain of exact 32x32->64 multiply-accumulates (SMLAL)
 * followed by ONE rounding and clamp:
 *
 *     u = clamp(floor((2^(S-1) + Σ x_i·m_i) / 2^S), lo, hi)      (= round half up, clamped)
 *
 * The accumulator starts at acc0 = 2^(S-1) − base·2^S, where base is the lower clamp limit
 * (raised to the smallest result the accumulator can reach when S is large), so that
 *
 *     accb = acc0 + Σ x_i·m_i  lies in [0, span)  <=>  the result lies in [lo, hi]
 *
 * (one unsigned 64-bit compare of the signed accb), and then floor(accb / 2^S) < 2^32, whose shift needs only the
 * low word of the product chain:
 *
 *     S <= 32:  floor(accb/2^S) = hi32·2^(32-S) + floor(lo32·2^(32-S) / 2^32)   (UMULL + MLA)
 *     S >  32:  floor(accb/2^S) = hi32 >> (S-32)                                (LSR)
 *
 * encoded branch-free as ((hi32·mul + umulhi(lo32, mul)) >> sh) + base with (mul, sh) =
 * (2^(32-S), 0) or (1, S-32). Exact: error <= 0.5 LSB against the real-valued law.
 * Out of range (the rare path) the true accumulator is accb + t_base and the side is acc < t_lo.
 *
 * Headroom: with Σ|m_i| < 3·2^29 and |x_i| <= 2^31, |Σ x_i·m_i| <= 0.75·2^62, |t_base| <= 2^62
 * and |acc0 + Σ| < 1.875·2^62: the signed 64-bit chain never overflows (no UB, no wrap), and a
 * negative accb is >= 2^63 as unsigned, above every span.
 */
#ifndef TAU_CTL_H
#define TAU_CTL_H

#include <stdbool.h>
#include <stddef.h>
#include <stdint.h>

#include "tau/tau_delay.h"
#include "tau/tau_err.h"
#include "tau/tau_fixed.h"

#if defined(__ARM_FEATURE_DSP) && (__ARM_FEATURE_DSP == 1)
#define TAU_CTL_HAVE_DSP 1
#include <arm_acle.h>
#else
#define TAU_CTL_HAVE_DSP 0
#endif

/* Largest common shift a controller uses (see tau_ctl_narrow_setup). */
#define TAU_CTL_SHIFT_MAX 59
/* Mantissa-sum bound of one accumulator: Σ|m| < 3·2^29 keeps |Σ x·m| <= 0.75·2^62, so that the
 * accumulator with its start value stays below 2^63 in magnitude (signed, no wrap). */
#define TAU_CTL_MANT_SUM_MAX ((uint64_t)3 << 29)
/* Smallest mantissa magnitude of a nonzero gain after alignment: >= 24 significant bits. */
#define TAU_CTL_MANT_MIN ((int32_t)1 << 23)

/* Narrowing constants for one accumulator (see the file comment). */
typedef struct {
    int64_t acc0;   /* 2^(S-1) − t_base: the accumulator's start value */
    uint64_t span;  /* (hi_eff − base + 1)·2^S, or 0 when no reachable result is in range */
    int64_t t_base; /* base·2^S (exact) */
    int64_t t_lo;   /* lo·2^S saturated to int64: acc < t_lo  <=>  result < lo */
    uint32_t mul;   /* 2^(32-S) for S <= 32, else 1 */
    uint32_t sh;    /* 0 for S <= 32, else S-32 */
    int32_t base;   /* max(lo, smallest reachable result) */
} tau_ctl_narrow_t;

/* Bring n gains to one shift S: S = min(s_max, smallest shift among the nonzero gains), lowered
 * while the aligned mantissas m[i] = round_half_up(g[i].m · 2^(S − g[i].s)) have Σ|m[i]| >=
 * sum_max (sum_max <= 2^32 keeps each |m[i]| < 2^31). Every shift is a right shift (S <= every
 * nonzero gain's shift), so the largest gain keeps its bits and smaller ones are rounded onto the
 * common grid (a gain given at S is used exactly). Errors: TAU_ERR_RANGE when a gain is invalid
 * (shift outside [TAU_GAIN_ACC_SHIFT_MIN, 62], mantissa INT32_MIN), when S would drop below
 * TAU_GAIN_ACC_SHIFT_MIN, or when a nonzero gain keeps fewer than 24 significant bits
 * (|m[i]| < 2^23). Outputs are written only on success. */
tau_err_t tau_ctl_align(const tau_gain_t *g, unsigned n, int s_max, uint64_t sum_max, int32_t *m,
                        uint32_t *s);

/* round_half_up(m · 2^-k) for any k (k >= 64 gives 0). */
int64_t tau_ctl_shr_round(int64_t m, unsigned k);

/* Narrowing constants for shift s (TAU_GAIN_ACC_SHIFT_MIN..TAU_CTL_SHIFT_MAX) and the clamp
 * [lo, hi] (lo <= hi), for sums |Σ x·m| <= 0.75·2^62 (the headroom rule). */
void tau_ctl_narrow_setup(tau_ctl_narrow_t *nw, uint32_t s, tau_q31_t lo, tau_q31_t hi);

/* The in-range result from accb (see the file comment). */
static inline int32_t tau_ctl_shift(int64_t acc, uint32_t mul, uint32_t sh, int32_t base)
{
    uint32_t lo = (uint32_t)(uint64_t)acc;
    uint32_t hi = (uint32_t)((uint64_t)acc >> 32);
    uint32_t t = (uint32_t)(((uint64_t)lo * mul) >> 32);
    return (int32_t)(((hi * mul + t) >> sh) + (uint32_t)base);
}

/* True when acc (started at acc0) is in range: one unsigned compare. */
static inline bool tau_ctl_in_range(int64_t acc, uint64_t span)
{
    return (uint64_t)acc < span;
}

/* True when the out-of-range acc (started at acc0) lies below lo (else above hi). */
static inline bool tau_ctl_below(int64_t acc, int64_t t_base, int64_t t_lo)
{
    return acc + t_base < t_lo; /* the true accumulator, |.| < 2^63 */
}

/* acc + a·b (64-bit, exact, wrapping like the SMLAL instruction; callers keep |acc| < 2^63).
 * GCC sometimes expands a widening product of a value it knows came from a 64-bit one into a
 * 64x64 multiply (three instructions more); on Thumb-2 the instruction is written out. */
static inline int64_t tau_ctl_smlal(int64_t acc, int32_t a, int32_t b)
{
#if defined(__thumb2__) || (defined(__ARM_ARCH) && __ARM_ARCH >= 6 && defined(__arm__))
    __asm__("smlal %Q0, %R0, %1, %2" : "+r"(acc) : "r"(a), "r"(b));
    return acc;
#else
    return (int64_t)((uint64_t)acc + (uint64_t)((int64_t)a * b));
#endif
}

/* (hi:lo) += a·b on an accumulator held as two separate words (no register pair needed). Exact,
 * the same as tau_ctl_smlal. */
static inline void tau_ctl_smlal_w(uint32_t *lo, uint32_t *hi, int32_t a, int32_t b)
{
#if defined(__thumb2__) || (defined(__ARM_ARCH) && __ARM_ARCH >= 6 && defined(__arm__))
    __asm__("smlal %0, %1, %2, %3" : "+r"(*lo), "+r"(*hi) : "r"(a), "r"(b));
#else
    uint64_t acc = (((uint64_t)*hi << 32) | *lo) + (uint64_t)((int64_t)a * b);
    *lo = (uint32_t)acc;
    *hi = (uint32_t)(acc >> 32);
#endif
}

/* (hi:lo) = a·b + lo + hi, unsigned (never overflows 64 bits): UMAAL on cores with the DSP
 * extension (ACLE has no intrinsic for it), the same integer formula elsewhere. */
static inline void tau_ctl_umaal(uint32_t *lo, uint32_t *hi, uint32_t a, uint32_t b)
{
#if defined(__GNUC__) && defined(__thumb2__) && TAU_CTL_HAVE_DSP
    __asm__("umaal %0, %1, %2, %3" : "+r"(*lo), "+r"(*hi) : "r"(a), "r"(b));
#else
    uint64_t r = (uint64_t)a * b + *lo + *hi;
    *lo = (uint32_t)r;
    *hi = (uint32_t)(r >> 32);
#endif
}

/* a + b, a - b into *r; true when the int32 result overflowed (*r is then the wrapped value).
 * GCC/Clang: the V flag of ADDS/SUBS on the M4. */
static inline bool tau_ctl_add_ovf(int32_t a, int32_t b, int32_t *r)
{
#if defined(__GNUC__)
    return __builtin_add_overflow(a, b, r);
#else
    int64_t w = (int64_t)a + b;
    *r = (int32_t)(uint32_t)(uint64_t)w;
    return w != *r;
#endif
}

static inline bool tau_ctl_sub_ovf(int32_t a, int32_t b, int32_t *r)
{
#if defined(__GNUC__)
    return __builtin_sub_overflow(a, b, r);
#else
    int64_t w = (int64_t)a - b;
    *r = (int32_t)(uint32_t)(uint64_t)w;
    return w != *r;
#endif
}

/* A point that GCC's instruction scheduler moves nothing across (a volatile asm is a scheduling
 * barrier; it touches no register and no memory, so it costs no instruction): a load placed
 * after it is not hoisted ahead of the work before it, where it would only lengthen the live
 * ranges and cost a spill. No effect on results. */
#if defined(__GNUC__)
#define TAU_CTL_SCHED_BARRIER() __asm__ volatile("")
#else
#define TAU_CTL_SCHED_BARRIER() ((void)0)
#endif

/* Leading zeros of x != 0 (CLZ). */
static inline unsigned tau_ctl_clz(uint32_t x)
{
#if defined(__GNUC__)
    return (unsigned)__builtin_clz(x);
#else
    unsigned n = 0;
    while ((x & 0x80000000u) == 0u) {
        x <<= 1;
        n++;
    }
    return n;
#endif
}

/* a - b saturated to Q31 (QSUB on cores with the DSP extension; same result everywhere). */
static inline int32_t tau_ctl_qsub(int32_t a, int32_t b)
{
#if TAU_CTL_HAVE_DSP
    return __qsub(a, b);
#else
    return tau_q31_sub(a, b);
#endif
}

/* a + b saturated to Q31. */
static inline int32_t tau_ctl_qadd(int32_t a, int32_t b)
{
#if TAU_CTL_HAVE_DSP
    return __qadd(a, b);
#else
    return tau_q31_add(a, b);
#endif
}

/* Saturating add/sub with a saturation flag: on cores with the DSP extension QADD/QSUB and the
 * sticky Q bit (cleared by TAU_CTL_Q_CLEAR at the start of a step, read once by TAU_CTL_Q_READ);
 * elsewhere an exact overflow test per operation. Both give the same results and the same flag.
 * Usage: uint32_t qf = 0; TAU_CTL_Q_CLEAR(); x = TAU_CTL_QSUB(a, b, qf); ...; TAU_CTL_Q_READ(qf);
 * then qf is 1 when any of them saturated. */
#if TAU_CTL_HAVE_DSP && defined(__ARM_FEATURE_QBIT)
/* The ACLE Q-bit intrinsics: GCC orders them against QADD/QSUB (plain inline asm would not). */
#define TAU_CTL_Q_CLEAR() __set_saturation_occurred(0)
#define TAU_CTL_Q_READ(flag) ((flag) = (uint32_t)(__saturation_occurred() != 0))
#define TAU_CTL_QSUB(a, b, flag) __qsub((a), (b))
#define TAU_CTL_QADD(a, b, flag) __qadd((a), (b))
#else
static inline int32_t tau_ctl_qsub_flag(int32_t a, int32_t b, uint32_t *flag)
{
    int64_t w = (int64_t)a - b;
    int32_t r = tau_sat_q31(w);
    *flag |= (uint32_t)(r != w);
    return r;
}
static inline int32_t tau_ctl_qadd_flag(int32_t a, int32_t b, uint32_t *flag)
{
    int64_t w = (int64_t)a + b;
    int32_t r = tau_sat_q31(w);
    *flag |= (uint32_t)(r != w);
    return r;
}
#define TAU_CTL_Q_CLEAR() ((void)0)
#define TAU_CTL_Q_READ(flag) ((void)0)
#define TAU_CTL_QSUB(a, b, flag) tau_ctl_qsub_flag((a), (b), &(flag))
#define TAU_CTL_QADD(a, b, flag) tau_ctl_qadd_flag((a), (b), &(flag))
#endif

/* Two adjacent 32-bit members f1, f2 (f2 right after f1, 4-aligned; nested designators such as
 * line.head allowed) of *p into a and b. On Thumb-2 one LDRD addressed from p itself (GCC splits
 * 64-bit loads early and seldom pairs the halves again; addressing from p avoids materialising
 * &p->f1). Elsewhere two plain loads: the same values (there a pointer member may be 8 bytes,
 * so the layout check is made on Thumb-2 only). The asm names all of *p as read, so it is
 * ordered after every earlier store to *p. */
#define TAU_CTL_PAIR_CHECK(p, f1, f2)                                                           \
    ((void)sizeof(char[(offsetof(__typeof__(*(p)), f2) ==                                      \
                        offsetof(__typeof__(*(p)), f1) + 4u) &&                                \
                               (offsetof(__typeof__(*(p)), f1) % 4u == 0u) &&                  \
                               sizeof((p)->f1) == 4u && sizeof((p)->f2) == 4u                  \
                           ? 1                                                                 \
                           : -1]))
#if defined(__GNUC__) && defined(__thumb2__)
#define TAU_CTL_LDRD(a, b, p, f1, f2)                                                           \
    do {                                                                                       \
        TAU_CTL_PAIR_CHECK(p, f1, f2);                                                         \
        __asm__("ldrd %0, %1, [%2, %3]"                                                        \
                : "=r"(a), "=r"(b)                                                             \
                : "r"(p), "i"(offsetof(__typeof__(*(p)), f1)), "m"(*(p)));                     \
    } while (0)
/* The 64-bit member f of *p (int64_t or uint64_t) into v, one LDRD straight into a register
 * pair (GCC otherwise loads the halves separately and moves them into the pair). */
#define TAU_CTL_LD64(v, p, f)                                                                   \
    do {                                                                                       \
        uint32_t ld64lo_, ld64hi_;                                                             \
        (void)sizeof(char[(sizeof((p)->f) == 8u && offsetof(__typeof__(*(p)), f) % 4u == 0u)  \
                              ? 1                                                              \
                              : -1]);                                                          \
        __asm__("ldrd %0, %1, [%2, %3]"                                                        \
                : "=r"(ld64lo_), "=r"(ld64hi_)                                                 \
                : "r"(p), "i"(offsetof(__typeof__(*(p)), f)), "m"(*(p)));                      \
        (v) = (__typeof__(v))(((uint64_t)ld64hi_ << 32) | ld64lo_);                            \
    } while (0)
/* The two words of the 64-bit member f of *p into lo and hi (separate registers): one LDRD. */
#define TAU_CTL_LD64W(lo, hi, p, f)                                                             \
    do {                                                                                       \
        (void)sizeof(char[(sizeof((p)->f) == 8u && offsetof(__typeof__(*(p)), f) % 4u == 0u)  \
                              ? 1                                                              \
                              : -1]);                                                          \
        __asm__("ldrd %0, %1, [%2, %3]"                                                        \
                : "=r"(lo), "=r"(hi)                                                           \
                : "r"(p), "i"(offsetof(__typeof__(*(p)), f)), "m"(*(p)));                      \
    } while (0)
/* p->f = hi·2^32 + lo for a 64-bit member: one STRD. */
#define TAU_CTL_ST64W(lo, hi, p, f)                                                             \
    do {                                                                                       \
        (void)sizeof(char[(sizeof((p)->f) == 8u && offsetof(__typeof__(*(p)), f) % 4u == 0u)  \
                              ? 1                                                              \
                              : -1]);                                                          \
        __asm__("strd %1, %2, [%3, %4]"                                                        \
                : "+m"(*(p))                                                                   \
                : "r"((uint32_t)(lo)), "r"((uint32_t)(hi)), "r"(p),                            \
                  "i"(offsetof(__typeof__(*(p)), f)));                                         \
    } while (0)
/* p->f1 = a, p->f2 = b (adjacent 32-bit members, as for TAU_CTL_LDRD): one STRD. The asm
 * names all of *p as read and written, so it stays ordered against every access to *p. */
#define TAU_CTL_STRD(a, b, p, f1, f2)                                                           \
    do {                                                                                       \
        TAU_CTL_PAIR_CHECK(p, f1, f2);                                                         \
        __asm__("strd %1, %2, [%3, %4]"                                                        \
                : "+m"(*(p))                                                                   \
                : "r"(a), "r"(b), "r"(p), "i"(offsetof(__typeof__(*(p)), f1)));                \
    } while (0)
/* p->f = v for a 64-bit member: one STRD of its two words (any two registers). */
#define TAU_CTL_ST64(v, p, f)                                                                   \
    do {                                                                                       \
        uint64_t st64v_ = (uint64_t)(v);                                                       \
        (void)sizeof(char[(sizeof((p)->f) == 8u && offsetof(__typeof__(*(p)), f) % 4u == 0u)  \
                              ? 1                                                              \
                              : -1]);                                                          \
        __asm__("strd %1, %2, [%3, %4]"                                                        \
                : "+m"(*(p))                                                                   \
                : "r"((uint32_t)st64v_), "r"((uint32_t)(st64v_ >> 32)), "r"(p),                \
                  "i"(offsetof(__typeof__(*(p)), f)));                                         \
    } while (0)
/* a = arr[i], b = arr[i + 1] for an int32_t array (a constant i): one LDRD. */
#define TAU_CTL_LDRD_IDX(a, b, arr, i)                                                          \
    __asm__("ldrd %0, %1, [%2, %3]"                                                            \
            : "=r"(a), "=r"(b)                                                                 \
            : "r"(arr), "i"((i) * 4), "m"(*(const int32_t(*)[(i) + 2])(const void *)(arr)))
#else
#define TAU_CTL_LDRD_IDX(a, b, arr, i)                                                          \
    do {                                                                                       \
        (a) = (arr)[i];                                                                        \
        (b) = (arr)[(i) + 1];                                                                  \
    } while (0)
#define TAU_CTL_LDRD(a, b, p, f1, f2)                                                           \
    do {                                                                                       \
        (a) = (p)->f1;                                                                         \
        (b) = (p)->f2;                                                                         \
    } while (0)
#define TAU_CTL_LD64(v, p, f) ((v) = (p)->f)
#define TAU_CTL_LD64W(lo, hi, p, f)                                                             \
    do {                                                                                       \
        (lo) = (uint32_t)(uint64_t)(p)->f;                                                     \
        (hi) = (uint32_t)((uint64_t)(p)->f >> 32);                                             \
    } while (0)
#define TAU_CTL_ST64W(lo, hi, p, f)                                                             \
    ((p)->f = (__typeof__((p)->f))(((uint64_t)(uint32_t)(hi) << 32) | (uint32_t)(lo)))
#define TAU_CTL_STRD(a, b, p, f1, f2)                                                           \
    do {                                                                                       \
        (p)->f1 = (a);                                                                         \
        (p)->f2 = (b);                                                                         \
    } while (0)
#define TAU_CTL_ST64(v, p, f) ((p)->f = (v))
#endif

/* tau_delay_step() plus the DELAY_FILL status, with the line's fields held in registers across
 * the buffer store (the header's inline version must reload them because the int32_t store may
 * alias them). Same effect on *d as tau_delay_push() followed by tau_delay_read(). */
static inline int32_t tau_ctl_delay_step(tau_delay_t *d, int32_t x, uint32_t *st)
{
    int32_t *buf = d->buf;
    uint32_t mask = d->mask;
    uint32_t n = d->delay;
    uint32_t cnt = d->count;
    uint32_t head = (d->head + 1u) & mask;
    d->head = head;
    buf[head] = x;
    int32_t y = buf[(head - n) & mask];
    if (cnt <= n) {
        cnt++;
        d->count = cnt;
        d->valid = (cnt > n);
        if (cnt <= n) {
            *st |= TAU_STATUS_DELAY_FILL;
        }
    }
    return y;
}

/* y = the push-and-read of line p->line (a tau_delay_t member of *p) for a line that is already
 * valid (count > delay: then tau_delay_push changes only head and the buffer, and there is no
 * DELAY_FILL status). Two LDRDs for buf/mask and head/delay, then 7 instructions: the same
 * effect as tau_delay_step(&p->line, x) on such a line. The callers' gates guarantee validity. */
#define TAU_CTL_DELAY_STEP_VALID(y, p, line, x)                                                 \
    do {                                                                                       \
        int32_t *dbuf_;                                                                        \
        uint32_t dmask_, dhead_, dn_;                                                          \
        TAU_CTL_LDRD(dbuf_, dmask_, p, line.buf, line.mask);                                   \
        TAU_CTL_LDRD(dhead_, dn_, p, line.head, line.delay);                                   \
        dhead_ = (dhead_ + 1u) & dmask_;                                                       \
        (p)->line.head = dhead_;                                                               \
        dbuf_[dhead_] = (x);                                                                   \
        (y) = dbuf_[(dhead_ - dn_) & dmask_];                                                  \
    } while (0)

#endif /* TAU_CTL_H */
