/* test_flexible_joint.c — the DC-motor flexible joint of Ochoa-Ortega et al. 2019
 * (Eqs. 26–32, Section 6.1): the lumped coefficients, the power balance of Eqs. 26–28, and the
 * analytic joint mode without back-EMF and gravity. */
#include <math.h>
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>

#include <cmocka.h>

#include "sim_flexible_joint.h"
#include "sim_plant.h"
#include "sim_rk4.h"

#define H 1e-4

/* Section 6.1 values in Eq. 32, by hand: kappa1 = 0.0724^2 16^2 / (0.0136 * 2.983) = 33.077 1/s,
 * kappa2 = 4 / 0.0136 = 294.1, kappa3 = 4 (0.016005) / (0.0136 * 0.002405) = 1957.4,
 * kappa4 = 0.1633 * 9.81 * 0.5 / (2 * 0.002405) = 166.525, delta = 0.0724 * 16 / (0.0136 * 2.983)
 * = 28.55 rad/(s^2 V). */
static void test_flexible_joint_kappa_from_section_6_1(void **state)
{
    (void)state;
    sim_flexible_joint_t p;
    sim_flexible_joint_defaults(&p);
    double k[5];
    sim_flexible_joint_kappa(&p, k);
    assert_true(fabs(k[0] - 0.0724 * 0.0724 * 256.0 / (0.0136 * 2.983)) < 1e-12);
    assert_true(fabs(k[0] - 33.077) < 0.001);
    assert_true(fabs(k[1] - 294.12) < 0.01);
    assert_true(fabs(k[2] - 1957.4) < 0.1);
    assert_true(fabs(k[3] - 166.525) < 0.001);
    assert_true(fabs(k[4] - 28.553) < 0.001);
}

/* Energy of Eqs. 26–27: E = J1 th1'^2 / 2 + J2 (th1' + th2')^2 / 2 + ks th2^2 / 2
 * + (m g l / 2)(1 - cos(th1 + th2)). With Eq. 28 the input power is
 * dE/dt = (N km / Rm) V th1' - (km^2 N^2 / Rm) th1'^2. */
static double energy(const sim_flexible_joint_t *p, const double *x)
{
    const double w = x[1] + x[3];
    return 0.5 * p->J1 * x[1] * x[1] + 0.5 * p->J2 * w * w + 0.5 * p->ks * x[2] * x[2] +
           0.5 * p->m * p->g * p->l * (1.0 - cos(x[0] + x[2]));
}

/* Integrating the power balance along the trajectory (trapezoid on 0.1 ms samples of a smooth
 * response) reproduces the energy change to 1e-6 of the energy scale, with a 2 V drive. */
static void test_flexible_joint_power_balance_matches_eqs_26_to_28(void **state)
{
    (void)state;
    sim_flexible_joint_cache_t c;
    sim_flexible_joint_t p;
    sim_flexible_joint_defaults(&p);
    sim_flexible_joint_cache(&c, &p);
    double x[4] = {0.3, 0.0, 0.2, -1.0};
    const double V = 2.0;
    const double e0 = energy(&p, x);
    double work = 0.0;
    double pw_prev = (p.N * p.km / p.Rm) * V * x[1] - (p.km * p.km * p.N * p.N / p.Rm) * x[1] * x[1];
    for (int i = 0; i < 20000; i++) {
        sim_rk4_step(sim_flexible_joint_derivs, &c, 4, x, V, H);
        const double pw =
            (p.N * p.km / p.Rm) * V * x[1] - (p.km * p.km * p.N * p.N / p.Rm) * x[1] * x[1];
        work += 0.5 * H * (pw + pw_prev);
        pw_prev = pw;
    }
    assert_true(fabs(energy(&p, x) - e0 - work) < 1e-6 * e0);
}

/* Without back-EMF (km = 0) and gravity (m = 0), Eq. 31 is theta2'' = -kappa3 theta2: the joint
 * deflection is theta2(0) cos(sqrt(kappa3) t) exactly, whatever the base does. */
static void test_flexible_joint_joint_mode_is_analytic_without_emf_and_gravity(void **state)
{
    (void)state;
    sim_plant_params_t pp;
    sim_plant_defaults(&pp);
    pp.kind = SIM_PLANT_FLEXIBLE_JOINT;
    pp.flexible_joint.km = 0.0;
    pp.flexible_joint.m = 0.0;
    sim_plant_t pl;
    const double q0[2] = {0.0, 0.05};
    assert_int_equal(sim_plant_init(&pl, &pp, q0, NULL), TAU_OK);
    const double w = sqrt(4.0 * (0.0136 + 0.002405) / (0.0136 * 0.002405));
    double err = 0.0;
    for (int i = 1; i <= 10000; i++) {
        sim_plant_advance(&pl, 0.0, 1e-3, 10);
        err = fmax(err, fabs(pl.x[2] - 0.05 * cos(w * i * 1e-3)));
    }
    assert_true(err < 1e-8); /* w h = 4.4e-3 per sub-step; RK4 phase error ~ (w h)^4 w t / 120 */
    /* And the base: theta1'' = kappa2 theta2 so momentum-like J1 th1' + J2 (th1'+th2') = 0. */
    assert_true(fabs(0.0136 * pl.x[1] + 0.002405 * (pl.x[1] + pl.x[3])) < 1e-12);
}

/* The voltage limit clamps V: 100 V with V_max = 12 V acts as 12 V. */
static void test_flexible_joint_voltage_is_clamped(void **state)
{
    (void)state;
    sim_flexible_joint_cache_t a, b;
    sim_flexible_joint_t p;
    sim_flexible_joint_defaults(&p);
    p.V_max = 12.0;
    sim_flexible_joint_cache(&a, &p);
    sim_flexible_joint_cache(&b, &p);
    double x[4] = {0}, y[4] = {0};
    for (int i = 0; i < 1000; i++) {
        sim_rk4_step(sim_flexible_joint_derivs, &a, 4, x, 100.0, H);
        sim_rk4_step(sim_flexible_joint_derivs, &b, 4, y, 12.0, H);
    }
    assert_memory_equal(x, y, sizeof(x));
    assert_true(x[1] > 0.0);
}

/* The fast path (sim_flexible_joint_advance: sin(theta1 + theta2) rotated between stages) and
 * RK4 on sim_flexible_joint_derivs (libm at every stage) agree to 1e-12 rad over 2 s of a driven
 * swing through large angles. */
static void test_flexible_joint_fast_path_equals_libm_path(void **state)
{
    (void)state;
    sim_flexible_joint_cache_t c;
    sim_flexible_joint_t p;
    sim_flexible_joint_defaults(&p);
    sim_flexible_joint_cache(&c, &p);
    double x[4] = {0.5, 2.0, 0.3, -5.0}, y[4] = {0.5, 2.0, 0.3, -5.0};
    double err = 0.0;
    for (int k = 0; k < 2000; k++) {
        const double V = 6.0 * sin(0.005 * k);
        sim_flexible_joint_advance(&c, x, V, 1e-3, 10);
        for (int i = 0; i < 10; i++) {
            sim_rk4_step(sim_flexible_joint_derivs, &c, 4, y, V, 1e-4);
        }
        for (int i = 0; i < 4; i++) {
            err = fmax(err, fabs(x[i] - y[i]));
        }
    }
    assert_true(fabs(x[0]) > 1.0); /* it did swing */
    assert_true(err < 1e-12);
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_flexible_joint_kappa_from_section_6_1),
        cmocka_unit_test(test_flexible_joint_power_balance_matches_eqs_26_to_28),
        cmocka_unit_test(test_flexible_joint_joint_mode_is_analytic_without_emf_and_gravity),
        cmocka_unit_test(test_flexible_joint_voltage_is_clamped),
        cmocka_unit_test(test_flexible_joint_fast_path_equals_libm_path),
    };
    return cmocka_run_group_tests(tests, NULL, NULL);
}
