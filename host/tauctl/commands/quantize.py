"""``tauctl quantize``: physical gains + loop rate -> firmware fixed-point config (JSON, C)."""

from __future__ import annotations

import argparse
import json

from . import _args as A

__all__ = ["add_subparser"]

_RANGES = A.numbers(lo=0.0, lo_open=True)


def add_subparser(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "quantize",
        help="quantize a scenario's controller into the firmware's fixed-point config",
        description=(
            "Scaled gains {m, s} on each controller's common grid, integer delays, Q31 limits and "
            "signal full scales, with each gain's quantization error and the spectrum shift it "
            "causes. Writes a JSON config (--out) and a C header (--header); see "
            "docs/fixed-point.md."
        ),
    )
    p.add_argument("scenario", help="scenario TOML")
    p.add_argument(
        "--pos-range", type=_RANGES,
        help="largest |position| per coordinate [rad or m], comma-separated",
    )
    p.add_argument("--vel-range", type=_RANGES,
                   help="largest |velocity| per coordinate [rad/s or m/s]")
    p.add_argument("--u-fs", type=A.positive, help="actuator full scale [N, N m or V]")
    p.add_argument("--z-scales", type=A.numbers(lo=0.0, lo_open=True, n=5),
                   help="fblin scales P,W,Z3,Z4,Z5 (default 8,64,16384,262144,2^25)")
    p.add_argument("--rounding", choices=("round", "ceil"), default="round", help="integer delays")
    p.add_argument("--no-spectrum", action="store_true", help="skip the spectrum shift")
    p.add_argument("--out", type=A.output, help="write the JSON config here (- for stdout)")
    p.add_argument("--header", type=A.output, help="write the C header here (- for stdout)")
    p.add_argument("--json", action="store_true", help="print the JSON config")
    p.set_defaults(func=_run)


def _run(args: argparse.Namespace) -> int:
    from ..cheader import c_header
    from ..output import Transaction, check_output, is_stdout
    from ..quantize import Ranges, quantize
    from ..scenario import load
    from ..sensitivity import spectrum_shift

    for opt, path in (("--out", args.out), ("--header", args.header)):
        if path is not None:
            check_output(path, opt, stdout=True)
    sc = load(args.scenario)
    ranges = Ranges(pos=args.pos_range, vel=args.vel_range, u_fs=args.u_fs, z=args.z_scales)
    cfg = quantize(sc, ranges, rounding=args.rounding)
    doc = cfg.to_dict()
    sp = {} if args.no_spectrum else spectrum_shift(sc, cfg)
    doc["spectrum"] = sp
    text = json.dumps(doc, indent=2)
    with Transaction() as tx:  # the config and its header appear together
        if args.out:
            tx.open(args.out, "--out", stdout=True).write(text + "\n")
        if args.header:
            tx.open(args.header, "--header", stdout=True).write(c_header(cfg))
    if is_stdout(args.out) or is_stdout(args.header):
        return 0
    if args.json:
        print(text)
        return 0
    print(f"{cfg.scenario}: {cfg.controller} at {cfg.rate_hz:g} Hz")
    sc_ = cfg.scales
    print(
        f"  full scales: pos {list(sc_.pos)}, vel {list(sc_.vel)}, u {sc_.u:g}"
        + (f", z {list(sc_.z)}" if sc_.z else "")
    )
    for note in sc_.notes:
        print(f"    {note}")
    for g in cfg.gains.values():
        print(
            f"  gain {g.name:9s} = {g.physical:<14.9g} fw {g.value:<14.9g} -> {{{g.m}, {g.s}}}"
            f"  rel err {g.rel_err:+.2e}"
        )
    for d in cfg.delays.values():
        print(
            f"  delay {d.name:8s} = {d.seconds:g} s -> {d.samples} samples "
            f"(error {d.error_s:+.3g} s)"
        )
    if sp.get("continuous"):
        r = sp["continuous"][0]
        print(
            f"  rightmost root {r['design'][0]:+.6f}{r['design'][1]:+.6f}j moves by "
            f"{r['shift'][0]:+.3g}{r['shift'][1]:+.3g}j with the quantized gains and delays"
        )
    if sp.get("sampled_quantized"):
        re_, im_, m_ = sp["sampled_quantized"][0]
        print(f"  sampled loop (firmware) rightmost root {re_:+.6f}{im_:+.6f}j x{m_}")
    for w in cfg.warnings:
        print(f"  warning: {w}")
    if args.out:
        print(f"  config: {args.out}")
    if args.header:
        print(f"  header: {args.header}")
    return 0
