/* fuzz_tau_can.c — libFuzzer target: arbitrary frame sequences into tau_can on the real tau_loop.
 *
 * Input: a sequence of records, each starting with an opcode byte (op % 4):
 *   0  frame: id (2 bytes, little end; bit 11 -> EXT, bit 12 -> RTR, bit 13 -> ERR, the rest
 *      masked to 11 bits; bit 14 -> address node 0 instead of NODE), dlc (1 byte, 0..15 kept
 *      as is so lengths above 8 are tried), then up to 8 data bytes;
 *   1  run 1 + (next byte % 64) control periods (tau_can_poll + tau_loop_tick), at most
 *      MAX_PERIODS per input in all;
 *   2  set encoder 0/1 counts (4 + 4 bytes);
 *   3  tau_can_periodic only.
 * After every step the harness checks invariants and aborts (a crash for libFuzzer) if one
 * fails: a result is OK, IGNORED or a class 1..7; a rejection is answered by exactly one Error
 * frame naming the class and the frame; per-class counts sum to the total; while a fault is
 * latched the actuator command is 0 and the power stage off; an estop addressed to the node
 * (whatever its length or RTR bit) latches ESTOP at the next tick; every transmitted frame has
 * our node's id and its DBC length. ASan and UBSan (no recovery) catch the rest.
 *
 * Each input starts from a copy of the state that tau_loop_init + tau_can_init left once (a
 * reset, not an init per input), and the HAL is the tests' fake (tests/fake/tau_hal_fake.h).
 */
#include <stddef.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

#include "tau/tau_can.h"
#include "tau/tau_hal.h"
#include "tau/tau_loop.h"
#include "tau_can_db.h"
#include "tau_hal_fake.h"

#define NODE 9u
#define PERIOD_US 1000u
/* Control periods one input may run (then opcode 1 does nothing): more than one heartbeat at the
 * default 100 ms, any watchdog up to 128 ms. An input costs its periods; without a budget the
 * corpus drifts to inputs of thousands of idle periods, which reach nothing new. */
#define MAX_PERIODS 128u

#define CHECK(c)          \
    do {                  \
        if (!(c)) {       \
            abort();      \
        }                 \
    } while (0)

/* ------------------------------------------------------------------ HAL: the tests' fake */

static tau_hal_can_frame_t last_tx;
static uint32_t n_tx; /* frames the driver sent, all checked */

static uint8_t db_len(uint32_t cmd)
{
    switch (cmd) {
    case TAU_CAN_DB_HEARTBEAT_FRAME_ID: return TAU_CAN_DB_HEARTBEAT_LENGTH;
    case TAU_CAN_DB_ERROR_FRAME_ID: return TAU_CAN_DB_ERROR_LENGTH;
    case TAU_CAN_DB_TELEMETRY_AXIS0_FRAME_ID: return TAU_CAN_DB_TELEMETRY_AXIS0_LENGTH;
    case TAU_CAN_DB_TELEMETRY_AXIS1_FRAME_ID: return TAU_CAN_DB_TELEMETRY_AXIS1_LENGTH;
    case TAU_CAN_DB_TELEMETRY_OUTPUT_FRAME_ID: return TAU_CAN_DB_TELEMETRY_OUTPUT_LENGTH;
    case TAU_CAN_DB_VERSION_INFO_FRAME_ID: return TAU_CAN_DB_VERSION_INFO_LENGTH;
    default: return 0xff; /* the driver sends nothing else */
    }
}

/* Check every frame sent since the last call (our node's id, no flags, its DBC length) and
 * consume them, so the fake's store never fills. */
static void take_tx(void)
{
    tau_hal_fake_t *h = &tau_hal_fake;
    for (uint32_t i = 0; i < h->n_tx; i++) {
        const tau_hal_can_frame_t *f = &h->tx[i];
        CHECK((f->id >> TAU_CAN_CMD_BITS) == NODE && f->flags == 0);
        CHECK(f->dlc == db_len(f->id & TAU_CAN_CMD_MASK));
        last_tx = *f;
    }
    n_tx += h->n_tx;
    h->n_tx = 0;
    CHECK(h->tx_total == n_tx);
}

/* ------------------------------------------------------------------ harness */

#define DELAY_CAP 256u

static tau_loop_t loop;
static tau_loop_cfg_t lcfg;
static int32_t dbuf[TAU_LOOP_N_DELAY][DELAY_CAP];
static tau_can_t can;
static tau_can_cfg_t ccfg;
static bool estop_pending;
static unsigned periods_left; /* of MAX_PERIODS for this input */

/* The state right after tau_loop_init + tau_can_init, taken once: each input starts from a copy
 * of it (the objects stay at the same addresses, so their internal pointers hold), which is
 * what a fresh init gives, at the cost of three memcpy instead of an init per input. */
static tau_loop_t loop0;
static tau_can_t can0;
static int32_t dbuf0[TAU_LOOP_N_DELAY][DELAY_CAP];

static void check_counts(void)
{
    take_tx();
    uint32_t sum = 0;
    for (unsigned k = 1; k < TAU_CAN_N_CLASSES; k++) {
        sum += can.n.rejected[k];
    }
    CHECK(can.n.rejected[0] == 0);
    CHECK(sum == can.n.rejected_total);
    CHECK(can.n.tx + can.n.tx_dropped == n_tx);
}

static void check_safe(void)
{
    uint32_t faults = tau_loop_faults(&loop);
    if (faults != 0u) {
        CHECK(tau_hal_fake.cmd == 0 && !tau_hal_fake.act_on);
        CHECK(tau_can_state(&can) == TAU_CAN_STATE_FAULT);
    }
    if (!tau_loop_enabled(&loop)) {
        CHECK(tau_hal_fake.cmd == 0);
    }
}

static void run_periods(unsigned k)
{
    for (unsigned i = 0; i < k; i++) {
        if (periods_left == 0u) {
            return;
        }
        periods_left--;
        tau_can_poll(&can);
        tau_loop_tick(&loop);
        tau_hal_fake.now_us += PERIOD_US;
        take_tx();
        if (estop_pending) {
            CHECK((tau_loop_faults(&loop) & TAU_LOOP_FAULT_ESTOP) != 0u);
            estop_pending = false;
        }
        check_safe();
    }
}

static void do_frame(const uint8_t *p, size_t n)
{
    tau_hal_can_frame_t f;
    memset(&f, 0, sizeof f);
    uint16_t raw = (uint16_t)(p[0] | (p[1] << 8));
    f.id = raw & 0x7ffu;
    if ((raw & 0x4000u) == 0u) {
        f.id = (f.id & TAU_CAN_CMD_MASK) | (NODE << TAU_CAN_CMD_BITS);
    }
    f.flags = (uint8_t)(((raw >> 11) & 1u) * TAU_HAL_CAN_FLAG_EXT |
                        ((raw >> 12) & 1u) * TAU_HAL_CAN_FLAG_RTR |
                        ((raw >> 13) & 1u) * TAU_HAL_CAN_FLAG_ERR);
    f.dlc = p[2] & 0x0fu;
    size_t nd = (n - 3 < 8) ? n - 3 : 8;
    memcpy(f.data, p + 3, nd);

    take_tx();
    unsigned tx0 = n_tx;
    uint32_t total0 = can.n.rejected_total;
    uint8_t r = tau_can_handle(&can, &f);
    take_tx();
    bool ours = (f.flags & (TAU_HAL_CAN_FLAG_EXT | TAU_HAL_CAN_FLAG_ERR)) == 0u &&
                (f.id >> TAU_CAN_CMD_BITS) == NODE;
    if (!ours) {
        CHECK(r == TAU_CAN_IGNORED && n_tx == tx0);
    } else if (r == TAU_CAN_OK) {
        /* an accepted command sends nothing, except Version: its one VersionInfo answer */
        bool ver = (f.id & TAU_CAN_CMD_MASK) == TAU_CAN_DB_VERSION_FRAME_ID;
        CHECK(n_tx == tx0 + (ver ? 1u : 0u) && can.n.rejected_total == total0);
        CHECK(!ver || (last_tx.id == TAU_CAN_ID(NODE, TAU_CAN_DB_VERSION_INFO_FRAME_ID) &&
                       last_tx.data[0] == f.data[0]));
    } else {
        CHECK(r >= 1u && r < TAU_CAN_N_CLASSES);
        CHECK(n_tx == tx0 + 1u && can.n.rejected_total == total0 + 1u);
        struct tau_can_db_error_t e;
        CHECK(last_tx.id == TAU_CAN_ID(NODE, TAU_CAN_DB_ERROR_FRAME_ID));
        CHECK(tau_can_db_error_unpack(&e, last_tx.data, last_tx.dlc) == 0);
        CHECK(e.class == r && e.rejected_id == f.id);
        CHECK(e.class_count == (can.n.rejected[r] > 0xffffu ? 0xffffu : can.n.rejected[r]));
    }
    if (ours && (f.id & TAU_CAN_CMD_MASK) == TAU_CAN_DB_ESTOP_FRAME_ID) {
        estop_pending = true;
    }
    check_counts();
}

static void init_once(void)
{
    tau_hal_fake_reset();
    tau_loop_cfg_default(&lcfg, PERIOD_US);
    tau_loop_storage_t st;
    for (unsigned i = 0; i < TAU_LOOP_N_DELAY; i++) {
        st.buf[i] = dbuf[i];
        st.capacity[i] = DELAY_CAP;
    }
    CHECK(tau_loop_init(&loop, &lcfg, &st) == TAU_OK);
    tau_can_cfg_default(&ccfg, NODE, PERIOD_US);
    ccfg.telemetry_div = 3;
    CHECK(tau_can_init(&can, &ccfg, &loop) == TAU_OK);
    CHECK(tau_hal_fake.tx_total == 0u);
    memcpy(&loop0, &loop, sizeof loop);
    memcpy(&can0, &can, sizeof can);
    memcpy(dbuf0, dbuf, sizeof dbuf);
}

static void setup(void)
{
    static bool ready;
    if (!ready) {
        init_once();
        ready = true;
    }
    tau_hal_fake_reset();
    memcpy(&loop, &loop0, sizeof loop);
    memcpy(&can, &can0, sizeof can);
    memcpy(dbuf, dbuf0, sizeof dbuf);
    n_tx = 0;
    estop_pending = false;
    periods_left = MAX_PERIODS;
}

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size);

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
    setup();
    size_t i = 0;
    while (i < size) {
        uint8_t op = data[i++] & 3u;
        size_t left = size - i;
        if (op == 0u) {
            if (left < 3) {
                break;
            }
            size_t len = 3u + ((data[i + 2] & 0x0fu) < 8u ? (data[i + 2] & 0x0fu) : 8u);
            if (len > left) {
                len = left;
            }
            do_frame(data + i, len);
            i += len;
        } else if (op == 1u) {
            unsigned k = 1u + (left > 0 ? data[i++] % 64u : 0u);
            run_periods(k);
        } else if (op == 2u) {
            if (left < 8) {
                break;
            }
            memcpy(&tau_hal_fake.count[0], data + i, 4);
            memcpy(&tau_hal_fake.count[1], data + i + 4, 4);
            i += 8;
        } else {
            tau_can_periodic(&can);
            check_counts();
        }
    }
    periods_left += 2u; /* two more, whatever the budget: a pending estop must show */
    run_periods(2);
    check_counts();
    return 0;
}
