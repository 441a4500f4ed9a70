/* test_closed_loop_motion_stage.c — the firmware PID + time-delayed feedback (tau_pid_tdf through
 * tau_loop) on the LuGre motion stage of Gupta, Wang & Barry 2020: steady sliding on the stable
 * side of the delay boundary, stick-slip limit cycles on the unstable side, and the
 * destabilising effect of the sampled loop itself. */
#include <math.h>
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>

#include <cmocka.h>

#include "fw_fixture.h"

#define W0 115.5   /* Table 1 omega0 [rad/s] */
#define X0 0.00073 /* Table 1 X0 [m] */

/* Section 5 parameters (Figs. 8-14): zeta = 0.2, ki = 0.1, K0 = 0.5, v_rv = 0.1, dimensional
 * through Eq. 10 with mt = 1 kg: kp* = mt w0^2, kd* = 2 zeta mt w0, ki* = ki mt w0^3,
 * K0* = K0 mt w0^2, T* = T / w0; reference ramp at v_rv X0 w0 = 8.43 mm/s. */
static tausim_job_t *pid_job(double rate, double T_nd, double duration)
{
    sim_plant_params_t pp;
    sim_plant_defaults(&pp);
    pp.kind = SIM_PLANT_MOTION_STAGE;
    const double P = 0.25, W = 0.25 * 256.0, U = 64.0, Ts = 1.0 / rate;
    tausim_job_t *job = fx_job(&pp, rate, duration, P, W, U, 0.0, 0);
    job->run.substeps = 2;
    job->run.ref.kind = SIM_REF_RAMP;
    job->run.ref.velocity = 0.1 * X0 * W0;
    const double kp = W0 * W0, kd = 2.0 * 0.2 * W0, ki = 0.1 * W0 * W0 * W0, k0 = 0.5 * W0 * W0;
    job->loop.kind = TAU_LOOP_CTRL_PID_TDF;
    tau_pid_tdf_cfg_t *c = &job->loop.ctrl.pid;
    const double v[3] = {kp * P / U, kd * P / (U * Ts), k0 * P / U};
    tau_gain_t g[3];
    fx_common(v, g, 3, (double)TAU_PID_TDF_MANT_SUM_MAX, TAU_PID_TDF_SHIFT_MAX);
    c->kp = g[0];
    c->kd = g[1];
    c->k0 = g[2];
    assert_int_equal(tau_gain_from_double(ki * Ts * P / U, g[0].s, &c->ki), TAU_OK);
    c->delay = fx_delay(T_nd / W0, rate);
    c->u_min = -TAU_Q31_MAX;
    c->u_max = TAU_Q31_MAX;
    c->d_beta = TAU_Q31_MAX;
    c->kb = 0;
    c->aw = TAU_PID_TDF_AW_CONDITIONAL;
    job->map.sp_src[0] = 0;
    job->map.sp_fs[0] = P;
    job->map.sp_src[1] = 1;
    job->map.sp_fs[1] = W;
    return job;
}

/* min and max of X' and max |X - r| over t >= t_from. */
static void stats(const double *rows, const tausim_result_t *res, double t_from, double *vmin,
                  double *vmax, double *emax)
{
    const int nc = res->n_cols;
    *vmin = 1e9;
    *vmax = -1e9;
    *emax = 0.0;
    for (int64_t i = 0; i < res->run.n_rows; i++) {
        if (rows[i * nc] < t_from) {
            continue;
        }
        const double V = rows[i * nc + 2];
        *vmin = fmin(*vmin, V);
        *vmax = fmax(*vmax, V);
        *emax = fmax(*emax, fabs(rows[i * nc + 1] - rows[i * nc + 5])); /* X - ref */
    }
}

/* At 10 kHz the sampled loop's delay boundary lies between T = 2.7 and 2.8 (tauctl.sampled:
 * rightmost root -0.80 and +0.63 1/s; the continuous DDE's T_cr = 2.867). On the stable side
 * (T = 2.4, root -6.4 1/s) the stage slides steadily at the reference velocity: after 6 s
 * X' = v_ref to 1e-6 and the tracking error is below 1e-8 m (the integral term carries the
 * friction force). */
static void test_pid_tdf_stable_side_slides_steadily(void **state)
{
    (void)state;
    tausim_job_t *job = pid_job(10000.0, 2.4, 8.0);
    tausim_result_t res;
    double *rows = fx_run(job, &res);
    assert_int_equal(res.run.status, SIM_RUN_OK);
    double vmin, vmax, emax;
    stats(rows, &res, 6.0, &vmin, &vmax, &emax);
    const double vref = job->run.ref.velocity;
    assert_true(fabs(vmin - vref) < 1e-6 * vref && fabs(vmax - vref) < 1e-6 * vref);
    assert_true(emax < 1e-8);
    free(rows);
    free(job);
}

/* On the unstable side (T = 3.3, root +5.0 1/s) the LuGre nonlinearity bounds the growth in a
 * stick-slip limit cycle (the paper's Fig. 15): in every cycle the stage nearly stops
 * (X' < 5 % of v_ref) and then slips at more than 1.8 v_ref; the error stays below 0.1 mm. */
static void test_pid_tdf_unstable_side_stick_slip(void **state)
{
    (void)state;
    tausim_job_t *job = pid_job(10000.0, 3.3, 8.0);
    tausim_result_t res;
    double *rows = fx_run(job, &res);
    assert_int_equal(res.run.status, SIM_RUN_OK);
    double vmin, vmax, emax;
    stats(rows, &res, 6.0, &vmin, &vmax, &emax);
    const double vref = job->run.ref.velocity;
    assert_true(vmin < 0.05 * vref);
    assert_true(vmax > 1.8 * vref);
    assert_true(emax < 1e-4);
    /* it is a cycle, not a transient: the same extremes over 4-6 s */
    double vmin2, vmax2, emax2;
    stats(rows, &res, 4.0, &vmin2, &vmax2, &emax2);
    assert_true(fabs(vmax2 - vmax) < 0.02 * vmax);
    free(rows);
    free(job);
}

/* The sampled loop itself destabilises: at 1 kHz with the one-period computation delay (0.12 in
 * the paper's time unit, plus the ZOH) the stable gains above have a root at +9.6 1/s
 * (tauctl.sampled), and the firmware loop on the rig would stick-slip too. */
static void test_pid_tdf_at_1khz_stick_slips_where_10khz_slides(void **state)
{
    (void)state;
    tausim_job_t *job = pid_job(1000.0, 2.4, 8.0);
    tausim_result_t res;
    double *rows = fx_run(job, &res);
    assert_int_equal(res.run.status, SIM_RUN_OK);
    double vmin, vmax, emax;
    stats(rows, &res, 6.0, &vmin, &vmax, &emax);
    const double vref = job->run.ref.velocity;
    assert_true(vmin < 0.05 * vref);
    assert_true(vmax > 1.5 * vref);
    free(rows);
    free(job);
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_pid_tdf_stable_side_slides_steadily),
        cmocka_unit_test(test_pid_tdf_unstable_side_stick_slip),
        cmocka_unit_test(test_pid_tdf_at_1khz_stick_slips_where_10khz_slides),
    };
    return cmocka_run_group_tests(tests, NULL, NULL);
}
