"""Jitter check (make jitter-check, part of make bench): every shipped stable scenario stays stable
with actuation jitter at 0.9 x its jitter margin, over --runs seeded simulator runs each.

For each closed-loop scenario in scenarios/ whose firmware sampled loop is stable and which is
expected to settle ([verify] expect = "settle" or "non_robust"), the jitter margin J of the loop
as implemented is computed (tauctl.timing.margins, the Kao-Lincoln small-gain bound on the linear
loop); then the native firmware loop runs in the linear regime the bound covers
(tauctl.verify.linear_regime: ideal sensor, small amplitude; --as-stated runs the scenario with
its encoder, limits and amplitude instead) with ``[timing] act_jitter = 0.9 J`` and timing seeds
0 .. runs-1 on a
Dask LocalCluster (2 workers, tasks of 25 runs). A run passes when it does not diverge and its
response decays: the tracked output's excursion from its target over the last quarter of the run
is at most half of that over the first quarter, or within two encoder counts. How many runs also
settle within the run (2 % band, as tauctl verify judges it) is reported. Exit status 1 if any
run fails.

Writes JSON {"jitter_check": {...}} to --out.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import logging
import math
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "host"))

from tauctl import scenario  # noqa: E402
from tauctl.quantize import quantize  # noqa: E402
from tauctl.sampled import sampled_spectrum  # noqa: E402
from tauctl.timing import margins  # noqa: E402

CHUNK = 25


def _decays(sc, res) -> bool:
    """The tracked output's excursion from its final value over the last quarter of the run is
    at most half of that over the first quarter after the manoeuvre starts, or within two
    encoder counts (a quantised loop may rest on a count-level cycle)."""
    import numpy as np
    from tauctl.simulate import coord_names

    if res.diverged:
        return False
    t = res.t
    if sc.plant.model == "flexible_joint":
        y = res.col("theta1") + res.col("theta2")
    else:
        ctl = sc.controller.params
        ch = int(ctl["channel"]) if "channel" in ctl else 0
        if "channel" not in ctl and sc.reference.kind == "none" and any(sc.initial.q):
            ch = int(np.argmax(np.abs(sc.initial.q)))
        y = res.col(coord_names(sc.plant.model, sc.plant.n_coords)[ch])
    if sc.reference.kind == "ramp":
        y = y - res.col("ref")
    ref = sc.reference
    t0 = ref.t0 if ref.kind != "none" else 0.0
    t1 = t[-1]
    if ref.kind == "rest_to_rest" and ref.hold > 0:
        t1 = min(t1, ref.t0 + ref.duration + ref.hold)
    target = ref.amplitude if ref.kind in ("step", "rest_to_rest") else 0.0
    if ref.kind in ("ramp", "square"):
        target = float(y[t <= t1][-1])
    quarter = (t1 - t0) / 4
    first = np.abs(y[(t >= t0) & (t < t0 + quarter)] - target)
    last = np.abs(y[(t >= t1 - quarter) & (t <= t1)] - target)
    counts = 0.0
    if sc.sensor.encoder_cpr > 0:
        rot = sc.plant.model in ("flexible_joint", "two_link_arm")
        counts = 2 * (2 * math.pi if rot else 1.0) / sc.sensor.encoder_cpr
    return bool(np.all(np.isfinite(y))) and (
        float(np.max(last)) <= max(0.5 * float(np.max(first)), counts)
    )


def _runs(
    path: str, jitter: float, seeds: list[int], as_stated: bool
) -> list[tuple[int, str, bool, float]]:
    from tauctl import robust
    from tauctl.simulate import simulate
    from tauctl.verify import linear_regime

    sc = scenario.load(path)
    if not as_stated:
        sc = linear_regime(sc)
    cfg = quantize(sc)
    out = []
    for seed in seeds:
        s2 = dataclasses.replace(sc, timing=scenario.Timing(act_jitter=jitter, seed=seed))
        res = simulate(s2, cfg)
        out.append((seed, res.status, _decays(s2, res), robust.settling_time(s2, res)))
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", required=True)
    ap.add_argument("--runs", type=int, default=1000)
    ap.add_argument("--fraction", type=float, default=0.9)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--only", default="", help="only the scenarios whose name contains this")
    ap.add_argument(
        "--as-stated",
        action="store_true",
        help="run the scenarios as stated (encoder, limits, full amplitude), not in the linear "
        "regime the margin covers",
    )
    args = ap.parse_args()
    from distributed import Client, LocalCluster

    t0 = time.perf_counter()
    report: dict = {
        "runs_per_scenario": args.runs,
        "fraction_of_margin": args.fraction,
        "regime": "as stated" if args.as_stated else "linear (tauctl.verify.linear_regime)",
    }
    todo = []
    for path in sorted((ROOT / "scenarios").glob("*.toml")):
        sc = scenario.load(path)
        if args.only not in path.stem:
            continue
        if sc.kind != "closed_loop" or sc.verify.expect not in ("settle", "non_robust"):
            continue
        cfg = quantize(sc)
        if not sampled_spectrum(sc, cfg, count=1).stable:
            continue
        m = margins(sc, cfg)
        if m.note:  # no margin to test against (a delay line beyond the dense analysis)
            report.setdefault("skipped", {})[sc.name] = m.note
            continue
        todo.append((sc.name, str(path), m))
    failed = 0
    with (
        LocalCluster(
            n_workers=args.workers,
            threads_per_worker=1,
            processes=True,
            dashboard_address=":0",
            silence_logs=logging.CRITICAL,
        ) as cl,
        Client(cl) as client,
    ):
        for name, path, m in todo:
            j = args.fraction * m.jitter
            seeds = list(range(args.runs))
            futs = [
                client.submit(_runs, path, j, seeds[i : i + CHUNK], args.as_stated, pure=False)
                for i in range(0, len(seeds), CHUNK)
            ]
            rows = [r for part in client.gather(futs) for r in part]
            bad = [r for r in rows if r[1] != "ok" or not r[2]]
            failed += len(bad)
            ts = [r[3] for r in rows if math.isfinite(r[3])]
            report[name] = {
                "jitter_margin_s": m.jitter,
                "delay_margin_s": m.delay if math.isfinite(m.delay) else "inf",
                "act_jitter_s": j,
                "runs": len(rows),
                "failed": len(bad),
                "failed_seeds": [r[0] for r in bad][:20],
                "settled_in_run": len(ts),
                "settling_s_max": max(ts) if ts else None,
            }
            print(
                f"jitter-check {name}: J = {m.jitter * 1e3:.4g} ms, {len(rows)} runs at "
                f"{j * 1e3:.4g} ms, {len(bad)} failed, {len(ts)} settled within the run",
                file=sys.stderr,
            )
    report["wall_s"] = time.perf_counter() - t0
    report["failed"] = failed
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps({"jitter_check": report}, indent=2) + "\n")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
