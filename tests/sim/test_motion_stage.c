/* test_motion_stage.c — the LuGre motion stage of Gupta, Wang & Barry 2020 (Eqs. 1, 6, 7, 9,
 * Table 1): parameter scaling, stable integration of the stiff bristle state, presliding,
 * steady sliding, and stick-slip under a spring-like drive at a low reference velocity. */
#include <math.h>
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <stdlib.h>

#include <cmocka.h>

#include "sim_motion_stage.h"
#include "sim_rk4.h"
#include "sim_runner.h"

#define W0 115.5   /* Table 1 time scale omega0 [rad/s] */
#define X0 0.00073 /* Table 1 length scale [m] */

/* Eq. 10 inverted for mt = 1 kg: sigma0* = 110 * 115.5^2 = 1.4674e6 N/m, sigma1* = 1.37 * 115.5
 * = 158.2 N·s/m, fc* = 0.35 * 0.00073 * 115.5^2 = 3.408 N (= 0.35 * mt * g with X0 = g/omega0^2),
 * a~ = 2.5 / (115.5 * 0.00073) = 29.65 s/m. */
static void test_motion_stage_table1_scaling(void **state)
{
    (void)state;
    sim_motion_stage_t p;
    sim_motion_stage_defaults(&p);
    assert_true(fabs(p.sigma0 / 1467427.5 - 1.0) < 1e-12);
    assert_true(fabs(p.sigma1 / 158.235 - 1.0) < 1e-12);
    assert_true(fabs(p.sigma2 / (0.0823 * W0) - 1.0) < 1e-12);
    assert_true(fabs(p.fc / (0.35 * X0 * W0 * W0) - 1.0) < 1e-12);
    assert_true(fabs(p.fs / (0.44 * X0 * W0 * W0) - 1.0) < 1e-12);
    assert_true(fabs(p.a_t / (2.5 / (W0 * X0)) - 1.0) < 1e-12);
    assert_true(fabs(sim_motion_stage_g(&p, 0.0) - p.fs) < 1e-12);
    assert_true(fabs(sim_motion_stage_g(&p, 1.0) - p.fc) < 1e-12); /* e^-29.65 ~ 1e-13 */
}

/* Constant pull u = 6 N from rest: break-away, then acceleration to 0.27 m/s at t = 0.5 s, where
 * the bristle rate lambda = sigma0 |V| / g = 1.2e5 1/s makes lambda h = 12 at h = 0.1 ms.
 * Classic RK4 at that step is wrong by a factor of 4 in V (and diverges at h = 1 ms); the ETDRK4
 * step stays within 2e-6 m of an RK4 reference at h = 0.1 us, also at h = 1 ms. */
static void test_motion_stage_etdrk4_is_stable_and_accurate_where_rk4_fails(void **state)
{
    (void)state;
    sim_motion_stage_t p;
    sim_motion_stage_defaults(&p);
    const double u = 6.0, T = 0.5;
    double ref[3] = {0.0, 0.0, 0.0};
    for (long i = 0; i < 5000000; i++) {
        sim_rk4_step(sim_motion_stage_derivs, &p, 3, ref, u, 1e-7);
    }
    const double hs[2] = {1e-4, 1e-3};
    for (int j = 0; j < 2; j++) {
        double x[3] = {0.0, 0.0, 0.0};
        const long n = (long)(T / hs[j] + 0.5);
        for (long i = 0; i < n; i++) {
            sim_motion_stage_step(&p, x, u, hs[j]);
        }
        assert_true(fabs(x[0] - ref[0]) < 2e-6);
        assert_true(fabs(x[1] - ref[1]) < 2e-6);
        /* Steady slip: the bristle deflection sits at g(V) / sigma0. */
        assert_true(fabs(x[2] - sim_motion_stage_g(&p, x[1]) / p.sigma0) < 1e-3 * x[2]);
    }
    double y[3] = {0.0, 0.0, 0.0};
    for (long i = 0; i < 5000; i++) {
        sim_rk4_step(sim_motion_stage_derivs, &p, 3, y, u, 1e-4);
    }
    assert_true(!(fabs(y[1] - ref[1]) < 0.1 * ref[1])); /* RK4 at 0.1 ms is off by > 10 % */
}

/* Below the break-away force the stage comes to rest after a presliding transient: a 0.8 fs step
 * makes the lightly damped bristles (zeta = sigma1 / (2 sqrt(sigma0 mt)) = 0.065) ring, a little
 * plastic slip happens while they do, and then X stays put (moves < 1 nm between 0.5 s and 1 s)
 * within 10 u / sigma0 (~20 um) of the start. A 1.2 fs step keeps sliding (> 10 mm in 1 s). */
static void test_motion_stage_presliding_below_breakaway(void **state)
{
    (void)state;
    sim_motion_stage_t p;
    sim_motion_stage_defaults(&p);
    double u = 0.8 * p.fs;
    double x[3] = {0.0, 0.0, 0.0};
    double x_early = 0.0;
    for (long i = 0; i < 10000; i++) {
        sim_motion_stage_step(&p, x, u, 1e-4);
        if (i == 4999) {
            x_early = x[0];
        }
    }
    assert_true(fabs(x[0]) < 10.0 * u / p.sigma0);
    assert_true(fabs(x[0] - x_early) < 1e-9);
    assert_true(fabs(x[1]) < 1e-9);
    u = 1.2 * p.fs;
    double y[3] = {0.0, 0.0, 0.0};
    for (long i = 0; i < 10000; i++) {
        sim_motion_stage_step(&p, y, u, 1e-4);
    }
    assert_true(y[0] > 0.01);
}

typedef struct {
    double kp, kd;
} drive_t;

/* A spring-damper drive toward the ramp reference: u = -kp (X - r) - kd (X' - r'). */
static void drive(void *ctx, const sim_sample_t *s, double *u, uint32_t *status)
{
    const drive_t *d = ctx;
    *u = -d->kp * (s->q[0] - s->r[0]) - d->kd * (s->qd[0] - s->r[1]);
    *status = 0;
}

/* Run the drive at reference velocity v_rv (nondimensional, x X0 omega0) and damping ratio
 * zeta; return min and max of X' over the last half of 3 s. */
static void run_drive(double zeta, double vnd, double *vmin, double *vmax, double *vref)
{
    sim_plant_params_t pp;
    sim_plant_defaults(&pp);
    pp.kind = SIM_PLANT_MOTION_STAGE;
    sim_plant_t pl;
    assert_int_equal(sim_plant_init(&pl, &pp, NULL, NULL), TAU_OK);
    drive_t d = {W0 * W0, 2.0 * zeta * W0}; /* kp* = mt omega0^2, kd* = 2 zeta mt omega0 */
    sim_run_cfg_t cfg = {0};
    cfg.rate_hz = 10000.0;
    cfg.duration = 3.0;
    cfg.substeps = 10;
    cfg.encoder_rotary = 0;
    cfg.bound = 1e3;
    cfg.ref.kind = SIM_REF_RAMP;
    cfg.ref.velocity = vnd * X0 * W0;
    const int nc = sim_run_columns(&pl);
    const int64_t n = sim_run_periods(&cfg);
    double *rows = malloc(sizeof(double) * (size_t)nc * (size_t)n);
    assert_non_null(rows);
    sim_run_result_t r;
    assert_int_equal(sim_run(&pl, &cfg, drive, &d, rows, n, &r), TAU_OK);
    assert_int_equal(r.status, SIM_RUN_OK);
    *vmin = 1e9;
    *vmax = -1e9;
    for (int64_t i = n / 2; i < n; i++) {
        const double V = rows[i * nc + 2];
        *vmin = fmin(*vmin, V);
        *vmax = fmax(*vmax, V);
    }
    *vref = cfg.ref.velocity;
    free(rows);
}

/* Stick-slip at a low reference velocity: at v_rv = 0.1 (8.4 mm/s) the Stribeck slope
 * -a~ (fs - fc) e^{-a~ V} = -20 N·s/m outweighs sigma2 + kd* = 9.5 + 4.6 N·s/m (zeta = 0.02), so
 * steady sliding is unstable and the stage alternates between near-rest (V < 5 % of the
 * reference) and slips faster than 1.8x the reference. With zeta = 0.3 (kd* = 69 N·s/m) it
 * slides steadily at the reference velocity. */
static void test_motion_stage_stick_slip_at_low_velocity_reference(void **state)
{
    (void)state;
    double vmin, vmax, vref;
    run_drive(0.02, 0.1, &vmin, &vmax, &vref);
    assert_true(vmin < 0.05 * vref);
    assert_true(vmax > 1.8 * vref);
    run_drive(0.3, 0.1, &vmin, &vmax, &vref);
    assert_true(vmax - vmin < 1e-6 * vref);
    assert_true(fabs(vmin - vref) < 1e-6 * vref);
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_motion_stage_table1_scaling),
        cmocka_unit_test(test_motion_stage_etdrk4_is_stable_and_accurate_where_rk4_fails),
        cmocka_unit_test(test_motion_stage_presliding_below_breakaway),
        cmocka_unit_test(test_motion_stage_stick_slip_at_low_velocity_reference),
    };
    return cmocka_run_group_tests(tests, NULL, NULL);
}
