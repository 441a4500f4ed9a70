/* bx_bench_native.c — native step times for `make bench`.
 *
 *   bxbench IN.bin      for every record: ns per step of the fixed-point case (the firmware
 *                       built with cc -O2, through the same case adapter as the bit-exactness
 *                       harness) and of its float64 reference (bx_ref_f64.c), one line each:
 *                       "time <label> kind=<kind> fixed_ns=<x> ref_ns=<y|nan>"
 * Each record's steps are run REPS times from a fresh init; the minimum over the repetitions is
 * reported (the least disturbed run on a shared machine). Inputs are read into memory first.
 */
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#include "bx_case.h"
#include "bx_format.h"
#include "bx_ref_f64.h"

#define REPS 7
#define MIN_STEPS 20000u /* each repetition runs the record's steps until at least this many */

void bx_mark(void)
{
}

void bx_port_run_isr(void (*fn)(void *), void *arg)
{
    fn(arg);
}

static double now_ns(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (double)ts.tv_sec * 1e9 + (double)ts.tv_nsec;
}

static uint32_t rd32(const uint8_t *p)
{
    return (uint32_t)p[0] | ((uint32_t)p[1] << 8) | ((uint32_t)p[2] << 16) | ((uint32_t)p[3] << 24);
}

static volatile int32_t sink_i;
static volatile double sink_d;

int main(int argc, char **argv)
{
    if (argc != 2) {
        fprintf(stderr, "usage: %s IN.bin\n", argv[0]);
        return 1;
    }
    FILE *f = fopen(argv[1], "rb");
    if (f == NULL) {
        perror(argv[1]);
        return 1;
    }
    fseek(f, 0, SEEK_END);
    long len = ftell(f);
    fseek(f, 0, SEEK_SET);
    uint8_t *data = malloc((size_t)len);
    if (data == NULL || fread(data, 1, (size_t)len, f) != (size_t)len) {
        fprintf(stderr, "bxbench: cannot read %s\n", argv[1]);
        return 1;
    }
    fclose(f);

    long pos = 0;
    while (pos < len) {
        if (rd32(data + pos) != BX_IN_MAGIC) {
            fprintf(stderr, "bxbench: bad record at %ld\n", pos);
            return 1;
        }
        char kind[BX_NAME_LEN + 1] = {0}, label[BX_NAME_LEN + 1] = {0};
        memcpy(kind, data + pos + 4, BX_NAME_LEN);
        memcpy(label, data + pos + 36, BX_NAME_LEN);
        uint32_t n_params = rd32(data + pos + 68), n_in = rd32(data + pos + 72);
        uint32_t n_out = rd32(data + pos + 76), n_steps = rd32(data + pos + 80);
        const uint8_t *pp = data + pos + 88;
        pos += 88 + 4L * (long)(n_params + n_in * n_steps);

        int32_t params[BX_MAX_PARAMS];
        for (uint32_t i = 0; i < n_params; i++) {
            params[i] = (int32_t)rd32(pp + 4 * i);
        }
        int32_t *in = malloc(sizeof(int32_t) * n_in * n_steps + 1);
        double *din = malloc(sizeof(double) * n_in * n_steps + 1);
        for (uint32_t k = 0; k < n_in * n_steps; k++) {
            in[k] = (int32_t)rd32(pp + 4 * (n_params + k));
            /* counts (vel) stay integers; everything else is a Q31 fraction */
            din[k] = (strcmp(kind, "vel") == 0) ? (double)in[k] : (double)in[k] / 2147483648.0;
        }
        const bx_case_t *c = NULL;
        for (const bx_case_t *const *cp = bx_case_list; *cp != NULL; cp++) {
            if (strcmp((*cp)->kind, kind) == 0) {
                c = *cp;
            }
        }
        if (c == NULL || c->n_in != n_in || c->n_out != n_out) {
            fprintf(stderr, "bxbench: record %s does not match a case\n", label);
            return 1;
        }
        uint32_t loops = (MIN_STEPS + n_steps - 1u) / n_steps;
        double best_fixed = 1e300, best_ref = 1e300;
        int have_ref = 0;
        for (int rep = 0; rep < REPS; rep++) {
            int32_t out[BX_MAX_OUT];
            uint32_t sb;
            double t = 0.0;
            for (uint32_t l = 0; l < loops; l++) {
                bx_arena_reset();
                if (c->init(bx_state(), params, &sb) != TAU_OK) {
                    fprintf(stderr, "bxbench: init of %s failed\n", label);
                    return 1;
                }
                double t0 = now_ns();
                for (uint32_t k = 0; k < n_steps; k++) {
                    c->step(bx_state(), &in[k * n_in], out);
                }
                t += now_ns() - t0;
                sink_i = out[0];
            }
            double ns = t / ((double)loops * n_steps);
            best_fixed = ns < best_fixed ? ns : best_fixed;

            const bx_ref_t *ref = bx_ref_find(kind);
            if (ref != NULL) {
                have_ref = 1;
                double dout[BX_MAX_OUT];
                t = 0.0;
                for (uint32_t l = 0; l < loops; l++) {
                    ref = bx_ref_find(kind);
                    ref->init(params);
                    double t0 = now_ns();
                    for (uint32_t k = 0; k < n_steps; k++) {
                        ref->step(&din[k * n_in], dout);
                    }
                    t += now_ns() - t0;
                    sink_d = dout[0];
                }
                ns = t / ((double)loops * n_steps);
                best_ref = ns < best_ref ? ns : best_ref;
            }
        }
        if (have_ref) {
            printf("time %s kind=%s fixed_ns=%.2f ref_ns=%.2f\n", label, kind, best_fixed, best_ref);
        } else {
            printf("time %s kind=%s fixed_ns=%.2f ref_ns=nan\n", label, kind, best_fixed);
        }
        free(in);
        free(din);
    }
    free(data);
    return 0;
}
