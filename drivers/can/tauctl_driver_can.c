/* tauctl_driver_can.c — a simulated motor driver that speaks the tauctl CAN protocol on a
 * SocketCAN interface: the firmware's tau_loop and tau_can, in real time, against a simulator
 * plant (sim/sim_plant.h), on the native board (firmware/port/native: tau_hal_sim with its CAN
 * routed to SocketCAN) and the simulator's closed-loop runner (sim/sim_runner.h).
 *
 *   tauctl-driver-can --iface vcan0 [--node N] [--rate HZ] [--duration S] [--plant NAME]
 *                     [--cpr C] [--pos-fs P] [--vel-fs V] [--act-fs F] [--substeps K]
 *                     [--friction C]
 *
 * sim_run() drives time with the same semantics as `tauctl sim` and the LCM driver: each
 * control period k it samples the plant, calls the controller below, and applies the command
 * with the one-period computation delay of the MCU (the command computed from sample k acts
 * from t_{k+1}, a zero-order hold over the period; sim_runner.h). The controller of period k:
 *   tau_can_poll    (the [thread] part: received frames, heartbeat, telemetry),
 *   tausim_fw_ctrl  (the [isr] part: encoders, tau_loop_tick, actuator; sim/harness/tausim_fw.h),
 *   pace            (absolute deadlines on CLOCK_MONOTONIC: t0 + (k + 1) T).
 * Board map: encoder ch i = round(q_i * cpr) counts of plant coordinate i (two-mass: x1, x2 [m]);
 * the actuator command u (Q31) is the plant input u / 2^31 * act_fs [N]; time is the loop's
 * simulated time (k * period). The setpoint comes over CAN only. The loop starts idle with
 * tau_loop_cfg_default plus encoder and velocity scales for the chosen full scales: position
 * Q31 of pos_fs [m], velocity Q31 of vel_fs [m/s], actuator Q31 of act_fs [N]; every delay line
 * holds DELAY_CAP - 1 periods, so CAN may set any delay up to that. The two-mass plant gets
 * Coulomb friction on the driven block (--friction, default 0.2 N; the paper's model has none):
 * a frictionless free mass would drift for ever once the output is cut (estop, watchdog), and
 * the position-range fault could then never be cleared; with friction the bench comes to rest
 * as a real one does.
 *
 * On SIGINT/SIGTERM or after --duration it prints one JSON line of counters and exits 0 (1 if
 * the plant state became non-finite); exit 2 on bad arguments or when the interface cannot be
 * opened.
 */
#include <errno.h>
#include <math.h>
#include <signal.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#include "sim_plant.h"
#include "sim_runner.h"
#include "tau/tau_can.h"
#include "tau/tau_fixed.h"
#include "tau/tau_loop.h"
#include "tau_hal_sim.h"
#include "tau_socketcan.h"
#include "tausim_fw.h"

#define DELAY_CAP 4096u /* delay-line capacity [periods] (a power of two) */

static tau_socketcan_t sock;
static sim_plant_t plant;
static double cpr = 1e7;   /* counts per metre (or radian) */
static double act_fs = 10; /* actuator full scale [N] */

/* ------------------------------------------------------------------ main */

static volatile sig_atomic_t stop;

static void on_signal(int sig)
{
    (void)sig;
    stop = 1;
}

static int usage(const char *msg)
{
    fprintf(stderr,
            "tauctl-driver-can: %s\n"
            "usage: tauctl-driver-can --iface IF [--node N] [--rate HZ] [--duration S]\n"
            "       [--plant two_mass|flexible_joint|motion_stage|two_link_arm] [--cpr C]\n"
            "       [--pos-fs P] [--vel-fs V] [--act-fs F] [--substeps K] [--friction C]\n",
            msg);
    return 2;
}

static int64_t mono_ns(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (int64_t)ts.tv_sec * 1000000000 + ts.tv_nsec;
}

static void sleep_until(int64_t t_ns)
{
    struct timespec ts = { (time_t)(t_ns / 1000000000), (long)(t_ns % 1000000000) };
    while (clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME, &ts, NULL) == EINTR && !stop) {
    }
}

static bool set_gain(tau_gain_t *g, double v)
{
    return tau_gain_from_double(v, 0, g) == TAU_OK;
}

typedef struct {
    tausim_fw_t fw;
    tau_can_t can;
    int64_t t0_ns, period_ns;
    int64_t k;                 /* last period run */
    uint64_t overruns, late_max_ns;
} drv_t;

/* The controller of one period (a sim_ctrl_fn): CAN, the firmware tick, then real-time pacing. */
static void driver_ctrl(void *ctx, const sim_sample_t *s, double *u, uint32_t *status)
{
    drv_t *d = ctx;
    if (stop) {
        *u = NAN; /* ends sim_run at this period */
        *status = 0;
        return;
    }
    d->k = s->k;
    tau_hal_sim()->time_us = (uint32_t)((uint64_t)s->k * d->fw.map.period_us);
    tau_can_poll(&d->can);
    tausim_fw_ctrl(&d->fw, s, u, status);

    const int64_t next = d->t0_ns + (s->k + 1) * d->period_ns;
    const int64_t now = mono_ns();
    if (now > next) {
        const uint64_t late = (uint64_t)(now - next);
        d->late_max_ns = (late > d->late_max_ns) ? late : d->late_max_ns;
        if (now - next > 20 * d->period_ns) { /* far behind (a loaded host): resynchronise */
            d->overruns++;
            d->t0_ns = now - (s->k + 1) * d->period_ns;
        }
    } else {
        sleep_until(next);
    }
}

int main(int argc, char **argv)
{
    const char *iface = NULL;
    long node = 1;
    double rate = 1000.0, duration = 0.0, pos_fs = 0.01, vel_fs = 1.0, friction = 0.2;
    int substeps = 10;
    const char *plant_name = "two_mass";
    for (int i = 1; i < argc; i++) {
        const char *a = argv[i];
        const char *v = (i + 1 < argc) ? argv[i + 1] : NULL;
        if (v == NULL) {
            return usage("missing value");
        }
        char *end = NULL;
        i++;
        if (strcmp(a, "--iface") == 0) {
            iface = v;
            continue;
        }
        if (strcmp(a, "--plant") == 0) {
            plant_name = v;
            continue;
        }
        double x = strtod(v, &end);
        if (end == v || *end != '\0' || !isfinite(x)) {
            return usage("expected a number");
        }
        if (strcmp(a, "--node") == 0) {
            node = (long)x;
        } else if (strcmp(a, "--rate") == 0) {
            rate = x;
        } else if (strcmp(a, "--duration") == 0) {
            duration = x;
        } else if (strcmp(a, "--cpr") == 0) {
            cpr = x;
        } else if (strcmp(a, "--pos-fs") == 0) {
            pos_fs = x;
        } else if (strcmp(a, "--vel-fs") == 0) {
            vel_fs = x;
        } else if (strcmp(a, "--act-fs") == 0) {
            act_fs = x;
        } else if (strcmp(a, "--friction") == 0) {
            friction = x;
        } else if (strcmp(a, "--substeps") == 0) {
            substeps = (int)x;
        } else {
            return usage("unknown option");
        }
    }
    if (iface == NULL) {
        return usage("--iface is required");
    }
    if (node < 0 || node > (long)TAU_CAN_NODE_MAX || !(rate >= 10.0 && rate <= 100000.0) ||
        !(cpr > 0) || !(pos_fs > 0) || !(vel_fs > 0) || !(act_fs > 0) || substeps < 1 ||
        duration < 0 || friction < 0) {
        return usage("argument out of range");
    }

    sim_plant_params_t pp;
    sim_plant_defaults(&pp);
    pp.two_mass.C = friction;
    pp.kind = -1;
    for (int k = 0; k <= SIM_PLANT_LINEAR; k++) {
        const char *n = sim_plant_name(k);
        if (n != NULL && strcmp(n, plant_name) == 0) {
            pp.kind = k;
        }
    }
    if (pp.kind < 0 || sim_plant_init(&plant, &pp, NULL, NULL) != TAU_OK) {
        return usage("unknown plant or invalid plant parameters");
    }

    uint32_t period_us = (uint32_t)lround(1e6 / rate);
    double T = period_us * 1e-6;
    static drv_t d;
    static tau_loop_cfg_t lcfg;
    tau_loop_cfg_default(&lcfg, period_us);
    for (unsigned i = 0; i < TAU_LOOP_N_ENC; i++) {
        if (!set_gain(&lcfg.enc_scale[i], 2147483648.0 / (cpr * pos_fs)) ||
            !set_gain(&lcfg.vel_scale[i], 2147483648.0 / (cpr * vel_fs * T))) {
            return usage("encoder/velocity scale not representable");
        }
    }
    tausim_fw_map_t map;
    memset(&map, 0, sizeof map);
    for (unsigned c = 0; c < TAU_LOOP_N_ENC; c++) {
        map.enc_coord[c] = (c < (unsigned)plant.n_coords) ? (int32_t)c : -1;
        map.counts_per_unit[c] = cpr;
    }
    for (unsigned i = 0; i < TAU_LOOP_REF_N; i++) {
        map.sp_src[i] = -1;
    }
    map.u_fs = act_fs;
    map.period_us = period_us;
    /* Delay lines sized for DELAY_CAP - 1 periods (tausim_fw_init sizes them from the longest
     * delay of the config it is given); the default config is swapped in at tick 0. */
    tau_loop_cfg_t sizing = lcfg;
    sizing.ctrl.pd.delay = DELAY_CAP - 1u;
    tau_err_t e = tausim_fw_init(&d.fw, &sizing, &map);
    tau_loop_cfg_t *sh = (e == TAU_OK) ? tau_loop_cfg_begin(&d.fw.loop) : NULL;
    if (sh != NULL) {
        *sh = lcfg;
        e = tau_loop_cfg_commit(&d.fw.loop);
    }
    if (e != TAU_OK) {
        fprintf(stderr, "tauctl-driver-can: tau_loop_init: %s\n", tau_err_str(e));
        tausim_fw_free(&d.fw);
        return 2;
    }
    tau_loop_enable(&d.fw.loop, false); /* idle until the host enables it over CAN */
    d.fw.sp_external = 1;               /* the setpoint comes over CAN */
    static tau_can_cfg_t ccfg;
    tau_can_cfg_default(&ccfg, (uint8_t)node, period_us);
    if (tau_can_init(&d.can, &ccfg, &d.fw.loop) != TAU_OK) {
        tausim_fw_free(&d.fw);
        return usage("tau_can_init failed");
    }
    e = tau_socketcan_open(&sock, iface);
    if (e != TAU_OK) {
        fprintf(stderr, "tauctl-driver-can: cannot open CAN interface %s: %s (%s)\n", iface,
                tau_err_str(e), strerror(sock.err));
        tausim_fw_free(&d.fw);
        return 2;
    }
    tau_hal_sim_can_attach(&sock);
    signal(SIGINT, on_signal);
    signal(SIGTERM, on_signal);
    fprintf(stderr, "tauctl-driver-can: node %ld on %s, %u us period, plant %s\n", node, iface,
            period_us, plant_name);

    sim_run_cfg_t run;
    memset(&run, 0, sizeof run);
    run.rate_hz = 1e6 / period_us;
    run.duration = (duration > 0) ? duration : 1e9; /* 0 = until stopped */
    run.substeps = substeps;
    run.computation_delay = 1;
    run.encoder_rotary = -1;
    run.ref.kind = SIM_REF_NONE;
    d.period_ns = (int64_t)period_us * 1000;
    d.t0_ns = mono_ns();
    d.k = -1;
    const int64_t start_ns = d.t0_ns;
    sim_run_result_t res;
    e = sim_run(&plant, &run, driver_ctrl, &d, NULL, 0, &res);
    const uint64_t ticks = (res.status == SIM_RUN_OK) ? (uint64_t)sim_run_periods(&run)
                                                      : (uint64_t)(d.k + 1);
    double wall = (mono_ns() - start_ns) * 1e-9;
    const char *how = (e != TAU_OK) ? "rejected"
                      : (res.status == SIM_RUN_DIVERGED) ? "diverged"
                      : (res.status == SIM_RUN_CTRL_FAULT) ? "stopped"
                      : "completed";
    const tau_can_t *can = &d.can;
    printf("{\"status\": \"%s\", \"ticks\": %llu, \"wall_s\": %.3f, \"overruns\": %llu, "
           "\"late_max_ms\": %.3f, "
           "\"rx\": %u, \"accepted\": %u, \"ignored\": %u, \"rejected\": %u, "
           "\"rejected_by_class\": [%u, %u, %u, %u, %u, %u, %u], \"tx\": %u, "
           "\"tx_dropped\": %u, \"faults\": %u}\n",
           how, (unsigned long long)ticks, wall, (unsigned long long)d.overruns,
           d.late_max_ns * 1e-6, can->n.rx, can->n.accepted, can->n.ignored,
           can->n.rejected_total, can->n.rejected[1], can->n.rejected[2], can->n.rejected[3],
           can->n.rejected[4], can->n.rejected[5], can->n.rejected[6], can->n.rejected[7],
           can->n.tx, can->n.tx_dropped, tau_loop_faults(&d.fw.loop));
    fflush(stdout);
    tau_hal_sim_can_attach(NULL);
    tau_socketcan_close(&sock);
    tausim_fw_free(&d.fw);
    return (e != TAU_OK) ? 2 : (res.status == SIM_RUN_DIVERGED ? 1 : 0);
}
