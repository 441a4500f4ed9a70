/* test_tau_loop.c — the control loop through a HAL test double: scaling, dispatch, clamping and
 * status bits, fault latching and clearing, watchdog timing, atomic config swap, setpoint
 * rejection, telemetry. The HAL is the tests' fake (tests/fake/tau_hal_fake.h). */
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>

#include <cmocka.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>

#include "tau/tau_hal.h"
#include "tau/tau_loop.h"
#include "tau_hal_fake.h"

/* tau_fblin_coords, then the coordinates it left in f->z copied into z. */
static void coords_z(tau_fblin_t *f, const tau_q31_t x[4], tau_q31_t z[4])
{
    tau_fblin_coords(f, x);
    for (int i = 0; i < 4; i++) {
        z[i] = f->z[i];
    }
}

static const double PI = 3.14159265358979323846;

/* ------------------------------------------------------------------ fixture */

#define PERIOD_US 1000u
#define CAP 64u

static int32_t bufs[TAU_LOOP_N_DELAY][CAP];
static tau_loop_t loop;
static tau_loop_storage_t storage;

static int setup(void **state)
{
    (void)state;
    tau_hal_fake_reset();
    for (unsigned i = 0; i < TAU_LOOP_N_DELAY; i++) {
        storage.buf[i] = bufs[i];
        storage.capacity[i] = CAP;
    }
    return 0;
}

static void tick(void)
{
    tau_loop_tick(&loop);
    tau_hal_fake.now_us += PERIOD_US;
}

static tau_loop_telemetry_t telem(void)
{
    tau_loop_telemetry_t t;
    assert_int_equal(tau_loop_telemetry_read(&loop, &t), TAU_OK);
    return t;
}

static void init_default(tau_loop_cfg_t *cfg)
{
    tau_loop_cfg_default(cfg, PERIOD_US);
    assert_int_equal(tau_loop_init(&loop, cfg, &storage), TAU_OK);
}

static void submit(tau_q31_t r0, tau_q31_t u_ff)
{
    tau_loop_setpoint_t sp = {{r0, 0, 0, 0, 0}, u_ff};
    assert_int_equal(tau_loop_set_setpoint(&loop, &sp), TAU_OK);
}

/* PD config with a common gain shift (tau_pd's rule) */
static void pd_cfg(tau_pd_cfg_t *pd, double kp, double kd, double q, uint32_t delay)
{
    pd->kp.m = (int32_t)lround(kp * 1073741824.0);
    pd->kp.s = 30;
    pd->kd.m = (int32_t)lround(kd * 1073741824.0);
    pd->kd.s = 30;
    pd->q = tau_q31_from_double(q);
    pd->delay = delay;
    pd->sat = TAU_PD_SAT_CLAMP;
}

/* ------------------------------------------------------------------ tests */

static void test_loop_init_rejects_bad_storage_and_configs(void **state)
{
    (void)state;
    tau_loop_cfg_t cfg;
    tau_loop_cfg_default(&cfg, PERIOD_US);
    assert_int_equal(tau_loop_init(NULL, &cfg, &storage), TAU_ERR_NULL);
    assert_int_equal(tau_loop_init(&loop, NULL, &storage), TAU_ERR_NULL);
    tau_loop_storage_t bad = storage;
    bad.capacity[1] = 48; /* not a power of two */
    assert_int_equal(tau_loop_init(&loop, &cfg, &bad), TAU_ERR_CAPACITY);
    bad = storage;
    bad.buf[2] = NULL;
    assert_int_equal(tau_loop_init(&loop, &cfg, &bad), TAU_ERR_NULL);

    tau_loop_cfg_t c = cfg;
    c.kind = TAU_LOOP_CTRL_COUNT;
    assert_int_equal(tau_loop_init(&loop, &c, &storage), TAU_ERR_CONFIG);
    c = cfg;
    c.channel = 2;
    assert_int_equal(tau_loop_init(&loop, &c, &storage), TAU_ERR_RANGE);
    c = cfg;
    c.u_min = 10;
    c.u_max = 9;
    assert_int_equal(tau_loop_init(&loop, &c, &storage), TAU_ERR_RANGE);
    c = cfg;
    c.pos_limit[1] = -1;
    assert_int_equal(tau_loop_init(&loop, &c, &storage), TAU_ERR_RANGE);
    c = cfg;
    c.vel_alpha = 0; /* tau_vel: beta must be > 0 */
    assert_int_equal(tau_loop_init(&loop, &c, &storage), TAU_ERR_RANGE);
    /* PD: delay beyond the storage capacity, and a gain tau_pd rejects */
    c = cfg;
    c.kind = TAU_LOOP_CTRL_PD;
    pd_cfg(&c.ctrl.pd, 0.5, 0.25, 0.5, CAP);
    assert_int_equal(tau_loop_init(&loop, &c, &storage), TAU_ERR_RANGE);
    pd_cfg(&c.ctrl.pd, 0.5, 0.25, 0.5, CAP - 1);
    assert_int_equal(tau_loop_init(&loop, &c, &storage), TAU_OK);
    c.ctrl.pd.sat = 7; /* unknown saturation kind */
    assert_int_equal(tau_loop_init(&loop, &c, &storage), TAU_ERR_CONFIG);
    /* fblin without valid coefficients */
    c = cfg;
    c.kind = TAU_LOOP_CTRL_FBLIN_FS;
    assert_int_equal(tau_loop_init(&loop, &c, &storage), TAU_ERR_RANGE);
    /* the default config is valid and the loop starts disabled and gated off */
    tau_hal_fake.act_on = true;
    assert_int_equal(tau_loop_init(&loop, &cfg, &storage), TAU_OK);
    assert_false(tau_hal_fake.act_on);
    assert_false(tau_loop_enabled(&loop));
    tau_loop_telemetry_t t;
    assert_int_equal(tau_loop_telemetry_read(&loop, &t), TAU_ERR_STATE); /* no tick yet */
    assert_int_equal(cfg.watchdog_ticks, 100u);
    assert_int_equal(tau_loop_watchdog_ticks(100, 300), 334u); /* rounded up */
    assert_int_equal(tau_loop_watchdog_ticks(0, 300), 0u);
}

static void test_loop_counts_become_scaled_positions_and_velocities(void **state)
{
    (void)state;
    tau_loop_cfg_t cfg;
    tau_loop_cfg_default(&cfg, PERIOD_US);
    /* 4096 counts/rev encoder, P = 8 rad, W = 64 rad/s, T = 1 ms */
    const double rad_per_count = 2.0 * PI / 4096.0;
    assert_int_equal(tau_gain_from_double(rad_per_count / 8.0 * 2147483648.0, 0,
                                          &cfg.enc_scale[0]), TAU_OK);
    cfg.enc_scale[1] = cfg.enc_scale[0];
    assert_int_equal(tau_gain_from_double(rad_per_count / (64.0 * 1e-3) * 2147483648.0, 0,
                                          &cfg.vel_scale[0]), TAU_OK);
    cfg.vel_scale[1] = cfg.vel_scale[0];
    cfg.enc_offset[1] = 1000;
    assert_int_equal(tau_loop_init(&loop, &cfg, &storage), TAU_OK);
    tau_hal_fake.count[0] = 0;
    tau_hal_fake.count[1] = 1000;
    tick();
    tau_loop_telemetry_t t = telem();
    assert_true(t.status & TAU_LOOP_STATUS_VEL_PRIMING);
    int32_t c0[] = {0, 3, 10, -5, 20, 19, 60, 61};
    for (size_t k = 1; k < sizeof c0 / sizeof c0[0]; k++) {
        tau_hal_fake.count[0] = c0[k];
        tau_hal_fake.count[1] = 1000 - c0[k];
        tick();
        t = telem();
        assert_false(t.status & TAU_LOOP_STATUS_VEL_PRIMING);
        double p0 = c0[k] * rad_per_count, p1 = -c0[k] * rad_per_count;
        double v0 = (c0[k] - c0[k - 1]) * rad_per_count / 1e-3;
        assert_int_equal(t.count[0], c0[k]);
        assert_true(llabs((int64_t)t.pos[0] - llround(p0 / 8.0 * 2147483648.0)) <= 1);
        assert_true(llabs((int64_t)t.pos[1] - llround(p1 / 8.0 * 2147483648.0)) <= 1);
        assert_true(llabs((int64_t)t.vel[0] - llround(v0 / 64.0 * 2147483648.0)) <= 1);
        assert_true(llabs((int64_t)t.vel[1] + llround(v0 / 64.0 * 2147483648.0)) <= 1);
    }
    assert_int_equal(t.faults, 0);
}

static void test_loop_clamps_output_and_reports_before_and_after(void **state)
{
    (void)state;
    tau_loop_cfg_t cfg;
    tau_loop_cfg_default(&cfg, PERIOD_US);
    cfg.u_min = -tau_q31_from_double(0.25);
    cfg.u_max = tau_q31_from_double(0.5);
    assert_int_equal(tau_loop_init(&loop, &cfg, &storage), TAU_OK);
    tau_loop_enable(&loop, true);
    submit(0, tau_q31_from_double(0.4));
    tick();
    tau_loop_telemetry_t t = telem();
    assert_true(t.status & TAU_LOOP_STATUS_ENABLED);
    assert_true(tau_hal_fake.act_on);
    assert_int_equal(t.u_raw, tau_q31_from_double(0.4));
    assert_int_equal(t.u, t.u_raw);
    assert_int_equal(tau_hal_fake.cmd, t.u);
    assert_false(t.status & TAU_STATUS_SAT_OUT);
    submit(0, tau_q31_from_double(0.75));
    tick();
    t = telem();
    assert_int_equal(t.u_raw, tau_q31_from_double(0.75));
    assert_int_equal(t.u, cfg.u_max);
    assert_int_equal(tau_hal_fake.cmd, cfg.u_max);
    assert_true(t.status & TAU_STATUS_SAT_OUT);
    submit(0, -tau_q31_from_double(0.9));
    tick();
    t = telem();
    assert_int_equal(t.u, cfg.u_min);
    assert_true(t.status & TAU_STATUS_SAT_OUT);
    /* disable: zero output, gate off, no clamp bit */
    tau_loop_enable(&loop, false);
    tick();
    t = telem();
    assert_int_equal(t.u, 0);
    assert_int_equal(tau_hal_fake.cmd, 0);
    assert_false(tau_hal_fake.act_on);
    assert_false(t.status & (TAU_LOOP_STATUS_ENABLED | TAU_STATUS_SAT_OUT));
}

static void test_loop_sensor_fault_latches_zero_output_until_clear_and_enable(void **state)
{
    (void)state;
    tau_loop_cfg_t cfg;
    init_default(&cfg);
    submit(0, tau_q31_from_double(0.3));
    tau_loop_enable(&loop, true);
    tick();
    assert_int_equal(tau_hal_fake.cmd, tau_q31_from_double(0.3));
    tau_hal_fake.enc_err[1] = TAU_ERR_STATE; /* encoder 1 reports a fault for one tick */
    tick();
    tau_loop_telemetry_t t = telem();
    assert_int_equal(t.faults, TAU_LOOP_FAULT_SENSOR);
    assert_int_equal(t.faults_new, TAU_LOOP_FAULT_SENSOR);
    assert_int_equal(tau_hal_fake.cmd, 0);
    assert_false(tau_hal_fake.act_on);
    assert_true(tau_hal_fake.fault);
    assert_true(t.status & TAU_LOOP_STATUS_FAULT);
    tau_hal_fake.enc_err[1] = TAU_OK; /* the sensor recovers: the fault stays latched */
    for (int i = 0; i < 10; i++) {
        tau_loop_enable(&loop, true); /* enabling is refused while latched */
        tau_loop_watchdog_feed(&loop);
        tick();
        t = telem();
        assert_int_equal(t.faults, TAU_LOOP_FAULT_SENSOR);
        assert_int_equal(t.faults_new, 0);
        assert_int_equal(tau_hal_fake.cmd, 0);
        assert_false(tau_loop_enabled(&loop));
    }
    tau_loop_clear_faults(&loop);
    tick();
    t = telem();
    assert_int_equal(t.faults, 0);
    assert_false(tau_hal_fake.fault);
    assert_false(tau_loop_enabled(&loop)); /* clear does not re-enable */
    assert_int_equal(tau_hal_fake.cmd, 0);
    tau_loop_enable(&loop, true);
    tick();
    assert_int_equal(tau_hal_fake.cmd, tau_q31_from_double(0.3));
    assert_true(tau_hal_fake.act_on);
    /* a fault still present at the clear tick latches again at once */
    tau_hal_fake.enc_err[0] = TAU_ERR_RANGE; /* simulator: non-finite plant state */
    tick();
    tau_loop_clear_faults(&loop);
    tick();
    t = telem();
    assert_int_equal(t.faults, TAU_LOOP_FAULT_SENSOR);
    assert_int_equal(tau_hal_fake.cmd, 0);
}

static void test_loop_out_of_range_inputs_fault(void **state)
{
    (void)state;
    tau_loop_cfg_t cfg;
    tau_loop_cfg_default(&cfg, PERIOD_US);
    cfg.pos_limit[0] = 1000; /* unit scale: 1 count = 1 LSB */
    cfg.vel_limit[1] = 50;
    cfg.n_analog = 2;
    cfg.analog_limit[1] = tau_q31_from_double(0.5);
    assert_int_equal(tau_loop_init(&loop, &cfg, &storage), TAU_OK);
    tau_hal_fake.count[0] = 1000;
    tick();
    assert_int_equal(tau_loop_faults(&loop), 0);
    tau_hal_fake.count[0] = -1001;
    tick();
    assert_int_equal(tau_loop_faults(&loop), TAU_LOOP_FAULT_POS_RANGE);
    tau_hal_fake.count[0] = 0;
    tau_loop_clear_faults(&loop);
    tick();
    assert_int_equal(tau_loop_faults(&loop), 0);
    tau_hal_fake.count[1] += 51; /* 51 counts in one tick */
    tick();
    assert_int_equal(tau_loop_faults(&loop), TAU_LOOP_FAULT_VEL_RANGE);
    tau_loop_clear_faults(&loop);
    tick();
    assert_int_equal(tau_loop_faults(&loop), 0);
    tau_hal_fake.analog[1] = INT32_MIN; /* the NaN code */
    tick();
    assert_int_equal(tau_loop_faults(&loop), TAU_LOOP_FAULT_ANALOG_RANGE);
    tau_hal_fake.analog[1] = tau_q31_from_double(0.25);
    tau_loop_clear_faults(&loop);
    tick();
    assert_int_equal(tau_loop_faults(&loop), 0);
    assert_int_equal(telem().analog[1], tau_q31_from_double(0.25));
    tau_hal_fake.analog[1] = -tau_q31_from_double(0.6);
    tick();
    assert_int_equal(tau_loop_faults(&loop), TAU_LOOP_FAULT_ANALOG_RANGE);
    tau_hal_fake.analog[1] = 0;
    tau_hal_fake.analog_err[0] = TAU_ERR_STATE;
    tau_loop_clear_faults(&loop);
    tick();
    assert_int_equal(tau_loop_faults(&loop), TAU_LOOP_FAULT_SENSOR);
}

static void test_loop_nan_or_out_of_range_setpoint_is_rejected_and_faults(void **state)
{
    (void)state;
    tau_loop_cfg_t cfg;
    tau_loop_cfg_default(&cfg, PERIOD_US);
    cfg.ref_limit[0] = tau_q31_from_double(0.5);
    cfg.u_ff_limit = tau_q31_from_double(0.5);
    assert_int_equal(tau_loop_init(&loop, &cfg, &storage), TAU_OK);
    tick();
    assert_true(telem().status & TAU_LOOP_STATUS_SP_HELD);
    tau_loop_enable(&loop, true);
    submit(tau_q31_from_double(0.5), tau_q31_from_double(0.2));
    tick();
    tau_loop_telemetry_t t = telem();
    assert_false(t.status & TAU_LOOP_STATUS_SP_HELD);
    assert_int_equal(tau_hal_fake.cmd, tau_q31_from_double(0.2));
    tau_loop_setpoint_t nan = {{INT32_MIN, 0, 0, 0, 0}, 0};
    assert_int_equal(tau_loop_set_setpoint(&loop, &nan), TAU_ERR_RANGE);
    tick();
    t = telem();
    assert_int_equal(t.faults, TAU_LOOP_FAULT_SETPOINT);
    assert_int_equal(tau_hal_fake.cmd, 0);
    assert_int_equal(t.sp.r[0], tau_q31_from_double(0.5)); /* the rejected one was not used */
    tau_loop_clear_faults(&loop);
    tick();
    tau_loop_setpoint_t big = {{0, 0, 0, 0, 0}, tau_q31_from_double(0.5) + 1};
    assert_int_equal(tau_loop_set_setpoint(&loop, &big), TAU_ERR_RANGE);
    tau_loop_setpoint_t nan_ff = {{0, 0, 0, 0, 0}, INT32_MIN};
    assert_int_equal(tau_loop_set_setpoint(&loop, &nan_ff), TAU_ERR_RANGE);
    tick();
    assert_int_equal(tau_loop_faults(&loop), TAU_LOOP_FAULT_SETPOINT);
    assert_int_equal(tau_loop_set_setpoint(&loop, NULL), TAU_ERR_NULL);
}

/* Timeout 100 ms at 1 kHz = 100 ticks. The fault must come 100 ms +- one period after the last
 * feed, stay latched whatever is fed afterwards, and clear only by tau_loop_clear_faults. */
static void test_loop_watchdog_expires_after_timeout_within_one_period(void **state)
{
    (void)state;
    tau_loop_cfg_t cfg;
    init_default(&cfg);
    assert_int_equal(cfg.watchdog_ticks, 100u);
    /* disabled: the watchdog does not count */
    for (int i = 0; i < 300; i++) {
        tick();
    }
    assert_int_equal(tau_loop_faults(&loop), 0);
    assert_false(telem().status & TAU_LOOP_STATUS_WDG_ARMED);
    /* enabled and fed every 50 ms for 2 s: never fires */
    tau_loop_enable(&loop, true);
    submit(0, tau_q31_from_double(0.1));
    for (int i = 0; i < 2000; i++) {
        if (i % 50 == 0) {
            tau_loop_watchdog_feed(&loop);
        }
        tick();
        assert_int_equal(tau_loop_faults(&loop), 0);
    }
    assert_true(telem().status & TAU_LOOP_STATUS_WDG_ARMED);
    /* last feed half a period before a tick; time of each tick is recorded by the HAL clock */
    tau_hal_fake.now_us += PERIOD_US / 2;
    uint32_t t_feed = tau_hal_fake.now_us;
    tau_hal_fake.now_us += PERIOD_US / 2;
    tau_loop_watchdog_feed(&loop);
    uint32_t t_fault = 0;
    for (int i = 0; i < 200 && t_fault == 0; i++) {
        uint32_t t_tick = tau_hal_fake.now_us;
        tick();
        if (tau_loop_faults(&loop) & TAU_LOOP_FAULT_WATCHDOG) {
            t_fault = t_tick;
        } else {
            assert_int_equal(tau_hal_fake.cmd, tau_q31_from_double(0.1));
        }
    }
    double dt_ms = (double)(t_fault - t_feed) / 1000.0;
    printf("# watchdog fired %.3f ms after the last feed (timeout 100 ms, period 1 ms)\n", dt_ms);
    assert_true(t_fault != 0);
    assert_true(dt_ms >= 100.0 - 1.0 && dt_ms <= 100.0 + 1.0);
    assert_int_equal(tau_hal_fake.cmd, 0);
    assert_false(tau_hal_fake.act_on);
    /* latched: feeding and enabling do nothing */
    for (int i = 0; i < 500; i++) {
        tau_loop_watchdog_feed(&loop);
        tau_loop_enable(&loop, true);
        tick();
        assert_int_equal(tau_loop_faults(&loop), TAU_LOOP_FAULT_WATCHDOG);
        assert_int_equal(tau_hal_fake.cmd, 0);
    }
    tau_loop_clear_faults(&loop);
    tick();
    assert_int_equal(tau_loop_faults(&loop), 0);
    assert_false(tau_loop_enabled(&loop));
    /* a fresh enable re-arms it from zero: fires 100 ticks after the enable tick */
    tau_loop_enable(&loop, true);
    int n = 0;
    while ((tau_loop_faults(&loop) & TAU_LOOP_FAULT_WATCHDOG) == 0 && n < 300) {
        tick();
        n++;
    }
    assert_int_equal(n, 101); /* the enable tick (count 0) + 100 counted ticks */
    /* a timeout of 0 switches it off */
    tau_loop_clear_faults(&loop);
    tau_loop_cfg_t *ed = tau_loop_cfg_begin(&loop);
    assert_non_null(ed);
    ed->watchdog_ticks = 0;
    assert_int_equal(tau_loop_cfg_commit(&loop), TAU_OK);
    tick();
    tau_loop_enable(&loop, true);
    for (int i = 0; i < 1000; i++) {
        tick();
    }
    assert_int_equal(tau_loop_faults(&loop), 0);
    assert_true(tau_loop_enabled(&loop));
}

static void test_loop_estop_latches(void **state)
{
    (void)state;
    tau_loop_cfg_t cfg;
    init_default(&cfg);
    submit(0, tau_q31_from_double(0.3));
    tau_loop_enable(&loop, true);
    tick();
    assert_int_equal(tau_hal_fake.cmd, tau_q31_from_double(0.3));
    tau_loop_estop(&loop);
    tick();
    assert_int_equal(tau_loop_faults(&loop), TAU_LOOP_FAULT_ESTOP);
    assert_int_equal(tau_hal_fake.cmd, 0);
    assert_true(tau_hal_fake.fault);
    /* a clear and an estop before the same tick: the estop wins */
    tau_loop_clear_faults(&loop);
    tau_loop_estop(&loop);
    tick();
    assert_int_equal(tau_loop_faults(&loop), TAU_LOOP_FAULT_ESTOP);
}

/* The config swap is atomic at a tick boundary: two fields edited together are never seen half
 * applied; nothing swaps while an edit is open; a rejected edit leaves a committed one intact. */
static void test_loop_shadow_config_swaps_atomically_at_a_tick_boundary(void **state)
{
    (void)state;
    tau_loop_cfg_t cfg;
    tau_loop_cfg_default(&cfg, PERIOD_US);
    cfg.u_min = -tau_q31_from_double(0.1);
    cfg.u_max = tau_q31_from_double(0.1);
    assert_int_equal(tau_loop_init(&loop, &cfg, &storage), TAU_OK);
    tau_loop_enable(&loop, true);
    submit(0, tau_q31_from_double(0.9));
    tick();
    assert_int_equal(tau_hal_fake.cmd, tau_q31_from_double(0.1));

    /* edit A: clamp +-0.3; ticks during the edit use the old config */
    tau_loop_cfg_t *ed = tau_loop_cfg_begin(&loop);
    assert_non_null(ed);
    assert_null(tau_loop_cfg_begin(&loop)); /* one edit at a time */
    ed->u_max = tau_q31_from_double(0.3);
    tick();
    assert_int_equal(tau_hal_fake.cmd, tau_q31_from_double(0.1));
    ed->u_min = -tau_q31_from_double(0.3);
    assert_int_equal(tau_loop_cfg_commit(&loop), TAU_OK);
    assert_true(tau_loop_cfg_pending(&loop));
    assert_int_equal(tau_loop_cfg_active(&loop)->u_max, tau_q31_from_double(0.1));
    tick();
    tau_loop_telemetry_t t = telem();
    assert_true(t.status & TAU_LOOP_STATUS_SWAPPED);
    assert_false(tau_loop_cfg_pending(&loop));
    assert_int_equal(tau_hal_fake.cmd, tau_q31_from_double(0.3));
    submit(0, -tau_q31_from_double(0.9));
    tick();
    assert_int_equal(tau_hal_fake.cmd, -tau_q31_from_double(0.3));
    assert_false(telem().status & TAU_LOOP_STATUS_SWAPPED);

    /* commit B (clamp +-0.5), then open edit C before the tick: B waits while C is open */
    ed = tau_loop_cfg_begin(&loop);
    ed->u_min = -tau_q31_from_double(0.5);
    ed->u_max = tau_q31_from_double(0.5);
    assert_int_equal(tau_loop_cfg_commit(&loop), TAU_OK);
    ed = tau_loop_cfg_begin(&loop);
    assert_int_equal(ed->u_min, -tau_q31_from_double(0.5)); /* C starts from the pending B */
    tick();
    t = telem();
    assert_true(t.status & TAU_LOOP_STATUS_SWAP_PENDING);
    assert_int_equal(tau_hal_fake.cmd, -tau_q31_from_double(0.3));
    /* C is invalid (u_min > u_max): rejected, B still pending and applied at the next tick */
    ed->u_min = tau_q31_from_double(0.6);
    assert_int_equal(tau_loop_cfg_commit(&loop), TAU_ERR_RANGE);
    assert_int_equal(tau_loop_cfg_commit(&loop), TAU_ERR_STATE); /* edit already closed */
    assert_true(tau_loop_cfg_pending(&loop));
    tick();
    assert_int_equal(tau_hal_fake.cmd, -tau_q31_from_double(0.5));
    assert_int_equal(tau_loop_cfg_active(&loop)->u_min, -tau_q31_from_double(0.5));
    /* abort discards */
    ed = tau_loop_cfg_begin(&loop);
    ed->u_min = -tau_q31_from_double(0.05);
    tau_loop_cfg_abort(&loop);
    tick();
    assert_int_equal(tau_hal_fake.cmd, -tau_q31_from_double(0.5));
    ed = tau_loop_cfg_begin(&loop);
    assert_int_equal(ed->u_min, -tau_q31_from_double(0.5));
    tau_loop_cfg_abort(&loop);
}

/* PD through the loop: u[n] = clamp(-kp e[n-N] - kd e'[n-N], -Q, Q) on the telemetry's own error
 * states; then a gain swap at a boundary: ticks before use the old forces, the history of the
 * delay line is kept (tau_pd_set_cfg), new forces enter from the swap tick on. */
static void test_loop_pd_dispatch_and_gain_swap_keep_history(void **state)
{
    (void)state;
    const uint32_t N = 5;
    tau_loop_cfg_t cfg;
    tau_loop_cfg_default(&cfg, PERIOD_US);
    cfg.kind = TAU_LOOP_CTRL_PD;
    cfg.channel = 1;
    cfg.watchdog_ticks = 0;
    /* positions: 2^20 LSB per count; velocities: 2^20 LSB per count per tick */
    cfg.enc_scale[1].m = 1 << 30;
    cfg.enc_scale[1].s = 10;
    cfg.vel_scale[1] = cfg.enc_scale[1];
    pd_cfg(&cfg.ctrl.pd, 0.5, 0.25, 0.6, N);
    assert_int_equal(tau_loop_init(&loop, &cfg, &storage), TAU_OK);
    tau_loop_enable(&loop, true);
    tau_loop_setpoint_t sp = {{(tau_q31_t)(100 << 20), 0, 0, 0, 0}, 0};
    assert_int_equal(tau_loop_set_setpoint(&loop, &sp), TAU_OK);
    double force[400];
    double kp = 0.5, kd = 0.25;
    int swap_at = 200;
    for (int n = 0; n < 400; n++) {
        tau_hal_fake.count[1] = (int32_t)lround(300.0 * sin(n * 0.05)) + 100;
        if (n == swap_at) {
            tau_loop_cfg_t *ed = tau_loop_cfg_begin(&loop);
            pd_cfg(&ed->ctrl.pd, 0.125, 0.5, 0.6, N);
            assert_int_equal(tau_loop_cfg_commit(&loop), TAU_OK);
            kp = 0.125;
            kd = 0.5;
        }
        tick();
        tau_loop_telemetry_t t = telem();
        double e = t.z[0] / 2147483648.0, ed = t.z[1] / 2147483648.0;
        assert_int_equal(t.z[0], t.pos[1] - sp.r[0]);
        double p = -kp * e - kd * ed;
        force[n] = fmax(-0.6, fmin(0.6, p));
        double expect = (n >= (int)N) ? force[n - N] : 0.0;
        assert_true(fabs(t.u / 2147483648.0 - expect) <= 1.5 / 2147483648.0);
        assert_int_equal(tau_hal_fake.cmd, t.u);
        assert_int_equal(t.delayed[0], t.u);
        assert_int_equal(t.kind, TAU_LOOP_CTRL_PD);
        if (n == 0) {
            assert_true(t.status & TAU_STATUS_DELAY_FILL);
        }
        if (n == swap_at) {
            assert_true(t.status & TAU_LOOP_STATUS_SWAPPED);
        }
    }
    /* re-enabling resets the controller: the delay line refills from zero */
    tau_loop_enable(&loop, false);
    tick();
    tau_loop_enable(&loop, true);
    tick();
    tau_loop_telemetry_t t = telem();
    assert_int_equal(t.u, 0);
    assert_true(t.status & TAU_STATUS_DELAY_FILL);
}

/* FBLIN_FS through the loop must equal tau_fblin + the FS law applied to the same measurement
 * and reference, bit for bit. */
static void test_loop_fblin_fs_dispatch_matches_module_bit_exactly(void **state)
{
    (void)state;
    tau_fblin_plant_t plant;
    tau_fblin_scales_t sc;
    tau_fblin_plant_default(&plant);
    tau_fblin_scales_default(&sc);
    tau_loop_cfg_t cfg;
    tau_loop_cfg_default(&cfg, PERIOD_US);
    cfg.kind = TAU_LOOP_CTRL_FBLIN_FS;
    cfg.watchdog_ticks = 0;
    assert_int_equal(tau_fblin_cfg_design(&plant, &sc, 24.0, &cfg.ctrl.fblin), TAU_OK);
    double beta[4];
    tau_fblin_fs_beta(1.8, 52.0, beta);
    assert_int_equal(tau_fblin_fs_design(beta, &sc, &cfg.ctrl.fs), TAU_OK);
    /* 4096-count encoders: positions in P = 8 rad, velocities in W = 64 rad/s at 1 kHz */
    const double rpc = 2.0 * PI / 4096.0;
    for (int i = 0; i < 2; i++) {
        assert_int_equal(tau_gain_from_double(rpc / 8.0 * 2147483648.0, 0, &cfg.enc_scale[i]),
                         TAU_OK);
        assert_int_equal(tau_gain_from_double(rpc / 64e-3 * 2147483648.0, 0, &cfg.vel_scale[i]),
                         TAU_OK);
    }
    cfg.u_min = -TAU_Q31_MAX;
    cfg.u_max = TAU_Q31_MAX;
    assert_int_equal(tau_loop_init(&loop, &cfg, &storage), TAU_OK);
    tau_loop_enable(&loop, true);
    tau_loop_setpoint_t sp = {{tau_q31_from_double(0.2 / 8.0), 0, 0, 0, 0}, 0};
    assert_int_equal(tau_loop_set_setpoint(&loop, &sp), TAU_OK);
    tau_fblin_t ref;
    assert_int_equal(tau_fblin_init(&ref, &cfg.ctrl.fblin), TAU_OK);
    int nonzero = 0;
    for (int n = 0; n < 200; n++) {
        tau_hal_fake.count[0] = (int32_t)lround(150.0 * sin(n * 0.07));
        tau_hal_fake.count[1] = (int32_t)lround(20.0 * cos(n * 0.11));
        tick();
        tau_loop_telemetry_t t = telem();
        const tau_q31_t x[4] = {t.pos[0], t.vel[0], t.pos[1], t.vel[1]};
        tau_q31_t z[4], e[4];
        coords_z(&ref, x, z);
        uint32_t st = 0;
        for (int i = 0; i < 4; i++) {
            assert_int_equal(t.z[i], z[i]);
            e[i] = tau_sat_q31((int64_t)z[i] - sp.r[i]);
        }
        tau_q31_t v = tau_fblin_fs_law(&cfg.ctrl.fs, e, &st);
        tau_q31_t V = tau_fblin_output(&ref, v, sp.r[4]);
        assert_int_equal(t.u, V);
        assert_int_equal(tau_hal_fake.cmd, V);
        nonzero += (V != 0);
        assert_int_equal(t.status & TAU_STATUS_SAT_OUT, ref.status & TAU_STATUS_SAT_OUT);
    }
    assert_true(nonzero > 150);
}

/* A gain m * 2^-30 (all the dispatch tests use one shift, as the controllers' rules want). */
static tau_gain_t g30(double v)
{
    tau_gain_t g = {(int32_t)lround(v * 1073741824.0), 30};
    return g;
}

/* Encoder trajectories for the dispatch tests (counts; 2^20 LSB per count, see dispatch_cfg). */
static void drive_encoders(int n)
{
    tau_hal_fake.count[0] = (int32_t)lround(300.0 * sin(n * 0.05)) + 40;
    tau_hal_fake.count[1] = (int32_t)lround(120.0 * cos(n * 0.031)) - 25;
}

static void dispatch_cfg(tau_loop_cfg_t *cfg, tau_loop_ctrl_t kind)
{
    tau_loop_cfg_default(cfg, PERIOD_US);
    cfg->kind = kind;
    cfg->watchdog_ticks = 0;
    for (unsigned i = 0; i < 2; i++) {
        cfg->enc_scale[i].m = 1 << 30;
        cfg->enc_scale[i].s = 10; /* 2^20 LSB per count */
        cfg->vel_scale[i] = cfg->enc_scale[i];
    }
}

static const tau_loop_setpoint_t dispatch_sp = {
    {(tau_q31_t)(30 << 20), (tau_q31_t)(2 << 20), (tau_q31_t)(-10 * (1 << 20)), 0, 0}, 0};

/* PR through the loop equals tau_pr on the error state x = (pos0 - r0, vel0 - r1, pos1 - r2,
 * vel1 - r3), bit for bit; delayed[] reports each delayed term's state x_src[n - N_j]. */
static void test_loop_pr_dispatch_matches_module_and_reports_delayed_states(void **state)
{
    (void)state;
    tau_loop_cfg_t cfg;
    dispatch_cfg(&cfg, TAU_LOOP_CTRL_PR);
    tau_pr_cfg_t *pr = &cfg.ctrl.pr;
    pr->n_states = 4;
    pr->k[0] = g30(-0.5);
    pr->k[1] = g30(-0.25);
    pr->k[2] = g30(0.125);
    pr->k[3] = g30(0.0625);
    pr->n_delayed = 2;
    pr->d[0].r = g30(0.25);
    pr->d[0].src = 0;
    pr->d[0].delay = 9;
    pr->d[1].r = g30(-0.125);
    pr->d[1].src = 2; /* a second line, in storage buffer 1 */
    pr->d[1].delay = 4;
    pr->u_min = -tau_q31_from_double(0.02);
    pr->u_max = tau_q31_from_double(0.02);
    assert_int_equal(tau_loop_init(&loop, &cfg, &storage), TAU_OK);
    tau_pr_t ref;
    static int32_t rb[2][CAP];
    int32_t *const rbufs[2] = {rb[0], rb[1]};
    const uint32_t rcaps[2] = {CAP, CAP};
    assert_int_equal(tau_pr_init(&ref, pr, rbufs, rcaps), TAU_OK);
    assert_int_equal(tau_loop_set_setpoint(&loop, &dispatch_sp), TAU_OK);
    tau_loop_enable(&loop, true);
    static tau_q31_t hist[300][4];
    int sat = 0;
    for (int n = 0; n < 300; n++) {
        drive_encoders(n);
        tick();
        tau_loop_telemetry_t t = telem();
        tau_q31_t x[4] = {t.pos[0] - dispatch_sp.r[0], t.vel[0] - dispatch_sp.r[1],
                          t.pos[1] - dispatch_sp.r[2], t.vel[1] - dispatch_sp.r[3]};
        for (int i = 0; i < 4; i++) {
            assert_int_equal(t.z[i], x[i]);
            hist[n][i] = x[i];
        }
        tau_q31_t u = tau_pr_step(&ref, x);
        assert_int_equal(t.u, u);
        assert_int_equal(tau_hal_fake.cmd, u);
        assert_int_equal(t.delayed[0], n >= 9 ? hist[n - 9][0] : 0);
        assert_int_equal(t.delayed[1], n >= 4 ? hist[n - 4][2] : 0);
        sat += (t.status & TAU_STATUS_SAT_OUT) != 0;
        assert_int_equal(t.status & TAU_STATUS_SAT_OUT, ref.status & TAU_STATUS_SAT_OUT);
    }
    printf("# PR dispatch: 300 ticks bit-exact, %d clamped\n", sat);
    assert_true(sat > 0 && sat < 300);
}

static void test_loop_pid_tdf_dispatch_matches_module(void **state)
{
    (void)state;
    tau_loop_cfg_t cfg;
    dispatch_cfg(&cfg, TAU_LOOP_CTRL_PID_TDF);
    cfg.channel = 1;
    tau_pid_tdf_cfg_t *pid = &cfg.ctrl.pid;
    pid->kp = g30(0.5);
    pid->kd = g30(0.25);
    pid->k0 = g30(0.125);
    pid->ki.m = (int32_t)lround(0.01 * 68719476736.0);
    pid->ki.s = 36;
    pid->delay = 12;
    pid->u_min = -tau_q31_from_double(0.3);
    pid->u_max = tau_q31_from_double(0.3);
    pid->d_beta = TAU_Q31_MAX;
    pid->kb = 0;
    pid->aw = TAU_PID_TDF_AW_CONDITIONAL;
    assert_int_equal(tau_loop_init(&loop, &cfg, &storage), TAU_OK);
    tau_pid_tdf_t ref;
    static int32_t rb[CAP];
    assert_int_equal(tau_pid_tdf_init(&ref, pid, rb, CAP), TAU_OK);
    assert_int_equal(tau_loop_set_setpoint(&loop, &dispatch_sp), TAU_OK);
    tau_loop_enable(&loop, true);
    static tau_q31_t alpha[300];
    for (int n = 0; n < 300; n++) {
        drive_encoders(n);
        tick();
        tau_loop_telemetry_t t = telem();
        tau_q31_t u = tau_pid_tdf_step(&ref, dispatch_sp.r[0], t.pos[1]);
        assert_int_equal(t.u, u);
        alpha[n] = t.pos[1] - dispatch_sp.r[0];
        assert_int_equal(t.z[0], alpha[n]);
        assert_int_equal(t.delayed[0], n >= 12 ? alpha[n - 12] : 0);
        assert_int_equal(t.status & 0xffu, ref.status & 0xffu);
    }
}

static void test_loop_receptance_dispatch_matches_module_with_feedforward(void **state)
{
    (void)state;
    tau_loop_cfg_t cfg;
    dispatch_cfg(&cfg, TAU_LOOP_CTRL_RECEPTANCE);
    tau_receptance_cfg_t *rec = &cfg.ctrl.rec;
    rec->n = 2;
    rec->f[0] = g30(0.25);
    rec->f[1] = g30(-0.125);
    rec->g[0] = g30(-0.5);
    rec->g[1] = g30(0.125);
    rec->delay_f = 3;
    rec->delay_g = 7;
    rec->u_min = -tau_q31_from_double(0.6);
    rec->u_max = tau_q31_from_double(0.6);
    assert_int_equal(tau_loop_init(&loop, &cfg, &storage), TAU_OK);
    tau_receptance_t ref;
    static int32_t rf[CAP], rg[CAP];
    assert_int_equal(tau_receptance_init(&ref, rec, rf, CAP, rg, CAP), TAU_OK);
    tau_loop_setpoint_t sp = dispatch_sp;
    sp.u_ff = tau_q31_from_double(0.05);
    assert_int_equal(tau_loop_set_setpoint(&loop, &sp), TAU_OK);
    tau_loop_enable(&loop, true);
    for (int n = 0; n < 300; n++) {
        drive_encoders(n);
        tick();
        tau_loop_telemetry_t t = telem();
        const tau_q31_t q[2] = {t.pos[0] - sp.r[0], t.pos[1] - sp.r[2]};
        const tau_q31_t qd[2] = {t.vel[0] - sp.r[1], t.vel[1] - sp.r[3]};
        tau_q31_t u = tau_receptance_step(&ref, q, qd, sp.u_ff);
        assert_int_equal(t.u, u); /* the feed-forward enters once, inside the controller */
        assert_int_equal(t.delayed[0], tau_delay_read(&ref.line_f));
        assert_int_equal(t.delayed[1], tau_delay_read(&ref.line_g));
    }
}

/* FBLIN_PR: z from tau_fblin, e = z - z*, the paper's PR (Eq. 42, Sec. 6.3 gains) in Z5 and the
 * linearising output with the fourth-derivative feed-forward, bit for bit against the modules. */
static void test_loop_fblin_pr_dispatch_matches_modules(void **state)
{
    (void)state;
    tau_fblin_plant_t plant;
    tau_fblin_scales_t sc;
    tau_fblin_plant_default(&plant);
    tau_fblin_scales_default(&sc);
    tau_loop_cfg_t cfg;
    tau_loop_cfg_default(&cfg, PERIOD_US);
    cfg.kind = TAU_LOOP_CTRL_FBLIN_PR;
    cfg.watchdog_ticks = 0;
    assert_int_equal(tau_fblin_cfg_design(&plant, &sc, 24.0, &cfg.ctrl.fblin), TAU_OK);
    const double rpc = 2.0 * PI / 4096.0;
    for (int i = 0; i < 2; i++) {
        assert_int_equal(tau_gain_from_double(rpc / 8.0 * 2147483648.0, 0, &cfg.enc_scale[i]),
                         TAU_OK);
        assert_int_equal(tau_gain_from_double(rpc / 64e-3 * 2147483648.0, 0, &cfg.vel_scale[i]),
                         TAU_OK);
    }
    /* kp P/Z5, kr P/Z5, alpha1 Z3/Z5, alpha2 Z4/Z5 at one shift (25) */
    tau_gain_t kp = {(int32_t)lround(4.5e7 * sc.pos / sc.u * 33554432.0), 25};
    tau_gain_t kr = {(int32_t)lround(3.3e7 * sc.pos / sc.u * 33554432.0), 25};
    tau_gain_t a1 = {(int32_t)lround(5.7e4 * sc.z3 / sc.u * 33554432.0), 25};
    tau_gain_t a2 = {(int32_t)lround(80.0 * sc.z4 / sc.u * 33554432.0), 25};
    assert_int_equal(tau_pr_cfg_eq42(&cfg.ctrl.pr, kp, kr, a1, a2, 35, -TAU_Q31_MAX,
                                     TAU_Q31_MAX), TAU_OK);
    assert_int_equal(tau_loop_init(&loop, &cfg, &storage), TAU_OK);
    tau_fblin_t fb;
    tau_pr_t pr;
    static int32_t rb[CAP];
    int32_t *const rbufs[1] = {rb};
    const uint32_t rcaps[1] = {CAP};
    assert_int_equal(tau_fblin_init(&fb, &cfg.ctrl.fblin), TAU_OK);
    assert_int_equal(tau_pr_init(&pr, &cfg.ctrl.pr, rbufs, rcaps), TAU_OK);
    tau_loop_setpoint_t sp = {{tau_q31_from_double(0.3 / 8.0), tau_q31_from_double(0.5 / 64.0),
                               0, 0, tau_q31_from_double(100.0 / sc.u)}, 0};
    assert_int_equal(tau_loop_set_setpoint(&loop, &sp), TAU_OK);
    tau_loop_enable(&loop, true);
    int unsat = 0;
    for (int n = 0; n < 300; n++) {
        tau_hal_fake.count[0] = (int32_t)lround(180.0 * sin(n * 0.02));
        tau_hal_fake.count[1] = (int32_t)lround(8.0 * sin(n * 0.09));
        tick();
        tau_loop_telemetry_t t = telem();
        const tau_q31_t x[4] = {t.pos[0], t.vel[0], t.pos[1], t.vel[1]};
        tau_q31_t z[4], e[4];
        coords_z(&fb, x, z);
        for (int i = 0; i < 4; i++) {
            assert_int_equal(t.z[i], z[i]);
            e[i] = tau_sat_q31((int64_t)z[i] - sp.r[i]);
        }
        tau_q31_t v = tau_pr_step(&pr, e);
        tau_q31_t V = tau_fblin_output(&fb, v, sp.r[4]);
        assert_int_equal(t.u, V);
        assert_int_equal(t.delayed[0], n >= 35 ? tau_delay_read(&pr.line[0]) : 0);
        unsat += (t.status & TAU_STATUS_SAT_OUT) == 0;
    }
    assert_true(unsat > 0);
}

static void test_loop_telemetry_sequence_increments_every_tick(void **state)
{
    (void)state;
    tau_loop_cfg_t cfg;
    init_default(&cfg);
    for (uint32_t k = 1; k <= 10; k++) {
        uint32_t t0 = tau_hal_fake.now_us;
        tick();
        tau_loop_telemetry_t t = telem();
        assert_int_equal(t.seq, k);
        assert_int_equal(t.t_us, t0);
        assert_int_equal(t.kind, TAU_LOOP_CTRL_NONE);
    }
    assert_int_equal(tau_hal_fake.writes, 10 + 1); /* one per tick plus the init's zero command */
}

/* tau_hal_sense through the per-channel reads (tau_hal_sense_reads, as the ports without a
 * faster way return it): the time base, both counts, and a mask of the reads that failed, whose
 * counts stay unwritten. */
static void test_hal_sense_reports_failed_channels_and_keeps_their_counts(void **state)
{
    (void)state;
    tau_hal_fake.now_us = 1234u;
    tau_hal_fake.count[0] = -7;
    tau_hal_fake.count[1] = 40000;
    uint32_t t_us = 0;
    int32_t cnt[TAU_HAL_N_ENCODERS] = {11, 22};
    assert_int_equal(tau_hal_sense(&t_us, cnt), 0u);
    assert_int_equal(t_us, 1234u);
    assert_int_equal(cnt[0], -7);
    assert_int_equal(cnt[1], 40000);
    for (unsigned bad = 1; bad < 4u; bad++) {
        tau_hal_fake.enc_err[0] = (bad & 1u) ? TAU_ERR_STATE : TAU_OK;
        tau_hal_fake.enc_err[1] = (bad & 2u) ? TAU_ERR_RANGE : TAU_OK;
        tau_hal_fake.now_us = 100u + bad;
        cnt[0] = 11;
        cnt[1] = 22;
        assert_int_equal(tau_hal_sense(&t_us, cnt), bad);
        assert_int_equal(t_us, 100u + bad);
        assert_int_equal(cnt[0], (bad & 1u) ? 11 : -7);
        assert_int_equal(cnt[1], (bad & 2u) ? 22 : 40000);
    }
}

/* ------------------------------------------------------------------ common-path windows */

static uint64_t edge_rng_state = 0x9E3779B97F4A7C15u;
static uint64_t edge_rng(void)
{
    edge_rng_state ^= edge_rng_state << 13;
    edge_rng_state ^= edge_rng_state >> 7;
    edge_rng_state ^= edge_rng_state << 17;
    return edge_rng_state;
}

/* The edge tests' config (defaults, no watchdog); returns a random word for its scale. */
static uint64_t edge_cfg(tau_loop_cfg_t *cfg)
{
    tau_loop_cfg_default(cfg, PERIOD_US);
    cfg->watchdog_ticks = 0;
    return edge_rng();
}

/* A scale mantissa of either sign, |m| >= 2^23, from the low 32 bits of r. */
static int32_t edge_mantissa(uint64_t r)
{
    int32_t m = (int32_t)((r & 0x7fffffffu) | ((uint32_t)1 << 23));
    return ((r >> 31) & 1u) ? -m : m;
}

/* round((cnt - off)·m / 2^s), half up, before saturation: 128-bit, independent of the loop. */
static __int128 pos_ref(int32_t cnt, int32_t off, tau_gain_t g)
{
    __int128 p = ((__int128)cnt - off) * g.m;
    if (g.s == 0) {
        return p;
    }
    return (p + ((__int128)1 << (g.s - 1))) >> g.s;
}

/* The first count (from INT32_MIN up) for which in_range(pos_ref) changes, by bisection. */
static int64_t pos_edge(int32_t off, tau_gain_t g, int32_t lim, bool upper)
{
    int64_t lo = INT32_MIN, hi = (int64_t)INT32_MAX + 1;
    while (lo < hi) {
        int64_t mid = lo + (hi - lo) / 2;
        __int128 p = pos_ref((int32_t)mid, off, g);
        if (g.m < 0) {
            p = -p;
        }
        bool past = upper ? (p > lim) : (p >= -(__int128)lim);
        if (past) {
            hi = mid;
        } else {
            lo = mid + 1;
        }
    }
    return lo;
}

/* The tick's common path reads a position inside a count window derived at each swap, and
 * every other count through the exact formula: over random scales (shifts 0..62, both signs),
 * offsets and limits, counts on and next to both window edges (found here by bisection on a
 * 128-bit reference) and random ones give the reference position (saturated to Q31) and
 * raise POS_RANGE exactly when |position| > pos_limit; after a fault the loop is cleared and
 * re-enabled, so fast and full ticks alternate. 200 configs x 400 ticks. */
static void test_loop_position_window_edges_match_exact_formula(void **state)
{
    (void)state;
    int n_fault = 0, n_ok = 0;
    for (int k = 0; k < 200; k++) {
        tau_loop_cfg_t cfg;
        uint64_t r = edge_cfg(&cfg);
        int32_t m = edge_mantissa(r);
        int8_t sh = (int8_t)((k % 4 == 0) ? (int)((r >> 32) % 63u) : 1 + (int)((r >> 32) % 32u));
        cfg.enc_scale[0] = (tau_gain_t){m, sh};
        cfg.enc_offset[0] = (int32_t)(edge_rng() >> 33) - (1 << 30);
        cfg.pos_limit[0] = (int32_t)(edge_rng() >> 33);
        cfg.vel_scale[0] = (tau_gain_t){(int32_t)1 << 30, 62}; /* tiny: no velocity fault */
        cfg.vel_scale[1] = cfg.vel_scale[0];
        tau_hal_fake_reset();
        tau_hal_fake.count[0] = cfg.enc_offset[0];
        assert_int_equal(tau_loop_init(&loop, &cfg, &storage), TAU_OK);
        tau_loop_enable(&loop, true);
        tick();
        int64_t a = pos_edge(cfg.enc_offset[0], cfg.enc_scale[0], cfg.pos_limit[0], false);
        int64_t b = pos_edge(cfg.enc_offset[0], cfg.enc_scale[0], cfg.pos_limit[0], true) - 1;
        const int64_t probes[6] = {a - 1, a, a + 1, b - 1, b, b + 1};
        for (int n = 0; n < 400; n++) {
            uint64_t q = edge_rng();
            int64_t c = (q & 1u) ? probes[(q >> 8) % 6u] : (int64_t)(int32_t)(q >> 32);
            if (c < INT32_MIN || c > INT32_MAX) {
                c = cfg.enc_offset[0];
            }
            tau_hal_fake.count[0] = (int32_t)c;
            tick();
            tau_loop_telemetry_t t;
            assert_int_equal(tau_loop_telemetry_read(&loop, &t), TAU_OK);
            __int128 p = pos_ref((int32_t)c, cfg.enc_offset[0], cfg.enc_scale[0]);
            bool out = p > cfg.pos_limit[0] || p < -(__int128)cfg.pos_limit[0];
            int32_t ps = (p > INT32_MAX) ? INT32_MAX : (p < INT32_MIN ? INT32_MIN : (int32_t)p);
            assert_int_equal(t.pos[0], ps);
            assert_int_equal((t.faults_new & TAU_LOOP_FAULT_POS_RANGE) != 0u, out);
            if (out) {
                n_fault++;
                tau_hal_fake.count[0] = cfg.enc_offset[0];
                tau_loop_clear_faults(&loop);
                tick();
                tau_loop_enable(&loop, true);
                tick();
            } else {
                n_ok++;
            }
        }
    }
    assert_true(n_fault > 5000 && n_ok > 5000); /* both sides of the edges were hit */
}

/* The common path's filtered velocity has no range test of its own: the estimator's window keeps
 * |v0| <= vel_limit there (tau_vel_set_limit), so its output stays within the limit after one
 * that was. Over random scales (shifts 1..32, both signs), filter coefficients (and none) and
 * limits (0 to INT32_MAX), count differences aimed at the limit's edges (v0 = +-limit + -2..2)
 * and random ones give the estimator's own output (a tau_vel without a limit, stepped alongside)
 * and raise VEL_RANGE exactly when it saturated or |v| > vel_limit; after a fault the loop is
 * cleared and re-enabled. 200 configs x 400 ticks, most of them on the common path (a tick
 * whose req_ack equals req_seen takes it). */
static void test_loop_velocity_limit_matches_exact_estimator(void **state)
{
    (void)state;
    int n_fault = 0, n_ok = 0, n_common = 0;
    for (int k = 0; k < 200; k++) {
        tau_loop_cfg_t cfg;
        uint64_t r = edge_cfg(&cfg);
        int32_t m = edge_mantissa(r);
        int8_t sh = (int8_t)(1 + (int)((r >> 32) % 32u));
        cfg.vel_scale[0] = (tau_gain_t){m, sh};
        cfg.vel_alpha = (k % 5 == 0) ? TAU_Q31_MAX : (int32_t)((edge_rng() >> 33) | 1u);
        cfg.vel_limit[0] = (k % 7 == 0) ? INT32_MAX
                                        : (int32_t)(edge_rng() >> (33 + edge_rng() % 24u));
        const int32_t lim = cfg.vel_limit[0];
        tau_vel_t ref;
        tau_vel_cfg_t vc = {cfg.vel_scale[0], cfg.vel_alpha};
        assert_int_equal(tau_vel_init(&ref, &vc), TAU_OK);
        tau_hal_fake_reset();
        uint32_t c = (uint32_t)edge_rng();
        tau_hal_fake.count[0] = (int32_t)c;
        assert_int_equal(tau_loop_init(&loop, &cfg, &storage), TAU_OK);
        tau_loop_enable(&loop, true);
        bool clear = false;
        for (int n = 0; n < 400; n++) {
            uint64_t q = edge_rng();
            double target = (q & 1u) ? 1.0 : -1.0;
            target = target * lim + (double)((int)((q >> 8) % 5u) - 2);
            int64_t d = (q & 2u) ? llround(target * ldexp(1.0, sh) / m) + (int)((q >> 16) % 3u) - 1
                                 : (int64_t)(int32_t)(q >> 32) >> ((q >> 24) % 32u);
            c += (uint32_t)d;
            tau_hal_fake.count[0] = (int32_t)c;
            n_common += (loop.req_ack == loop.req_seen);
            tick();
            if (clear) {
                tau_vel_reset(&ref); /* the clear resets the estimators before they step */
                clear = false;
            }
            int32_t v = tau_vel_step(&ref, (int32_t)c);
            bool out = (ref.status & TAU_STATUS_SAT_ACC) != 0 || tau_q31_abs(v) > lim;
            tau_loop_telemetry_t t = telem();
            assert_int_equal(t.vel[0], v);
            assert_int_equal((t.faults_new & TAU_LOOP_FAULT_VEL_RANGE) != 0u, out);
            if (out) {
                n_fault++;
                tau_loop_clear_faults(&loop);
                tau_loop_enable(&loop, true);
                clear = true;
            } else {
                n_ok++;
            }
        }
    }
    assert_true(n_fault > 2000 && n_ok > 20000); /* both sides of the limit were hit */
    assert_true(n_common > 20000);
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test_setup(test_loop_init_rejects_bad_storage_and_configs, setup),
        cmocka_unit_test_setup(test_loop_counts_become_scaled_positions_and_velocities, setup),
        cmocka_unit_test_setup(test_loop_clamps_output_and_reports_before_and_after, setup),
        cmocka_unit_test_setup(test_loop_sensor_fault_latches_zero_output_until_clear_and_enable,
                               setup),
        cmocka_unit_test_setup(test_loop_out_of_range_inputs_fault, setup),
        cmocka_unit_test_setup(test_loop_nan_or_out_of_range_setpoint_is_rejected_and_faults,
                               setup),
        cmocka_unit_test_setup(test_loop_watchdog_expires_after_timeout_within_one_period, setup),
        cmocka_unit_test_setup(test_loop_estop_latches, setup),
        cmocka_unit_test_setup(test_loop_shadow_config_swaps_atomically_at_a_tick_boundary,
                               setup),
        cmocka_unit_test_setup(test_loop_pd_dispatch_and_gain_swap_keep_history, setup),
        cmocka_unit_test_setup(test_loop_fblin_fs_dispatch_matches_module_bit_exactly, setup),
        cmocka_unit_test_setup(test_loop_pr_dispatch_matches_module_and_reports_delayed_states,
                               setup),
        cmocka_unit_test_setup(test_loop_pid_tdf_dispatch_matches_module, setup),
        cmocka_unit_test_setup(test_loop_receptance_dispatch_matches_module_with_feedforward,
                               setup),
        cmocka_unit_test_setup(test_loop_fblin_pr_dispatch_matches_modules, setup),
        cmocka_unit_test_setup(test_loop_telemetry_sequence_increments_every_tick, setup),
        cmocka_unit_test_setup(test_loop_position_window_edges_match_exact_formula, setup),
        cmocka_unit_test_setup(test_loop_velocity_limit_matches_exact_estimator, setup),
        cmocka_unit_test_setup(test_hal_sense_reports_failed_channels_and_keeps_their_counts,
                               setup),
    };
    return cmocka_run_group_tests(tests, NULL, NULL);
}
