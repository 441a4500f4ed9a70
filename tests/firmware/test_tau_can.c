/* test_tau_can.c — the CAN handler (tau_can) on the real tau_loop behind a test-double HAL, and
 * the generated codec against host cantools (golden vectors from protocol/gen_c_vectors.py).
 *
 * The HAL is the tests' fake (tests/fake/tau_hal_fake.h): it records every transmitted frame and
 * the actuator, and feeds received frames from a queue; time advances one period per tick. */
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>

#include <cmocka.h>
#include <string.h>

#include "tau/tau_can.h"
#include "tau/tau_hal.h"
#include "tau/tau_loop.h"
#include "tau_can_db.h"
#include "tau_can_vectors.h"
#include "tau_hal_fake.h"

#define PERIOD_US 1000u
#define NODE 5u

/* ------------------------------------------------------------------ fixture */

static tau_loop_t loop;
static tau_loop_cfg_t lcfg;
static int32_t dbuf[4][64];
static tau_can_t can;
static tau_can_cfg_t ccfg;

static void tick(void)
{
    tau_loop_tick(&loop);
    tau_hal_fake.now_us += PERIOD_US;
}

/* One control period as the native driver runs it: handle what arrived, tick, periodic TX. */
static void period(void)
{
    tau_can_poll(&can);
    tick();
}

static int setup(void **state)
{
    (void)state;
    tau_hal_fake_reset();
    tau_hal_fake.cmd = 12345;
    tau_hal_fake.act_on = true;
    tau_loop_cfg_default(&lcfg, PERIOD_US);
    tau_loop_storage_t st;
    for (unsigned i = 0; i < 4; i++) {
        st.buf[i] = dbuf[i];
        st.capacity[i] = 64;
    }
    assert_int_equal(tau_loop_init(&loop, &lcfg, &st), TAU_OK);
    tau_can_cfg_default(&ccfg, NODE, PERIOD_US);
    assert_int_equal(tau_can_init(&can, &ccfg, &loop), TAU_OK);
    tick(); /* one snapshot exists */
    return 0;
}

static tau_hal_can_frame_t frame(uint32_t cmd, uint8_t dlc, const uint8_t *data)
{
    tau_hal_can_frame_t f;
    memset(&f, 0, sizeof f);
    f.id = TAU_CAN_ID(NODE, cmd);
    f.dlc = dlc;
    if (data != NULL && dlc <= 8) {
        memcpy(f.data, data, dlc);
    }
    return f;
}

static uint8_t handle(tau_hal_can_frame_t f)
{
    return tau_can_handle(&can, &f);
}

static uint8_t send_setpoint(int32_t pos, int32_t vel)
{
    struct tau_can_db_setpoint_t m = { pos, vel };
    uint8_t b[8];
    int n = tau_can_db_setpoint_pack(b, &m, sizeof b);
    return handle(frame(TAU_CAN_DB_SETPOINT_FRAME_ID, (uint8_t)n, b));
}

static uint8_t send_ff(int32_t u)
{
    struct tau_can_db_feed_forward_t m = { u };
    uint8_t b[8];
    int n = tau_can_db_feed_forward_pack(b, &m, sizeof b);
    return handle(frame(TAU_CAN_DB_FEED_FORWARD_FRAME_ID, (uint8_t)n, b));
}

static uint8_t send_ctrl(uint8_t kind, uint8_t enable)
{
    struct tau_can_db_set_controller_t m = { kind, enable };
    uint8_t b[8];
    int n = tau_can_db_set_controller_pack(b, &m, sizeof b);
    return handle(frame(TAU_CAN_DB_SET_CONTROLLER_FRAME_ID, (uint8_t)n, b));
}

static uint8_t send_param(uint8_t index, int32_t mant, uint8_t shift, uint8_t commit)
{
    struct tau_can_db_set_param_t m = { index, shift, mant, commit };
    uint8_t b[8];
    int n = tau_can_db_set_param_pack(b, &m, sizeof b);
    return handle(frame(TAU_CAN_DB_SET_PARAM_FRAME_ID, (uint8_t)n, b));
}

static uint8_t send_link(uint16_t div, uint16_t wd_ms)
{
    struct tau_can_db_set_link_t m = { div, wd_ms };
    uint8_t b[8];
    int n = tau_can_db_set_link_pack(b, &m, sizeof b);
    return handle(frame(TAU_CAN_DB_SET_LINK_FRAME_ID, (uint8_t)n, b));
}

static uint8_t send_clear(void)
{
    return handle(frame(TAU_CAN_DB_CLEAR_FAULTS_FRAME_ID, 0, NULL));
}

/* The last transmitted Error frame (fails if the last frame is not one). */
static struct tau_can_db_error_t last_error(void)
{
    struct tau_can_db_error_t e;
    assert_true(tau_hal_fake.n_tx > 0);
    const tau_hal_can_frame_t *f = &tau_hal_fake.tx[tau_hal_fake.n_tx - 1];
    assert_int_equal(f->id, TAU_CAN_ID(NODE, TAU_CAN_DB_ERROR_FRAME_ID));
    assert_int_equal(f->dlc, TAU_CAN_DB_ERROR_LENGTH);
    assert_int_equal(tau_can_db_error_unpack(&e, f->data, f->dlc), 0);
    return e;
}

static unsigned count_tx(uint32_t cmd, unsigned from)
{
    unsigned n = 0;
    for (unsigned i = from; i < tau_hal_fake.n_tx; i++) {
        n += tau_hal_fake.tx[i].id == TAU_CAN_ID(NODE, cmd);
    }
    return n;
}

/* ------------------------------------------------------------------ codec vs cantools */

#define CHECK_VECTORS(name, cmd, len)                                                          \
    for (size_t i = 0; i < sizeof tau_can_vec_##name / sizeof tau_can_vec_##name[0]; i++) {   \
        uint8_t out[8];                                                                        \
        memset(out, 0xa5, sizeof out);                                                         \
        int n = tau_can_db_##name##_pack(out, &tau_can_vec_##name[i].msg, sizeof out);         \
        assert_int_equal(n, (int)(len));                                                       \
        if ((len) != 0u) {                                                                     \
            assert_memory_equal(out, tau_can_vec_##name[i].bytes, len);                        \
        }                                                                                      \
        struct tau_can_db_##name##_t back;                                                     \
        memset(&back, 0x5a, sizeof back);                                                      \
        assert_int_equal(tau_can_db_##name##_unpack(&back, tau_can_vec_##name[i].bytes, len),  \
                         0);                                                                   \
        if ((len) != 0u) {                                                                     \
            assert_true(tau_can_vec_eq_##name(&back, &tau_can_vec_##name[i].msg));             \
        }                                                                                      \
        assert_int_equal((cmd), TAU_CAN_DB_##name##_FRAME_ID_UC);                              \
        checked++;                                                                             \
    }                                                                                          \
    messages++;

/* Map X(name, ...) to the generated upper-case FRAME_ID macro through a lookup. */
static uint32_t frame_id_of(const char *name)
{
#define NAME_ID(n, cmd, len) \
    if (strcmp(name, #n) == 0) { return cmd; }
    TAU_CAN_VEC_MESSAGES(NAME_ID)
#undef NAME_ID
    return 0xffffffffu;
}

static void test_codec_matches_cantools_bytes_and_values_for_every_message(void **state)
{
    (void)state;
    unsigned checked = 0, messages = 0;
#define TAU_CAN_DB_estop_FRAME_ID_UC TAU_CAN_DB_ESTOP_FRAME_ID
#define TAU_CAN_DB_heartbeat_FRAME_ID_UC TAU_CAN_DB_HEARTBEAT_FRAME_ID
#define TAU_CAN_DB_error_FRAME_ID_UC TAU_CAN_DB_ERROR_FRAME_ID
#define TAU_CAN_DB_clear_faults_FRAME_ID_UC TAU_CAN_DB_CLEAR_FAULTS_FRAME_ID
#define TAU_CAN_DB_set_controller_FRAME_ID_UC TAU_CAN_DB_SET_CONTROLLER_FRAME_ID
#define TAU_CAN_DB_set_param_FRAME_ID_UC TAU_CAN_DB_SET_PARAM_FRAME_ID
#define TAU_CAN_DB_set_link_FRAME_ID_UC TAU_CAN_DB_SET_LINK_FRAME_ID
#define TAU_CAN_DB_setpoint_FRAME_ID_UC TAU_CAN_DB_SETPOINT_FRAME_ID
#define TAU_CAN_DB_feed_forward_FRAME_ID_UC TAU_CAN_DB_FEED_FORWARD_FRAME_ID
#define TAU_CAN_DB_telemetry_axis0_FRAME_ID_UC TAU_CAN_DB_TELEMETRY_AXIS0_FRAME_ID
#define TAU_CAN_DB_telemetry_axis1_FRAME_ID_UC TAU_CAN_DB_TELEMETRY_AXIS1_FRAME_ID
#define TAU_CAN_DB_telemetry_output_FRAME_ID_UC TAU_CAN_DB_TELEMETRY_OUTPUT_FRAME_ID
#define TAU_CAN_DB_version_FRAME_ID_UC TAU_CAN_DB_VERSION_FRAME_ID
#define TAU_CAN_DB_version_info_FRAME_ID_UC TAU_CAN_DB_VERSION_INFO_FRAME_ID
    TAU_CAN_VEC_MESSAGES(CHECK_VECTORS)
    assert_int_equal(messages, TAU_CAN_VEC_N_MESSAGES);
    assert_true(checked >= TAU_CAN_VEC_N_MESSAGES * 64u);
    assert_int_equal(frame_id_of("telemetry_output"), TAU_CAN_DB_TELEMETRY_OUTPUT_FRAME_ID);
}

static void test_handler_knows_exactly_the_dbc_parameters(void **state)
{
    (void)state;
    bool in_dbc[256] = { false };
#define MARK(idx, name) in_dbc[idx] = true;
    TAU_CAN_VEC_PARAMS(MARK)
#undef MARK
    for (unsigned i = 0; i < 256; i++) {
        assert_int_equal(tau_can_param_known((uint8_t)i), in_dbc[i]);
        if (in_dbc[i]) {
            /* 0 is representable in every type: staging it must be accepted (the table entry
             * matches the field it names). */
            assert_int_equal(send_param((uint8_t)i, 0, 0, 0), TAU_CAN_OK);
        }
    }
    tau_can_reset(&can); /* drop the staged zeros */
    assert_int_equal(can.n.rejected_total, 0);
}

/* ------------------------------------------------------------------ accepted commands */

static void test_valid_commands_are_applied_and_counted(void **state)
{
    (void)state;
    assert_int_equal(send_param(TAU_CAN_DB_SET_PARAM_INDEX_U_MAX_CHOICE, 1 << 29, 30, 1),
                     TAU_CAN_OK); /* 0.5 */
    assert_int_equal(send_ctrl(TAU_LOOP_CTRL_NONE, 1), TAU_CAN_OK);
    assert_int_equal(send_ff(TAU_Q31_ONE_HALF / 2), TAU_CAN_OK); /* 0.25 */
    assert_int_equal(send_setpoint(1000, -1000), TAU_CAN_OK);
    tick();
    assert_int_equal(tau_loop_cfg_active(&loop)->u_max, TAU_Q31_ONE_HALF);
    assert_true(tau_loop_enabled(&loop));
    assert_int_equal(tau_hal_fake.cmd, TAU_Q31_ONE_HALF / 2);
    assert_true(tau_hal_fake.act_on);
    assert_int_equal(can.n.accepted, 4);
    assert_int_equal(can.n.rejected_total, 0);
    assert_int_equal(tau_hal_fake.n_tx, 0); /* no error frames; periodic frames are sent by poll only */
    /* the feed-forward saturates at the new u_max */
    assert_int_equal(send_ff(TAU_Q31_MAX - 1), TAU_CAN_OK);
    tick();
    assert_int_equal(tau_hal_fake.cmd, TAU_Q31_ONE_HALF);
}

static void test_setpoint_keeps_feed_forward_and_vice_versa(void **state)
{
    (void)state;
    assert_int_equal(send_ff(777), TAU_CAN_OK);
    assert_int_equal(send_setpoint(111, 222), TAU_CAN_OK);
    tick();
    tau_loop_telemetry_t t;
    assert_int_equal(tau_loop_telemetry_read(&loop, &t), TAU_OK);
    assert_int_equal(t.sp.r[0], 111);
    assert_int_equal(t.sp.r[1], 222);
    assert_int_equal(t.sp.u_ff, 777);
}

/* ------------------------------------------------------------------ malformed frames */

typedef struct {
    tau_hal_can_frame_t f;
    uint8_t cls;
    uint8_t detail;
    void (*prep)(void); /* accepted frames to send just before this one */
} bad_t;

#define BAD(f, c, d) ((bad_t){ (f), (c), (d), NULL })

static void stage(uint8_t index, uint8_t shift, int32_t mant)
{
    assert_int_equal(send_param(index, mant, shift, 0), TAU_CAN_OK);
}

/* u_max = 0.25 staged: committing u_min = 0.5 with it must fail in the loop's check. */
static void prep_u_max(void)
{
    stage(TAU_CAN_DB_SET_PARAM_INDEX_U_MAX_CHOICE, 31, 1 << 29);
}

/* A PD set with an unknown saturation mode staged: selecting PD must fail with
 * TAU_ERR_CONFIG (tau_pd_init's verdict, relayed by tau_loop_cfg_commit). */
static void prep_pd_bad_sat(void)
{
    stage(TAU_CAN_DB_SET_PARAM_INDEX_PD_KP_CHOICE, 31, 1 << 30);
    stage(TAU_CAN_DB_SET_PARAM_INDEX_PD_KD_CHOICE, 31, 1 << 30);
    stage(TAU_CAN_DB_SET_PARAM_INDEX_PD_Q_CHOICE, 31, 1 << 30);
    stage(TAU_CAN_DB_SET_PARAM_INDEX_PD_SAT_CHOICE, 0, 7);
}

static void test_every_malformed_class_is_rejected_counted_and_answered(void **state)
{
    (void)state;
    /* A config in which the range checks against the loop are meaningful. */
    assert_int_equal(send_param(TAU_CAN_DB_SET_PARAM_INDEX_REF_LIMIT0_CHOICE, 1 << 30, 31, 0),
                     TAU_CAN_OK);
    assert_int_equal(send_param(TAU_CAN_DB_SET_PARAM_INDEX_REF_LIMIT1_CHOICE, 1 << 30, 31, 0),
                     TAU_CAN_OK);
    assert_int_equal(send_param(TAU_CAN_DB_SET_PARAM_INDEX_U_FF_LIMIT_CHOICE, 1 << 30, 31, 1),
                     TAU_CAN_OK);
    tick();
    tau_loop_cfg_t before = *tau_loop_cfg_active(&loop);
    unsigned accepted = can.n.accepted;

    uint8_t b8[8] = { 0 };
    bad_t cases[160];
    unsigned n = 0;
    /* DLC: every accepted command one byte short and one long, and the impossible 9..15. */
    static const uint8_t cmds[] = { 3, 4, 5, 6, 7, 8, 12 };
    static const uint8_t lens[] = { 0, 2, 7, 4, 8, 4, 1 };
    for (unsigned i = 0; i < sizeof cmds; i++) {
        if (lens[i] > 0) {
            cases[n++] = BAD(frame(cmds[i], (uint8_t)(lens[i] - 1), b8), TAU_CAN_REJ_DLC, (uint8_t)(lens[i] - 1));
        }
        if (lens[i] < 8) {
            cases[n++] = BAD(frame(cmds[i], (uint8_t)(lens[i] + 1), b8), TAU_CAN_REJ_DLC, (uint8_t)(lens[i] + 1));
        }
        cases[n++] = BAD(frame(cmds[i], 15, b8), TAU_CAN_REJ_DLC, 15);
    }
    /* ID: undefined commands and the driver's own messages. */
    for (uint8_t cmd = 14; cmd < 32; cmd++) {
        cases[n++] = BAD(frame(cmd, 8, b8), TAU_CAN_REJ_ID, cmd);
    }
    static const uint8_t own[] = { 1, 2, 9, 10, 11, 13 };
    for (unsigned i = 0; i < sizeof own; i++) {
        cases[n++] = BAD(frame(own[i], 8, b8), TAU_CAN_REJ_ID, own[i]);
    }
    /* FRAME: remote frames of accepted commands. */
    for (unsigned i = 0; i < sizeof cmds; i++) {
        bad_t c = BAD(frame(cmds[i], lens[i], b8), TAU_CAN_REJ_FRAME, 0);
        c.f.flags = TAU_HAL_CAN_FLAG_RTR;
        cases[n++] = c;
    }
    /* RANGE and NAN: signal values. */
    {
        uint8_t d[8];
        struct tau_can_db_set_controller_t sc = { 7, 1 };
        tau_can_db_set_controller_pack(d, &sc, 8);
        cases[n++] = BAD(frame(4, 2, d), TAU_CAN_REJ_RANGE, 1);
        sc = (struct tau_can_db_set_controller_t){ 0, 2 };
        tau_can_db_set_controller_pack(d, &sc, 8);
        cases[n++] = BAD(frame(4, 2, d), TAU_CAN_REJ_RANGE, 2);
        struct tau_can_db_set_param_t sp = { 200, 0, 1, 1 }; /* unknown index */
        tau_can_db_set_param_pack(d, &sp, 8);
        cases[n++] = BAD(frame(5, 7, d), TAU_CAN_REJ_RANGE, 1);
        d[0] = TAU_CAN_VERSION_PARTS; /* Version.Part beyond the last part */
        cases[n++] = BAD(frame(12, 1, d), TAU_CAN_REJ_RANGE, 1);
        sp = (struct tau_can_db_set_param_t){ TAU_CAN_DB_SET_PARAM_INDEX_PD_KP_CHOICE, 63, 1, 1 };
        tau_can_db_set_param_pack(d, &sp, 8);
        cases[n++] = BAD(frame(5, 7, d), TAU_CAN_REJ_RANGE, 2);
        sp = (struct tau_can_db_set_param_t){ TAU_CAN_DB_SET_PARAM_INDEX_PD_KP_CHOICE, 30, 1, 2 };
        tau_can_db_set_param_pack(d, &sp, 8);
        cases[n++] = BAD(frame(5, 7, d), TAU_CAN_REJ_RANGE, 4);
        /* values not representable in the parameter's type */
        sp = (struct tau_can_db_set_param_t){ TAU_CAN_DB_SET_PARAM_INDEX_U_MAX_CHOICE, 30, 1 << 30, 1 };
        tau_can_db_set_param_pack(d, &sp, 8); /* 1.0 is not a Q31 */
        cases[n++] = BAD(frame(5, 7, d), TAU_CAN_REJ_RANGE, 3);
        sp = (struct tau_can_db_set_param_t){ TAU_CAN_DB_SET_PARAM_INDEX_PD_DELAY_CHOICE, 1, 3, 1 };
        tau_can_db_set_param_pack(d, &sp, 8); /* 1.5 samples */
        cases[n++] = BAD(frame(5, 7, d), TAU_CAN_REJ_RANGE, 3);
        sp = (struct tau_can_db_set_param_t){ TAU_CAN_DB_SET_PARAM_INDEX_PD_DELAY_CHOICE, 0, -4, 1 };
        tau_can_db_set_param_pack(d, &sp, 8); /* negative delay */
        cases[n++] = BAD(frame(5, 7, d), TAU_CAN_REJ_RANGE, 3);
        sp = (struct tau_can_db_set_param_t){ TAU_CAN_DB_SET_PARAM_INDEX_CHANNEL_CHOICE, 0, 256, 1 };
        tau_can_db_set_param_pack(d, &sp, 8); /* u8 overflow */
        cases[n++] = BAD(frame(5, 7, d), TAU_CAN_REJ_RANGE, 3);
        sp = (struct tau_can_db_set_param_t){ TAU_CAN_DB_SET_PARAM_INDEX_PD_KP_CHOICE, 30, INT32_MIN, 1 };
        tau_can_db_set_param_pack(d, &sp, 8);
        cases[n++] = BAD(frame(5, 7, d), TAU_CAN_REJ_NAN, 3);
        struct tau_can_db_set_link_t sl = { 10, 0 };
        tau_can_db_set_link_pack(d, &sl, 8);
        cases[n++] = BAD(frame(6, 4, d), TAU_CAN_REJ_RANGE, 2);
        sl = (struct tau_can_db_set_link_t){ 10, 60001 };
        tau_can_db_set_link_pack(d, &sl, 8);
        cases[n++] = BAD(frame(6, 4, d), TAU_CAN_REJ_RANGE, 2);
        struct tau_can_db_setpoint_t spt = { INT32_MIN, 0 };
        tau_can_db_setpoint_pack(d, &spt, 8);
        cases[n++] = BAD(frame(7, 8, d), TAU_CAN_REJ_NAN, 1);
        spt = (struct tau_can_db_setpoint_t){ 0, INT32_MIN };
        tau_can_db_setpoint_pack(d, &spt, 8);
        cases[n++] = BAD(frame(7, 8, d), TAU_CAN_REJ_NAN, 2);
        spt = (struct tau_can_db_setpoint_t){ (1 << 30) + 1, 0 }; /* beyond ref_limit0 = 0.5 */
        tau_can_db_setpoint_pack(d, &spt, 8);
        cases[n++] = BAD(frame(7, 8, d), TAU_CAN_REJ_RANGE, 1);
        spt = (struct tau_can_db_setpoint_t){ 0, -(1 << 30) - 1 };
        tau_can_db_setpoint_pack(d, &spt, 8);
        cases[n++] = BAD(frame(7, 8, d), TAU_CAN_REJ_RANGE, 2);
        struct tau_can_db_feed_forward_t ff = { INT32_MIN };
        tau_can_db_feed_forward_pack(d, &ff, 8);
        cases[n++] = BAD(frame(8, 4, d), TAU_CAN_REJ_NAN, 1);
        ff = (struct tau_can_db_feed_forward_t){ -(1 << 30) - 1 };
        tau_can_db_feed_forward_pack(d, &ff, 8);
        cases[n++] = BAD(frame(8, 4, d), TAU_CAN_REJ_RANGE, 1);
        /* The loop refuses a committed set: u_min > u_max (RANGE, detail 0), and a PD set with an
         * unknown saturation mode selected by SetController (CONFIG, detail -TAU_ERR_CONFIG). */
        sp = (struct tau_can_db_set_param_t){ TAU_CAN_DB_SET_PARAM_INDEX_U_MIN_CHOICE, 31, 1 << 30, 1 };
        tau_can_db_set_param_pack(d, &sp, 8);
        cases[n++] = (bad_t){ frame(5, 7, d), TAU_CAN_REJ_RANGE, 0, prep_u_max };
        sc = (struct tau_can_db_set_controller_t){ TAU_LOOP_CTRL_PD, 0 };
        tau_can_db_set_controller_pack(d, &sc, 8);
        cases[n++] = (bad_t){ frame(4, 2, d), TAU_CAN_REJ_CONFIG, (uint8_t)-TAU_ERR_CONFIG,
                              prep_pd_bad_sat };
    }
    assert_true(n <= sizeof cases / sizeof cases[0]);

    uint32_t per_class[TAU_CAN_N_CLASSES] = { 0 };
    for (unsigned i = 0; i < n; i++) {
        if (cases[i].prep != NULL) {
            unsigned acc0 = can.n.accepted;
            cases[i].prep();
            accepted += can.n.accepted - acc0;
        }
        unsigned tx_before = tau_hal_fake.n_tx;
        uint8_t r = tau_can_handle(&can, &cases[i].f);
        if (r != cases[i].cls) {
            print_error("case %u: id 0x%03x dlc %u: got class %u, expected %u\n", i,
                        (unsigned)cases[i].f.id, cases[i].f.dlc, r, cases[i].cls);
        }
        assert_int_equal(r, cases[i].cls);
        per_class[r]++;
        assert_int_equal(tau_hal_fake.n_tx, tx_before + 1); /* exactly one answer */
        struct tau_can_db_error_t e = last_error();
        assert_int_equal(e.rejected_id, cases[i].f.id);
        assert_int_equal(e.class, cases[i].cls);
        assert_int_equal(e.detail, cases[i].detail);
        assert_int_equal(e.class_count, per_class[r]);
        assert_int_equal(e.total, i + 1);
    }
    for (unsigned k = 1; k < TAU_CAN_N_CLASSES; k++) {
        assert_int_equal(can.n.rejected[k], per_class[k]);
        /* every class was exercised (STATE needs a running or faulted loop: test_state_rejections) */
        assert_true(per_class[k] > 0 || k == TAU_CAN_REJ_STATE);
    }
    assert_int_equal(can.n.rejected_total, n);
    assert_int_equal(can.n.accepted, accepted);

    /* Nothing reached the loop: same config, setpoint still held, no fault, not enabled. */
    tick();
    tick();
    const tau_loop_cfg_t *after = tau_loop_cfg_active(&loop);
    assert_int_equal(after->u_min, before.u_min);
    assert_int_equal(after->u_max, before.u_max);
    assert_int_equal(after->ctrl.pd.kp.m, before.ctrl.pd.kp.m);
    assert_int_equal(after->ctrl.pd.delay, before.ctrl.pd.delay);
    assert_int_equal(after->watchdog_ticks, before.watchdog_ticks);
    assert_int_equal(tau_loop_faults(&loop), 0);
    assert_false(tau_loop_enabled(&loop));
    tau_loop_telemetry_t t;
    assert_int_equal(tau_loop_telemetry_read(&loop, &t), TAU_OK);
    assert_true((t.status & TAU_LOOP_STATUS_SP_HELD) != 0u);
}

static void test_state_rejections(void **state)
{
    (void)state;
    assert_int_equal(send_ctrl(TAU_LOOP_CTRL_NONE, 1), TAU_CAN_OK);
    tick();
    assert_true(tau_loop_enabled(&loop));
    /* changing the controller while enabled */
    assert_int_equal(send_ctrl(TAU_LOOP_CTRL_PD, 1), TAU_CAN_REJ_STATE);
    assert_int_equal(last_error().detail, TAU_CAN_STATE_RUNNING);
    /* the same controller again is a no-op that keeps running */
    assert_int_equal(send_ctrl(TAU_LOOP_CTRL_NONE, 1), TAU_CAN_OK);
    tick();
    assert_true(tau_loop_enabled(&loop));
    /* enable while a fault is latched */
    handle(frame(TAU_CAN_DB_ESTOP_FRAME_ID, 0, NULL));
    tick();
    assert_int_equal(send_ctrl(TAU_LOOP_CTRL_NONE, 1), TAU_CAN_REJ_STATE);
    assert_int_equal(last_error().detail, TAU_CAN_STATE_FAULT);
    assert_int_equal(can.n.rejected[TAU_CAN_REJ_STATE], 2);
}

static void test_frames_for_others_are_ignored_silently(void **state)
{
    (void)state;
    tau_hal_can_frame_t f = frame(TAU_CAN_DB_ESTOP_FRAME_ID, 0, NULL);
    f.id = TAU_CAN_ID(NODE + 1, TAU_CAN_DB_ESTOP_FRAME_ID); /* another node's estop */
    assert_int_equal(tau_can_handle(&can, &f), TAU_CAN_IGNORED);
    f = frame(TAU_CAN_DB_ESTOP_FRAME_ID, 0, NULL);
    f.flags = TAU_HAL_CAN_FLAG_EXT; /* 29-bit frame with our bits */
    assert_int_equal(tau_can_handle(&can, &f), TAU_CAN_IGNORED);
    f.flags = TAU_HAL_CAN_FLAG_ERR;
    assert_int_equal(tau_can_handle(&can, &f), TAU_CAN_IGNORED);
    f.flags = 0;
    f.id = 0x800u | TAU_CAN_ID(NODE, 0); /* wider than 11 bits without EXT */
    assert_int_equal(tau_can_handle(&can, &f), TAU_CAN_IGNORED);
    tick();
    assert_int_equal(tau_loop_faults(&loop), 0);
    assert_int_equal(tau_hal_fake.n_tx, 0);
    assert_int_equal(can.n.ignored, 4);
    assert_int_equal(can.n.rx, 0);
}

/* ------------------------------------------------------------------ estop */

static void test_estop_zeroes_output_latches_and_needs_clear(void **state)
{
    (void)state;
    assert_int_equal(send_ctrl(TAU_LOOP_CTRL_NONE, 1), TAU_CAN_OK);
    assert_int_equal(send_ff(TAU_Q31_ONE_HALF), TAU_CAN_OK);
    tick();
    assert_int_equal(tau_hal_fake.cmd, TAU_Q31_ONE_HALF);
    assert_int_equal(handle(frame(TAU_CAN_DB_ESTOP_FRAME_ID, 0, NULL)), TAU_CAN_OK);
    tick();
    assert_int_equal(tau_hal_fake.cmd, 0);
    assert_false(tau_hal_fake.act_on);
    assert_true(tau_hal_fake.fault);
    assert_true((tau_loop_faults(&loop) & TAU_LOOP_FAULT_ESTOP) != 0u);
    assert_int_equal(tau_can_state(&can), TAU_CAN_STATE_FAULT);
    /* valid commands do not release it */
    for (int i = 0; i < 50; i++) {
        assert_int_equal(send_ff(TAU_Q31_ONE_HALF), TAU_CAN_OK);
        tick();
        assert_int_equal(tau_hal_fake.cmd, 0);
    }
    assert_int_equal(send_clear(), TAU_CAN_OK);
    tick();
    assert_int_equal(tau_loop_faults(&loop), 0);
    assert_int_equal(tau_can_state(&can), TAU_CAN_STATE_IDLE); /* cleared, not re-enabled */
    assert_int_equal(tau_hal_fake.cmd, 0);
    assert_int_equal(send_ctrl(TAU_LOOP_CTRL_NONE, 1), TAU_CAN_OK);
    tick();
    assert_int_equal(tau_hal_fake.cmd, TAU_Q31_ONE_HALF);
}

static void test_malformed_estop_is_obeyed_and_reported(void **state)
{
    (void)state;
    assert_int_equal(send_ctrl(TAU_LOOP_CTRL_NONE, 1), TAU_CAN_OK);
    assert_int_equal(send_ff(1000), TAU_CAN_OK);
    tick();
    uint8_t junk[8] = { 1, 2, 3 };
    assert_int_equal(handle(frame(TAU_CAN_DB_ESTOP_FRAME_ID, 3, junk)), TAU_CAN_REJ_DLC);
    assert_int_equal(last_error().detail, 3);
    tick();
    assert_true((tau_loop_faults(&loop) & TAU_LOOP_FAULT_ESTOP) != 0u);
    assert_int_equal(tau_hal_fake.cmd, 0);
    assert_int_equal(send_clear(), TAU_CAN_OK);
    tick();
    tau_hal_can_frame_t r = frame(TAU_CAN_DB_ESTOP_FRAME_ID, 0, NULL);
    r.flags = TAU_HAL_CAN_FLAG_RTR;
    assert_int_equal(handle(r), TAU_CAN_REJ_FRAME);
    tick();
    assert_true((tau_loop_faults(&loop) & TAU_LOOP_FAULT_ESTOP) != 0u);
}

/* ------------------------------------------------------------------ watchdog */

/* Enable, feed with valid commands for a while, then send only `noise` (rejected frames or
 * nothing); return the number of periods from the last valid command to the first faulted tick.
 * The last command arrives after tick k0 (time t_k0 + a fraction of T); the fault is seen at the
 * end of tick k. The firmware's timing contract: timeout <= (k - k0) * T <= timeout + T. */
static unsigned periods_to_watchdog(bool noise)
{
    assert_int_equal(send_ctrl(TAU_LOOP_CTRL_NONE, 1), TAU_CAN_OK);
    for (int i = 0; i < 30; i++) {
        assert_int_equal(send_setpoint(0, 0), TAU_CAN_OK);
        tick();
        assert_int_equal(tau_loop_faults(&loop), 0);
    }
    assert_int_equal(send_setpoint(0, 0), TAU_CAN_OK); /* the last valid command */
    for (unsigned k = 1; k < 100000; k++) {
        if (noise) {
            assert_int_equal(send_setpoint(INT32_MIN, 0), TAU_CAN_REJ_NAN);
            assert_int_equal(handle(frame(31, 0, NULL)), TAU_CAN_REJ_ID);
        }
        tick();
        if ((tau_loop_faults(&loop) & TAU_LOOP_FAULT_WATCHDOG) != 0u) {
            return k;
        }
    }
    fail_msg("watchdog never fired");
    return 0;
}

static void test_watchdog_default_100ms_fires_within_one_period(void **state)
{
    (void)state;
    unsigned k = periods_to_watchdog(false);
    /* 100 ms at 1 ms periods: 100 <= k * 1 ms <= 101 */
    assert_in_range(k * PERIOD_US, 100000u, 100000u + PERIOD_US);
    assert_int_equal(tau_hal_fake.cmd, 0);
    assert_false(tau_hal_fake.act_on);
}

static void test_rejected_frames_do_not_feed_the_watchdog(void **state)
{
    (void)state;
    unsigned k = periods_to_watchdog(true);
    assert_in_range(k * PERIOD_US, 100000u, 100000u + PERIOD_US);
    assert_true(can.n.rejected_total >= 2u * (k - 1u));
}

static void test_watchdog_timeout_set_over_can(void **state)
{
    (void)state;
    static const uint16_t ms[] = { 1, 7, 37, 250 };
    for (unsigned i = 0; i < sizeof ms / sizeof ms[0]; i++) {
        assert_int_equal(send_clear(), TAU_CAN_OK);
        assert_int_equal(send_link(0, ms[i]), TAU_CAN_OK);
        tick();
        unsigned k = periods_to_watchdog(false);
        assert_in_range(k * PERIOD_US, ms[i] * 1000u, ms[i] * 1000u + PERIOD_US);
    }
}

static void test_watchdog_stays_latched_until_clear(void **state)
{
    (void)state;
    (void)periods_to_watchdog(false);
    tau_can_poll(&can);
    for (int i = 0; i < 2000; i++) { /* valid commands and enables for 2 s */
        assert_int_equal(send_setpoint(0, 0), TAU_CAN_OK);
        if (i % 100 == 0) {
            assert_int_equal(send_ctrl(TAU_LOOP_CTRL_NONE, 1), TAU_CAN_REJ_STATE);
        }
        period();
        assert_true((tau_loop_faults(&loop) & TAU_LOOP_FAULT_WATCHDOG) != 0u);
        assert_int_equal(tau_hal_fake.cmd, 0);
        assert_false(tau_hal_fake.act_on);
    }
    assert_int_equal(send_clear(), TAU_CAN_OK);
    tick();
    assert_int_equal(tau_loop_faults(&loop), 0);
    assert_false(tau_loop_enabled(&loop)); /* the watchdog is disarmed while disabled */
    for (int i = 0; i < 500; i++) {
        tick();
    }
    assert_int_equal(tau_loop_faults(&loop), 0);
}

/* ------------------------------------------------------------------ parameters */

static void test_staged_parameters_take_effect_at_one_boundary(void **state)
{
    (void)state;
    /* 1.25 is not a Q31; 0.75 as m = 3, s = 2 is, exactly; -0.25 as m = -1, s = 2 */
    assert_int_equal(send_param(TAU_CAN_DB_SET_PARAM_INDEX_U_MAX_CHOICE, 5, 2, 0), TAU_CAN_REJ_RANGE);
    assert_int_equal(send_param(TAU_CAN_DB_SET_PARAM_INDEX_U_MAX_CHOICE, 3, 2, 0), TAU_CAN_OK);
    assert_int_equal(send_param(TAU_CAN_DB_SET_PARAM_INDEX_U_MIN_CHOICE, -1, 2, 0), TAU_CAN_OK);
    tick();
    tick();
    assert_int_equal(tau_loop_cfg_active(&loop)->u_max, TAU_Q31_MAX); /* staged only */
    assert_int_equal(send_param(TAU_CAN_DB_SET_PARAM_INDEX_PD_DELAY_CHOICE, 40, 3, 1), TAU_CAN_OK);
    assert_int_equal(tau_loop_cfg_active(&loop)->u_max, TAU_Q31_MAX); /* not before the tick */
    tick();
    const tau_loop_cfg_t *a = tau_loop_cfg_active(&loop);
    assert_int_equal(a->u_max, 3 << 29);
    assert_int_equal(a->u_min, -(1 << 29));
    assert_int_equal(a->ctrl.pd.delay, 5); /* 40 * 2^-3 */
}

static void test_parameter_value_conversions(void **state)
{
    (void)state;
    /* Q31 rounding for shifts above 31: 3 * 2^-33 = 0.75 LSB -> 1 LSB (half up); 2^-33 -> 0 */
    assert_int_equal(send_param(TAU_CAN_DB_SET_PARAM_INDEX_VEL_ALPHA_CHOICE, 3, 33, 1), TAU_CAN_OK);
    tick();
    assert_int_equal(tau_loop_cfg_active(&loop)->vel_alpha, 1);
    /* -2^30 at shift 31 = -0.5 exactly */
    assert_int_equal(send_param(TAU_CAN_DB_SET_PARAM_INDEX_U_MIN_CHOICE, -(1 << 30), 31, 1), TAU_CAN_OK);
    tick();
    assert_int_equal(tau_loop_cfg_active(&loop)->u_min, -(1 << 30));
    /* gains are stored as sent */
    assert_int_equal(send_param(TAU_CAN_DB_SET_PARAM_INDEX_ENC_SCALE0_CHOICE, 123456789, 40, 1),
                     TAU_CAN_OK);
    tick();
    assert_int_equal(tau_loop_cfg_active(&loop)->enc_scale[0].m, 123456789);
    assert_int_equal(tau_loop_cfg_active(&loop)->enc_scale[0].s, 40);
    /* integers: -7 as (-7 << 20) * 2^-20 */
    assert_int_equal(send_param(TAU_CAN_DB_SET_PARAM_INDEX_ENC_OFFSET1_CHOICE, -(7 << 20), 20, 1),
                     TAU_CAN_OK);
    tick();
    assert_int_equal(tau_loop_cfg_active(&loop)->enc_offset[1], -7);
    /* a rejected value leaves the staged set as it was */
    assert_int_equal(send_param(TAU_CAN_DB_SET_PARAM_INDEX_ENC_OFFSET0_CHOICE, 9, 0, 0), TAU_CAN_OK);
    assert_int_equal(send_param(TAU_CAN_DB_SET_PARAM_INDEX_CHANNEL_CHOICE, 3, 1, 0), TAU_CAN_REJ_RANGE);
    assert_int_equal(send_param(TAU_CAN_DB_SET_PARAM_INDEX_CHANNEL_CHOICE, 1, 0, 1), TAU_CAN_OK);
    tick();
    assert_int_equal(tau_loop_cfg_active(&loop)->enc_offset[0], 9);
    assert_int_equal(tau_loop_cfg_active(&loop)->channel, 1);
}

static void test_pd_runs_after_gains_over_can(void **state)
{
    (void)state;
    /* PD with kp = kd = 2^-1 (mantissa 2^30, shift 31), clamp at Q = 0.5, delay 3 samples */
    assert_int_equal(send_param(TAU_CAN_DB_SET_PARAM_INDEX_PD_KP_CHOICE, 1 << 30, 31, 0), TAU_CAN_OK);
    assert_int_equal(send_param(TAU_CAN_DB_SET_PARAM_INDEX_PD_KD_CHOICE, 1 << 30, 31, 0), TAU_CAN_OK);
    assert_int_equal(send_param(TAU_CAN_DB_SET_PARAM_INDEX_PD_Q_CHOICE, 1 << 30, 31, 0), TAU_CAN_OK);
    assert_int_equal(send_param(TAU_CAN_DB_SET_PARAM_INDEX_PD_DELAY_CHOICE, 3, 0, 0), TAU_CAN_OK);
    assert_int_equal(send_ctrl(TAU_LOOP_CTRL_PD, 1), TAU_CAN_OK);
    tick();
    assert_true(tau_loop_enabled(&loop));
    assert_int_equal(tau_loop_cfg_active(&loop)->kind, TAU_LOOP_CTRL_PD);
    /* a position error (count = 1000 LSB) produces a negative force after the 3-sample delay */
    tau_hal_fake.count[0] = 1000;
    assert_int_equal(send_setpoint(0, 0), TAU_CAN_OK);
    tau_q31_t u = 0;
    for (int i = 0; i < 8; i++) {
        assert_int_equal(send_setpoint(0, 0), TAU_CAN_OK);
        tick();
        u = tau_hal_fake.cmd;
    }
    assert_true(u < 0);
    assert_int_equal(tau_loop_faults(&loop), 0);
}

/* ------------------------------------------------------------------ periodic frames */

static void test_heartbeat_and_telemetry_schedule(void **state)
{
    (void)state;
    tau_hal_fake.count[0] = 111;
    tau_hal_fake.count[1] = -222;
    tick(); /* the snapshot the first burst reports already has the counts */
    assert_int_equal(send_link(10, 100), TAU_CAN_OK);
    unsigned start = tau_hal_fake.n_tx;
    for (int i = 0; i < 1000; i++) {
        period();
    }
    tau_can_poll(&can);
    /* 1000 periods at 1 ms: heartbeat every 100 ms (+1 at the first poll), telemetry every 10 */
    unsigned hb = count_tx(TAU_CAN_DB_HEARTBEAT_FRAME_ID, start);
    assert_in_range(hb, 10, 11);
    assert_in_range(count_tx(TAU_CAN_DB_TELEMETRY_OUTPUT_FRAME_ID, start), 100, 101);
    assert_int_equal(count_tx(TAU_CAN_DB_TELEMETRY_AXIS0_FRAME_ID, start),
                     count_tx(TAU_CAN_DB_TELEMETRY_OUTPUT_FRAME_ID, start));
    assert_int_equal(count_tx(TAU_CAN_DB_TELEMETRY_AXIS1_FRAME_ID, start),
                     count_tx(TAU_CAN_DB_TELEMETRY_OUTPUT_FRAME_ID, start));
    /* order and content of one burst: Axis0, Axis1, Output (tick step 10) */
    int last_tick = -1;
    for (unsigned i = start; i + 2 < tau_hal_fake.n_tx; i++) {
        if (tau_hal_fake.tx[i].id != TAU_CAN_ID(NODE, TAU_CAN_DB_TELEMETRY_AXIS0_FRAME_ID)) {
            continue;
        }
        struct tau_can_db_telemetry_axis0_t a0;
        struct tau_can_db_telemetry_axis1_t a1;
        struct tau_can_db_telemetry_output_t o;
        assert_int_equal(tau_hal_fake.tx[i + 1].id, TAU_CAN_ID(NODE, TAU_CAN_DB_TELEMETRY_AXIS1_FRAME_ID));
        assert_int_equal(tau_hal_fake.tx[i + 2].id, TAU_CAN_ID(NODE, TAU_CAN_DB_TELEMETRY_OUTPUT_FRAME_ID));
        tau_can_db_telemetry_axis0_unpack(&a0, tau_hal_fake.tx[i].data, tau_hal_fake.tx[i].dlc);
        tau_can_db_telemetry_axis1_unpack(&a1, tau_hal_fake.tx[i + 1].data, tau_hal_fake.tx[i + 1].dlc);
        tau_can_db_telemetry_output_unpack(&o, tau_hal_fake.tx[i + 2].data, tau_hal_fake.tx[i + 2].dlc);
        assert_int_equal(a0.position, 111 << 0); /* unit scale: 1 count = 1 LSB */
        assert_int_equal(a1.position, -222);
        assert_int_equal(o.output, 0);
        if (last_tick >= 0) {
            assert_int_equal((uint16_t)(o.tick - last_tick), 10);
        }
        last_tick = o.tick;
    }
    assert_true(last_tick >= 0);
    /* a state change sends a heartbeat at once */
    unsigned before = tau_hal_fake.n_tx;
    handle(frame(TAU_CAN_DB_ESTOP_FRAME_ID, 0, NULL));
    tick();
    tau_can_periodic(&can);
    assert_int_equal(count_tx(TAU_CAN_DB_HEARTBEAT_FRAME_ID, before), 1);
    struct tau_can_db_heartbeat_t h;
    for (unsigned i = before; i < tau_hal_fake.n_tx; i++) {
        if (tau_hal_fake.tx[i].id == TAU_CAN_ID(NODE, TAU_CAN_DB_HEARTBEAT_FRAME_ID)) {
            tau_can_db_heartbeat_unpack(&h, tau_hal_fake.tx[i].data, tau_hal_fake.tx[i].dlc);
            assert_int_equal(h.state, TAU_CAN_STATE_FAULT);
            assert_int_equal(h.faults, TAU_LOOP_FAULT_ESTOP);
        }
    }
    /* telemetry off */
    assert_int_equal(send_clear(), TAU_CAN_OK);
    assert_int_equal(send_link(0, 100), TAU_CAN_OK);
    before = tau_hal_fake.n_tx;
    for (int i = 0; i < 100; i++) {
        period();
    }
    assert_int_equal(count_tx(TAU_CAN_DB_TELEMETRY_OUTPUT_FRAME_ID, before), 0);
}

static void test_tx_queue_full_is_counted(void **state)
{
    (void)state;
    tau_hal_fake.tx_full = true;
    assert_int_equal(handle(frame(31, 0, NULL)), TAU_CAN_REJ_ID);
    assert_int_equal(can.n.tx_dropped, 1);
    assert_int_equal(can.n.tx, 0);
    tau_hal_fake.tx_full = false;
}

static void test_poll_takes_at_most_a_batch_of_frames_from_the_hal(void **state)
{
    (void)state;
    for (unsigned i = 0; i < 40; i++) {
        const tau_hal_can_frame_t f = frame(31, 0, NULL); /* 40 undefined commands */
        assert_int_equal(tau_hal_fake_inject(&f), TAU_OK);
    }
    tau_can_poll(&can);
    assert_int_equal(can.n.rejected[TAU_CAN_REJ_ID], TAU_CAN_RX_PER_POLL);
    tau_can_poll(&can);
    assert_int_equal(can.n.rejected[TAU_CAN_REJ_ID], 40);
    const tau_hal_can_frame_t estop = frame(TAU_CAN_DB_ESTOP_FRAME_ID, 0, NULL);
    assert_int_equal(tau_hal_fake_inject(&estop), TAU_OK);
    period();
    assert_true((tau_loop_faults(&loop) & TAU_LOOP_FAULT_ESTOP) != 0u);
}

static void test_commands_needing_the_config_wait_for_another_editor(void **state)
{
    (void)state;
    /* another thread-side user (e.g. a live-tuning link) holds the loop's edit slot */
    tau_loop_cfg_t *other = tau_loop_cfg_begin(&loop);
    assert_non_null(other);
    assert_int_equal(send_param(TAU_CAN_DB_SET_PARAM_INDEX_U_MAX_CHOICE, 1 << 30, 31, 1),
                     TAU_CAN_REJ_STATE);
    assert_int_equal(send_link(0, 50), TAU_CAN_REJ_STATE);
    assert_int_equal(send_ctrl(TAU_LOOP_CTRL_PD, 0), TAU_CAN_REJ_STATE);
    assert_int_equal(last_error().detail, TAU_CAN_STATE_IDLE);
    /* commands that do not touch the config still work */
    assert_int_equal(send_setpoint(5, 6), TAU_CAN_OK);
    tau_loop_cfg_abort(&loop);
    assert_int_equal(send_param(TAU_CAN_DB_SET_PARAM_INDEX_U_MAX_CHOICE, 1 << 30, 31, 1),
                     TAU_CAN_OK);
}

static void test_integer_parameters_at_large_shifts(void **state)
{
    (void)state;
    assert_int_equal(send_param(TAU_CAN_DB_SET_PARAM_INDEX_ENC_OFFSET0_CHOICE, 5, 40, 0),
                     TAU_CAN_REJ_RANGE); /* 5 * 2^-40 is not an integer */
    assert_int_equal(send_param(TAU_CAN_DB_SET_PARAM_INDEX_ENC_OFFSET0_CHOICE, 0, 40, 1),
                     TAU_CAN_OK);
    assert_int_equal(send_param(TAU_CAN_DB_SET_PARAM_INDEX_PD_DELAY_CHOICE, 12 << 20, 20, 1),
                     TAU_CAN_OK);
    tick();
    assert_int_equal(tau_loop_cfg_active(&loop)->enc_offset[0], 0);
    assert_int_equal(tau_loop_cfg_active(&loop)->ctrl.pd.delay, 12);
}

static void test_nothing_periodic_before_the_first_tick(void **state)
{
    (void)state;
    tau_loop_t fresh;
    tau_loop_storage_t st;
    for (unsigned i = 0; i < 4; i++) {
        st.buf[i] = dbuf[i];
        st.capacity[i] = 64;
    }
    assert_int_equal(tau_loop_init(&fresh, &lcfg, &st), TAU_OK);
    tau_can_t c;
    assert_int_equal(tau_can_init(&c, &ccfg, &fresh), TAU_OK);
    assert_int_equal(tau_can_state(&c), TAU_CAN_STATE_IDLE);
    unsigned before = tau_hal_fake.n_tx;
    tau_can_periodic(&c);
    assert_int_equal(tau_hal_fake.n_tx, before);
}

static void test_init_checks_arguments(void **state)
{
    (void)state;
    tau_can_t c;
    tau_can_cfg_t cfg;
    tau_can_cfg_default(&cfg, 63, 1000);
    assert_int_equal(tau_can_init(NULL, &cfg, &loop), TAU_ERR_NULL);
    assert_int_equal(tau_can_init(&c, NULL, &loop), TAU_ERR_NULL);
    assert_int_equal(tau_can_init(&c, &cfg, NULL), TAU_ERR_NULL);
    assert_int_equal(tau_can_init(&c, &cfg, &loop), TAU_OK);
    cfg.node = 64;
    assert_int_equal(tau_can_init(&c, &cfg, &loop), TAU_ERR_RANGE);
    cfg.node = 1;
    cfg.period_us = 0;
    assert_int_equal(tau_can_init(&c, &cfg, &loop), TAU_ERR_RANGE);
}

/* ------------------------------------------------------------------ version */

/* The record is build id then code SHA-256, 6 bytes a part, zero-padded past byte 51; each
 * request gets exactly one VersionInfo answer with the same part (the board's TX FIFO holds 3). */
static void test_version_answers_each_part_of_build_id_and_code_hash(void **state)
{
    (void)state;
    static uint8_t bid[TAU_CAN_BUILD_ID_LEN], sha[TAU_CAN_CODE_SHA256_LEN];
    for (unsigned i = 0; i < sizeof bid; i++) {
        bid[i] = (uint8_t)(0xa0u + i);
    }
    for (unsigned i = 0; i < sizeof sha; i++) {
        sha[i] = (uint8_t)(0x10u + 3u * i);
    }
    static const tau_can_version_t ver = { bid, sha };
    uint8_t record[TAU_CAN_VERSION_PARTS * TAU_CAN_VERSION_PART_BYTES];
    memset(record, 0, sizeof record);
    memcpy(record, bid, sizeof bid);
    memcpy(record + sizeof bid, sha, sizeof sha);
    for (int with = 0; with < 2; with++) {
        ccfg.version = with ? &ver : NULL;
        for (uint8_t part = 0; part < TAU_CAN_VERSION_PARTS; part++) {
            tau_hal_fake.n_tx = 0;
            uint8_t d[1] = { part };
            assert_int_equal(handle(frame(TAU_CAN_DB_VERSION_FRAME_ID, 1, d)), TAU_CAN_OK);
            assert_int_equal(tau_hal_fake.n_tx, 1);
            assert_int_equal(tau_hal_fake.tx[0].id, TAU_CAN_ID(NODE, TAU_CAN_DB_VERSION_INFO_FRAME_ID));
            assert_int_equal(tau_hal_fake.tx[0].dlc, TAU_CAN_DB_VERSION_INFO_LENGTH);
            assert_int_equal(tau_hal_fake.tx[0].data[0], part);
            for (unsigned k = 0; k < TAU_CAN_VERSION_PART_BYTES; k++) {
                uint8_t want = with ? record[part * TAU_CAN_VERSION_PART_BYTES + k] : 0u;
                assert_int_equal(tau_hal_fake.tx[0].data[1 + k], want);
            }
        }
    }
    ccfg.version = NULL;
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_codec_matches_cantools_bytes_and_values_for_every_message),
        cmocka_unit_test_setup(test_handler_knows_exactly_the_dbc_parameters, setup),
        cmocka_unit_test_setup(test_valid_commands_are_applied_and_counted, setup),
        cmocka_unit_test_setup(test_setpoint_keeps_feed_forward_and_vice_versa, setup),
        cmocka_unit_test_setup(test_every_malformed_class_is_rejected_counted_and_answered, setup),
        cmocka_unit_test_setup(test_state_rejections, setup),
        cmocka_unit_test_setup(test_frames_for_others_are_ignored_silently, setup),
        cmocka_unit_test_setup(test_estop_zeroes_output_latches_and_needs_clear, setup),
        cmocka_unit_test_setup(test_malformed_estop_is_obeyed_and_reported, setup),
        cmocka_unit_test_setup(test_watchdog_default_100ms_fires_within_one_period, setup),
        cmocka_unit_test_setup(test_rejected_frames_do_not_feed_the_watchdog, setup),
        cmocka_unit_test_setup(test_watchdog_timeout_set_over_can, setup),
        cmocka_unit_test_setup(test_watchdog_stays_latched_until_clear, setup),
        cmocka_unit_test_setup(test_staged_parameters_take_effect_at_one_boundary, setup),
        cmocka_unit_test_setup(test_parameter_value_conversions, setup),
        cmocka_unit_test_setup(test_pd_runs_after_gains_over_can, setup),
        cmocka_unit_test_setup(test_heartbeat_and_telemetry_schedule, setup),
        cmocka_unit_test_setup(test_tx_queue_full_is_counted, setup),
        cmocka_unit_test_setup(test_poll_takes_at_most_a_batch_of_frames_from_the_hal, setup),
        cmocka_unit_test_setup(test_commands_needing_the_config_wait_for_another_editor, setup),
        cmocka_unit_test_setup(test_integer_parameters_at_large_shifts, setup),
        cmocka_unit_test_setup(test_nothing_periodic_before_the_first_tick, setup),
        cmocka_unit_test_setup(test_init_checks_arguments, setup),
        cmocka_unit_test_setup(test_version_answers_each_part_of_build_id_and_code_hash, setup),
    };
    return cmocka_run_group_tests(tests, NULL, NULL);
}
