/* bx_native.c — the host runner of the bit-exactness harness.
 *
 *   bitexact IN.bin OUT.bin    run every record of IN.bin, write OUT.bin, log to stderr
 *   bitexact --list            print the case table
 * Exit status 0 on success, 1 on any harness error.
 */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "bx_case.h"
#include "tau_modules.h"
#include "bx_runner.h"

#if defined(TAU_HAVE_tau_fblin)
#include "tau/tau_fblin.h"

/* The 25 tau_fblin_cfg_t words (12 gains as m s, then v_max) of the Section 6.1 plant at the
 * default scales, designed by the firmware's own host-side function, so the vectors use the
 * real coefficients rather than a second copy of the design formulas. */
static int print_fblin_default(double v_max)
{
    tau_fblin_plant_t p;
    tau_fblin_scales_t sc;
    tau_fblin_cfg_t c;
    tau_fblin_plant_default(&p);
    tau_fblin_scales_default(&sc);
    tau_err_t err = tau_fblin_cfg_design(&p, &sc, v_max, &c);
    if (err != TAU_OK) {
        fprintf(stderr, "bitexact: tau_fblin_cfg_design: %s\n", tau_err_str(err));
        return 1;
    }
    const tau_gain_t *g[12] = {&c.ang, &c.z3_x3, &c.z3_s, &c.z4_x4, &c.z4_cw, &c.v_u,
                               &c.v_x2, &c.v_x3, &c.v_sw2, &c.v_s, &c.v_sc, &c.v_x3c};
    for (int i = 0; i < 12; i++) {
        printf("%ld %d ", (long)g[i]->m, (int)g[i]->s);
    }
    printf("%ld\n", (long)c.v_max);
    printf("scales %.17g %.17g %.17g %.17g %.17g %.17g\n", sc.pos, sc.vel, sc.z3, sc.z4, sc.u,
           sc.out);
    return 0;
}
#endif

static int32_t f_read(void *ctx, void *buf, uint32_t n)
{
    size_t r = fread(buf, 1, n, ctx);
    return ferror((FILE *)ctx) ? -1 : (int32_t)r;
}

static int32_t f_write(void *ctx, const void *buf, uint32_t n)
{
    return fwrite(buf, 1, n, ctx) == n ? 0 : -1;
}

static void f_log(void *ctx, const char *line)
{
    fprintf(ctx, "%s\n", line);
}

void bx_mark(void)
{
    __asm__ volatile("" ::: "memory");
}

void bx_port_run_isr(void (*fn)(void *), void *arg)
{
    fn(arg);
}

int main(int argc, char **argv)
{
    bx_io_t io = {f_read, f_write, f_log, NULL, NULL, stdout};
    if (argc == 2 && strcmp(argv[1], "--list") == 0) {
        bx_list(&io);
        return 0;
    }
#if defined(TAU_HAVE_tau_fblin)
    if (argc == 3 && strcmp(argv[1], "--fblin-default") == 0) {
        return print_fblin_default(strtod(argv[2], NULL));
    }
#endif
    if (argc != 3) {
        fprintf(stderr, "usage: %s IN.bin OUT.bin | --list\n", argv[0]);
        return 1;
    }
    FILE *in = fopen(argv[1], "rb");
    FILE *out = fopen(argv[2], "wb");
    if (in == NULL || out == NULL) {
        fprintf(stderr, "bitexact: cannot open %s or %s\n", argv[1], argv[2]);
        return 1;
    }
    io.in_ctx = in;
    io.out_ctx = out;
    io.log_ctx = stderr;
    int32_t rc = bx_run(&io);
    fclose(in);
    if (fclose(out) != 0) {
        rc = -1;
    }
    return rc == 0 ? 0 : 1;
}
