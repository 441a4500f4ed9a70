/* test_closed_loop_flexible_joint.c — the firmware feedback linearisation (tau_fblin) with the
 * PR law (tau_pr) and the full-state law on the flexible joint of Ochoa-Ortega et al. 2019:
 * the Section 6.3 rest-to-rest move, and the destabilising one-period computation delay. */
#include <math.h>
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>

#include <cmocka.h>

#include "fw_fixture.h"

/* A 1 kHz job (as on the paper's rig) with the Section 6.3 trajectory: 0 -> pi/2 in 0.6 s at
 * t = 1 s, held 8 s, back in 0.6 s. Scales: tau_fblin_scales_default (P = 8 rad, W = 64 rad/s,
 * Z3 = 2^14, Z4 = 2^18, Z5 = 2^25, U = 24 V). */
static tausim_job_t *fj_job(int comp_delay, tau_fblin_scales_t *sc)
{
    sim_plant_params_t pp;
    sim_plant_defaults(&pp);
    pp.kind = SIM_PLANT_FLEXIBLE_JOINT;
    tau_fblin_scales_default(sc);
    tausim_job_t *job = fx_job(&pp, 1000.0, 12.0, sc->pos, sc->vel, sc->out, 0.0, 1);
    job->run.computation_delay = comp_delay;
    job->run.substeps = 2;
    job->run.ref.kind = SIM_REF_REST_TO_REST;
    job->run.ref.amplitude = 0.5 * SIM_TWO_PI / 2.0;
    job->run.ref.t0 = 1.0;
    job->run.ref.duration = 0.6;
    job->run.ref.hold = 8.0;
    tau_fblin_plant_t fp;
    tau_fblin_plant_default(&fp);
    assert_int_equal(tau_fblin_cfg_design(&fp, sc, sc->out, &job->loop.ctrl.fblin), TAU_OK);
    const double fs[5] = {sc->pos, sc->vel, sc->z3, sc->z4, sc->u};
    for (int i = 0; i < 5; i++) {
        job->map.sp_src[i] = i; /* z* = (h*, h*', h*'', h*''') and h*'''' */
        job->map.sp_fs[i] = fs[i];
    }
    return job;
}

/* Section 6.3 PR gains: kp = 4.5e7, alpha1 = 5.7e4, alpha2 = 80, and (sigma*, tau*, kr*) =
 * (28.5495, 0.0349 s, 3.3e7) from Eqs. 57-59. */
static void pr_gains(tausim_job_t *job, const tau_fblin_scales_t *sc)
{
    job->loop.kind = TAU_LOOP_CTRL_FBLIN_PR;
    tau_pr_cfg_t *c = &job->loop.ctrl.pr;
    const double v[4] = {-4.5e7 * sc->pos / sc->u, -5.7e4 * sc->z3 / sc->u,
                         -80.0 * sc->z4 / sc->u, 3.3e7 * sc->pos / sc->u};
    tau_gain_t g[4];
    fx_common(v, g, 4, (double)TAU_PR_MANT_SUM_MAX, TAU_PR_SHIFT_MAX);
    c->n_states = 4;
    c->k[0] = g[0];
    c->k[1] = (tau_gain_t){0, g[0].s};
    c->k[2] = g[1];
    c->k[3] = g[2];
    c->n_delayed = 1;
    c->d[0].r = g[3];
    c->d[0].src = 0;
    c->d[0].delay = fx_delay(0.0349, 1000.0);
    c->u_min = -TAU_Q31_MAX;
    c->u_max = TAU_Q31_MAX;
}

/* max |h - h*| over the run, over the hold (5-9.6 s), and at the end. */
static void track(const double *rows, const tausim_result_t *res, double *all, double *hold,
                  double *end)
{
    const int nc = res->n_cols;
    *all = *hold = 0.0;
    for (int64_t i = 0; i < res->run.n_rows; i++) {
        const double *r = rows + i * nc;
        const double e = fabs(r[1] + r[3] - r[7]); /* theta1 + theta2 - ref */
        *all = fmax(*all, e);
        if (r[0] > 5.0 && r[0] < 9.6) {
            *hold = fmax(*hold, e);
        }
        *end = e;
    }
}

/* Without the computation delay (the paper's Simulink loop computes within the period) the PR
 * law at sigma* tracks the move with |h - h*| < 0.02 rad (the paper's experimental error band,
 * Fig. 6), holds pi/2 to 1e-4 rad and returns to 0 within 1e-4 rad; the voltage stays inside
 * the +-15 V of Fig. 7. */
static void test_fblin_pr_tracks_rest_to_rest_within_paper_band(void **state)
{
    (void)state;
    tau_fblin_scales_t sc;
    tausim_job_t *job = fj_job(0, &sc);
    pr_gains(job, &sc);
    tausim_result_t res;
    double *rows = fx_run(job, &res);
    assert_int_equal(res.run.status, SIM_RUN_OK);
    double all, hold, end;
    track(rows, &res, &all, &hold, &end);
    assert_true(all < 0.02);
    assert_true(hold < 1e-4);
    assert_true(end < 1e-4);
    double umax = 0.0;
    for (int64_t i = 0; i < res.run.n_rows; i++) {
        umax = fmax(umax, fabs(rows[i * res.n_cols + res.n_cols - 3]));
        assert_int_equal((uint32_t)rows[i * res.n_cols + res.n_cols - 1] >> 16, 0); /* no fault */
    }
    assert_true(umax < 15.0);
    free(rows);
    free(job);
}

/* With the one-period computation delay the same gains are unstable at 1 kHz: the sampled loop's
 * rightmost roots are +3.2 +- 239.8j 1/s (tauctl.sampled; an independent double-precision
 * re-implementation of Eqs. 35-42 agrees), so the hold at pi/2 ends in a limit cycle bounded by
 * the 24 V actuator range. The voltage saturates for more than a third of each cycle, which
 * lowers the loop's describing-function gain and with it the frequency: the cycle runs within
 * 15 % below the 38 Hz of the linear root. */
static void test_fblin_pr_with_computation_delay_oscillates_at_the_sampled_root(void **state)
{
    (void)state;
    tau_fblin_scales_t sc;
    tausim_job_t *job = fj_job(1, &sc);
    pr_gains(job, &sc);
    tausim_result_t res;
    double *rows = fx_run(job, &res);
    assert_int_equal(res.run.status, SIM_RUN_OK);
    double all, hold, end;
    track(rows, &res, &all, &hold, &end);
    assert_true(hold > 1e-3);
    const int nc = res.n_cols;
    double mean = 0.0;
    for (int64_t i = 6000; i < 9000; i++) {
        mean += rows[i * nc + 1] + rows[i * nc + 3] - rows[i * nc + 7];
    }
    mean /= 3000.0; /* the cycle is not centred on the target (gravity) */
    int64_t first = -1, last = -1, count = 0, sat = 0;
    for (int64_t i = 6001; i < 9000; i++) {
        const double e0 = rows[(i - 1) * nc + 1] + rows[(i - 1) * nc + 3] - rows[(i - 1) * nc + 7];
        const double e1 = rows[i * nc + 1] + rows[i * nc + 3] - rows[i * nc + 7];
        if (e0 < mean && e1 >= mean) {
            first = (first < 0) ? i : first;
            last = i;
            count++;
        }
        sat += fabs(rows[i * nc + nc - 3]) > 23.9;
    }
    assert_true(count > 50);
    const double w = SIM_TWO_PI * (double)(count - 1) / ((double)(last - first) * 1e-3);
    assert_true(w < 239.8 && w > 0.85 * 239.8); /* measured 213 rad/s, 11 % below */
    assert_true(sat > 1000); /* saturated more than a third of the time */
    free(rows);
    free(job);
}

/* The full-state law of Eqs. 65-68 with zeta = 1.8, omega = 52 rad/s (Section 6.3) tracks the
 * move within the paper's FS band (0.03 rad), with or without the computation delay (its
 * sampled loop keeps a margin: rightmost root -13.9 1/s either way). */
static void test_fblin_fs_tracks_rest_to_rest(void **state)
{
    (void)state;
    for (int cd = 0; cd < 2; cd++) {
        tau_fblin_scales_t sc;
        tausim_job_t *job = fj_job(cd, &sc);
        job->loop.kind = TAU_LOOP_CTRL_FBLIN_FS;
        double beta[4];
        tau_fblin_fs_beta(1.8, 52.0, beta);
        assert_true(fabs(beta[0] - pow(52.0, 4)) < 1e-6);
        assert_int_equal(tau_fblin_fs_design(beta, &sc, &job->loop.ctrl.fs), TAU_OK);
        tausim_result_t res;
        double *rows = fx_run(job, &res);
        assert_int_equal(res.run.status, SIM_RUN_OK);
        double all, hold, end;
        track(rows, &res, &all, &hold, &end);
        assert_true(all < 0.03);
        assert_true(hold < 1e-4 && end < 1e-4);
        free(rows);
        free(job);
    }
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_fblin_pr_tracks_rest_to_rest_within_paper_band),
        cmocka_unit_test(test_fblin_pr_with_computation_delay_oscillates_at_the_sampled_root),
        cmocka_unit_test(test_fblin_fs_tracks_rest_to_rest),
    };
    return cmocka_run_group_tests(tests, NULL, NULL);
}
