"""Design benchmark (make bench-design): time and result of tauctl design on the papers' cases,
and the tdcpy peer on the PD case.

Each case runs :func:`tauctl.design.design` as the CLI does (parallel starts on the machine's
cores). The build machine is shared, so the time is stated three ways: wall seconds, CPU
seconds of this process and its worker processes together (``cpu_s``: what the work costs),
and ``cpu_s / cores`` (``ideal_wall_s``: the wall time on idle cores). The targets
(docs/design-tools.md) are <= 60 s for 2 free parameters and <= 180 s for 4-5.

Peer: tdcpy 0.0.1 (PyPI) ``stabopt.controller_bfgs.design_bfgs`` minimises the spectral
abscissa of x' = A x + B K y(t - h) over the static gains K with scipy's L-BFGS-B. It takes the
PD loop of szaksz2021-pd-stable (y = (x1, x1'), h = tau) from the shipped gains; both optima are
evaluated with tauctl's certified engine.

The PID+TDF designs are also written (``write_design``, as ``--out`` does), read back and run
through :func:`tauctl.verify.verify_scenario`: the target of docs/design-tools.md asks that
``tauctl verify`` pass on the designed file. Its verdict, the failing checks and the notes on
the identification window are recorded with the case.

Writes JSON {"design": {...}} to --out.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
CASES = [
    # name, scenario, free, options
    ("pd_szaksz_kp_kd", "szaksz2021-pd-stable", "kp,kd", {"starts": 4}),
    ("pr_ochoa_kr_tau_6starts", "ochoa2019-pr-table1-sigma2", "kr,tau", {"starts": 6}),
    ("receptance_araujo_tc1_f_g_ms1.75", "araujo2021-tc1-k", "f,g", {"ms_max": 1.75}),
    ("pid_tdf_gupta_5_within3", "gupta2020-pid-tdf-stable", None, {"within": 3.0, "starts": 4}),
    (
        "pid_tdf_gupta_5_within3_robust_decay20",
        "gupta2020-pid-tdf-stable",
        None,
        {"within": 3.0, "starts": 4, "objective": "robust", "decay_min": 20.0},
    ),
]
#: Cases whose written design is also run through tauctl verify (the PID+TDF target asks for it).
VERIFIED = ("pid_tdf_",)


def _cpu() -> float:
    a = resource.getrusage(resource.RUSAGE_SELF)
    b = resource.getrusage(resource.RUSAGE_CHILDREN)
    return a.ru_utime + a.ru_stime + b.ru_utime + b.ru_stime


def _peer() -> dict:
    from tauctl import models, scenario
    from tauctl.design import continuous_abscissa, design

    try:
        from tdcpy.stabopt.controller_bfgs import design_bfgs
    except ImportError as exc:  # the dev extra installs it
        return {"skipped": f"tdcpy not importable ({exc})"}
    sc = scenario.load(ROOT / "scenarios" / "szaksz2021-pd-stable.toml")
    pl = models.linear_plant(sc)
    c = np.vstack([pl.Cq[0], pl.Cv[0]])
    k0 = np.array([-sc.controller["kp"], -sc.controller["kd"]]).reshape(1, 2, 1)
    t0 = time.process_time()
    sol = design_bfgs(
        np.eye(4), pl.A[:, :, None], np.array([0.0]), k0, np.array([sc.controller["tau"]]),
        pl.B, c,
    )
    t_peer = time.process_time() - t0
    kp, kd = -float(sol.x[0]), -float(sol.x[1])
    a_peer = continuous_abscissa(scenario.with_controller_params(sc, {"kp": kp, "kd": kd}))[0]
    t0 = time.process_time()
    d = design(sc, "kp,kd", starts=1, workers=1)
    t_ours = time.process_time() - t0
    return {
        "case": "szaksz2021-pd-stable, free kp, kd, from the shipped gains, one start",
        "tdcpy": {
            "method": "L-BFGS-B (scipy) on the spectral abscissa",
            "kp": kp,
            "kd": kd,
            "abscissa_reported": float(sol.fun),
            "abscissa_certified": a_peer,
            "message": str(sol.message),
            "cpu_s": t_peer,
        },
        "tauctl": {
            "method": "BFGS (weak Wolfe) + gradient sampling",
            "kp": d.continuous_params[0],
            "kd": d.continuous_params[1],
            "abscissa_certified": d.continuous_abscissa,
            "active_multiplicity": d.active_multiplicity,
            "cpu_s": t_ours,
        },
    }


def _verify_written(d, scen: str) -> dict:
    """tauctl verify on the design as --out writes it (written, then read back)."""
    from tauctl import scenario, verify
    from tauctl.design import write_design

    src = (ROOT / "scenarios" / f"{scen}.toml").read_text(encoding="utf-8")
    with tempfile.TemporaryDirectory() as tmp:
        path = write_design(d, src, Path(tmp) / f"{scen}-designed.toml")
        v = verify.verify_scenario(scenario.load(path))
    return {
        "passed": v.passed,
        "failed": [{"check": c.name, "detail": c.detail} for c in v.failures()],
        "sampled": [[z.real, z.imag] for z in v.sampled[:6]],
        "identified": [[z.real, z.imag] for z in v.identified[:6]],
        "window": [n for n in v.notes if n.startswith("identification window")],
        "wall_s": v.wall_s,
    }


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", required=True)
    ap.add_argument("--only", help="run only the case whose name contains this")
    args = ap.parse_args()
    from tauctl import scenario
    from tauctl.design import design

    cores = os.cpu_count() or 1
    out: dict = {"cores": cores, "cases": {}}
    for name, scen, free, kw in CASES:
        if args.only and args.only not in name:
            continue
        sc = scenario.load(ROOT / "scenarios" / f"{scen}.toml")
        c0, w0 = _cpu(), time.perf_counter()
        d = design(sc, free, **kw)
        cpu, wall = _cpu() - c0, time.perf_counter() - w0
        nfree = len(d.free)
        limit = 60.0 if nfree <= 2 else 180.0
        out["cases"][name] = {
            "free": d.labels,
            "wall_s": wall,
            "cpu_s": cpu,
            "ideal_wall_s": cpu / cores,
            "target_s": limit,
            "within_target_ideal": cpu / cores <= limit,
            "continuous_abscissa": d.continuous_abscissa,
            "sampled_abscissa": d.sampled_abscissa,
            "design_continuous_abscissa": d.design_continuous_abscissa,
            "active_multiplicity": d.active_multiplicity,
            "ms": d.ms,
            "passed": d.passed,
            "starts": len(d.starts),
            "evaluations": sum(s.nfev for s in d.starts),
        }
        if name.startswith(VERIFIED) and d.passed:
            out["cases"][name]["verify"] = _verify_written(d, scen)
        print(f"bench-design: {name}: {json.dumps(out['cases'][name])}", file=sys.stderr)
    if not args.only or "peer" in args.only:
        out["peer_tdcpy"] = _peer()
    Path(args.out).write_text(json.dumps({"design": out}, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
