/* test_closed_loop_two_link_arm.c — the firmware receptance law (tau_receptance through tau_loop)
 * on the nonlinear two-link flexible arm of Araujo et al. 2021 (Eq. 13, Table 1), with the
 * paper's delays tau_f = 40 ms, tau_g = 50 ms at 1 kHz: the assigned pole of test case 1, the
 * coarse 500-line encoder, and test case 2's non-robust k0 held bounded by the 0.4 N·m motor. */
#include <math.h>
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>

#include <cmocka.h>

#include "fw_fixture.h"

/* An impulse-like start (theta1' = qd0 rad/s) and gains f, g; P, W, U full scales. */
static tausim_job_t *arm_job(const double f[2], const double g[2], double cpr, double qd0,
                             double P, double W, double duration)
{
    sim_plant_params_t pp;
    sim_plant_defaults(&pp);
    pp.kind = SIM_PLANT_TWO_LINK_ARM;
    const double U = 0.4;
    tausim_job_t *job = fx_job(&pp, 1000.0, duration, P, W, U, cpr, 1);
    job->run.substeps = 2;
    job->run.act_limit = 0.4;
    job->qd0[0] = qd0;
    job->loop.kind = TAU_LOOP_CTRL_RECEPTANCE;
    tau_receptance_cfg_t *c = &job->loop.ctrl.rec;
    const double v[4] = {f[0] * W / U, f[1] * W / U, g[0] * P / U, g[1] * P / U};
    tau_gain_t q[4];
    fx_common(v, q, 4, (double)TAU_RECEPTANCE_MANT_SUM_MAX, TAU_RECEPTANCE_SHIFT_MAX);
    c->n = 2;
    c->f[0] = q[0];
    c->f[1] = q[1];
    c->g[0] = q[2];
    c->g[1] = q[3];
    c->delay_f = fx_delay(0.04, 1000.0);
    c->delay_g = fx_delay(0.05, 1000.0);
    c->u_min = -TAU_Q31_MAX;
    c->u_max = TAU_Q31_MAX;
    return job;
}

/* Half the peak-to-peak of theta2 - theta1 (the paper's theta2^r) over [a, b) s. */
static double rel_amp(const double *rows, int nc, double a, double b)
{
    double lo = 1e9, hi = -1e9;
    for (int64_t i = (int64_t)(a * 1000.0); i < (int64_t)(b * 1000.0); i++) {
        const double v = rows[i * nc + 2] - rows[i * nc + 1];
        lo = fmin(lo, v);
        hi = fmax(hi, v);
    }
    return 0.5 * (hi - lo);
}

/* Test case 1 (Sec. 4.2.1): k with f = (-0.0388, -0.0071), g = (0.2311, -0.3180) assigns the
 * second mode to -5.000 +- 38.177j (Table 2); the first goes to -13.6 +- 11.5j. After the first
 * mode has died out the relative angle rings on the assigned pair, so its envelope must decay at
 * 5.0 1/s: the amplitude ratio between [1, 1.5) s and [2, 2.5) s is e^{-5} within 15 % (the
 * sampled loop's rightmost root is -4.99, tauctl.sampled; quantization-free sensors). */
static void test_receptance_tc1_decays_at_the_assigned_pole(void **state)
{
    (void)state;
    const double f[2] = {-0.0388, -0.0071}, g[2] = {0.2311, -0.3180};
    tausim_job_t *job = arm_job(f, g, 0.0, 3.0, 4.0, 512.0, 4.0);
    tausim_result_t res;
    double *rows = fx_run(job, &res);
    assert_int_equal(res.run.status, SIM_RUN_OK);
    const int nc = res.n_cols;
    const double a1 = rel_amp(rows, nc, 1.0, 1.5), a2 = rel_amp(rows, nc, 2.0, 2.5);
    assert_true(rel_amp(rows, nc, 0.0, 0.5) > 0.05); /* a real swing to start with */
    assert_true(fabs(log(a1 / a2) / 5.0 - 1.0) < 0.15);
    free(rows);
    free(job);
}

/* The same loop with the rig's 500-line encoders (2000 counts/rev): the coarse quantization
 * (3.1 mrad per count) keeps a small limit cycle instead of the exponential decay, bounded at a
 * few counts (below 4 counts, 12.6 mrad, from 6 s on) and never diverging. */
static void test_receptance_tc1_with_500_line_encoder_stays_within_counts(void **state)
{
    (void)state;
    const double f[2] = {-0.0388, -0.0071}, g[2] = {0.2311, -0.3180};
    tausim_job_t *job = arm_job(f, g, 2000.0, 3.0, 4.0, 512.0, 10.0);
    tausim_result_t res;
    double *rows = fx_run(job, &res);
    assert_int_equal(res.run.status, SIM_RUN_OK);
    const double a = rel_amp(rows, res.n_cols, 6.0, 10.0);
    assert_true(a > 0.0 && a < 4.0 * SIM_TWO_PI / 2000.0);
    free(rows);
    free(job);
}

/* Test case 2 (Sec. 4.2.2): the minimum-norm k0 (f0 = (-0.0883, 0.0114), g0 = (-0.0011,
 * -0.0098)) leaves the second mode at +1.370 +- 45.847j (Table 3): the response grows until
 * the 0.4 N·m motor limit holds it, and "theta2^r oscillates between two bounded values" (Sec.
 * 4.3.2): the torque saturates in every cycle and the amplitude is steady (within 5 % between
 * 6-8 s and 8-10 s). The robust k (f = (-0.0641, -0.0049), g = (0.0041, -0.2466)) is stable:
 * the same start dies out (below 1e-3 of the first swing by 8 s). */
static void test_receptance_tc2_k0_is_held_by_the_torque_limit_k_is_stable(void **state)
{
    (void)state;
    const double f0[2] = {-0.0883, 0.0114}, g0[2] = {-0.0011, -0.0098};
    /* W = P = 32: ~0.7 rad swings at ~45 rad/s fit, and so do k0's gains (spread 80 < 2^7) */
    tausim_job_t *job = arm_job(f0, g0, 0.0, 1.0, 32.0, 32.0, 10.0);
    tausim_result_t res;
    double *rows = fx_run(job, &res);
    assert_int_equal(res.run.status, SIM_RUN_OK);
    const int nc = res.n_cols;
    const double a1 = rel_amp(rows, nc, 6.0, 8.0), a2 = rel_amp(rows, nc, 8.0, 10.0);
    assert_true(a2 > 0.005);
    assert_true(fabs(a2 / a1 - 1.0) < 0.05);
    int sat = 0;
    for (int64_t i = 8000; i < 10000; i++) {
        sat += fabs(rows[i * nc + nc - 2]) >= 0.4 * (1.0 - 1e-9); /* u_applied at the limit */
        assert_int_equal((uint32_t)rows[i * nc + nc - 1] >> 16, 0); /* no loop fault */
    }
    assert_true(sat > 100);
    free(rows);
    free(job);

    const double f[2] = {-0.0641, -0.0049}, g[2] = {0.0041, -0.2466};
    job = arm_job(f, g, 0.0, 1.0, 4.0, 16.0, 10.0);
    rows = fx_run(job, &res);
    assert_int_equal(res.run.status, SIM_RUN_OK);
    assert_true(rel_amp(rows, res.n_cols, 8.0, 10.0) < 1e-3 * rel_amp(rows, res.n_cols, 0.0, 1.0));
    free(rows);
    free(job);
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_receptance_tc1_decays_at_the_assigned_pole),
        cmocka_unit_test(test_receptance_tc1_with_500_line_encoder_stays_within_counts),
        cmocka_unit_test(test_receptance_tc2_k0_is_held_by_the_torque_limit_k_is_stable),
    };
    return cmocka_run_group_tests(tests, NULL, NULL);
}
