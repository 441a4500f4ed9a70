/* bx_runner.h — reads bit-exactness records, runs each case, writes the outputs (see
 * bx_format.h). Portable: the caller supplies the I/O. */
#ifndef TAU_BX_RUNNER_H
#define TAU_BX_RUNNER_H

#include <stdint.h>

typedef struct {
    /* Read up to n bytes into buf; returns the number read (0 at end), negative on error. */
    int32_t (*read)(void *ctx, void *buf, uint32_t n);
    /* Write n bytes; returns 0 on success. */
    int32_t (*write)(void *ctx, const void *buf, uint32_t n);
    /* Print one line of text (no newline included). */
    void (*log)(void *ctx, const char *line);
    void *in_ctx;
    void *out_ctx;
    void *log_ctx;
} bx_io_t;

/* Process every record; returns 0 on success, or a negative error (format, unknown case,
 * I/O), after logging the reason. */
int32_t bx_run(const bx_io_t *io);

/* Print the case table, one "case <kind> <n_params> <n_in> <n_out>" line each. */
void bx_list(const bx_io_t *io);

#endif /* TAU_BX_RUNNER_H */
