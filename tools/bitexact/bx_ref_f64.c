/* bx_ref_f64.c — float64 references of the benchmarked control laws, for `make bench`'s
 * native_ns_per_step comparison (host only; libm allowed here, never in firmware).
 *
 * Each reference takes the same params as the fixed-point case (bx_case_<kind>.c), converts
 * gains to double (m·2^-s) and Q31 values to fractions (raw / 2^31), and runs the same law in
 * double with double delay lines (ring buffers with a mask, O(1) per step like the firmware).
 * Inputs arrive already converted to double, as a floating-point controller would get them.
 */
#include "bx_ref_f64.h"

#include <math.h>
#include <stdint.h>
#include <string.h>

#define LINE_CAP 8192u
#define N_LINES 4u

static double lines[N_LINES][LINE_CAP];
static uint32_t head;

static double g_of(const int32_t *p)
{
    return ldexp((double)p[0], -(int)(int8_t)p[1]);
}

static double q_of(int32_t v)
{
    return (double)v / 2147483648.0;
}

static double clampd(double x, double lo, double hi)
{
    return x > hi ? hi : (x < lo ? lo : x);
}

/* Push x on line l (all lines advance together at line_advance) and read k samples back. */
static void line_put(uint32_t l, double x)
{
    lines[l][head & (LINE_CAP - 1u)] = x;
}

static double line_get(uint32_t l, uint32_t k)
{
    return lines[l][(head - k) & (LINE_CAP - 1u)];
}

static void line_advance(void)
{
    head++;
}

static struct {
    double g[40];
    uint32_t n[8];
    double x1, x2, y1, integ, dfilt, v;
    int32_t prev;
    int have_prev;
} r;

/* ------------------------------------------------------------------ pd */
static int pd_init(const int32_t *p)
{
    r.g[0] = g_of(&p[0]);
    r.g[1] = g_of(&p[2]);
    r.g[2] = q_of(p[4]);
    r.n[0] = (uint32_t)p[5];
    r.n[1] = (uint32_t)p[6];
    return 0;
}

static void pd_step(const double *in, double *out)
{
    double p = -r.g[0] * in[0] - r.g[1] * in[1];
    double q = r.g[2];
    double u = (r.n[1] == 0u) ? clampd(p, -q, q) : q * tanh(p / q);
    line_put(0, u);
    out[0] = line_get(0, r.n[0]);
    line_advance();
}

/* ------------------------------------------------------------------ pr (general form) */
static int pr_init(const int32_t *p)
{
    r.n[0] = (uint32_t)p[0]; /* states */
    r.n[1] = (uint32_t)p[1]; /* delayed terms */
    for (uint32_t i = 0; i < 8; i++) {
        r.g[i] = g_of(&p[2 + 2 * i]);
    }
    for (uint32_t j = 0; j < 4; j++) {
        r.g[8 + j] = g_of(&p[18 + 4 * j]);
        r.g[12 + j] = (double)p[18 + 4 * j + 2]; /* src */
        r.g[16 + j] = (double)p[18 + 4 * j + 3]; /* delay */
    }
    r.g[20] = q_of(p[34]);
    r.g[21] = q_of(p[35]);
    return 0;
}

static void pr_step(const double *in, double *out)
{
    double u = 0.0;
    for (uint32_t i = 0; i < r.n[0]; i++) {
        u += r.g[i] * in[i];
    }
    for (uint32_t j = 0; j < r.n[1]; j++) {
        line_put(j, in[(uint32_t)r.g[12 + j]]);
        u += r.g[8 + j] * line_get(j, (uint32_t)r.g[16 + j]);
    }
    line_advance();
    out[0] = clampd(u, r.g[20], r.g[21]);
}

/* ------------------------------------------------------------------ pid_tdf */
static int pid_init(const int32_t *p)
{
    r.g[0] = g_of(&p[0]); /* kp */
    r.g[1] = g_of(&p[2]); /* kd */
    r.g[2] = g_of(&p[4]); /* ki */
    r.g[3] = g_of(&p[6]); /* K0 */
    r.n[0] = (uint32_t)p[8];
    r.g[4] = q_of(p[9]);
    r.g[5] = q_of(p[10]);
    r.g[6] = q_of(p[11]); /* beta */
    r.g[7] = q_of(p[12]); /* kb */
    r.n[1] = (uint32_t)p[13];
    r.integ = r.dfilt = r.y1 = 0.0;
    r.have_prev = 0;
    return 0;
}

static void pid_step(const double *in, double *out)
{
    double a = in[1] - in[0];
    double d = r.have_prev ? in[1] - r.y1 : 0.0;
    r.y1 = in[1];
    r.have_prev = 1;
    r.dfilt += r.g[6] * (d - r.dfilt);
    line_put(0, a);
    double a_del = line_get(0, r.n[0]);
    line_advance();
    double us = -(r.g[0] + r.g[3]) * a - r.g[1] * r.dfilt + r.g[3] * a_del + r.integ;
    double u = clampd(us, r.g[4], r.g[5]);
    double inc = -r.g[2] * a;
    if (r.n[1] == 0u) {
        if (!((us > r.g[5] && inc > 0.0) || (us < r.g[4] && inc < 0.0))) {
            r.integ += inc;
        }
    } else {
        r.integ += inc + r.g[7] * (u - us);
    }
    out[0] = u;
}

/* ------------------------------------------------------------------ receptance */
static int rec_init(const int32_t *p)
{
    r.n[0] = (uint32_t)p[0];
    for (uint32_t i = 0; i < 8; i++) {
        r.g[i] = g_of(&p[1 + 2 * i]);
        r.g[8 + i] = g_of(&p[17 + 2 * i]);
    }
    r.n[1] = (uint32_t)p[33];
    r.n[2] = (uint32_t)p[34];
    r.g[16] = q_of(p[35]);
    r.g[17] = q_of(p[36]);
    return 0;
}

static void rec_step(const double *in, double *out)
{
    double sf = 0.0, sg = 0.0;
    for (uint32_t i = 0; i < r.n[0]; i++) {
        sf += r.g[i] * in[8 + i];
        sg += r.g[8 + i] * in[i];
    }
    line_put(0, sf);
    line_put(1, sg);
    double u = line_get(0, r.n[1]) + line_get(1, r.n[2]) + in[16];
    line_advance();
    out[0] = clampd(u, r.g[16], r.g[17]);
}

/* ------------------------------------------------------------------ vel */
static int vel_init(const int32_t *p)
{
    r.g[0] = g_of(&p[0]) / 2147483648.0; /* counts per sample -> fraction of full scale */
    r.g[1] = q_of(p[2]);
    r.v = 0.0;
    r.have_prev = 0;
    return 0;
}

static void vel_step(const double *in, double *out)
{
    /* The count arrives as a double holding an integer; the difference wraps like the counter. */
    int32_t c = (int32_t)in[0];
    double v0 = r.have_prev ? r.g[0] * (double)(int32_t)((uint32_t)c - (uint32_t)r.prev) : 0.0;
    r.prev = c;
    r.have_prev = 1;
    r.v += r.g[1] * (v0 - r.v);
    out[0] = r.v;
}

/* ------------------------------------------------------------------ fblin + pr */
static int fblin_pr_init(const int32_t *p)
{
    for (uint32_t i = 0; i < 12; i++) {
        r.g[i] = g_of(&p[2 * i]);
    }
    r.g[12] = q_of(p[24]); /* v_max */
    r.g[13] = g_of(&p[25]); /* kp */
    r.g[14] = g_of(&p[27]); /* kr */
    r.g[15] = g_of(&p[29]); /* alpha1 */
    r.g[16] = g_of(&p[31]); /* alpha2 */
    r.n[0] = (uint32_t)p[33];
    r.g[17] = q_of(p[34]);
    r.g[18] = q_of(p[35]);
    return 0;
}

static void fblin_pr_step(const double *in, double *out)
{
    const double *x = in, *zref = &in[4];
    double phi = x[0] + x[2], w = x[1] + x[3];
    double ang = 3.14159265358979323846 * r.g[0] * phi; /* ang maps the P fraction to half-turns */
    double s = sin(ang), c = cos(ang);
    double z[4] = {phi, w, r.g[1] * x[2] + r.g[2] * s, r.g[3] * x[3] + r.g[4] * c * w};
    double e[4];
    for (int i = 0; i < 4; i++) {
        e[i] = z[i] - zref[i];
    }
    line_put(0, e[0]);
    double u = -r.g[13] * e[0] + r.g[14] * line_get(0, r.n[0]) - r.g[15] * e[2] - r.g[16] * e[3];
    line_advance();
    u = clampd(u, r.g[17], r.g[18]);
    double v = r.g[5] * (u + in[8]) + r.g[6] * x[1] + r.g[7] * x[2] + r.g[8] * s * w * w +
               r.g[9] * s + r.g[10] * s * c + r.g[11] * x[2] * c;
    out[0] = clampd(v, -r.g[12], r.g[12]);
}

/* ------------------------------------------------------------------ plain PIDs */
static int ref_pid_init(const int32_t *p)
{
    r.n[0] = (uint32_t)p[0];
    double kp = q_of(p[1]), ki = q_of(p[2]), kd = q_of(p[3]);
    r.g[0] = kp + ki + kd;
    r.g[1] = -(kp + 2.0 * kd);
    r.g[2] = kd;
    r.g[3] = kp;
    r.g[4] = ki;
    r.g[5] = q_of(p[4]);
    r.g[6] = q_of(p[5]);
    r.x1 = r.x2 = r.y1 = r.integ = 0.0;
    return 0;
}

static void ref_pid_step(const double *in, double *out)
{
    double e = in[0];
    if (r.n[0] == 0u) {
        double y = r.y1 + r.g[0] * e + r.g[1] * r.x1 + r.g[2] * r.x2;
        r.x2 = r.x1;
        r.x1 = e;
        r.y1 = y;
        out[0] = y;
        return;
    }
    r.integ = clampd(r.integ + r.g[4] * e, -r.g[5], r.g[5]);
    double u = r.g[3] * e + r.integ + r.g[2] * (e - r.x1);
    r.x1 = e;
    out[0] = clampd(u, -r.g[6], r.g[6]);
}

/* ------------------------------------------------------------------ table */
static const bx_ref_t refs[] = {
    {"pd", pd_init, pd_step},
    {"pr", pr_init, pr_step},
    {"pid_tdf", pid_init, pid_step},
    {"receptance", rec_init, rec_step},
    {"vel", vel_init, vel_step},
    {"fblin_pr", fblin_pr_init, fblin_pr_step},
    {"ref_pid", ref_pid_init, ref_pid_step},
    {NULL, NULL, NULL},
};

const bx_ref_t *bx_ref_find(const char *kind)
{
    for (const bx_ref_t *f = refs; f->kind != NULL; f++) {
        if (strcmp(f->kind, kind) == 0) {
            memset(lines, 0, sizeof lines);
            head = 0;
            memset(&r, 0, sizeof r);
            return f;
        }
    }
    return NULL;
}
