"""``tauctl spectrum FILE``: rightmost characteristic roots of a scenario's closed loop.

Output (``--json``): ``{"roots": [{"re", "im", "multiplicity", "residual", ...}, ...],
"certificate": {...}, "model": ..., "scenario": ...}``, roots sorted by descending real part
(rightmost first; a conjugate pair lists +im first). ``--model continuous`` is the DDE of
:mod:`tauctl.models` (certified by the argument principle), ``--model sampled`` the exact
sampled-data loop of :mod:`tauctl.sampled` at the scenario's rate (a finite eigenproblem).
"""

from __future__ import annotations

import argparse
import json
import sys

from . import _args as A

__all__ = ["add_subparser", "run"]


def add_subparser(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "spectrum",
        help="rightmost characteristic roots of a scenario (continuous DDE or sampled loop)",
        description=__doc__.splitlines()[0],
    )
    p.add_argument("file", metavar="FILE", help="scenario TOML file")
    p.add_argument("--json", action="store_true", help="print JSON")
    p.add_argument(
        "--min-re",
        type=A.finite,
        default=None,
        metavar="X",
        help="report every root with Re s >= X [1/s] (default: the rightmost --count roots)",
    )
    p.add_argument(
        "--model",
        choices=("continuous", "sampled"),
        default="continuous",
        help="continuous DDE (default) or exact sampled-data loop at the scenario's rate",
    )
    p.add_argument(
        "--count",
        type=A.integer(1, 100_000),
        default=None,
        metavar="N",
        help="at most the N rightmost roots, counted with multiplicity (default 10 when "
        "--min-re is not given)",
    )
    p.add_argument(
        "--sampling-delay",
        action="store_true",
        help="continuous model: add the computation delay + Ts/2 of the sampled loop",
    )
    p.add_argument(
        "--memory-budget",
        default=None,
        metavar="SIZE",
        help="refuse an analysis that would need more memory than SIZE (bytes, or 512M, 2G; "
        "default 2G or $TAUCTL_MEMORY_BUDGET)",
    )
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from ..budget import limit, parse_size
    from ..models import closed_loop
    from ..scenario import load
    from ..spectrum import rightmost_roots

    cap = None if args.memory_budget is None else parse_size(args.memory_budget, "--memory-budget")
    sc = load(args.file)
    count = args.count if (args.count is not None or args.min_re is not None) else 10
    with limit(cap):
        if args.model == "sampled":
            from ..quantize import quantize
            from ..sampled import sampled_spectrum

            spec = sampled_spectrum(sc, quantize(sc), min_re=args.min_re, count=count)
            out = spec.as_dict()
        else:
            dde = closed_loop(sc, sampling_delay=args.sampling_delay)
            spec = rightmost_roots(dde, min_re=args.min_re, count=count)
            out = spec.as_dict()
    out = {"scenario": sc.name, "model": args.model, **out}
    if args.json:
        json.dump(out, sys.stdout, indent=2)
        sys.stdout.write("\n")
    else:
        _print_table(out)
    if not out["certificate"].get("ok", True):
        print(f"warning: certificate not closed: {out['certificate']['note']}", file=sys.stderr)
    return 0


def _print_table(out: dict) -> None:
    print(f"{out['scenario']}: {out['model']} model, rightmost first")
    print(f"  {'Re [1/s]':>18} {'Im [rad/s]':>18} {'mult':>4} {'residual':>10}")
    for r in out["roots"]:
        print(f"  {r['re']:18.10g} {r['im']:18.10g} {r['multiplicity']:4d} {r['residual']:10.2e}")
    c = out["certificate"]
    if out["model"] == "continuous":
        x0, x1, y0, y1 = c["region"]
        state = "ok" if c["ok"] else "NOT closed"
        print(
            f"  certificate {state}: {c['count']} roots (argument principle) in "
            f"[{x0:.6g}, {x1:.6g}] x [{y0:.6g}, {y1:.6g}], {c['found']} found"
        )
    elif "deadbeat" in c:
        print(
            f"  finite eigenproblem of size {c['size']} ({c['deadbeat']} deadbeat), Ts = "
            f"{c['Ts']:g} s"
        )
    else:
        state = "ok" if c["ok"] else "NOT closed"
        print(
            f"  certificate {state}: {c['count']} eigenvalues of the size-{c['size']} map "
            f"(argument principle) outside |z| = exp({c['min_re']:.6g} Ts), {c['found']} found, "
            f"Ts = {c['Ts']:g} s"
        )
