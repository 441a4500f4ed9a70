"""Simulator benchmark (make bench-sim): throughput per shipped scenario, and a jitcdde peer.

1. Throughput. Every closed-loop scenario in scenarios/ is run through tauctl.simulate at a 1 kHz
   loop (the scenario's other settings kept, sub-steps included), best of REPEATS runs. Reported:
   simulated seconds per wall second of the native loop (``realtime``), the same per CPU second
   of the calling thread (``realtime_cpu``: what an idle core gives; the build machine is shared),
   and per wall second of the whole simulate() call including the quantizer and Python
   (``realtime_total``). A scenario whose sampled loop is unstable at 1 kHz stops at its
   divergence bound; its throughput is over the time it did simulate, and it is marked.

2. Peer. The same closed loop of szaksz2021-pd-stable (two-mass arm, delayed PD with tanh
   saturation, Eqs. 1-3) -- started from a 10 mm offset instead of the step so that the delay
   equation has a smooth constant past -- is integrated by jitcdde (the continuous DDE, adaptive
   Bogacki-Shampine with Hermite interpolation of the past) and by tauctl sim (the sampled-data
   loop at the scenario's 10 kHz with the firmware PD). Each integrates its own model, so each is
   scored against its own fine-step reference: tauctl sim at 256 sub-steps per period, jitcdde at
   atol = rtol = 1e-15. For each sub-step count of ours, the loosest jitcdde tolerance whose error
   is at most ours is found and the integration wall times are compared (jitcdde's C compilation
   and our library load excluded, both reported). The distance between the two models'
   trajectories (sampling, ZOH, fixed point) is reported for information.

Writes JSON {"sim": {...}} to --out.
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import json
import math
import os
import sys
import tempfile
import time
import warnings
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "host"))

from tauctl import scenario  # noqa: E402
from tauctl import simulate as S  # noqa: E402
from tauctl.native import load_library  # noqa: E402
from tauctl.quantize import quantize  # noqa: E402

REPEATS = 3
RATE = 1000.0
TARGET_REALTIME = 2000.0
TARGET_PEER = 10.0
PEER = "szaksz2021-pd-stable"
OUR_SUBSTEPS = (1, 2, 4, 16)
REF_SUBSTEPS = 256
JIT_TOLS = (1e-6, 1e-8, 1e-10, 1e-11, 1e-12, 1e-13, 1e-14)
JIT_REF_TOL = 1e-15
SAMPLE_DT = 0.01  # [s] error sampling grid (jitcdde output points)


def throughput(paths: list[Path]) -> dict:
    out: dict[str, dict] = {}
    for p in paths:
        scn = scenario.load(p)
        if scn.kind != "closed_loop":
            continue
        scn = scenario.with_rate(scn, RATE)
        best = None
        for _ in range(REPEATS):
            t0 = time.perf_counter()
            r = S.simulate(scn, quantize(scn))
            total = time.perf_counter() - t0
            cand = (r.wall_s, r.cpu_s, total, r)
            if best is None or cand[0] < best[0]:
                best = (r.wall_s, r.cpu_s, min(total, best[2]) if best else total, r)
        wall, cpu, total, r = best
        out[scn.name] = {
            "rate_hz": RATE,
            "substeps": scn.sim.substeps,
            "plant": scn.plant.model,
            "controller": scn.controller.kind,
            "status": r.status,
            "sim_s": r.t_end,
            "periods": int(r.data.shape[0]),
            "wall_s": wall,
            "cpu_s": cpu,
            "realtime": r.t_end / wall,
            "realtime_cpu": r.t_end / cpu if cpu > 0 else None,
            "realtime_total": r.t_end / total,
            "ns_per_period_cpu": 1e9 * cpu / max(1, r.data.shape[0]),
        }
        print(
            f"  {scn.name:34s} {r.status:9s} {r.t_end / wall:8.0f}x wall  "
            f"{r.t_end / cpu:8.0f}x cpu  ({scn.sim.substeps} sub-steps)",
            file=sys.stderr,
        )
    return out


@contextlib.contextmanager
def _in_tempdir():
    """jitcdde compiles through setuptools in the current directory, which must not be the repo
    (its pyproject.toml is not a setup script)."""
    old = os.getcwd()
    with tempfile.TemporaryDirectory(prefix="bench-jitcdde-") as d:
        os.chdir(d)
        try:
            yield d
        finally:
            os.chdir(old)


def peer() -> dict:
    scn0 = scenario.load(ROOT / "scenarios" / f"{PEER}.toml")
    x0 = -0.01
    scn = dataclasses.replace(
        scn0,
        reference=scenario.Reference(kind="none"),
        initial=scenario.Initial(q=(x0, x0), qd=(0.0, 0.0)),
    )
    p, c = scn.plant.params, scn.controller.params
    T = scn.sim.duration
    grid = np.arange(SAMPLE_DT, T + 1e-12, SAMPLE_DT)

    # ---- ours
    t_lib = time.perf_counter()
    load_library()
    t_lib = time.perf_counter() - t_lib
    cfg = quantize(scn)
    ref = S.simulate(scn, cfg, substeps=REF_SUBSTEPS)
    ti = np.rint(grid * scn.loop.rate).astype(int)
    ti = ti[ti < ref.data.shape[0]]
    x_ref = ref.col("x1")
    ours = {}
    for sub in OUR_SUBSTEPS:
        runs = [S.simulate(scn, cfg, substeps=sub) for _ in range(REPEATS)]
        r = min(runs, key=lambda x: x.wall_s)
        err = float(np.max(np.abs(r.col("x1") - x_ref)))
        ours[sub] = {
            "substeps": sub,
            "wall_s": r.wall_s,
            "cpu_s": min(x.cpu_s for x in runs),
            "err_max_m": err,
            "err_on_grid_m": float(np.max(np.abs(r.col("x1")[ti] - x_ref[ti]))),
            "status": r.status,
        }

    # ---- jitcdde
    warnings.simplefilter("ignore")
    import symengine as se
    from jitcdde import jitcdde, t, y

    m1, m2, k = p["m1"], p["m2"], p["k"]
    Kp, Kd, tau, Q = c["kp"], c["kd"], c["tau"], c["Q"]
    if c["saturation"] == "tanh":
        F = Q * se.tanh((-Kp * y(0, t - tau) - Kd * y(1, t - tau)) / Q)
    else:
        raise SystemExit(f"{PEER}: the peer model is written for the tanh saturation")
    f = [y(1), (-k * (y(0) - y(2)) + F) / m1, y(3), k * (y(0) - y(2)) / m2]
    with _in_tempdir():
        t_comp = time.perf_counter()
        dde = jitcdde(f, verbose=False)
        dde.compile_C(verbose=False)
        t_comp = time.perf_counter() - t_comp

        def run(tol: float) -> tuple[float, float, np.ndarray]:
            dde.set_integration_parameters(atol=tol, rtol=tol, first_step=1e-6, min_step=1e-13)
            dde.constant_past([x0, 0.0, x0, 0.0], time=0.0)
            dde.adjust_diff()
            w0, c0 = time.perf_counter(), time.process_time()
            out = np.array([dde.integrate(tt) for tt in grid])
            return time.perf_counter() - w0, time.process_time() - c0, out[:, 0]

        _, _, j_ref = run(JIT_REF_TOL)
        jit = {}
        for tol in JIT_TOLS:
            best = min((run(tol) for _ in range(REPEATS)), key=lambda a: a[0])
            jit[tol] = {
                "tol": tol,
                "wall_s": best[0],
                "cpu_s": best[1],
                "err_max_m": float(np.max(np.abs(best[2] - j_ref))),
            }
    n = min(len(j_ref), len(ti))
    model_gap = float(np.max(np.abs(j_ref[:n] - x_ref[ti[:n]])))

    # ---- matched accuracy
    matched = []
    for sub, o in ours.items():
        ok = [j for j in jit.values() if j["err_max_m"] <= o["err_on_grid_m"]]
        reached = bool(ok)
        j = max(ok, key=lambda a: a["tol"]) if ok else min(jit.values(), key=lambda a: a["tol"])
        matched.append(
            {
                "substeps": sub,
                "ours_err_m": o["err_on_grid_m"],
                "ours_wall_s": o["wall_s"],
                "ours_cpu_s": o["cpu_s"],
                "jitcdde_tol": j["tol"],
                "jitcdde_err_m": j["err_max_m"],
                "jitcdde_wall_s": j["wall_s"],
                "jitcdde_cpu_s": j["cpu_s"],
                "jitcdde_reached_our_accuracy": reached,
                "ratio_wall": j["wall_s"] / o["wall_s"],
                "ratio_cpu": j["cpu_s"] / o["cpu_s"] if o["cpu_s"] > 0 else None,
            }
        )
    head = next(m for m in matched if m["substeps"] == scn.sim.substeps)
    for m in matched:
        print(
            f"  peer: {m['substeps']:3d} sub-steps err {m['ours_err_m']:.2e} m in "
            f"{1e3 * m['ours_wall_s']:.2f} ms; jitcdde tol {m['jitcdde_tol']:.0e} err "
            f"{m['jitcdde_err_m']:.2e} m in {1e3 * m['jitcdde_wall_s']:.2f} ms -> "
            f"{m['ratio_wall']:.1f}x",
            file=sys.stderr,
        )
    return {
        "scenario": PEER,
        "modification": f"reference none, initial q = ({x0}, {x0}) m (smooth constant past)",
        "rate_hz": scn.loop.rate,
        "sim_s": T,
        "reference": {
            "ours": f"{REF_SUBSTEPS} sub-steps per period",
            "jitcdde": f"atol = rtol = {JIT_REF_TOL:g}",
        },
        "error_grid_s": SAMPLE_DT,
        "ours": list(ours.values()),
        "jitcdde": list(jit.values()),
        "matched": matched,
        "headline": {
            "substeps": head["substeps"],
            "ratio_wall": head["ratio_wall"],
            "ratio_cpu": head["ratio_cpu"],
            "ours_err_m": head["ours_err_m"],
            "jitcdde_err_m": head["jitcdde_err_m"],
            "jitcdde_tol": head["jitcdde_tol"],
            "jitcdde_reached_our_accuracy": head["jitcdde_reached_our_accuracy"],
        },
        "excluded": {"jitcdde_compile_s": t_comp, "library_load_s": t_lib},
        "model_gap_m": model_gap,
        "model_gap_note": "max |x1| difference, sampled-data firmware loop vs continuous DDE",
    }


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", required=True)
    ap.add_argument("--scenarios", default=str(ROOT / "scenarios"))
    ap.add_argument("--no-peer", action="store_true")
    args = ap.parse_args()
    paths = sorted(Path(args.scenarios).glob("*.toml"))
    print(f"bench-sim: throughput at 1 kHz (best of {REPEATS})", file=sys.stderr)
    tp = throughput(paths)
    rt = [v["realtime"] for v in tp.values()]
    rtc = [v["realtime_cpu"] for v in tp.values() if v["realtime_cpu"]]
    res: dict = {
        "load_average_1min": os.getloadavg()[0],
        "cpus": os.cpu_count(),
        "note": "realtime = simulated s per wall s of the native loop (best of 3); realtime_cpu = "
        "per CPU s of the thread (the build machine is shared: wall varies with its load); a "
        "'diverged' scenario (its sampled loop is unstable at 1 kHz) stopped at its bound and its "
        "figure covers the time it ran",
        "scenarios": tp,
        "min_realtime": min(rt) if rt else None,
        "min_realtime_cpu": min(rtc) if rtc else None,
        "target_realtime": TARGET_REALTIME,
        "below_target": sorted(k for k, v in tp.items() if v["realtime"] < TARGET_REALTIME),
        "below_target_cpu": sorted(
            k for k, v in tp.items() if (v["realtime_cpu"] or 0) < TARGET_REALTIME
        ),
    }
    if not args.no_peer:
        print("bench-sim: jitcdde peer", file=sys.stderr)
        res["peer_jitcdde"] = peer()
        res["peer_jitcdde"]["target_ratio"] = TARGET_PEER
    from tauctl.output import write_text

    write_text(args.out, json.dumps({"sim": res}, indent=2, default=_json) + "\n", "--out")
    print(f"bench-sim: wrote {args.out}", file=sys.stderr)
    return 0


def _json(o):
    if isinstance(o, float) and not math.isfinite(o):
        return None
    raise TypeError(type(o))


if __name__ == "__main__":
    sys.exit(main())
