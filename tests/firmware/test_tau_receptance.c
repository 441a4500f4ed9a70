/* test_tau_receptance.c — tau_receptance against a float64 reference of Araujo et al. Eq. (2)
 * with feed-forward, for 1, 2 and 8 coordinates, separate delays on the two paths, across the
 * output clamp, path saturation and the ring wrap; config rejection. */
#include <math.h>
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <string.h>

#include <cmocka.h>

#define TEST_RNG_SEED 0xD1B54A32D192ED03ull
#include "test_support.h"

#include "tau/tau_receptance.h"

#define NMAX TAU_RECEPTANCE_MAX_COORDS

static double sat1(double v)
{
    return fmin(fmax(v, -1.0), 1.0 - LSB);
}

#define H 512

/* Reference: each path's partial sum is saturated to the Q31 range before its delay (the
 * documented behaviour); the total is clamped. Returns the max error in LSB. */
static double run_vs_ref(const tau_receptance_cfg_t *cfg, uint32_t cap, int steps, int *n_sat,
                         int *n_lin, int *n_path_sat)
{
    static int32_t bf[H], bg[H];
    tau_receptance_t c;
    assert_int_equal(tau_receptance_init(&c, cfg, bf, cap, bg, cap), TAU_OK);
    double hf[H] = {0}, hg[H] = {0};
    double f[NMAX], g[NMAX];
    for (unsigned i = 0; i < cfg->n; i++) {
        f[i] = tau_gain_to_double(cfg->f[i]);
        g[i] = tau_gain_to_double(cfg->g[i]);
    }
    int64_t q[NMAX] = {0}, qd[NMAX] = {0};
    double worst = 0.0;
    *n_sat = *n_lin = *n_path_sat = 0;
    for (int n = 0; n < steps; n++) {
        int32_t qs[NMAX], qds[NMAX];
        double sf = 0.0, sg = 0.0;
        for (unsigned i = 0; i < cfg->n; i++) {
            q[i] += rq31() / 64;
            qd[i] += rq31() / 16;
            if ((n + (int)i) % 401 == 0) {
                qd[i] = (rng() & 1u) ? INT32_MAX : INT32_MIN;
            }
            if (q[i] > INT32_MAX || q[i] < INT32_MIN) {
                q[i] /= 2;
            }
            if (qd[i] > INT32_MAX || qd[i] < INT32_MIN) {
                qd[i] /= 2;
            }
            qs[i] = (int32_t)q[i];
            qds[i] = (int32_t)qd[i];
            sf += f[i] * q2d(qds[i]);
            sg += g[i] * q2d(qs[i]);
        }
        int32_t uff = rq31() / 8;
        unsigned head = (unsigned)n % H;
        hf[head] = sat1(sf);
        hg[head] = sat1(sg);
        double df = ((uint32_t)n >= cfg->delay_f) ? hf[(head + H - cfg->delay_f) % H] : 0.0;
        double dg = ((uint32_t)n >= cfg->delay_g) ? hg[(head + H - cfg->delay_g) % H] : 0.0;
        double u = df + dg + q2d(uff); /* exact sum, then the clamp */
        u = fmin(fmax(u, q2d(cfg->u_min)), q2d(cfg->u_max));
        int32_t uf = tau_receptance_step(&c, qs, qds, uff);
        double err = fabs((double)uf - u * 2147483648.0);
        if (err > worst) {
            worst = err;
        }
        uint32_t longest = cfg->delay_f > cfg->delay_g ? cfg->delay_f : cfg->delay_g;
        assert_int_equal((c.status & TAU_STATUS_DELAY_FILL) != 0, (uint32_t)n < longest);
        *n_path_sat += (fabs(sf) >= 1.0 || fabs(sg) >= 1.0);
        if (c.status & TAU_STATUS_SAT_OUT) {
            (*n_sat)++;
        } else {
            (*n_lin)++;
        }
    }
    return worst;
}

static void test_receptance_two_coords_match_double_reference_with_two_delays(void **state)
{
    (void)state;
    /* f = (-0.0388, -0.0071), g = (0.2311, -0.3180): the robust design of Araujo et al. Sec. 4,
     * here as normalised gains scaled by 4 (velocity and position full scales chosen so), all
     * on one shift so they are used exactly. */
    tau_receptance_cfg_t cfg = {0};
    cfg.n = 2;
    const double f[2] = {-0.0388 * 4, -0.0071 * 4}, g[2] = {0.2311 * 4, -0.3180 * 4};
    for (unsigned i = 0; i < 2; i++) {
        cfg.f[i] = gain((int32_t)(f[i] * (1 << 29)), 29);
        cfg.g[i] = gain((int32_t)(g[i] * (1 << 29)), 29);
    }
    cfg.delay_f = 40; /* tau_f = 0.04 s at 1 kHz */
    cfg.delay_g = 50; /* tau_g = 0.05 s */
    cfg.u_min = (int32_t)(-0.5 * 2147483648.0);
    cfg.u_max = (int32_t)(0.5 * 2147483648.0);
    int n_sat, n_lin, n_ps;
    double worst = run_vs_ref(&cfg, 64, 30000, &n_sat, &n_lin, &n_ps);
    print_message("receptance n=2: max |u - u_ref| = %.3f LSB (%d clamped, %d linear)\n", worst,
                  n_sat, n_lin);
    assert_true(n_sat > 1000 && n_lin > 1000);
    assert_true(worst <= 1.0 + 1e-6); /* two roundings of 0.5 LSB */
}

static void test_receptance_eight_coords_and_path_saturation(void **state)
{
    (void)state;
    tau_receptance_cfg_t cfg = {0};
    cfg.n = 8;
    for (unsigned i = 0; i < 8; i++) {
        cfg.f[i] = gain((int32_t)((int32_t)(rng() >> 40) - (1 << 23)) * 12, 26);
        cfg.g[i] = gain((int32_t)((int32_t)(rng() >> 40) - (1 << 23)) * 12, 26);
        if ((cfg.f[i].m < (1 << 23) && cfg.f[i].m > -(1 << 23))) {
            cfg.f[i].m = 1 << 24;
        }
        if ((cfg.g[i].m < (1 << 23) && cfg.g[i].m > -(1 << 23))) {
            cfg.g[i].m = -(1 << 24);
        }
    }
    cfg.delay_f = 0;
    cfg.delay_g = 300;
    cfg.u_min = INT32_MIN;
    cfg.u_max = INT32_MAX;
    int n_sat, n_lin, n_ps;
    double worst = run_vs_ref(&cfg, 512, 20000, &n_sat, &n_lin, &n_ps);
    print_message("receptance n=8: max error %.3f LSB (%d path-saturated steps)\n", worst, n_ps);
    assert_true(n_ps > 100);
    assert_true(worst <= 1.0 + 1e-6);
}

static void test_receptance_one_coord_is_delayed_pd(void **state)
{
    (void)state;
    tau_receptance_cfg_t cfg = {0};
    cfg.n = 1;
    cfg.f[0] = gain(1 << 29, 30); /* 0.5 */
    cfg.g[0] = gain(-(1 << 30), 30); /* -1 */
    cfg.delay_f = 1;
    cfg.delay_g = 2;
    cfg.u_min = INT32_MIN;
    cfg.u_max = INT32_MAX;
    int32_t bf[4], bg[4];
    tau_receptance_t c;
    assert_int_equal(tau_receptance_init(&c, &cfg, bf, 4, bg, 4), TAU_OK);
    int32_t q = 1000, qd = 600;
    assert_int_equal(tau_receptance_step(&c, &q, &qd, 7), 7);
    assert_true(c.status & TAU_STATUS_DELAY_FILL);
    q = 0;
    qd = 0;
    assert_int_equal(tau_receptance_step(&c, &q, &qd, 0), 300); /* f·qd(n-1) */
    assert_int_equal(tau_receptance_step(&c, &q, &qd, 0), -1000); /* g·q(n-2) */
    assert_false(c.status & TAU_STATUS_DELAY_FILL);
}

static void test_receptance_rejects_bad_configs_with_their_error_codes(void **state)
{
    (void)state;
    tau_receptance_cfg_t ok = {0};
    ok.n = 2;
    ok.f[0] = gain(1 << 29, 30);
    ok.g[1] = gain(1 << 29, 30);
    ok.delay_f = 3;
    ok.delay_g = 7;
    ok.u_min = -5;
    ok.u_max = 5;
    int32_t bf[8], bg[8];
    tau_receptance_t c;
    assert_int_equal(tau_receptance_init(&c, &ok, bf, 8, bg, 8), TAU_OK);
    assert_int_equal(tau_receptance_init(NULL, &ok, bf, 8, bg, 8), TAU_ERR_NULL);
    assert_int_equal(tau_receptance_init(&c, NULL, bf, 8, bg, 8), TAU_ERR_NULL);
    assert_int_equal(tau_receptance_init(&c, &ok, NULL, 8, bg, 8), TAU_ERR_NULL);
    assert_int_equal(tau_receptance_init(&c, &ok, bf, 8, NULL, 8), TAU_ERR_NULL);
    assert_int_equal(tau_receptance_init(&c, &ok, bf, 5, bg, 8), TAU_ERR_CAPACITY);
    assert_int_equal(tau_receptance_init(&c, &ok, bf, 8, bg, 4), TAU_ERR_RANGE); /* 7 > 3 */
    tau_receptance_cfg_t bad = ok;
    bad.n = TAU_RECEPTANCE_MAX_COORDS + 1;
    assert_int_equal(tau_receptance_init(&c, &bad, bf, 8, bg, 8), TAU_ERR_CONFIG);
    bad.n = 0;
    assert_int_equal(tau_receptance_init(&c, &bad, bf, 8, bg, 8), TAU_ERR_CONFIG);
    bad = ok;
    bad.u_min = 6;
    assert_int_equal(tau_receptance_init(&c, &bad, bf, 8, bg, 8), TAU_ERR_RANGE);
    bad = ok;
    bad.g[0] = gain(1 << 29, 2);
    assert_int_equal(tau_receptance_init(&c, &bad, bf, 8, bg, 8), TAU_ERR_RANGE);
    bad = ok;
    bad.g[0] = gain(1 << 29, 41); /* 2^11 below f[0] */
    assert_int_equal(tau_receptance_init(&c, &bad, bf, 8, bg, 8), TAU_ERR_RANGE);
    /* set_cfg: shape changes are rejected, gains are swapped */
    assert_int_equal(tau_receptance_init(&c, &ok, bf, 8, bg, 8), TAU_OK);
    bad = ok;
    bad.delay_g = 6;
    assert_int_equal(tau_receptance_set_cfg(&c, &bad), TAU_ERR_CONFIG);
    bad = ok;
    bad.n = 3;
    assert_int_equal(tau_receptance_set_cfg(&c, &bad), TAU_ERR_CONFIG);
    bad = ok;
    bad.u_max = 100;
    assert_int_equal(tau_receptance_set_cfg(&c, &bad), TAU_OK);
    int32_t q[2] = {0, 0}, qd[2] = {0, 0};
    assert_int_equal(tau_receptance_step(&c, q, qd, 50), 50);
    tau_receptance_reset(&c);
    assert_true(c.line_f.valid == false && c.line_g.valid == false);
}

/* One input in one of four regimes (small, full scale, extremes, hold), switching now and then. */
/* With two coordinates the step runs one of three kernels while its gate is open (chosen by the
 * common shift and whether a path sum can saturate at all); every other n runs the generic
 * loops. The same law with a third, zero-gain coordinate is generic: outputs and status bits
 * must agree step by step, through path saturation, output clamps, fills after resets and gain
 * swaps, for gains that select each kernel, and with unequal capacities (generic only). */
static void test_receptance_kernels_match_generic_step_by_step(void **state)
{
    (void)state;
    /* {f0, f1, g0, g1} mantissas and the shift: large path gains (s = 30, paths saturate),
     * gains summing below one (s = 31), small gains (s = 40: the high-word narrowing) */
    static const int32_t gm[3][4] = {{1 << 30, -(1 << 29), 3 << 28, 1 << 29},
                                     {1 << 29, -(1 << 28), 3 << 28, 1 << 28},
                                     {1 << 30, -(1 << 29), 3 << 28, 1 << 29}};
    static const int8_t gs[3] = {30, 31, 40};
    static const uint32_t capg[2] = {32, 64};
    static int32_t bf2[32], bg2[64], bf3[32], bg3[64];
    for (int kind = 0; kind < 6; kind++) {
        int gi = kind % 3;
        tau_receptance_cfg_t a[2];
        memset(a, 0, sizeof a);
        a[0].n = 2;
        a[0].f[0] = gain(gm[gi][0], gs[gi]);
        a[0].f[1] = gain(gm[gi][1], gs[gi]);
        a[0].g[0] = gain(gm[gi][2], gs[gi]);
        a[0].g[1] = gain(gm[gi][3], gs[gi]);
        a[0].delay_f = 5;
        a[0].delay_g = 19;
        a[0].u_min = -(1 << 30);
        a[0].u_max = 3 << 28;
        a[1] = a[0];
        a[1].f[0] = gain(gm[gi][0] / 2, gs[gi]);
        a[1].u_min = INT32_MIN;
        a[1].u_max = INT32_MAX;
        tau_receptance_cfg_t b[2] = {a[0], a[1]};
        b[0].n = b[1].n = 3;
        uint32_t cg = capg[kind / 3];
        tau_receptance_t c2, c3;
        assert_int_equal(tau_receptance_init(&c2, &a[0], bf2, 32, bg2, cg), TAU_OK);
        assert_int_equal(tau_receptance_init(&c3, &b[0], bf3, 32, bg3, cg), TAU_OK);
        uint32_t rg[7] = {0};
        int32_t in[7] = {0};
        int n_sat = 0, n_path = 0;
        unsigned which = 0;
        for (int n = 0; n < 20000; n++) {
            if (n % 2999 == 2998) {
                tau_receptance_reset(&c2);
                tau_receptance_reset(&c3);
            }
            if (n % 1301 == 1300) {
                which ^= 1u;
                assert_int_equal(tau_receptance_set_cfg(&c2, &a[which]), TAU_OK);
                assert_int_equal(tau_receptance_set_cfg(&c3, &b[which]), TAU_OK);
            }
            for (int i = 0; i < 7; i++) {
                in[i] = regime_input(&rg[i], in[i]);
            }
            int32_t q[3] = {in[0], in[1], in[6]}, qd[3] = {in[2], in[3], in[5]};
            int32_t u2 = tau_receptance_step(&c2, q, qd, in[4]);
            int32_t u3 = tau_receptance_step(&c3, q, qd, in[4]);
            assert_int_equal(u2, u3);
            assert_int_equal(c2.status, c3.status);
            n_sat += (c2.status & TAU_STATUS_SAT_OUT) != 0u;
            n_path += (c2.status & TAU_STATUS_SAT_ACC) != 0u;
        }
        print_message("receptance kernel %d vs generic: 20000 steps equal (%d clamped, %d path "
                      "saturated)\n",
                      kind, n_sat, n_path);
        assert_true(n_sat > 1000);
        assert_true(gi == 0 ? n_path > 1000 : n_path == 0);
    }
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_receptance_two_coords_match_double_reference_with_two_delays),
        cmocka_unit_test(test_receptance_eight_coords_and_path_saturation),
        cmocka_unit_test(test_receptance_one_coord_is_delayed_pd),
        cmocka_unit_test(test_receptance_rejects_bad_configs_with_their_error_codes),
        cmocka_unit_test(test_receptance_kernels_match_generic_step_by_step),
    };
    return cmocka_run_group_tests(tests, NULL, NULL);
}
