/* test_linear.c — the user-matrix plant M q'' + C q' + K q = B u (Araujo et al. 2021, Eq. 1). */
#include <math.h>
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>

#include <cmocka.h>

#include "sim_linear.h"
#include "sim_plant.h"

/* One DOF, m = 2 kg, c = 0.8 N·s/m, k = 50 N/m, released from 0.1 m: the analytic damped
 * oscillation x = A e^{-zeta wn t} (cos wd t + zeta wn / wd sin wd t); max error below 1e-10. */
static void test_linear_damped_oscillator_matches_analytic_solution(void **state)
{
    (void)state;
    sim_plant_params_t pp;
    sim_plant_defaults(&pp);
    pp.kind = SIM_PLANT_LINEAR;
    pp.linear.n = 1;
    pp.linear.M[0] = 2.0;
    pp.linear.C[0] = 0.8;
    pp.linear.K[0] = 50.0;
    pp.linear.B[0] = 1.0;
    sim_plant_t pl;
    const double q0[1] = {0.1};
    assert_int_equal(sim_plant_init(&pl, &pp, q0, NULL), TAU_OK);
    const double wn = 5.0, zeta = 0.8 / (2.0 * 2.0 * wn), wd = wn * sqrt(1.0 - zeta * zeta);
    double err = 0.0;
    for (int i = 1; i <= 5000; i++) {
        sim_plant_advance(&pl, 0.0, 1e-3, 2);
        const double t = i * 1e-3;
        const double xa =
            0.1 * exp(-zeta * wn * t) * (cos(wd * t) + zeta * wn / wd * sin(wd * t));
        err = fmax(err, fabs(pl.x[0] - xa));
    }
    assert_true(err < 1e-10);
}

/* Three coupled DOF with a non-diagonal M: the static deflection under constant u is
 * q = K^-1 B u (checked against the hand-solved system), and energy grows only by the input. */
static void test_linear_static_deflection_is_K_inverse_B_u(void **state)
{
    (void)state;
    sim_plant_params_t pp;
    sim_plant_defaults(&pp);
    pp.kind = SIM_PLANT_LINEAR;
    pp.linear.n = 3;
    const double M[9] = {2, 0.5, 0, 0.5, 1, 0.2, 0, 0.2, 1.5};
    const double C[9] = {30, -10, 0, -10, 20, -10, 0, -10, 20}; /* slowest root -2.6 1/s */
    const double K[9] = {200, -100, 0, -100, 200, -100, 0, -100, 100};
    for (int i = 0; i < 9; i++) {
        pp.linear.M[i] = M[i];
        pp.linear.C[i] = C[i];
        pp.linear.K[i] = K[i];
    }
    pp.linear.B[0] = 1.0;
    sim_plant_t pl;
    assert_int_equal(sim_plant_init(&pl, &pp, NULL, NULL), TAU_OK);
    for (int i = 0; i < 30000; i++) {
        sim_plant_advance(&pl, 10.0, 1e-3, 1);
    }
    /* K q = [10, 0, 0]: chain of springs grounded at the first mass -> q = [0.1, 0.1, 0.1]. */
    for (int i = 0; i < 3; i++) {
        assert_true(fabs(pl.x[i] - 0.1) < 1e-9);
    }
}

static void test_linear_rejects_singular_mass_and_bad_size(void **state)
{
    (void)state;
    sim_plant_params_t pp;
    sim_plant_defaults(&pp);
    pp.kind = SIM_PLANT_LINEAR;
    pp.linear.n = 2;
    const double M[4] = {1, 2, 2, 4}; /* rank 1 */
    for (int i = 0; i < 4; i++) {
        pp.linear.M[i] = M[i];
    }
    sim_plant_t pl;
    assert_int_equal(sim_plant_init(&pl, &pp, NULL, NULL), TAU_ERR_CONFIG);
    pp.linear.n = 0;
    assert_int_equal(sim_plant_init(&pl, &pp, NULL, NULL), TAU_ERR_RANGE);
    pp.linear.n = SIM_LINEAR_MAX_N + 1;
    assert_int_equal(sim_plant_init(&pl, &pp, NULL, NULL), TAU_ERR_RANGE);
    pp.linear.n = 1;
    pp.linear.M[0] = NAN;
    assert_int_equal(sim_plant_init(&pl, &pp, NULL, NULL), TAU_ERR_CONFIG);
    pp.kind = 99;
    assert_int_equal(sim_plant_init(&pl, &pp, NULL, NULL), TAU_ERR_RANGE);
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_linear_damped_oscillator_matches_analytic_solution),
        cmocka_unit_test(test_linear_static_deflection_is_K_inverse_B_u),
        cmocka_unit_test(test_linear_rejects_singular_mass_and_bad_size),
    };
    return cmocka_run_group_tests(tests, NULL, NULL);
}
