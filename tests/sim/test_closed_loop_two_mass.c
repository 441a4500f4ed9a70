/* test_closed_loop_two_mass.c — the firmware PD (tau_pd through tau_loop and the simulator HAL)
 * on the two-mass arm of Szaksz & Stepan 2021: settling inside the band, the Coulomb static error
 * bound of Eq. 4, the saturated limit cycle past kp_cr against the Hopf amplitude of Eq. 48, and
 * energy conservation with the loop running but commanding nothing. */
#include <math.h>
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>

#include <cmocka.h>

#include "fw_fixture.h"

/* Fig. 7 parameters made dimensional with m1 = m2 = 1 kg, tau = 10 ms: mu = 1, alpha = 0.5
 * -> k = alpha^2 m2 / tau^2 = 2500 N/m, q = 0.2 -> Q = q m1 / tau^2 = 2000 N, kd = 1 ->
 * Kd = kd m1 / tau = 100 N·s/m, kp = Kp tau^2 / m1. */
#define TAU 0.01
#define K_SPRING 2500.0
#define Q_SAT 2000.0

static sim_plant_params_t plant(double C)
{
    sim_plant_params_t pp;
    sim_plant_defaults(&pp);
    pp.kind = SIM_PLANT_TWO_MASS;
    pp.two_mass.k = K_SPRING;
    pp.two_mass.C = C;
    return pp;
}

/* PD job: kp [N/m], kd [N·s/m], delay line ceil(tau rate), tanh saturation at Q. */
static tausim_job_t *pd_job(const sim_plant_params_t *pp, double rate, double duration, double kp,
                            double kd, double tau, int comp_delay)
{
    const double P = 0.125, W = 0.125 * 256.0, U = Q_SAT;
    tausim_job_t *job = fx_job(pp, rate, duration, P, W, U, 0.0, 0);
    job->run.computation_delay = comp_delay;
    job->run.substeps = 2;
    job->loop.kind = TAU_LOOP_CTRL_PD;
    const double v[2] = {kp * P / U, kd * W / U};
    tau_gain_t g[2];
    fx_common(v, g, 2, (double)TAU_PD_MANT_SUM_MAX, TAU_PD_SHIFT_MAX);
    job->loop.ctrl.pd.kp = g[0];
    job->loop.ctrl.pd.kd = g[1];
    job->loop.ctrl.pd.q = TAU_Q31_MAX; /* Q = U */
    job->loop.ctrl.pd.delay = fx_delay(tau, rate);
    job->loop.ctrl.pd.sat = TAU_PD_SAT_TANH;
    job->map.sp_src[0] = 0; /* r[0] = reference position, r[1] = its rate */
    job->map.sp_fs[0] = P;
    job->map.sp_src[1] = 1;
    job->map.sp_fs[1] = W;
    return job;
}

/* kp = 1000 N/m, kd = 60 N·s/m at 1 kHz with the one-period computation delay: the sampled
 * loop's rightmost root is -9.3 1/s (tauctl.sampled, the exact one-period map), so a 10 mm step
 * settles inside a 2 % band (0.2 mm) within 1 s and stays there; the loop reports no fault. */
static void test_pd_two_mass_settles_inside_the_band(void **state)
{
    (void)state;
    sim_plant_params_t pp = plant(0.0);
    tausim_job_t *job = pd_job(&pp, 1000.0, 3.0, 1000.0, 60.0, TAU, 1);
    job->run.ref.kind = SIM_REF_STEP;
    job->run.ref.amplitude = 0.01;
    tausim_result_t res;
    double *rows = fx_run(job, &res);
    assert_int_equal(res.run.status, SIM_RUN_OK);
    const int nc = res.n_cols;
    double e_late = 0.0, e_peak = 0.0;
    for (int64_t i = 0; i < res.run.n_rows; i++) {
        const double e = fabs(rows[i * nc + 1] - 0.01);
        if (rows[i * nc] >= 1.0) {
            e_late = fmax(e_late, e);
        }
        e_peak = fmax(e_peak, e);
        const uint32_t st = (uint32_t)rows[i * nc + nc - 1];
        assert_int_equal(st >> TAUSIM_STATUS_FAULT_SHIFT, 0);
    }
    assert_true(e_late < 2e-4);
    assert_true(e_peak >= 0.01); /* it did start from the step */
    /* the end mass follows (the spring is relaxed at rest) */
    assert_true(fabs(rows[(res.run.n_rows - 1) * nc + 3] - 0.01) < 2e-4);
    free(rows);
    free(job);
}

/* With Coulomb friction C on m1 the block sticks short of the target; Eq. 4 bounds the static
 * error by delta = C / Kp (2 mm for C = 2 N, Kp = 1000 N/m). The undamped end mass keeps ringing
 * on the spring, so the net force on m1 touches +-C now and then and m1 creeps in short slips;
 * the stick itself is exact (x1' = 0, not a small chattering value) at >= 90 % of the periods of
 * the last second, and the creep over that second is below 1 um. */
static void test_pd_two_mass_coulomb_static_error_within_eq4_bound(void **state)
{
    (void)state;
    sim_plant_params_t pp = plant(2.0);
    tausim_job_t *job = pd_job(&pp, 1000.0, 4.0, 1000.0, 60.0, TAU, 1);
    job->run.ref.kind = SIM_REF_STEP;
    job->run.ref.amplitude = 0.01;
    tausim_result_t res;
    double *rows = fx_run(job, &res);
    assert_int_equal(res.run.status, SIM_RUN_OK);
    const int nc = res.n_cols;
    const int64_t n = res.run.n_rows;
    const double x_end = rows[(n - 1) * nc + 1];
    assert_true(fabs(x_end - 0.01) <= 2.0 / 1000.0);
    int stuck = 0;
    for (int64_t i = n - 1000; i < n; i++) {
        stuck += rows[i * nc + 2] == 0.0;
        assert_true(fabs(rows[i * nc + 2]) < 1e-3); /* slips are brief and slow */
    }
    assert_true(stuck >= 900);
    assert_true(fabs(x_end - rows[(n - 1000) * nc + 1]) < 1e-6);
    free(rows);
    free(job);
}

/* Past the stability boundary the saturated PD settles on a limit cycle (supercritical Hopf,
 * Eq. 44). To compare with the continuous-time analysis the loop runs at 20 kHz without the
 * computation delay and with a 199-sample line (9.95 ms): the ZOH and the backward-difference
 * velocity add about half a sample each, so the effective delay is the paper's 10 ms. At
 * kp = 1.05 kp_cr (kp_cr = 0.387067, omega = 1.276351 for alpha = 0.5, mu = 1, kd = 1,
 * q = 0.2; tauctl.hopf) Eq. 48 gives A1 = 0.04888 m and Eq. 49 A2 = alpha^2/(alpha^2 - omega^2)
 * A1 = -0.00886 m. The simulated cycle is steady (amplitude change < 1e-4 between 30-35 s and
 * 35-40 s), its amplitudes are within 10 % of Eqs. 48-49 (measured: +4 % and +8 %; the normal
 * form is third order) and its frequency lies within 2 % below omega / tau (measured -1.4 %: the
 * cycle's frequency falls with its amplitude squared, Im c1 < 0). Below kp_cr (0.95 kp_cr) the
 * same loop decays. */
static void test_saturated_pd_past_kp_cr_oscillates_with_bounded_amplitude(void **state)
{
    (void)state;
    const double kp_cr = 0.387066884062416 / (TAU * TAU), w = 1.276350883529174 / TAU;
    sim_plant_params_t pp = plant(0.0);
    const double f[2] = {1.05, 0.95};
    for (int c = 0; c < 2; c++) {
        tausim_job_t *job = pd_job(&pp, 20000.0, 40.0, f[c] * kp_cr, 100.0, 0.00995, 0);
        job->q0[0] = 0.01;
        tausim_result_t res;
        double *rows = fx_run(job, &res);
        assert_int_equal(res.run.status, SIM_RUN_OK);
        const int nc = res.n_cols;
        const double a1 = fx_amplitude(rows, nc, 1, 700000, 800000);
        const double a1_prev = fx_amplitude(rows, nc, 1, 600000, 700000);
        const double a2 = fx_amplitude(rows, nc, 3, 700000, 800000);
        if (c == 0) {
            assert_true(fabs(a1 / a1_prev - 1.0) < 1e-4);
            assert_true(fabs(a1 / 0.04887748 - 1.0) < 0.10);
            assert_true(fabs(a2 / 0.00886058 - 1.0) < 0.10);
            /* period from the upward zero crossings of x1 over the last 10 s */
            int64_t first = -1, last = -1, count = 0;
            for (int64_t i = 600001; i < 800000; i++) {
                if (rows[(i - 1) * nc + 1] < 0.0 && rows[i * nc + 1] >= 0.0) {
                    if (first < 0) {
                        first = i;
                    }
                    last = i;
                    count++;
                }
            }
            const double period = (double)(last - first) / 20000.0 / (double)(count - 1);
            assert_true(count > 100);
            const double wc = SIM_TWO_PI / period;
            assert_true(wc < w && wc > 0.98 * w);
        } else {
            assert_true(a1 < 1e-3 * 0.01);
        }
        free(rows);
        free(job);
    }
}

/* The loop running with kind NONE (u = feed-forward = 0) leaves the undamped, frictionless plant
 * alone: the command is exactly 0 every period and the energy is conserved as in the open plant
 * (2e-8 relative over 10 s at 10 sub-steps per 1 ms period, RK4's (w h)^6 / 144 loss). */
static void test_zero_control_two_mass_conserves_energy_through_the_loop(void **state)
{
    (void)state;
    sim_plant_params_t pp = plant(0.0);
    pp.two_mass.k = 1.0e4;
    tausim_job_t *job = fx_job(&pp, 1000.0, 10.0, 0.125, 32.0, 100.0, 0.0, 0);
    job->q0[0] = 0.01;
    job->loop.kind = TAU_LOOP_CTRL_NONE;
    tausim_result_t res;
    double *rows = fx_run(job, &res);
    const int nc = res.n_cols;
    const sim_two_mass_t *p = &pp.two_mass;
    const double e0 = 0.5 * p->k * 0.01 * 0.01;
    double emax = 0.0;
    for (int64_t i = 0; i < res.run.n_rows; i++) {
        const double *x = rows + i * nc + 1;
        emax = fmax(emax, fabs(sim_two_mass_energy(p, x) - e0) / e0);
        assert_true(rows[i * nc + nc - 3] == 0.0); /* u_cmd */
        assert_true(((uint32_t)rows[i * nc + nc - 1] & TAU_LOOP_STATUS_ENABLED) != 0 || i == 0);
    }
    assert_true(emax < 2e-8);
    free(rows);
    free(job);
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_pd_two_mass_settles_inside_the_band),
        cmocka_unit_test(test_pd_two_mass_coulomb_static_error_within_eq4_bound),
        cmocka_unit_test(test_saturated_pd_past_kp_cr_oscillates_with_bounded_amplitude),
        cmocka_unit_test(test_zero_control_two_mass_conserves_energy_through_the_loop),
    };
    return cmocka_run_group_tests(tests, NULL, NULL);
}
