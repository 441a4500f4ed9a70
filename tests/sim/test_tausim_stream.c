/* test_tausim_stream.c — streamed runs (tausim_run_stream): the CSV rows equal the stored rows
 * with exact times and named status flags, the bounded trace is a uniform decimation, a failed
 * write and a cancel stop the run with the reason, and the row sink of the runner sees every
 * period in order. */
#include <errno.h>
#include <fcntl.h>
#include <math.h>
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

#include <cmocka.h>

#include "tausim.h"

/* A free two-coordinate linear plant with no controller: q = q0 + v0 t exactly. */
static tausim_job_t free_job(double rate, double duration)
{
    tausim_job_t job;
    memset(&job, 0, sizeof(job));
    sim_plant_defaults(&job.plant);
    job.plant.kind = SIM_PLANT_LINEAR;
    job.plant.linear.n = 2;
    job.plant.linear.M[0] = job.plant.linear.M[3] = 1.0;
    job.plant.linear.B[0] = 1.0;
    job.q0[0] = 0.25;
    job.qd0[0] = 2.0;
    job.run.rate_hz = rate;
    job.run.duration = duration;
    job.run.substeps = 2;
    job.run.encoder_rotary = 0;
    job.controller = TAUSIM_CTRL_ZERO;
    return job;
}

static tausim_stream_t stream(int fd, double *trace, int64_t cap)
{
    tausim_stream_t st;
    memset(&st, 0, sizeof(st));
    st.fd = fd;
    st.chunk_rows = 64;
    st.trace = trace;
    st.trace_cap = cap;
    return st;
}

static char *slurp(FILE *f, size_t *len)
{
    fflush(f);
    fseek(f, 0, SEEK_END);
    long n = ftell(f);
    fseek(f, 0, SEEK_SET);
    char *buf = malloc((size_t)n + 1);
    assert_non_null(buf);
    assert_int_equal(fread(buf, 1, (size_t)n, f), (size_t)n);
    buf[n] = '\0';
    *len = (size_t)n;
    return buf;
}

static void test_stream_csv_rows_are_the_stored_rows_with_exact_times(void **state)
{
    (void)state;
    tausim_job_t job = free_job(3000.0, 0.1); /* 1/3000 has no finite decimal: shortest repr */
    tausim_result_t res;
    int64_t n = 0;
    assert_int_equal(tausim_shape(&job, &res, &n), TAU_OK);
    const int ncol = res.n_cols;
    double *rows = malloc(sizeof(double) * (size_t)n * (size_t)ncol);
    double *trace = malloc(sizeof(double) * (size_t)n * (size_t)ncol);
    assert_int_equal(tausim_run(&job, rows, n, &res), TAU_OK);
    FILE *f = tmpfile();
    assert_non_null(f);
    tausim_stream_t st = stream(fileno(f), trace, n);
    assert_int_equal(tausim_run_stream(&job, &st, &res), TAU_OK);
    assert_int_equal(res.run.status, SIM_RUN_OK);
    assert_int_equal(st.stopped, TAUSIM_STOP_NONE);
    assert_int_equal(st.rows_done, n);
    assert_int_equal(st.trace_rows, n);
    assert_int_equal(st.trace_stride, 1);
    size_t len = 0;
    char *csv = slurp(f, &len);
    /* the shortest decimals that read back (Python's repr(k / 3000) gives the same) */
    assert_true(strncmp(csv, "0,", 2) == 0);
    assert_non_null(strstr(csv, "\n0.0003333333333333333,"));
    assert_non_null(strstr(csv, "\n0.001,"));
    char *line = csv;
    for (int64_t k = 0; k < n; k++) {
        char *end = strchr(line, '\n');
        assert_non_null(end);
        *end = '\0';
        char *p = line;
        double t = strtod(p, &p);
        assert_true(t == (double)k / 3000.0); /* exactly k / rate, not k * (1 / rate) */
        assert_true(trace[k * ncol] == rows[k * ncol]); /* the runner's t_k */
        for (int c = 1; c < ncol - 1; c++) {
            assert_int_equal(*p++, ',');
            const double v = strtod(p, &p);
            assert_true(v == rows[k * ncol + c]); /* %.17g reads back bit-exactly */
            assert_true(trace[k * ncol + c] == v);
        }
        assert_int_equal(*p++, ',');
        assert_int_equal(strtoul(p, &p, 10), (unsigned long)rows[k * ncol + ncol - 1]);
        assert_int_equal(*p++, ',');
        assert_string_equal(p, ""); /* no controller: no status bits, no flag names */
        line = end + 1;
    }
    assert_true(line == csv + len);
    free(csv);
    fclose(f);
    free(rows);
    free(trace);
}

static void test_stream_trace_is_a_uniform_decimation_of_bounded_size(void **state)
{
    (void)state;
    tausim_job_t job = free_job(1000.0, 1.0); /* 1000 rows */
    tausim_result_t res;
    int64_t n = 0;
    assert_int_equal(tausim_shape(&job, &res, &n), TAU_OK);
    const int ncol = res.n_cols;
    double *rows = malloc(sizeof(double) * (size_t)n * (size_t)ncol);
    assert_int_equal(tausim_run(&job, rows, n, &res), TAU_OK);
    double trace[100 * SIM_MAX_COLS];
    tausim_stream_t st = stream(-1, trace, 100);
    assert_int_equal(tausim_run_stream(&job, &st, &res), TAU_OK);
    assert_int_equal(st.trace_stride, 16); /* 1000 rows into 100: every 16th period */
    assert_int_equal(st.trace_rows, 63);   /* periods 0, 16, ..., 992 */
    for (int64_t i = 0; i < st.trace_rows; i++) {
        for (int c = 1; c < ncol; c++) {
            assert_true(trace[i * ncol + c] == rows[i * 16 * ncol + c]);
        }
    }
    for (int c = 1; c < ncol; c++) {
        assert_true(st.last[c] == rows[(n - 1) * ncol + c]); /* the last row, not decimated */
    }
    free(rows);
}

static void test_stream_write_failure_stops_the_run_with_errno(void **state)
{
    (void)state;
    int fd = open("/dev/full", O_WRONLY);
    if (fd < 0) {
        skip();
    }
    tausim_job_t job = free_job(1000.0, 10.0);
    tausim_result_t res;
    tausim_stream_t st = stream(fd, NULL, 0);
    assert_int_equal(tausim_run_stream(&job, &st, &res), TAU_OK);
    assert_int_equal(res.run.status, SIM_RUN_STOPPED);
    assert_int_equal(st.stopped, TAUSIM_STOP_WRITE);
    assert_int_equal(st.os_errno, ENOSPC);
    assert_true(st.rows_done < 10000); /* stopped at the first chunk, not at the end */
    close(fd);
}

static void test_stream_cancel_stops_at_the_next_chunk(void **state)
{
    (void)state;
    tausim_job_t job = free_job(1000.0, 10.0);
    tausim_result_t res;
    tausim_stream_t st = stream(-1, NULL, 0);
    st.cancel = 1;
    assert_int_equal(tausim_run_stream(&job, &st, &res), TAU_OK);
    assert_int_equal(res.run.status, SIM_RUN_STOPPED);
    assert_int_equal(st.stopped, TAUSIM_STOP_CANCEL);
    assert_int_equal(st.rows_done, st.chunk_rows);
}

static void test_stream_rejects_a_trace_without_room(void **state)
{
    (void)state;
    tausim_job_t job = free_job(1000.0, 0.01);
    tausim_result_t res;
    double one[SIM_MAX_COLS];
    tausim_stream_t st = stream(-1, one, 1);
    assert_int_equal(tausim_run_stream(&job, &st, &res), TAU_ERR_RANGE);
    st = stream(-1, NULL, 0);
    st.chunk_rows = 0;
    assert_int_equal(tausim_run_stream(&job, &st, &res), TAU_ERR_RANGE);
}

static void test_status_flags_name_the_firmware_bits(void **state)
{
    (void)state;
    assert_string_equal(tausim_status_flag(0), "SAT_OUT");
    assert_string_equal(tausim_status_flag(8), "ENABLED");
    assert_string_equal(tausim_status_flag(9), "FAULT");
    assert_string_equal(tausim_status_flag(16), "FAULT_SENSOR");
    assert_string_equal(tausim_status_flag(22), "FAULT_ESTOP");
    assert_null(tausim_status_flag(15));
    assert_null(tausim_status_flag(32));
    assert_null(tausim_status_flag(-1));
}

typedef struct {
    int64_t next;
    int64_t stop_after;
} order_t;

static int check_order(void *ctx, int64_t k, const double *row, int ncol)
{
    order_t *o = ctx;
    assert_int_equal(k, o->next);
    assert_true(ncol >= 1 && ncol <= SIM_MAX_COLS);
    assert_true(fabs(row[0] - (double)k * 1e-3) < 1e-12);
    o->next++;
    return o->next == o->stop_after;
}

static void test_runner_sink_sees_every_period_in_order_and_can_stop(void **state)
{
    (void)state;
    tausim_job_t job = free_job(1000.0, 0.2);
    sim_plant_t pl;
    assert_int_equal(sim_plant_init(&pl, &job.plant, job.q0, job.qd0), TAU_OK);
    order_t o = {0, -1};
    sim_run_result_t r;
    assert_int_equal(sim_run_sink(&pl, &job.run, NULL, NULL, check_order, &o, &r), TAU_OK);
    assert_int_equal(r.status, SIM_RUN_OK);
    assert_int_equal(o.next, 200);
    assert_int_equal(r.n_rows, 200);
    assert_int_equal(sim_plant_init(&pl, &job.plant, job.q0, job.qd0), TAU_OK);
    o = (order_t){0, 37};
    assert_int_equal(sim_run_sink(&pl, &job.run, NULL, NULL, check_order, &o, &r), TAU_OK);
    assert_int_equal(r.status, SIM_RUN_STOPPED);
    assert_int_equal(r.n_rows, 37);
    assert_true(fabs(r.t_end - 0.037) < 1e-12);
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_stream_csv_rows_are_the_stored_rows_with_exact_times),
        cmocka_unit_test(test_stream_trace_is_a_uniform_decimation_of_bounded_size),
        cmocka_unit_test(test_stream_write_failure_stops_the_run_with_errno),
        cmocka_unit_test(test_stream_cancel_stops_at_the_next_chunk),
        cmocka_unit_test(test_stream_rejects_a_trace_without_room),
        cmocka_unit_test(test_status_flags_name_the_firmware_bits),
        cmocka_unit_test(test_runner_sink_sees_every_period_in_order_and_can_stop),
    };
    return cmocka_run_group_tests(tests, NULL, NULL);
}
