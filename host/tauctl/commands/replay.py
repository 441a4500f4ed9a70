"""``tauctl replay``: identify dominant roots and settling time from a recorded LCM log."""

from __future__ import annotations

import argparse
import json

from .. import lcm_types as T
from ..record import identify_log, read_log

__all__ = ["add_subparser"]


def add_subparser(subparsers) -> None:
    p = subparsers.add_parser(
        "replay", help="identify dominant roots and settling time from a recorded log",
        description="Read the telemetry of an LCM log (tauctl record or lcm-logger) and run the "
        "identification used by verify: matrix-pencil dominant roots and the 2 % settling time "
        "of the response after the last setpoint step.",
    )
    p.add_argument("log", metavar="LOG")
    p.add_argument("--channel", default=T.CHANNEL_TELEMETRY)
    p.add_argument("--field", default="measured[0]",
                   help="the response to identify (default %(default)s)")
    p.add_argument("--order", type=int, default=2,
                   help="modes to fit: 2 per oscillatory pair, 1 per real root (default 2)")
    p.add_argument("--band", type=float, default=0.02, help="settling band (default 0.02)")
    p.add_argument("--t-start", type=float, default=None, metavar="S",
                   help="start of the identified window (default: the last setpoint step)")
    p.add_argument("--stride", type=int, default=1, help="decimate before identifying")
    p.add_argument("--json", action="store_true", help="print the result as JSON")
    p.set_defaults(func=_run)


def _run(args: argparse.Namespace) -> int:
    data = read_log(args.log, args.channel)
    res = identify_log(data, args.field, order=args.order, band=args.band,
                       t_start=args.t_start, stride=args.stride)
    p = data.params
    out = {
        "log": data.path, "events": data.events, "telemetry": data.messages,
        "drops": data.drops, "malformed": data.malformed, "truncated_tail": data.truncated_tail,
        "rate_hz": data.rate_hz,
        "scenario": p.scenario if p is not None else None,
        "params_version": p.version if p is not None else None,
        **res.as_dict(),
    }
    if args.json:
        print(json.dumps(out, indent=2))
        return 0
    print(f"{data.path}: {data.messages} telemetry samples ({data.events} events), "
          f"drops {data.drops}, malformed {sum(data.malformed.values())}"
          + (", log truncated at the end" if data.truncated_tail else ""))
    if p is not None:
        print(f"scenario {p.scenario}, controller {p.controller}, {p.rate_hz:g} Hz, "
              f"params v{p.version}")
    print(f"window: {res.field} from t = {res.t_step:.6g} s (step {res.step:.6g}), "
          f"{res.samples} samples at dt = {res.dt:.6g} s, {res.gaps_filled} filled")
    print("dominant roots [1/s]:")
    for r in res.roots:
        print(f"  {r.s.real:+.6g} {r.s.imag:+.6g}j   (amplitude {r.amplitude:.3g})")
    print(f"settling time (2 % band): {res.settling_time:.6g} s; rise time 10-90 %: "
          f"{res.rise_time:.6g} s; overshoot {100 * res.overshoot:.3g} %; final {res.final:.6g}")
    return 0
