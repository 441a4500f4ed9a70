/* test_two_link_arm.c — the nonlinear two-link flexible arm of Araujo et al. 2021 (Eq. 13,
 * Table 1): energy conservation at large angles, agreement with the linearisation (Eq. 14) at
 * small ones, and the 0.4 N·m motor limit. */
#include <math.h>
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>

#include <cmocka.h>

#include "sim_linear.h"
#include "sim_plant.h"
#include "sim_rk4.h"
#include "sim_two_link_arm.h"

#define H 1e-4

/* Damping removed, no torque, released from 1 rad / -0.5 rad: the Lagrangian model conserves
 * energy; RK4 at 0.1 ms keeps it to 1e-9 relative over 10 s (fast mode 38 rad/s, w h = 4e-3). */
static void test_two_link_arm_conserves_energy_at_large_angles(void **state)
{
    (void)state;
    sim_two_link_arm_t p;
    sim_two_link_arm_defaults(&p);
    p.c11 = p.c12 = p.c21 = p.c22 = 0.0;
    double x[4] = {1.0, -0.5, 0.0, 2.0};
    const double e0 = sim_two_link_arm_energy(&p, x);
    double emax = 0.0;
    for (int i = 0; i < 100000; i++) {
        sim_rk4_step(sim_two_link_arm_derivs, &p, 4, x, 0.0, H);
        emax = fmax(emax, fabs(sim_two_link_arm_energy(&p, x) - e0) / e0);
    }
    assert_true(emax < 1e-9);
}

/* With Table 1 damping, the energy only decreases (dE/dt = -q'^T C q' <= 0: C is positive
 * definite, c11 c22 > c12 c21). */
static void test_two_link_arm_damping_only_dissipates(void **state)
{
    (void)state;
    sim_two_link_arm_t p;
    sim_two_link_arm_defaults(&p);
    double x[4] = {0.8, 0.3, 0.0, 0.0};
    double e_prev = sim_two_link_arm_energy(&p, x);
    for (int i = 0; i < 20000; i++) {
        sim_rk4_step(sim_two_link_arm_derivs, &p, 4, x, 0.0, H);
        const double e = sim_two_link_arm_energy(&p, x);
        assert_true(e <= e_prev + 1e-15);
        e_prev = e;
    }
}

/* The nonlinear model and its linearisation about theta = 0 (Eq. 14, run as the linear plant)
 * differ, relative to the amplitude, by O(theta^2) (the neglected terms are cubic): 2.6e-8 at
 * 0.1 mrad, and 100 times that at 1 mrad (ratio within 10 %). At 0.3 rad the difference exceeds
 * 10 % (the geometric nonlinearity the paper treats as uncertainty). */
static double max_rel_diff(double amp)
{
    sim_plant_params_t pp;
    sim_plant_defaults(&pp);
    pp.kind = SIM_PLANT_LINEAR;
    pp.linear.n = 2;
    sim_two_link_arm_linear(&pp.two_link_arm, pp.linear.M, pp.linear.C, pp.linear.K);
    pp.linear.B[0] = 1.0;
    pp.linear.B[1] = 0.0;
    sim_plant_t lin, nl;
    const double q0[2] = {amp, -amp};
    assert_int_equal(sim_plant_init(&lin, &pp, q0, NULL), TAU_OK);
    pp.kind = SIM_PLANT_TWO_LINK_ARM;
    assert_int_equal(sim_plant_init(&nl, &pp, q0, NULL), TAU_OK);
    double d = 0.0;
    for (int i = 0; i < 2000; i++) {
        sim_plant_advance(&lin, 0.0, 1e-3, 10);
        sim_plant_advance(&nl, 0.0, 1e-3, 10);
        d = fmax(d, fabs(lin.x[0] - nl.x[0]) + fabs(lin.x[1] - nl.x[1]));
    }
    return d / amp;
}

static void test_two_link_arm_matches_linearisation_at_small_angles(void **state)
{
    (void)state;
    const double d4 = max_rel_diff(1e-4), d3 = max_rel_diff(1e-3);
    assert_true(d4 < 1e-7);
    assert_true(fabs(d3 / d4 - 100.0) < 10.0);
    assert_true(max_rel_diff(0.3) > 0.1);
}

/* The motor limit: a 1 N·m command acts as 0.4 N·m (Section 4.3.2). */
static void test_two_link_arm_torque_limit_is_0_4_Nm(void **state)
{
    (void)state;
    sim_two_link_arm_t p;
    sim_two_link_arm_defaults(&p);
    assert_true(p.Tm_max == 0.4);
    double x[4] = {0}, y[4] = {0};
    for (int i = 0; i < 1000; i++) {
        sim_rk4_step(sim_two_link_arm_derivs, &p, 4, x, 1.0, H);
        sim_rk4_step(sim_two_link_arm_derivs, &p, 4, y, 0.4, H);
    }
    assert_memory_equal(x, y, sizeof(x));
}

/* The fast path (sim_two_link_arm_advance: stage sines rotated from the sub-step start) and the
 * reference path (RK4 on sim_two_link_arm_derivs, libm at every stage) agree to 1e-12 rad over
 * 2 s of a large, fast swing (|theta'| up to ~10 rad/s, so the rotation angle per stage reaches
 * 5e-4 rad). */
static void test_two_link_arm_fast_path_equals_libm_path(void **state)
{
    (void)state;
    sim_two_link_arm_t p;
    sim_two_link_arm_defaults(&p);
    double x[4] = {1.2, -0.7, 3.0, -8.0}, y[4] = {1.2, -0.7, 3.0, -8.0};
    double wmax = 0.0, err = 0.0;
    for (int k = 0; k < 2000; k++) {
        const double T = 0.3 * sin(0.01 * k);
        sim_two_link_arm_advance(&p, x, T, 1e-3, 10);
        for (int i = 0; i < 10; i++) {
            sim_rk4_step(sim_two_link_arm_derivs, &p, 4, y, T, 1e-4);
        }
        for (int i = 0; i < 4; i++) {
            err = fmax(err, fabs(x[i] - y[i]));
        }
        wmax = fmax(wmax, fabs(x[3]));
    }
    assert_true(wmax > 5.0);
    assert_true(err < 1e-12);
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_two_link_arm_conserves_energy_at_large_angles),
        cmocka_unit_test(test_two_link_arm_damping_only_dissipates),
        cmocka_unit_test(test_two_link_arm_matches_linearisation_at_small_angles),
        cmocka_unit_test(test_two_link_arm_torque_limit_is_0_4_Nm),
        cmocka_unit_test(test_two_link_arm_fast_path_equals_libm_path),
    };
    return cmocka_run_group_tests(tests, NULL, NULL);
}
