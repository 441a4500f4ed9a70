/* sim_runner.c — sampled-data closed loop (see sim_runner.h). */
#include "sim_runner.h"

#include <math.h>
#include <stdlib.h>
#include <string.h>

#define FRAC_EPS 1e-9 /* delays within 1e-9 periods of a multiple of Ts count as that multiple */

int64_t sim_run_periods(const sim_run_cfg_t *cfg)
{
    return (int64_t)llround(cfg->duration * cfg->rate_hz);
}

int sim_run_columns(const sim_plant_t *p)
{
    return 1 + p->n_states + p->n_coords + 4;
}

/* Split a delay [s] into whole periods m and a fraction f in [0, 1). */
static void split_delay(double delay, double rate, int64_t *m, double *f)
{
    const double periods = delay * rate;
    double w = floor(periods + FRAC_EPS);
    double fr = periods - w;
    if (fr < FRAC_EPS) {
        fr = 0.0;
    }
    *m = (int64_t)w;
    *f = fr;
}

tau_err_t sim_run_check(const sim_run_cfg_t *cfg)
{
    if (!(cfg->rate_hz > 0.0) || !isfinite(cfg->rate_hz) || !(cfg->duration > 0.0) ||
        !isfinite(cfg->duration) || cfg->substeps < 1 || !(cfg->sense_delay >= 0.0) ||
        !(cfg->act_delay >= 0.0) || !(cfg->act_limit >= 0.0) || !(cfg->encoder_cpr >= 0.0) ||
        !(cfg->noise_std >= 0.0) || !(cfg->bound >= 0.0) || !isfinite(cfg->sense_delay) ||
        !isfinite(cfg->act_delay)) {
        return TAU_ERR_RANGE;
    }
    int64_t ms, ma;
    double fs, fa;
    split_delay(cfg->sense_delay, cfg->rate_hz, &ms, &fs);
    split_delay(cfg->act_delay + (cfg->computation_delay ? 1.0 / cfg->rate_hz : 0.0),
                cfg->rate_hz, &ma, &fa);
    if (ms + 2 > (int64_t)SIM_HIST_MAX || ma + 2 > (int64_t)SIM_HIST_MAX) {
        return TAU_ERR_RANGE;
    }
    const sim_timing_t *tm = &cfg->timing;
    if (!(tm->sense_jitter >= 0.0) || !(tm->act_jitter >= 0.0) ||
        !(tm->sense_jitter * cfg->rate_hz <= (double)SIM_JITTER_MAX_PERIODS) ||
        !(tm->act_jitter * cfg->rate_hz <= (double)SIM_JITTER_MAX_PERIODS) ||
        !(tm->miss_prob >= 0.0 && tm->miss_prob < 1.0)) {
        return TAU_ERR_RANGE;
    }
    if (sim_timing_active(tm) && (ms + SIM_JITTER_MAX_PERIODS + 4 > (int64_t)SIM_HIST_MAX ||
                                  ma + SIM_JITTER_MAX_PERIODS + 4 > (int64_t)SIM_HIST_MAX)) {
        return TAU_ERR_RANGE;
    }
    return TAU_OK;
}

static uint32_t ring_size(int64_t need)
{
    uint32_t n = 4;
    while ((int64_t)n < need) {
        n <<= 1;
    }
    return n;
}

typedef struct {
    double off; /* offset within the period [s] */
    int what;   /* 1 = input switch, 2 = sensing instant */
} split_t;

/* The controller's view of one sensed entry e (q, q'; NULL = the initial state): noise, then
 * encoder quantization. */
static void take_sample(sim_sample_t *smp, const double *e, const double *q0, const double *qd0,
                        const sim_run_cfg_t *cfg, double span, sim_rng_t *rng)
{
    const int nc = smp->n;
    for (int i = 0; i < nc; i++) {
        double q = e ? e[i] : q0[i];
        smp->qd[i] = e ? e[nc + i] : qd0[i];
        if (cfg->noise_std > 0.0) {
            q += cfg->noise_std * sim_rng_normal(rng);
        }
        if (smp->quantized) {
            smp->counts[i] = sim_encoder_count(q, cfg->encoder_cpr, span);
            q = sim_encoder_position(smp->counts[i], cfg->encoder_cpr, span);
        }
        smp->q[i] = q;
    }
}

/* Row k handed to the sink (NULL: none); returns the sink's stop request. */
static int put_row(sim_row_fn sink, void *sink_ctx, int64_t k, int ncol, sim_run_result_t *res,
                   const sim_plant_t *p, const sim_sample_t *smp, double tk, double u_cmd,
                   double u_applied, uint32_t status)
{
    if (!sink) {
        return 0;
    }
    double row[SIM_MAX_COLS];
    int c = 0;
    row[c++] = tk;
    for (int i = 0; i < p->n_states; i++) {
        row[c++] = p->x[i];
    }
    for (int i = 0; i < smp->n; i++) {
        row[c++] = smp->q[i];
    }
    row[c++] = smp->r[0];
    row[c++] = u_cmd;
    row[c++] = u_applied;
    row[c++] = (double)status;
    res->n_rows++;
    return sink(sink_ctx, k, row, ncol);
}

typedef struct {
    double *rows;
    int64_t max_rows;
} row_store_t;

static int store_row(void *ctx, int64_t k, const double *row, int ncol)
{
    row_store_t *st = ctx;
    if (k < st->max_rows) {
        memcpy(st->rows + (size_t)k * (size_t)ncol, row, sizeof(double) * (size_t)ncol);
    }
    return 0;
}

/* ------------------------------------------------------------------ jitter and missed periods */

typedef struct {
    double off;  /* offset within the period [s] */
    int64_t idx; /* sample or command index */
    int what;    /* 1 = command arrival, 2 = sensing instant */
} event_t;

/* Instant of an event scheduled `periods` after t_0 (a sample's t_j - delay, a command's
 * t_i + delay, in periods): its period index and its offset in that period [s]. Values within
 * FRAC_EPS of a tick count as that tick, as split_delay does. */
static int64_t event_period(double periods, double Ts, double *off)
{
    const double r = floor(periods + 0.5);
    if (fabs(periods - r) < FRAC_EPS) {
        periods = r;
    }
    const double w = floor(periods);
    double o = (periods - w) * Ts;
    if (o >= Ts) {
        o = nextafter(Ts, 0.0);
    }
    *off = o;
    return (int64_t)w;
}

/* The encoder's span: 2 pi rad for a rotary encoder (by plant kind when cfg says -1), else 1 m. */
static double encoder_span(const sim_plant_t *p, const sim_run_cfg_t *cfg)
{
    int rotary = cfg->encoder_rotary;
    if (rotary < 0) {
        rotary = (p->kind == SIM_PLANT_FLEXIBLE_JOINT || p->kind == SIM_PLANT_TWO_LINK_ARM);
    }
    return rotary ? SIM_TWO_PI : 1.0;
}

/* Every entry of the sensing ring (hs entries of q, q') holds the initial state: the constant
 * past before t = 0. */
static void history_fill(double *hq, uint32_t hs, int nc, const double *q0, const double *qd0)
{
    for (uint32_t j = 0; j < hs; j++) {
        memcpy(hq + (size_t)j * nc * 2, q0, sizeof(double) * nc);
        memcpy(hq + (size_t)j * nc * 2 + nc, qd0, sizeof(double) * nc);
    }
}

/* The end of a period: the time reached, then divergence or the sink's stop request end the run
 * (returns 1, res->status set). */
static int period_done(const sim_plant_t *p, const sim_run_cfg_t *cfg, sim_run_result_t *res,
                       double t_end, int stop)
{
    res->t_end = t_end;
    if (!sim_plant_ok(p, cfg->bound)) {
        res->status = SIM_RUN_DIVERGED;
        return 1;
    }
    if (stop) {
        res->status = SIM_RUN_STOPPED;
        return 1;
    }
    return 0;
}

/* The loop of sim_run with cfg->timing active: every sample's sensing instant and every
 * command's arrival is looked up from its counter-based draw, and the period is split at each
 * one that falls inside it. */
static tau_err_t run_timed(sim_plant_t *p, const sim_run_cfg_t *cfg, sim_ctrl_fn ctrl, void *ctx,
                           sim_row_fn sink, void *sink_ctx, sim_run_result_t *res)
{
    const sim_timing_t *tm = &cfg->timing;
    const double rate = cfg->rate_hz, Ts = 1.0 / rate;
    const int64_t n_periods = sim_run_periods(cfg);
    const int nc = p->n_coords;
    const int ncol = sim_run_columns(p);
    const double span = encoder_span(p, cfg);
    const double dact = cfg->act_delay + (cfg->computation_delay ? Ts : 0.0);

    /* Sample j is taken at t_j - sense_delay - b_j and used at tick j; command i is computed at
     * t_i and arrives at t_i + dact + a_i. Candidates for period k: samples j in
     * [k + js0, k + js1], commands i in [k - ia1, k - ia0]. */
    const int64_t js0 = (int64_t)floor(cfg->sense_delay * rate) - 1;
    const int64_t js1 = (int64_t)ceil((cfg->sense_delay + tm->sense_jitter) * rate) + 1;
    const int64_t ia0 = (int64_t)floor(dact * rate) - 1;
    const int64_t ia1 = (int64_t)ceil((dact + tm->act_jitter) * rate) + 1;
    const uint32_t hs = ring_size(js1 + 4), hu = ring_size(ia1 + 4);
    double *hq = malloc(sizeof(double) * hs * (size_t)nc * 2u);
    double *hcmd = malloc(sizeof(double) * hu);
    uint8_t *hok = malloc(hu);
    if (!hq || !hcmd || !hok) {
        free(hq);
        free(hcmd);
        free(hok);
        return TAU_ERR_CAPACITY;
    }
    double q0[SIM_MAX_COORDS], qd0[SIM_MAX_COORDS];
    sim_plant_coords(p, q0, qd0);
    history_fill(hq, hs, nc, q0, qd0);

    sim_rng_t rng;
    sim_rng_seed(&rng, cfg->seed);
    sim_sample_t smp;
    memset(&smp, 0, sizeof(smp));
    smp.n = nc;
    smp.quantized = cfg->encoder_cpr > 0.0;
    for (int i = 0; i < nc; i++) {
        smp.q[i] = q0[i];
        smp.qd[i] = qd0[i];
    }

    event_t ev[2 * (SIM_JITTER_MAX_PERIODS + 8)];
    double u_held = 0.0, u_in = 0.0; /* last command computed; input the actuator holds */
    int64_t applied = -1;            /* index of the command the actuator holds */
    uint32_t status = 0;
    res->status = SIM_RUN_OK;
    res->n_rows = 0;
    res->t_end = 0.0;
    for (int64_t k = 0; k < n_periods; k++) {
        const double tk = (double)k * Ts;
        int nev = 0;
        for (int64_t j = k + js0; j <= k + js1; j++) {
            double off;
            const double b = tm->sense_jitter * sim_timing_draw(tm->seed, SIM_TIMING_SENSE, j);
            if (j >= 0 && event_period((double)j - (cfg->sense_delay + b) * rate, Ts, &off) == k) {
                ev[nev++] = (event_t){off, j, 2};
            }
        }
        for (int64_t i = k - ia1; i <= k - ia0; i++) {
            double off;
            if (i < 0 || i > k) {
                continue;
            }
            const double a = tm->act_jitter * sim_timing_draw(tm->seed, SIM_TIMING_ACT, i);
            if (event_period((double)i + (dact + a) * rate, Ts, &off) == k) {
                ev[nev++] = (event_t){off, i, 1};
            }
        }
        for (int a = 1; a < nev; a++) { /* by offset; samples before arrivals at a tie */
            const event_t e = ev[a];
            int b = a - 1;
            while (b >= 0 && (ev[b].off > e.off || (ev[b].off == e.off && ev[b].what < e.what))) {
                ev[b + 1] = ev[b];
                b--;
            }
            ev[b + 1] = e;
        }
        int next = 0;
        for (; next < nev && ev[next].off == 0.0 && ev[next].what == 2; next++) {
            double *en = hq + (size_t)((uint64_t)ev[next].idx & (hs - 1u)) * nc * 2;
            sim_plant_coords(p, en, en + nc);
        }

        const int missed = tm->miss_prob > 0.0 &&
                           sim_timing_draw(tm->seed, SIM_TIMING_MISS, k) < tm->miss_prob;
        int bad_u = 0;
        if (missed) {
            res->n_missed++;
        } else {
            take_sample(&smp, hq + (size_t)((uint64_t)k & (hs - 1u)) * nc * 2, q0, qd0, cfg, span,
                        &rng);
            smp.k = k;
            smp.t = tk;
            sim_reference_eval(&cfg->ref, tk, smp.r);
            double u = 0.0;
            status = 0;
            if (ctrl) {
                ctrl(ctx, &smp, &u, &status);
            }
            bad_u = !isfinite(u);
            if (bad_u) {
                u = 0.0;
            }
            if (cfg->act_limit > 0.0) {
                u = (u > cfg->act_limit) ? cfg->act_limit
                                         : ((u < -cfg->act_limit) ? -cfg->act_limit : u);
            }
            u_held = u;
        }
        hcmd[(uint64_t)k & (hu - 1u)] = u_held;
        hok[(uint64_t)k & (hu - 1u)] = (uint8_t)!missed;
        for (; next < nev && ev[next].off == 0.0; next++) {
            const int64_t i = ev[next].idx;
            if (hok[(uint64_t)i & (hu - 1u)] && i > applied) {
                applied = i;
                u_in = hcmd[(uint64_t)i & (hu - 1u)];
            }
        }
        if (missed) {
            sim_reference_eval(&cfg->ref, tk, smp.r);
        }
        const int stop = put_row(sink, sink_ctx, k, ncol, res, p, &smp, tk, bad_u ? NAN : u_held,
                                 u_in, status);
        if (bad_u) {
            res->status = SIM_RUN_CTRL_FAULT;
            res->t_end = tk;
            break;
        }

        double off = 0.0;
        for (int s = next; s <= nev; s++) {
            const double end = (s < nev) ? ev[s].off : Ts;
            const double len = end - off;
            if (len > 0.0) {
                int nsub = (int)ceil((double)cfg->substeps * len / Ts - 1e-9);
                if (nsub < 1) {
                    nsub = 1;
                }
                sim_plant_advance(p, u_in, len, nsub);
            }
            off = end;
            if (s == nev) {
                break;
            }
            const int64_t i = ev[s].idx;
            if (ev[s].what == 2) {
                double *en = hq + (size_t)((uint64_t)i & (hs - 1u)) * nc * 2;
                sim_plant_coords(p, en, en + nc);
            } else if (hok[(uint64_t)i & (hu - 1u)] && i > applied) {
                applied = i;
                u_in = hcmd[(uint64_t)i & (hu - 1u)];
            }
        }
        if (period_done(p, cfg, res, tk + Ts, stop)) {
            break;
        }
    }
    free(hq);
    free(hcmd);
    free(hok);
    return TAU_OK;
}

tau_err_t sim_run(sim_plant_t *p, const sim_run_cfg_t *cfg, sim_ctrl_fn ctrl, void *ctx,
                  double *rows, int64_t max_rows, sim_run_result_t *res)
{
    row_store_t st = {rows, max_rows};
    tau_err_t err = sim_run_sink(p, cfg, ctrl, ctx, rows ? store_row : NULL, &st, res);
    if (err == TAU_OK) {
        res->n_rows = rows ? (res->n_rows < max_rows ? res->n_rows : max_rows) : 0;
    }
    return err;
}

tau_err_t sim_run_sink(sim_plant_t *p, const sim_run_cfg_t *cfg, sim_ctrl_fn ctrl, void *ctx,
                       sim_row_fn sink, void *sink_ctx, sim_run_result_t *res)
{
    tau_err_t err = sim_run_check(cfg);
    if (err != TAU_OK) {
        return err;
    }
    res->n_missed = 0;
    if (sim_timing_active(&cfg->timing)) {
        return run_timed(p, cfg, ctrl, ctx, sink, sink_ctx, res);
    }
    const double Ts = 1.0 / cfg->rate_hz;
    const int64_t n_periods = sim_run_periods(cfg);
    const int nc = p->n_coords;
    const int ncol = sim_run_columns(p);
    const double span = encoder_span(p, cfg);

    int64_t ms, ma;
    double fs, fa;
    split_delay(cfg->sense_delay, cfg->rate_hz, &ms, &fs);
    split_delay(cfg->act_delay + (cfg->computation_delay ? Ts : 0.0), cfg->rate_hz, &ma, &fa);

    /* Sensing history: entry j holds q, q' at s_j = t_j - fs Ts; commands: entry k holds u_k. */
    const uint32_t hs = ring_size(ms + 2), hu = ring_size(ma + 2);
    double *hq = malloc(sizeof(double) * hs * (size_t)nc * 2u);
    double *hcmd = malloc(sizeof(double) * hu);
    if (!hq || !hcmd) {
        free(hq);
        free(hcmd);
        return TAU_ERR_CAPACITY;
    }
    double q0[SIM_MAX_COORDS], qd0[SIM_MAX_COORDS];
    sim_plant_coords(p, q0, qd0);
    history_fill(hq, hs, nc, q0, qd0);
    for (uint32_t j = 0; j < hu; j++) {
        hcmd[j] = 0.0;
    }

    /* Split points inside a period, sorted. */
    split_t sp[2];
    int nsp = 0;
    if (fa > 0.0) {
        sp[nsp++] = (split_t){fa * Ts, 1};
    }
    if (fs > 0.0) {
        sp[nsp++] = (split_t){(1.0 - fs) * Ts, 2};
    }
    if (nsp == 2 && sp[1].off < sp[0].off) {
        split_t t = sp[0];
        sp[0] = sp[1];
        sp[1] = t;
    }

    sim_rng_t rng;
    sim_rng_seed(&rng, cfg->seed);
    sim_sample_t smp;
    memset(&smp, 0, sizeof(smp));
    smp.n = nc;
    smp.quantized = cfg->encoder_cpr > 0.0;

    res->status = SIM_RUN_OK;
    res->n_rows = 0;
    res->t_end = 0.0;
    for (int64_t k = 0; k < n_periods; k++) {
        const double tk = (double)k * Ts;
        if (fs == 0.0) { /* s_k = t_k: record before the period */
            double *e = hq + (size_t)((uint64_t)k & (hs - 1u)) * nc * 2;
            sim_plant_coords(p, e, e + nc);
        }
        /* 1. Sample s_{k - ms}; indices <= 0 are the initial state (pre-filled). */
        const int64_t j = k - ms;
        const double *e = (j >= 0) ? hq + (size_t)((uint64_t)j & (hs - 1u)) * nc * 2 : NULL;
        take_sample(&smp, e ? e : NULL, q0, qd0, cfg, span, &rng);
        smp.k = k;
        smp.t = tk;
        sim_reference_eval(&cfg->ref, tk, smp.r);

        /* 2. Compute. */
        double u = 0.0;
        uint32_t status = 0;
        if (ctrl) {
            ctrl(ctx, &smp, &u, &status);
        }
        const int bad_u = !isfinite(u);
        if (bad_u) {
            u = 0.0;
        }
        if (cfg->act_limit > 0.0) {
            u = (u > cfg->act_limit) ? cfg->act_limit : ((u < -cfg->act_limit) ? -cfg->act_limit : u);
        }
        hcmd[(uint64_t)k & (hu - 1u)] = u;

        /* 3. Inputs on the two sides of the switching instant. */
        const int64_t i0 = k - ma - 1, i1 = k - ma;
        const double u_before = (fa > 0.0) ? ((i0 >= 0) ? hcmd[(uint64_t)i0 & (hu - 1u)] : 0.0)
                                           : ((i1 >= 0) ? hcmd[(uint64_t)i1 & (hu - 1u)] : 0.0);
        const double u_after = (i1 >= 0) ? hcmd[(uint64_t)i1 & (hu - 1u)] : 0.0;

        const int stop = put_row(sink, sink_ctx, k, ncol, res, p, &smp, tk, bad_u ? NAN : u,
                                 u_before, status);
        if (bad_u) {
            res->status = SIM_RUN_CTRL_FAULT;
            res->t_end = tk;
            break;
        }

        /* 4. Integrate piecewise over the period. */
        double off = 0.0, uin = u_before;
        for (int s = 0; s <= nsp; s++) {
            const double end = (s < nsp) ? sp[s].off : Ts;
            const double len = end - off;
            if (len > 0.0) {
                int nsub = (int)ceil((double)cfg->substeps * len / Ts - 1e-9);
                if (nsub < 1) {
                    nsub = 1;
                }
                sim_plant_advance(p, uin, len, nsub);
            }
            off = end;
            if (s < nsp) {
                if (sp[s].what == 1) {
                    uin = u_after;
                } else { /* s_{k+1} = t_{k+1} - fs Ts lies here */
                    double *en = hq + (size_t)((uint64_t)(k + 1) & (hs - 1u)) * nc * 2;
                    sim_plant_coords(p, en, en + nc);
                }
            }
        }
        if (period_done(p, cfg, res, tk + Ts, stop)) {
            break;
        }
    }
    free(hq);
    free(hcmd);
    return TAU_OK;
}
