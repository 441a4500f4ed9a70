"""``tauctl tune pr``: maximal-decay-rate PR tuning and sigma-stability boundaries."""

from __future__ import annotations

import argparse
import json

from ..errors import ModelError
from . import _args as A

__all__ = ["add_subparser"]

_FLOATS = A.numbers()


def add_subparser(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser("tune", help="controller tuning (PR: maximal decay rate)")
    sub = p.add_subparsers(dest="tune_kind", metavar="KIND", required=True)
    pr = sub.add_parser(
        "pr",
        help="proportional-retarded tuning (Ochoa-Ortega 2019, Propositions 1-2)",
        description=(
            "sigma*, tau*, kr* placing a triple root at -sigma* for "
            "Q(s) = p(s) + kr q(s) e^{-s tau}; "
            "p, q from the PR law on a chain of integrators (--kp, --alpha1, --alpha2, --alpha) or "
            "given directly (--p, --q). Also the sigma-stability boundaries in (tau, kr)."
        ),
    )
    pr.add_argument("--kp", type=A.finite, help="proportional gain kp")
    pr.add_argument("--alpha1", type=A.finite, help="gain on e3 (Eq. 42)")
    pr.add_argument("--alpha2", type=A.finite, help="gain on e4 (Eq. 42)")
    pr.add_argument(
        "--alpha", type=_FLOATS,
        help="comma-separated alpha_1..alpha_{n-2} for a chain of n integrators (Eq. 4); "
        "overrides --alpha1/--alpha2",
    )
    pr.add_argument("--p", type=_FLOATS,
                    help="p(s) coefficients, highest power first (general form)")
    pr.add_argument("--q", type=_FLOATS,
                    help="q(s) coefficients, highest power first (general form)")
    pr.add_argument("--sigma", type=A.numbers(lo=0.0), default="2,6,12",
                    help="decay rates for the boundaries [1/s] (>= 0)")
    pr.add_argument("--kr", type=A.finite, help="kr at which to list boundary delays "
                    "(default kr*)")
    pr.add_argument("--tau-max", type=A.seconds,
                    help="largest delay considered [s] (default 5 tau*)")
    pr.add_argument(
        "--count", type=A.integer(0, 10_000), default=5,
        help="rightmost roots to list (spectrum engine)",
    )
    pr.add_argument("--out", type=A.output, help="write a (tau, kr) chart per sigma (PNG + CSV) "
                    "into this folder (created if missing; its parent must exist)")
    pr.add_argument("--grid", type=A.integer(8, 2000), default=101,
                    help="chart grid points per axis (8..2000)")
    pr.add_argument("--json", action="store_true", help="print JSON")
    pr.set_defaults(func=_run_pr)
    p.set_defaults(func=lambda args: (p.print_help(), 2)[1])


def _polys(args: argparse.Namespace):
    from ..tune_pr import pr_chain_polynomials

    if args.p or args.q:
        if not (args.p and args.q):
            raise ModelError("--p and --q: give both polynomials")
        return args.p, args.q, "general"
    if args.kp is None:
        raise ModelError("--kp: required (or give --p and --q)")
    if args.alpha:
        alphas = args.alpha
    else:
        if args.alpha1 is None or args.alpha2 is None:
            raise ModelError(
                "--alpha1, --alpha2: required for the flexible-joint chain (or --alpha)"
            )
        alphas = [args.alpha1, args.alpha2]
    p, q = pr_chain_polynomials(args.kp, alphas)
    return p.tolist(), q.tolist(), f"chain of {len(alphas) + 2} integrators"


def _run_pr(args: argparse.Namespace) -> int:
    with A.renamed("delay", "--tau-max"):
        return _pr(args)


def _pr(args: argparse.Namespace) -> int:
    from ..charts import write_chart
    from ..output import output_dir
    from ..tune_pr import pr_chart, tau_intervals, tune_pr

    if args.out:
        output_dir(args.out, "--out")  # refuse a bad folder before the work, not after
    import numpy as np

    p, q, form = _polys(args)
    inputs = "--p, --q" if form == "general" else "--kp, --alpha1, --alpha2 (or --alpha)"
    try:
        with np.errstate(all="ignore"):
            res = tune_pr(p, q, spectrum_count=args.count)
    except (np.linalg.LinAlgError, FloatingPointError, OverflowError) as exc:
        raise ModelError(f"{inputs}: the tuning fails numerically for p = {p}, q = {q} "
                         f"({exc}); use gains of a sensible magnitude") from exc
    sigmas = args.sigma
    kr = res.kr if args.kr is None else args.kr
    tau_max = 5 * res.tau if args.tau_max is None else args.tau_max
    bounds = []
    for sg in sigmas:
        crossings, intervals = tau_intervals(p, q, sg, kr, tau_max)
        bounds.append(
            {
                "sigma": sg,
                "kr": kr,
                "crossings": [{"tau": t, "omega": w} for t, w in crossings],
                "intervals": [
                    {
                        "tau_lo": iv.tau_lo,
                        "tau_hi": iv.tau_hi,
                        "roots_right_of_minus_sigma": iv.count,
                    }
                    for iv in intervals
                ],
                "sigma_stable": [[iv.tau_lo, iv.tau_hi] for iv in intervals if iv.count == 0],
            }
        )
    charts = {}
    for sg in sigmas if args.out else ():
        ch = pr_chart(
            p,
            q,
            sg,
            (0.0, min(tau_max, 3 * res.tau)),
            (0.0, 2.0 * max(res.kr, kr)),
            n=args.grid,
            progress=not args.json,
            marks={"(tau*, kr*)": (res.tau, res.kr)},
        )
        charts[f"sigma={sg:g}"] = {**write_chart(ch, args.out), **ch.summary()}
    out = {"form": form, "p": list(p), "q": list(q), "design": res.to_dict(), "boundaries": bounds}
    if charts:
        out["charts"] = charts
    if args.json:
        print(json.dumps(out, indent=2))
        return 0
    d = res
    print(f"PR tuning ({form}): p = {p}, q = {q}")
    print(f"  sigma* = {d.sigma:.9g} 1/s   tau* = {d.tau:.9g} s   kr* = {d.kr:.9g}")
    print(
        f"  root at -sigma*: multiplicity {d.multiplicity}; dominant: {d.dominant} "
        f"(roots right of -sigma*+{d.eps:.3g}: {d.count_right_of_minus_sigma_plus_eps}, "
        f"of -sigma*-{d.eps:.3g}: {d.count_right_of_minus_sigma_minus_eps})"
    )
    for r in d.rightmost:
        print(f"    {r['re']:+.6f} {r['im']:+.6f}j  x{r['multiplicity']}")
    for b in bounds:
        stable = ", ".join(f"[{lo:.6g}, {hi:.6g})" for lo, hi in b["sigma_stable"]) or "none"
        print(f"  sigma = {b['sigma']:g}, kr = {b['kr']:.6g}: sigma-stable tau in {stable}")
    for k, v in charts.items():
        print(f"  chart {k}: {v['png']}")
    return 0
