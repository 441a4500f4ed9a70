"""``tauctl replay``: identify dominant roots and settling time from a recorded LCM log."""

from __future__ import annotations

import argparse
import json

from . import _args as A

__all__ = ["add_subparser"]

CHANNEL_TELEMETRY = "TAU_TELEMETRY"  # tauctl.lcm_types.CHANNEL_TELEMETRY, without importing lcm


def add_subparser(subparsers) -> None:
    p = subparsers.add_parser(
        "replay", help="identify dominant roots and settling time from a recorded log",
        description="Read the telemetry of an LCM log (tauctl record or lcm-logger) and run the "
        "identification used by verify: matrix-pencil dominant roots and the 2 % settling time "
        "of the response after the last setpoint step.",
    )
    p.add_argument("log", metavar="LOG")
    p.add_argument("--channel", type=A.nonempty, default=CHANNEL_TELEMETRY)
    p.add_argument("--field", default="measured[0]",
                   help="the response to identify (default %(default)s)")
    p.add_argument("--order", type=A.integer(1, 200), default=None,
                   help="modes to fit: 2 per oscillatory pair, 1 per real root (default: at the "
                   "largest drop of the pencil's singular values)")
    p.add_argument("--band", type=A.number(0.0, 1.0, lo_open=True, hi_open=True), default=0.02,
                   help="settling band, a fraction of the step in (0, 1) (default 0.02)")
    p.add_argument("--t-start", type=A.nonneg, default=None, metavar="S",
                   help="start of the identified window (default: the last setpoint step)")
    p.add_argument("--skip", type=A.nonneg, default=None, metavar="S",
                   help="fit from S seconds after the step (default 3x the longest delay)")
    p.add_argument("--stride", type=A.integer(1, 10**9), default=None,
                   help="decimate before fitting (default: to at most 1500 samples)")
    p.add_argument("--json", action="store_true", help="print the result as JSON")
    p.set_defaults(func=_run)


def _run(args: argparse.Namespace) -> int:
    from ..record import identify_log, read_log

    data = read_log(args.log, args.channel)
    res = identify_log(data, args.field, order=args.order, band=args.band,
                       t_start=args.t_start, skip=args.skip, stride=args.stride)
    p = data.params
    out = {
        "log": data.path, "events": data.events, "telemetry": data.messages,
        "drops": data.drops, "malformed": data.malformed, "truncated_tail": data.truncated_tail,
        "damage": [{"offset": d.offset, "after_event": d.after_event, "bytes": d.length,
                    "reason": d.reason, "tail": d.tail} for d in data.damage],
        "foreign_channels": data.foreign, "wrong_type": data.wrong_type,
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
          + (f", {len(data.damage)} damaged region(s), {data.damaged_bytes} bytes skipped"
             if data.damage else ""))
    for line in data.problems():
        print(f"  {line}")
    if p is not None:
        print(f"scenario {p.scenario}, controller {p.controller}, {p.rate_hz:g} Hz, "
              f"params v{p.version}")
    print(f"response: {res.field} after the step at t = {res.t_step:.6g} s (step {res.step:.6g}); "
          f"fit from t = {res.t_fit:.6g} s, {res.samples} samples at dt = {res.dt:.6g} s "
          f"(stride {res.stride}), {res.gaps_filled} filled, order {res.order}"
          + (f" (singular value drop {res.sv_gap:.3g}x)" if res.sv_gap == res.sv_gap else ""))
    print("dominant roots [1/s]:")
    for r in res.roots:
        print(f"  {r.s.real:+.6g} {r.s.imag:+.6g}j   (amplitude {r.amplitude:.3g})")
    print(f"settling time (2 % band): {res.settling_time:.6g} s; rise time 10-90 %: "
          f"{res.rise_time:.6g} s; overshoot {100 * res.overshoot:.3g} %; final {res.final:.6g}")
    return 0
