/* test_two_mass.c — the two-mass spring of Szaksz & Stepan 2021 (Eqs. 1–2): conservation without
 * friction, the analytic frequency, and exact stick/slip behaviour with Coulomb friction. */
#include <math.h>
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>

#include <cmocka.h>

#include "sim_plant.h"
#include "sim_sensor.h"
#include "sim_two_mass.h"

#define H 1e-4 /* sub-step [s]: 1 kHz loop with 10 sub-steps */

/* Zero control, undamped, frictionless: mechanical energy is conserved to 2e-8 (relative) over
 * 10 s at the 0.1 ms sub-step. RK4's only loss on this linear system is its amplitude factor
 * |R(i w h)| = 1 - (w h)^6 / 144 per step (w = sqrt(k (1/m1 + 1/m2)) = 141 rad/s), so the
 * oscillation energy must fall by 2 (w h)^6 / 144 per step, 1.1e-8 after 1e5 steps; the test
 * checks the drift against that prediction to 2 %, and momentum to 1e-12. */
static void test_two_mass_conserves_energy_without_friction(void **state)
{
    (void)state;
    sim_two_mass_t p;
    sim_two_mass_defaults(&p);
    double x[4] = {0.01, 0.0, -0.005, 0.3};
    int mode = sim_two_mass_mode(&p, x, 0.0);
    const double e0 = sim_two_mass_energy(&p, x);
    const double mu = p.m1 * p.m2 / (p.m1 + p.m2);
    const double d0 = x[0] - x[2], dd0 = x[1] - x[3];
    const double e_osc = 0.5 * (mu * dd0 * dd0 + p.k * d0 * d0);
    const double wh = sqrt(p.k / mu) * H;
    const int n = 100000;
    double emax = 0.0;
    for (int i = 0; i < n; i++) {
        sim_two_mass_step(&p, x, &mode, 0.0, H);
        emax = fmax(emax, fabs(sim_two_mass_energy(&p, x) - e0) / e0);
    }
    assert_true(emax < 2e-8);
    const double predicted = -2.0 * pow(wh, 6) / 144.0 * n * e_osc;
    assert_true(fabs((sim_two_mass_energy(&p, x) - e0) / predicted - 1.0) < 0.02);
    assert_true(fabs(p.m1 * x[1] + p.m2 * x[3] - 0.3) < 1e-12);
}

/* The relative coordinate d = x1 - x2 oscillates at omega = sqrt(k (1/m1 + 1/m2)). */
static void test_two_mass_relative_motion_matches_analytic_frequency(void **state)
{
    (void)state;
    sim_two_mass_t p;
    sim_two_mass_defaults(&p);
    p.m2 = 3.0;
    const double w = sqrt(p.k * (1.0 / p.m1 + 1.0 / p.m2));
    double x[4] = {0.002, 0.0, 0.0, 0.0};
    int mode = 0;
    double err = 0.0;
    for (int i = 1; i <= 20000; i++) {
        sim_two_mass_step(&p, x, &mode, 0.0, H);
        const double t = i * H;
        err = fmax(err, fabs((x[0] - x[2]) - 0.002 * cos(w * t)));
    }
    assert_true(err < 1e-9); /* 5e-7 of the amplitude after 2 s (~45 periods) */
}

/* k = 0: a block launched at v0 decelerates at C/m1, stops at t* = m1 v0 / C after
 * m1 v0^2 / (2C), and then stays exactly at rest (no sign() chatter). */
static void test_two_mass_coulomb_block_stops_exactly(void **state)
{
    (void)state;
    sim_two_mass_t p = {.m1 = 2.0, .m2 = 1.0, .k = 0.0, .C = 3.0, .Q = 0.0};
    const double v0 = 0.7;
    double x[4] = {0.0, v0, 0.0, 0.0};
    int mode = sim_two_mass_mode(&p, x, 0.0);
    assert_int_equal(mode, SIM_MODE_SLIP_POS);
    int switches = 0, last = mode;
    for (int i = 0; i < 10000; i++) { /* 1 s; t* = 0.4667 s */
        sim_two_mass_step(&p, x, &mode, 0.0, H);
        if (mode != last) {
            switches++;
            last = mode;
        }
    }
    assert_int_equal(mode, SIM_MODE_STICK);
    assert_int_equal(switches, 1);
    assert_true(x[1] == 0.0);
    assert_true(fabs(x[0] - p.m1 * v0 * v0 / (2.0 * p.C)) < 1e-12);
}

/* A force below C leaves a stuck block exactly where it is; above C it accelerates at
 * (F - C) / m1, so x1 = (F - C) t^2 / (2 m1) (RK4 is exact on quadratics). */
static void test_two_mass_breaks_away_only_above_friction(void **state)
{
    (void)state;
    sim_two_mass_t p = {.m1 = 1.5, .m2 = 1.0, .k = 0.0, .C = 2.0, .Q = 0.0};
    double x[4] = {0.1, 0.0, 0.0, 0.0};
    int mode = sim_two_mass_mode(&p, x, 1.99);
    assert_int_equal(mode, SIM_MODE_STICK);
    for (int i = 0; i < 1000; i++) {
        sim_two_mass_step(&p, x, &mode, 1.99, H);
    }
    assert_true(x[0] == 0.1 && x[1] == 0.0 && mode == SIM_MODE_STICK);
    for (int i = 0; i < 1000; i++) {
        sim_two_mass_step(&p, x, &mode, -2.6, H); /* negative pull of 2.6 N > C */
    }
    assert_int_equal(mode, SIM_MODE_SLIP_NEG);
    const double t = 1000 * H, a = (-2.6 + 2.0) / 1.5;
    assert_true(fabs(x[0] - (0.1 + 0.5 * a * t * t)) < 1e-12);
    assert_true(fabs(x[1] - a * t) < 1e-12);
}

/* With m2 >> m1 the driven block is a spring-mass with Coulomb friction: each half cycle lasts
 * pi/omega and loses 2C/k of amplitude, and the block sticks at the first turning point where
 * k|x1| <= C. From 10 mm with C/k = 1.5 mm: 10 -> -7 -> 4 -> -1 mm, stuck after 3 half cycles. */
static void test_two_mass_coulomb_oscillator_decays_linearly_and_sticks(void **state)
{
    (void)state;
    sim_two_mass_t p = {.m1 = 1.0, .m2 = 1e12, .k = 1.0e4, .C = 15.0, .Q = 0.0};
    double x[4] = {0.010, 0.0, 0.0, 0.0};
    int mode = sim_two_mass_mode(&p, x, 0.0);
    assert_int_equal(mode, SIM_MODE_SLIP_NEG); /* k x1 = 100 N > C: slides back at once */
    const double w = sqrt(p.k / p.m1);
    int switches = 0, last = mode;
    double t_stick = -1.0;
    for (int i = 1; i <= 20000; i++) {
        sim_two_mass_step(&p, x, &mode, 0.0, H);
        if (mode != last) {
            switches++;
            last = mode;
            if (mode == SIM_MODE_STICK) {
                t_stick = i * H;
            }
        }
    }
    assert_int_equal(mode, SIM_MODE_STICK);
    assert_int_equal(switches, 3); /* slip- -> slip+ -> slip- -> stick, no chatter */
    assert_true(fabs(x[0] - (-0.001)) < 1e-9);
    assert_true(x[1] == 0.0);
    assert_true(fabs(t_stick - 3.0 * (0.5 * SIM_TWO_PI) / w) <= H); /* within the sub-step that holds it */
}

/* The actuator limit Q clamps the force: F = 50 N with Q = 10 N on a free block gives 10 N. */
static void test_two_mass_force_is_clamped_to_Q(void **state)
{
    (void)state;
    sim_two_mass_t p = {.m1 = 1.0, .m2 = 1.0, .k = 0.0, .C = 0.0, .Q = 10.0};
    double x[4] = {0.0, 0.0, 0.0, 0.0};
    int mode = 0;
    for (int i = 0; i < 100; i++) {
        sim_two_mass_step(&p, x, &mode, 50.0, H);
    }
    assert_true(fabs(x[1] - 10.0 * 100 * H) < 1e-12);
}

/* Through the generic plant handle: q0/qd0 land in the state layout, the energy matches. */
static void test_two_mass_plant_handle_layout(void **state)
{
    (void)state;
    sim_plant_params_t pp;
    sim_plant_defaults(&pp);
    pp.kind = SIM_PLANT_TWO_MASS;
    sim_plant_t pl;
    const double q0[2] = {0.01, 0.02}, qd0[2] = {0.1, -0.2};
    assert_int_equal(sim_plant_init(&pl, &pp, q0, qd0), TAU_OK);
    assert_int_equal(pl.n_states, 4);
    assert_int_equal(pl.n_coords, 2);
    double q[2], qd[2];
    sim_plant_coords(&pl, q, qd);
    assert_true(q[0] == 0.01 && q[1] == 0.02 && qd[0] == 0.1 && qd[1] == -0.2);
    const double e = 0.5 * (0.01 + 0.04) + 0.5 * 1e4 * 1e-4;
    assert_true(fabs(sim_plant_energy(&pl) - e) < 1e-15);
    pp.two_mass.m1 = -1.0;
    assert_int_equal(sim_plant_init(&pl, &pp, q0, qd0), TAU_ERR_CONFIG);
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_two_mass_conserves_energy_without_friction),
        cmocka_unit_test(test_two_mass_relative_motion_matches_analytic_frequency),
        cmocka_unit_test(test_two_mass_coulomb_block_stops_exactly),
        cmocka_unit_test(test_two_mass_breaks_away_only_above_friction),
        cmocka_unit_test(test_two_mass_coulomb_oscillator_decays_linearly_and_sticks),
        cmocka_unit_test(test_two_mass_force_is_clamped_to_Q),
        cmocka_unit_test(test_two_mass_plant_handle_layout),
    };
    return cmocka_run_group_tests(tests, NULL, NULL);
}
