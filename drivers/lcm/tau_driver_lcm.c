/* tau_driver_lcm.c — the simulated motor driver: the firmware loop and the plant, run in real
 * time (or k times faster), publishing LCM telemetry and taking live parameter changes.
 *
 * This is the native program behind `tauctl run` (host/tauctl/driver.py starts it). The host
 * side owns everything that needs the scenario: it builds the tausim_job_t (plant, run settings,
 * the quantized tau_loop_cfg_t and the board map, exactly as `tauctl sim` does) and, for live
 * tuning, re-quantizes a changed scenario into a new tau_loop_cfg_t. This program owns the
 * loop: sim_run() drives time, and driver_ctrl() below wraps the firmware controller
 * tausim_fw_ctrl() once per control period k:
 *
 *   1. between periods (the period boundary): take at most one pending configuration from the
 *      host and hand it to the loop through its shadow config (tau_loop_cfg_begin / commit); the
 *      loop swaps it at the start of tick k, so tick k is the first to run on it;
 *   2. run the firmware tick (tausim_fw_ctrl: encoders, setpoint, tau_loop_tick, actuator);
 *   3. every `decimation` periods publish a tauctl_telemetry_t from the loop's telemetry
 *      snapshot (Q31 -> physical with the run's full scales) and the true plant state;
 *   4. pace: sleep until t0 + (k + 1) T / speed on CLOCK_MONOTONIC (speed 0 = no pacing).
 * A stop (SIGINT/SIGTERM, a stop frame, or the host closing stdin) ends the run at the next
 * period: the callback returns a non-finite command, which sim_run() treats as the end.
 *
 * Host -> driver frames on stdin (native byte order, the host is this machine):
 *   uint32 magic TAU_DRV_MAGIC, uint32 kind, int64 request_id, uint32 params_len,
 *   kind APPLY: tau_loop_cfg_t, tausim_fw_map_t, then params_len bytes of an encoded params_t
 *   kind STOP:  nothing more.
 * The job file: 8-byte magic "TAUJOB1\0", uint32 sizeof(tausim_job_t), the tausim_job_t.
 *
 * Stdout, one JSON object a line: {"ready": true, ...} once the LCM provider is open and just
 * before the first period runs (the readiness handshake), {"ack": request_id, ...} for each
 * APPLY frame (after it was handed to the loop or rejected by it), and on exit the summary:
 * periods run, messages published, late periods, wall time.
 * Exit status 0 on a normal end or stop, 1 on divergence, 2 on bad arguments or input.
 */
#include <errno.h>
#include <fcntl.h>
#include <math.h>
#include <poll.h>
#include <signal.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>
#include <unistd.h>

#include <lcm/lcm.h>

#include "tau_hal_sim.h"
#include "tauctl_param_response_t.h"
#include "tauctl_params_t.h"
#include "tauctl_telemetry_t.h"
#include "tausim.h"
#include "tausim_fw.h"

#define TAU_DRV_MAGIC 0x50554154u /* "TAUP" */
#define TAU_DRV_APPLY 1u
#define TAU_DRV_STOP 2u
#define IN_CAP (1u << 20)          /* host frame buffer [bytes] */
#define PARAMS_PERIOD_NS 1000000000LL /* re-publish params_t every second of wall time */
#define MAX_DELAYED TAU_LOOP_N_DELAY
#define PACE_MIN_NS 200000LL          /* do not sleep for less than 0.2 ms */

typedef struct {
    uint32_t magic, kind;
    int64_t request_id;
    uint32_t params_len;
} frame_hdr_t;

typedef struct {
    /* options */
    const char *url;
    const char *ch_telemetry, *ch_params, *ch_response;
    double speed;        /* simulated seconds per wall second; 0 = as fast as possible */
    int64_t decimation;  /* publish every N periods */
    double pos_fs[TAU_LOOP_N_ENC], vel_fs[TAU_LOOP_N_ENC]; /* firmware full scales */
    int n_delayed;
    double delayed_fs[MAX_DELAYED]; /* physical value of Q31 full scale of telemetry.delayed[i] */
    int quiet;
    /* state */
    lcm_t *lcm;
    tausim_fw_t fw;
    sim_plant_t plant;
    double rate_hz;
    int64_t k;           /* current period */
    int64_t sequence;    /* telemetry messages published */
    int64_t late;        /* periods that started behind their wall-clock slot by > 1 period */
    int64_t t0_ns, last_params_ns;
    int n_enc;
    tauctl_params_t params; /* the set in effect (decoded from the host's bytes) */
    int have_params;
    int32_t version;
    unsigned char *in;   /* host frames not yet complete */
    size_t in_len;
    int in_eof;
    int pending_init;    /* apply the scenario's own config at tick 0 (see main) */
    tau_loop_cfg_t cfg0;
    int64_t published;
} drv_t;

static volatile sig_atomic_t g_stop;

static void on_signal(int sig)
{
    (void)sig;
    g_stop = 1;
}

static int64_t now_ns(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (int64_t)ts.tv_sec * 1000000000LL + ts.tv_nsec;
}

static int64_t wall_us(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_REALTIME, &ts);
    return (int64_t)ts.tv_sec * 1000000LL + ts.tv_nsec / 1000;
}

static void sleep_until(int64_t t_ns)
{
    struct timespec ts = {(time_t)(t_ns / 1000000000LL), (long)(t_ns % 1000000000LL)};
    while (clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME, &ts, NULL) == EINTR && !g_stop) {
    }
}

static int64_t sim_utime(const drv_t *d, int64_t k)
{
    return (int64_t)llround((double)k * 1e6 / d->rate_hz);
}

/* ------------------------------------------------------------------ publishing */

static void publish_params(drv_t *d, int64_t applied_tick)
{
    if (!d->have_params) {
        return;
    }
    d->params.utime = sim_utime(d, d->k);
    if (applied_tick >= 0) {
        d->params.applied_tick = applied_tick;
    }
    d->params.version = d->version;
    d->params.decimation = (int32_t)d->decimation;
    d->params.speed = d->speed;
    tauctl_params_t_publish(d->lcm, d->ch_params, &d->params);
    d->last_params_ns = now_ns();
}

static void publish_response(drv_t *d, int64_t request_id, int accepted, int32_t err,
                             const char *message, int64_t applied_tick)
{
    tauctl_param_response_t r;
    memset(&r, 0, sizeof(r));
    r.utime = sim_utime(d, d->k);
    r.request_id = request_id;
    r.accepted = (int8_t)(accepted != 0);
    r.error = err;
    r.message = (char *)message;
    r.applied_tick = applied_tick;
    if (d->have_params) {
        r.params = d->params;
    } else {
        r.params.scenario = (char *)"";
        r.params.controller = (char *)"";
    }
    tauctl_param_response_t_publish(d->lcm, d->ch_response, &r);
}

static double q31_to(tau_q31_t v, double fs)
{
    return (double)v / 2147483648.0 * fs;
}

static void publish_telemetry(drv_t *d, const sim_sample_t *s, const tau_loop_telemetry_t *tl)
{
    double meas[2 * TAU_LOOP_N_ENC], del[MAX_DELAYED];
    tauctl_telemetry_t m;
    memset(&m, 0, sizeof(m));
    m.utime = sim_utime(d, s->k);
    m.wall_utime = wall_us();
    m.sequence = d->sequence++;
    m.tick = s->k;
    m.source = TAUCTL_TELEMETRY_T_SOURCE_SIM;
    m.setpoint = s->r[0];
    for (int c = 0; c < d->n_enc; c++) {
        meas[2 * c] = q31_to(tl->pos[c], d->pos_fs[c]);
        meas[2 * c + 1] = q31_to(tl->vel[c], d->vel_fs[c]);
    }
    m.n_measured = (int8_t)(2 * d->n_enc);
    m.measured = meas;
    for (int i = 0; i < d->n_delayed; i++) {
        del[i] = q31_to(tl->delayed[i], d->delayed_fs[i]);
    }
    m.n_delayed = (int8_t)d->n_delayed;
    m.delayed = del;
    m.n_plant = (int8_t)d->plant.n_states;
    m.plant = d->plant.x;
    m.u_raw = q31_to(tl->u_raw, d->fw.map.u_fs);
    m.u_sat = q31_to(tl->u, d->fw.map.u_fs);
    m.u_q31 = tl->u;
    m.status = (int32_t)tl->status;
    m.faults = (int32_t)tl->faults;
    m.state = tl->faults ? TAUCTL_TELEMETRY_T_STATE_FAULT
                         : ((tl->status & TAU_LOOP_STATUS_ENABLED) ? TAUCTL_TELEMETRY_T_STATE_RUNNING
                                                                   : TAUCTL_TELEMETRY_T_STATE_IDLE);
    if (tauctl_telemetry_t_publish(d->lcm, d->ch_telemetry, &m) == 0) {
        d->published++;
    }
}

/* ------------------------------------------------------------------ host frames */

static void read_host(drv_t *d)
{
    struct pollfd p = {STDIN_FILENO, POLLIN, 0};
    while (!d->in_eof && poll(&p, 1, 0) > 0) {
        if (d->in_len == IN_CAP) {
            fprintf(stderr, "tauctl-driver-lcm: host frame larger than %u bytes\n", IN_CAP);
            d->in_eof = 1;
            break;
        }
        const ssize_t n = read(STDIN_FILENO, d->in + d->in_len, IN_CAP - d->in_len);
        if (n > 0) {
            d->in_len += (size_t)n;
        } else if (n == 0 || (errno != EAGAIN && errno != EINTR)) {
            d->in_eof = 1; /* the host went away: stop */
        } else {
            break;
        }
    }
}

static void consume(drv_t *d, size_t n)
{
    memmove(d->in, d->in + n, d->in_len - n);
    d->in_len -= n;
}

/* Apply the first complete frame, if any: called between periods only. */
static void apply_host_frame(drv_t *d)
{
    frame_hdr_t h;
    if (d->in_len < sizeof(h)) {
        return;
    }
    memcpy(&h, d->in, sizeof(h));
    if (h.magic != TAU_DRV_MAGIC || (h.kind != TAU_DRV_APPLY && h.kind != TAU_DRV_STOP)) {
        fprintf(stderr, "tauctl-driver-lcm: bad host frame (magic %08x kind %u)\n", h.magic,
                h.kind);
        d->in_eof = 1;
        d->in_len = 0;
        return;
    }
    if (h.kind == TAU_DRV_STOP) {
        consume(d, sizeof(h));
        g_stop = 1;
        return;
    }
    const size_t need = sizeof(h) + sizeof(tau_loop_cfg_t) + sizeof(tausim_fw_map_t) + h.params_len;
    if (d->in_len < need) {
        return;
    }
    tau_loop_cfg_t cfg;
    tausim_fw_map_t map;
    memcpy(&cfg, d->in + sizeof(h), sizeof(cfg));
    memcpy(&map, d->in + sizeof(h) + sizeof(cfg), sizeof(map));
    const unsigned char *pb = d->in + sizeof(h) + sizeof(cfg) + sizeof(map);

    tau_err_t err = TAU_ERR_STATE;
    tau_loop_cfg_t *sh = tau_loop_cfg_begin(&d->fw.loop);
    if (sh != NULL) {
        *sh = cfg;
        err = tau_loop_cfg_commit(&d->fw.loop); /* validates; swap at the start of tick k */
    }
    if (err == TAU_OK) {
        tauctl_params_t np;
        if (tauctl_params_t_decode(pb, 0, (int)h.params_len, &np) >= 0) {
            if (d->have_params) {
                tauctl_params_t_decode_cleanup(&d->params);
            }
            d->params = np;
            d->have_params = 1;
        }
        d->fw.map = map; /* same boundary: tick k converts with the new full scales */
        d->version++;
        publish_params(d, d->k);
        publish_response(d, h.request_id, 1, TAU_OK, "", d->k);
        printf("{\"ack\": %lld, \"accepted\": true, \"error\": 0, \"applied_tick\": %lld, "
               "\"version\": %d}\n", (long long)h.request_id, (long long)d->k, (int)d->version);
        fflush(stdout);
    } else {
        char msg[160];
        snprintf(msg, sizeof(msg), "the firmware rejected the configuration: %s%s",
                 tau_err_str(err),
                 err == TAU_ERR_RANGE ? " (a delay longer than the delay-line capacity, or a "
                                        "gain outside its format)"
                                      : "");
        publish_response(d, h.request_id, 0, err, msg, -1);
        printf("{\"ack\": %lld, \"accepted\": false, \"error\": %d, \"applied_tick\": -1, "
               "\"message\": \"%s\"}\n", (long long)h.request_id, (int)err, msg);
        fflush(stdout);
    }
    consume(d, need);
}

/* ------------------------------------------------------------------ the loop */

static void driver_ctrl(void *ctx, const sim_sample_t *s, double *u, uint32_t *status)
{
    drv_t *d = ctx;
    d->k = s->k;
    if (g_stop || d->in_eof) {
        *u = NAN; /* ends sim_run at this period */
        *status = 0;
        return;
    }
    if (d->pending_init) { /* the scenario's config replaces the capacity-sizing one at tick 0 */
        tau_loop_cfg_t *sh = tau_loop_cfg_begin(&d->fw.loop);
        if (sh != NULL) {
            *sh = d->cfg0;
            if (tau_loop_cfg_commit(&d->fw.loop) != TAU_OK) {
                fprintf(stderr, "tauctl-driver-lcm: the scenario's config was rejected\n");
                g_stop = 1;
            }
        }
        d->pending_init = 0;
    } else {
        read_host(d);
        apply_host_frame(d);
    }

    tausim_fw_ctrl(&d->fw, s, u, status);

    if (s->k % d->decimation == 0) {
        tau_loop_telemetry_t tl;
        if (tau_loop_telemetry_read(&d->fw.loop, &tl) == TAU_OK) {
            publish_telemetry(d, s, &tl);
        }
    }
    const int64_t now = now_ns();
    if (now - d->last_params_ns > PARAMS_PERIOD_NS) {
        publish_params(d, -1);
    }
    if (d->speed > 0.0) {
        /* Absolute slots, so sleep overshoot never accumulates; sleep only when at least
         * PACE_MIN_NS ahead (short naps cost more than they are worth at 10 kHz). A period is
         * late when it starts more than max(1 period, 1 ms) after its slot. */
        const double per_ns = 1e9 / (d->rate_hz * d->speed);
        const int64_t slot = d->t0_ns + (int64_t)llround((double)(s->k + 1) * per_ns);
        const int64_t late_ns = per_ns > 1e6 ? (int64_t)per_ns : 1000000;
        if (now > slot + late_ns) {
            d->late++;
        } else if (slot - now > PACE_MIN_NS) {
            sleep_until(slot);
        }
    }
}

/* Raise every delay of cfg to at least `min_len` periods (and 4x its value), so that the delay
 * lines tausim_fw_init sizes from it leave room for live increases. */
static void with_headroom(tau_loop_cfg_t *cfg, uint32_t min_len)
{
    tau_loop_ctrl_cfg_t *c = &cfg->ctrl;
    uint32_t *ds[4 + TAU_PR_MAX_DELAYED] = {&c->pd.delay, &c->pid.delay, &c->rec.delay_f,
                                            &c->rec.delay_g};
    unsigned n = 4;
    for (unsigned i = 0; i < TAU_PR_MAX_DELAYED; i++) {
        ds[n++] = &c->pr.d[i].delay;
    }
    for (unsigned i = 0; i < n; i++) {
        uint32_t v = *ds[i] * 4u;
        v = v < min_len ? min_len : v;
        *ds[i] = v > TAU_DELAY_MAX_CAPACITY - 1u ? TAU_DELAY_MAX_CAPACITY - 1u : v;
    }
}

/* ------------------------------------------------------------------ main */

static int read_file(const char *path, unsigned char **buf, size_t *len)
{
    FILE *f = fopen(path, "rb");
    if (!f) {
        return -1;
    }
    size_t cap = 1 << 16, n = 0;
    unsigned char *b = malloc(cap);
    while (b) {
        const size_t r = fread(b + n, 1, cap - n, f);
        n += r;
        if (n < cap) {
            break;
        }
        unsigned char *nb = realloc(b, cap * 2);
        if (!nb) {
            free(b);
            b = NULL;
            break;
        }
        b = nb;
        cap *= 2;
    }
    fclose(f);
    if (!b) {
        return -1;
    }
    *buf = b;
    *len = n;
    return 0;
}

static int parse_list(const char *s, double *out, int max)
{
    int n = 0;
    char *end;
    while (*s && n < max) {
        out[n++] = strtod(s, &end);
        if (end == s) {
            return -1;
        }
        s = (*end == ',') ? end + 1 : end;
    }
    return n;
}

static void usage(void)
{
    fprintf(stderr,
            "usage: tauctl-driver-lcm --job FILE [--params FILE] [--url URL] [--speed K]\n"
            "         [--decimation N] [--duration S] [--pos-fs A[,B]] [--vel-fs A[,B]]\n"
            "         [--delayed-fs A[,B]] [--delay-headroom N] [--quiet]\n"
            "  (normally started by `tauctl run`, which writes the job file)\n");
}

int main(int argc, char **argv)
{
    static drv_t d;
    const char *job_path = NULL, *params_path = NULL;
    double duration = -1.0;
    long headroom = 64;
    d.ch_telemetry = "TAU_TELEMETRY";
    d.ch_params = "TAU_PARAMS";
    d.ch_response = "TAU_PARAM_RESPONSE";
    d.speed = 1.0;
    d.decimation = 1;
    for (int c = 0; c < (int)TAU_LOOP_N_ENC; c++) {
        d.pos_fs[c] = d.vel_fs[c] = 1.0;
    }
    for (int i = 1; i < argc; i++) {
        const char *a = argv[i];
        const char *v = (i + 1 < argc) ? argv[i + 1] : NULL;
        int ok = 1;
        if (!strcmp(a, "--quiet")) {
            d.quiet = 1;
            continue;
        }
        if (!v) {
            usage();
            return 2;
        }
        i++;
        if (!strcmp(a, "--job")) {
            job_path = v;
        } else if (!strcmp(a, "--params")) {
            params_path = v;
        } else if (!strcmp(a, "--url")) {
            d.url = v;
        } else if (!strcmp(a, "--speed")) {
            d.speed = strtod(v, NULL);
            ok = d.speed >= 0.0 && isfinite(d.speed);
        } else if (!strcmp(a, "--decimation")) {
            d.decimation = strtoll(v, NULL, 10);
            ok = d.decimation >= 1;
        } else if (!strcmp(a, "--duration")) {
            duration = strtod(v, NULL);
            ok = duration >= 0.0 && isfinite(duration);
        } else if (!strcmp(a, "--pos-fs")) {
            ok = parse_list(v, d.pos_fs, TAU_LOOP_N_ENC) > 0;
        } else if (!strcmp(a, "--vel-fs")) {
            ok = parse_list(v, d.vel_fs, TAU_LOOP_N_ENC) > 0;
        } else if (!strcmp(a, "--delayed-fs")) {
            d.n_delayed = parse_list(v, d.delayed_fs, MAX_DELAYED);
            ok = d.n_delayed >= 0;
        } else if (!strcmp(a, "--delay-headroom")) {
            headroom = strtol(v, NULL, 10);
            ok = headroom >= 1 && headroom < (long)TAU_DELAY_MAX_CAPACITY;
        } else {
            ok = 0;
        }
        if (!ok) {
            fprintf(stderr, "tauctl-driver-lcm: bad option %s %s\n", a, v);
            usage();
            return 2;
        }
    }
    if (!job_path) {
        usage();
        return 2;
    }

    unsigned char *jb = NULL;
    size_t jl = 0;
    tausim_job_t job;
    if (read_file(job_path, &jb, &jl) != 0 || jl != 12 + sizeof(job) ||
        memcmp(jb, "TAUJOB1", 8) != 0) {
        fprintf(stderr, "tauctl-driver-lcm: %s is not a job file for this build (%zu bytes, "
                "expected %zu)\n", job_path, jl, 12 + sizeof(job));
        free(jb);
        return 2;
    }
    uint32_t sz;
    memcpy(&sz, jb + 8, 4);
    if (sz != sizeof(job)) {
        fprintf(stderr, "tauctl-driver-lcm: job layout %u bytes, this build has %zu\n", sz,
                sizeof(job));
        free(jb);
        return 2;
    }
    memcpy(&job, jb + 12, sizeof(job));
    free(jb);
    if (job.controller != TAUSIM_CTRL_FIRMWARE) {
        fprintf(stderr, "tauctl-driver-lcm: the job has no firmware controller\n");
        return 2;
    }
    if (duration == 0.0) {
        job.run.duration = 1e9; /* until stopped */
    } else if (duration > 0.0) {
        job.run.duration = duration;
    }
    d.rate_hz = job.run.rate_hz;

    if (params_path) {
        unsigned char *pb = NULL;
        size_t pl = 0;
        if (read_file(params_path, &pb, &pl) != 0 ||
            tauctl_params_t_decode(pb, 0, (int)pl, &d.params) < 0) {
            fprintf(stderr, "tauctl-driver-lcm: %s is not an encoded params_t\n", params_path);
            free(pb);
            return 2;
        }
        free(pb);
        d.have_params = 1;
    }

    tau_err_t err = sim_plant_init(&d.plant, &job.plant, job.q0, job.qd0);
    if (err == TAU_OK) {
        err = sim_run_check(&job.run);
    }
    if (err != TAU_OK) {
        fprintf(stderr, "tauctl-driver-lcm: plant or run settings rejected: %s\n",
                tau_err_str(err));
        return 2;
    }
    tau_loop_cfg_t sizing = job.loop;
    with_headroom(&sizing, (uint32_t)headroom);
    err = tausim_fw_init(&d.fw, &sizing, &job.map);
    if (err != TAU_OK) {
        fprintf(stderr, "tauctl-driver-lcm: firmware config rejected: %s\n", tau_err_str(err));
        return 2;
    }
    d.cfg0 = job.loop;
    d.pending_init = 1;
    for (int c = 0; c < (int)TAU_LOOP_N_ENC; c++) {
        d.n_enc += job.map.enc_coord[c] >= 0;
    }

    d.lcm = lcm_create(d.url);
    if (!d.lcm) {
        fprintf(stderr, "tauctl-driver-lcm: cannot open LCM provider %s\n",
                d.url ? d.url : "(default)");
        tausim_fw_free(&d.fw);
        return 2;
    }
    d.in = malloc(IN_CAP);
    (void)fcntl(STDIN_FILENO, F_SETFL, fcntl(STDIN_FILENO, F_GETFL) | O_NONBLOCK);
    struct sigaction sa;
    memset(&sa, 0, sizeof(sa));
    sa.sa_handler = on_signal;
    sigaction(SIGINT, &sa, NULL);
    sigaction(SIGTERM, &sa, NULL);
    signal(SIGPIPE, SIG_IGN);

    publish_params(&d, 0);
    /* The readiness handshake: the provider is open and the loop starts now. */
    printf("{\"ready\": true, \"rate_hz\": %.9g, \"decimation\": %lld}\n", d.rate_hz,
           (long long)d.decimation);
    fflush(stdout);
    d.t0_ns = now_ns();
    sim_run_result_t res;
    err = sim_run(&d.plant, &job.run, driver_ctrl, &d, NULL, 0, &res);
    const double wall = (double)(now_ns() - d.t0_ns) * 1e-9;
    const int stopped = g_stop || d.in_eof;
    const char *how = (res.status == SIM_RUN_DIVERGED) ? "diverged"
                      : (res.status == SIM_RUN_CTRL_FAULT && stopped) ? "stopped"
                      : (res.status == SIM_RUN_CTRL_FAULT) ? "controller_fault"
                      : "completed";
    const int64_t periods = (res.status == SIM_RUN_OK) ? sim_run_periods(&job.run) : d.k;
    printf("{\"status\": \"%s\", \"periods\": %lld, \"t_end\": %.9g, \"published\": %lld, "
           "\"late\": %lld, \"wall_s\": %.6f, \"speed\": %.6g, \"param_changes\": %d}\n",
           how, (long long)periods, res.t_end, (long long)d.published, (long long)d.late, wall,
           wall > 0 ? res.t_end / wall : 0.0, (int)d.version);
    fflush(stdout);

    if (d.have_params) {
        tauctl_params_t_decode_cleanup(&d.params);
    }
    free(d.in);
    lcm_destroy(d.lcm);
    tausim_fw_free(&d.fw);
    return (err != TAU_OK) ? 2 : (res.status == SIM_RUN_DIVERGED ? 1 : 0);
}
