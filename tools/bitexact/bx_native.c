/* bx_native.c — the host runner of the bit-exactness harness.
 *
 *   bitexact IN.bin OUT.bin    run every record of IN.bin, write OUT.bin, log to stderr
 *   bitexact --list            print the case table
 * Exit status 0 on success, 1 on any harness error.
 */
#include <stdio.h>
#include <string.h>

#include "bx_case.h"
#include "bx_runner.h"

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
