"""``tauctl design SCENARIO``: the law's gains (and delay) that maximise the decay rate.

Minimises the spectral abscissa of the scenario's closed loop over ``--free`` parameters, first
on the continuous DDE, then on the firmware's sampled loop with quantized gains and integer
delays (:mod:`tauctl.design`). Prints both optima, the optimum's active roots and the design's
checks; ``--out`` writes the designed scenario (only when every check passes). ``--json`` prints
the whole result with each start's iterate history. Exit status: 0 when the checks pass, 1 when
one fails, 2 on bad input or when no stabilising point is found.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

from ..errors import ScenarioError
from . import _args as A

__all__ = ["add_subparser", "run"]


def add_subparser(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "design",
        help="gains (and delay) of the scenario's law that maximise the decay rate, for the "
        "firmware",
        description=__doc__.splitlines()[0],
    )
    p.add_argument("scenario", metavar="SCENARIO", help="scenario TOML file")
    p.add_argument(
        "--free",
        metavar="P,Q,...",
        help="parameters to design (default: the law's gains, and PR's tau / PID+TDF's T); "
        "vectors by name (f) or entry (f[1])",
    )
    p.add_argument(
        "--objective",
        choices=("decay", "robust"),
        default="decay",
        help="decay: minimise the spectral abscissa (default); robust: minimise Ms among "
        "stabilising points",
    )
    p.add_argument("--ms-max", type=A.number(1.0, lo_open=True), metavar="X",
                   help="constraint: Ms <= X on the Nyquist (> 1)")
    p.add_argument(
        "--delay-margin", type=A.nonneg, metavar="Y", help="constraint: delay margin >= Y [s]"
    )
    p.add_argument(
        "--decay-min",
        type=A.finite,
        metavar="S",
        help="with --objective robust: constraint abscissa <= -S [1/s]",
    )
    p.add_argument(
        "--bound",
        action="append",
        default=[],
        metavar="NAME=LO:HI",
        help="bounds of a free parameter in the scenario's units (repeatable)",
    )
    p.add_argument(
        "--within",
        type=A.number(1.0, lo_open=True),
        metavar="F",
        help="every free parameter within a factor F of the scenario's value",
    )
    p.add_argument("--starts", type=A.integer(1, 1000), default=4,
                   help="number of starts (default 4)")
    p.add_argument("--seed", type=A.integer(0, 2**32 - 1), default=1,
                   help="seed of the random starts (default 1)")
    p.add_argument(
        "--spread", type=A.number(1.0, lo_open=True), default=3.0,
        help="random starts within this factor (> 1, default 3)",
    )
    p.add_argument("--workers", type=A.integer(1, 1024),
                   help="processes (default: the machine's cores)")
    p.add_argument("--out", type=A.output, metavar="FILE", help="write the designed scenario here")
    p.add_argument("--json", action="store_true", help="print JSON (with the iterate history)")
    p.set_defaults(func=run)


def _bounds(items: list[str]) -> dict[str, tuple[float, float]]:
    out = {}
    for item in items:
        name, sep, rng = item.partition("=")
        lo, sep2, hi = rng.partition(":")
        try:
            a = float(lo) if lo.strip() else -math.inf
            b = float(hi) if hi.strip() else math.inf
        except ValueError:
            a = b = math.nan
        if not sep or not sep2 or not name or math.isnan(a) or math.isnan(b) or not a < b:
            raise ScenarioError("--bound", "NAME=LO:HI with LO < HI", item)
        out[name.strip()] = (a, b)
    return out


def _fmt_root(r: dict) -> str:
    im = r["im"]
    z = f"{r['re']:.6f}" + (f" {'+' if im >= 0 else '-'} {abs(im):.4f}j" if im else "")
    return z + (f" (x{r['multiplicity']})" if r["multiplicity"] > 1 else "")


def run(args: argparse.Namespace) -> int:
    from ..design import design, write_design
    from ..scenario import load

    if args.out is not None:
        from ..output import check_output

        check_output(args.out, "--out")  # before the work, not after
    sc = load(args.scenario)
    d = design(
        sc,
        args.free,
        objective=args.objective,
        ms_max=args.ms_max,
        delay_margin_min=args.delay_margin,
        decay_min=args.decay_min,
        bounds=_bounds(args.bound),
        within=args.within,
        starts=args.starts,
        seed=args.seed,
        spread=args.spread,
        workers=args.workers,
        progress=not args.json,
    )
    wrote = None
    if args.out and d.passed:
        wrote = write_design(d, Path(args.scenario).read_text(encoding="utf-8"), args.out)
    res = d.as_dict(history=True)
    if args.json:
        res["written"] = str(wrote) if wrote else None
        print(json.dumps(res, indent=2, default=float))
        return 0 if d.passed else 1
    lab = d.labels
    units = {fp.label: (" s" if fp.is_delay else "") for fp in d.free}

    def params(vals) -> str:
        return ", ".join(f"{k} = {v:.9g}{units[k]}" for k, v in zip(lab, vals, strict=True))

    cont = res["continuous"]
    print(
        f"design: {sc.name} ({sc.controller.kind}), free {', '.join(lab)}; objective "
        f"{d.objective}; {len(d.starts)} starts"
    )
    print(f"  continuous optimum: {params(d.continuous_params)}")
    print(f"    abscissa {d.continuous_abscissa:.7g} 1/s (true rightmost root)")
    print(
        f"    active roots: {', '.join(_fmt_root(r) for r in cont['active_roots'])}; "
        f"multiplicity {d.active_multiplicity}"
    )
    best = d.continuous_abscissa
    close = sum(1 for s in d.starts if abs(s.abscissa - best) <= 1e-3 * max(1.0, abs(best)))
    print(f"    starts within 0.1 % of it: {close} of {len(d.starts)}")
    for s in d.starts:
        print(f"      start {s.index}: abscissa {s.abscissa:.7g} ({s.nfev} evaluations)")
    rate = sc.loop.rate
    nd = ", ".join(
        f"{fp.label} = {round(v * rate)} samples"
        for fp, v in zip(d.free, d.sampled_params, strict=True)
        if fp.is_delay
    )
    print(
        f"  sampled optimum at {rate:g} Hz: {params(d.sampled_params)}" + (f" ({nd})" if nd else "")
    )
    print(
        f"  design (quantized gains, integer delays): sampled abscissa "
        f"{d.sampled_abscissa:.7g} 1/s, continuous {d.design_continuous_abscissa:.7g} 1/s"
    )
    for text, ok, detail in d.checks:
        print(f"  [{'PASS' if ok else 'FAIL'}] {text}: {detail}")
    if wrote:
        print(f"  wrote {wrote}")
    elif args.out:
        print(f"  not written: a check failed ({args.out})", file=sys.stderr)
    return 0 if d.passed else 1
