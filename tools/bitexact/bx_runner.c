/* bx_runner.c — the record loop of the bit-exactness harness (format in bx_format.h).
 *
 * Written without the C library (no stdio, no memcpy, no printf): the Cortex-M4 image links it
 * against newlib-nano without syscalls, and the instruction counter must see no library code
 * between two bx_mark() calls other than what the firmware itself calls.
 */
#include "bx_runner.h"

#include <stdbool.h>
#include <stddef.h>

#include "bx_case.h"
#include "bx_format.h"

#define BX_IOBUF_BYTES 4096u

/* ------------------------------------------------------------------ buffered I/O */
typedef struct {
    const bx_io_t *io;
    uint8_t buf[BX_IOBUF_BYTES];
    uint32_t pos, len;
    bool eof;
} reader_t;

typedef struct {
    const bx_io_t *io;
    uint8_t buf[BX_IOBUF_BYTES];
    uint32_t len;
    bool failed;
} writer_t;

static reader_t rd;
static writer_t wr;

/* Read exactly n bytes; returns n, or fewer at end of file / error. */
static uint32_t rd_bytes(void *dst, uint32_t n)
{
    uint8_t *d = dst;
    uint32_t got = 0;
    while (got < n) {
        if (rd.pos == rd.len) {
            if (rd.eof) {
                break;
            }
            int32_t r = rd.io->read(rd.io->in_ctx, rd.buf, BX_IOBUF_BYTES);
            if (r <= 0) {
                rd.eof = true;
                break;
            }
            rd.pos = 0;
            rd.len = (uint32_t)r;
        }
        d[got++] = rd.buf[rd.pos++];
    }
    return got;
}

static bool rd_u32(uint32_t *v)
{
    uint8_t b[4];
    if (rd_bytes(b, 4) != 4) {
        return false;
    }
    *v = (uint32_t)b[0] | ((uint32_t)b[1] << 8) | ((uint32_t)b[2] << 16) | ((uint32_t)b[3] << 24);
    return true;
}

static bool rd_i32s(int32_t *v, uint32_t n)
{
    for (uint32_t i = 0; i < n; i++) {
        uint32_t u;
        if (!rd_u32(&u)) {
            return false;
        }
        v[i] = (int32_t)u;
    }
    return true;
}

static void wr_flush(void)
{
    if (wr.len > 0 && !wr.failed) {
        if (wr.io->write(wr.io->out_ctx, wr.buf, wr.len) != 0) {
            wr.failed = true;
        }
    }
    wr.len = 0;
}

static void wr_bytes(const void *src, uint32_t n)
{
    const uint8_t *s = src;
    for (uint32_t i = 0; i < n; i++) {
        if (wr.len == BX_IOBUF_BYTES) {
            wr_flush();
        }
        wr.buf[wr.len++] = s[i];
    }
}

static void wr_u32(uint32_t v)
{
    uint8_t b[4] = {(uint8_t)v, (uint8_t)(v >> 8), (uint8_t)(v >> 16), (uint8_t)(v >> 24)};
    wr_bytes(b, 4);
}

/* ------------------------------------------------------------------ text */
typedef struct {
    char s[160];
    uint32_t n;
} line_t;

static void ln_str(line_t *l, const char *s)
{
    while (*s != '\0' && l->n + 1 < sizeof l->s) {
        l->s[l->n++] = *s++;
    }
    l->s[l->n] = '\0';
}

static void ln_int(line_t *l, int32_t v)
{
    char tmp[12];
    uint32_t u = (v < 0) ? 0u - (uint32_t)v : (uint32_t)v;
    int i = 0;
    do {
        tmp[i++] = (char)('0' + u % 10u);
        u /= 10u;
    } while (u != 0u);
    if (v < 0) {
        tmp[i++] = '-';
    }
    char out[13];
    int j = 0;
    while (i > 0) {
        out[j++] = tmp[--i];
    }
    out[j] = '\0';
    ln_str(l, out);
}

static void ln_kv(line_t *l, const char *key, int32_t v)
{
    ln_str(l, " ");
    ln_str(l, key);
    ln_str(l, "=");
    ln_int(l, v);
}

static void log_line(const bx_io_t *io, const line_t *l)
{
    io->log(io->log_ctx, l->s);
}

static int32_t fail(const bx_io_t *io, const char *what, const char *label)
{
    line_t l = {.n = 0};
    ln_str(&l, "error: ");
    ln_str(&l, what);
    if (label != NULL) {
        ln_str(&l, " in record '");
        ln_str(&l, label);
        ln_str(&l, "'");
    }
    log_line(io, &l);
    return -1;
}

static bool name_eq(const char *a, const char *b)
{
    for (uint32_t i = 0; i < BX_NAME_LEN; i++) {
        if (a[i] != b[i]) {
            return false;
        }
        if (a[i] == '\0') {
            return true;
        }
    }
    return true;
}

/* ------------------------------------------------------------------ runner */
static int32_t params[BX_MAX_PARAMS];
static int32_t in_row[BX_MAX_IN];
static int32_t out_row[BX_MAX_OUT];

void bx_list(const bx_io_t *io)
{
    for (const bx_case_t *const *cp = bx_case_list; *cp != NULL; cp++) {
        const bx_case_t *c = *cp;
        line_t l = {.n = 0};
        ln_str(&l, "case ");
        ln_str(&l, c->kind);
        ln_str(&l, " ");
        ln_int(&l, (int32_t)c->n_params);
        ln_str(&l, " ");
        ln_int(&l, (int32_t)c->n_in);
        ln_str(&l, " ");
        ln_int(&l, (int32_t)c->n_out);
        log_line(io, &l);
    }
}

int32_t bx_run(const bx_io_t *io)
{
    rd.io = io;
    rd.pos = rd.len = 0;
    rd.eof = false;
    wr.io = io;
    wr.len = 0;
    wr.failed = false;
    uint32_t records = 0;

    for (;;) {
        uint32_t magic;
        if (!rd_u32(&magic)) {
            break; /* clean end of file */
        }
        char kind[BX_NAME_LEN + 1], label[BX_NAME_LEN + 1];
        uint32_t hdr[5];
        if (magic != BX_IN_MAGIC) {
            return fail(io, "bad record magic", NULL);
        }
        if (rd_bytes(kind, BX_NAME_LEN) != BX_NAME_LEN ||
            rd_bytes(label, BX_NAME_LEN) != BX_NAME_LEN) {
            return fail(io, "truncated record header", NULL);
        }
        kind[BX_NAME_LEN] = label[BX_NAME_LEN] = '\0';
        for (uint32_t i = 0; i < 5; i++) {
            if (!rd_u32(&hdr[i])) {
                return fail(io, "truncated record header", label);
            }
        }
        uint32_t n_params = hdr[0], n_in = hdr[1], n_out = hdr[2], n_steps = hdr[3];
        uint32_t mark_from = hdr[4];

        const bx_case_t *const *cp = bx_case_list;
        while (*cp != NULL && !name_eq((*cp)->kind, kind)) {
            cp++;
        }
        if (*cp == NULL) {
            return fail(io, "unknown case kind", label);
        }
        const bx_case_t *c = *cp;
        if (n_params != c->n_params || n_in != c->n_in || n_out != c->n_out ||
            n_params > BX_MAX_PARAMS || n_in > BX_MAX_IN || n_out > BX_MAX_OUT) {
            return fail(io, "record shape does not match the case", label);
        }
        if (!rd_i32s(params, n_params)) {
            return fail(io, "truncated params", label);
        }

        bx_arena_reset();
        uint32_t state_bytes = 0;
        void *st = bx_state();
        tau_err_t err = c->init(st, params, &state_bytes);

        wr_u32(BX_OUT_MAGIC);
        wr_bytes(label, BX_NAME_LEN);
        wr_u32((uint32_t)err);
        wr_u32(n_out);
        wr_u32(err == TAU_OK ? n_steps : 0u);

        uint32_t marks = 0;
        for (uint32_t k = 0; k < n_steps; k++) {
            if (!rd_i32s(in_row, n_in)) {
                return fail(io, "truncated inputs", label);
            }
            if (err != TAU_OK) {
                continue;
            }
            if (k >= mark_from) {
                bx_mark();
                c->step(st, in_row, out_row);
                bx_mark();
                marks += 2;
            } else {
                c->step(st, in_row, out_row);
            }
            for (uint32_t j = 0; j < n_out; j++) {
                wr_u32((uint32_t)out_row[j]);
            }
        }
        if (wr.failed) {
            return fail(io, "write failed", label);
        }

        line_t l = {.n = 0};
        ln_str(&l, "record ");
        ln_str(&l, label);
        ln_str(&l, " kind=");
        ln_str(&l, kind);
        ln_kv(&l, "init", err);
        ln_kv(&l, "steps", (int32_t)n_steps);
        ln_kv(&l, "marks", (int32_t)marks);
        ln_kv(&l, "state_bytes", (int32_t)state_bytes);
        ln_kv(&l, "buf_bytes", (int32_t)bx_arena_used_bytes());
        log_line(io, &l);
        records++;
    }
    wr_flush();
    if (wr.failed) {
        return fail(io, "write failed", NULL);
    }
    line_t l = {.n = 0};
    ln_str(&l, "done");
    ln_kv(&l, "records", (int32_t)records);
    log_line(io, &l);
    return 0;
}
