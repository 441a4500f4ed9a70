"""``tauctl sim SCENARIO``: run a scenario's closed loop natively (C plant + firmware loop)."""

from __future__ import annotations

import argparse
import json
import sys

from . import _args as A

__all__ = ["add_subparser", "run"]


def add_subparser(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "sim",
        help="simulate a scenario: C plant model with the firmware control loop in the loop",
        description=(
            "Run the sampled-data closed loop of SCENARIO: the plant integrated in C between "
            "control ticks, the real firmware loop (tau_loop) behind the simulator HAL, with the "
            "scenario's encoder quantization, noise, transport delays and saturation. Rows are "
            "streamed to --out as they are computed (constant memory for any duration; the CSV "
            "format is in docs/simulator.md). Exit status 0 on success, 1 if the run diverged "
            "(no output file is written), 2 for an invalid scenario or option."
        ),
    )
    p.add_argument("scenario", help="scenario TOML file")
    p.add_argument("--out", metavar="CSV", type=A.output,
                   help="write the rows (one per control period) here; - for standard output")
    p.add_argument("--json", action="store_true", help="print the summary as JSON")
    p.add_argument("--duration", type=A.seconds, help="override [sim] duration [s]")
    p.add_argument("--rate", type=A.rate_hz, help="override [loop] rate [Hz]")
    p.add_argument("--substeps", type=A.integer(1, 100_000), help="override [sim] substeps")
    p.set_defaults(func=run)


def _fmt(v: float) -> str:
    return f"{v:.6g}"


def run(args: argparse.Namespace) -> int:
    from .. import output, scenario
    from ..quantize import quantize
    from ..simulate import TRACE_BYTES, check_size, column_units, simulate

    scn = scenario.load(args.scenario)
    if args.rate is not None:
        scn = scenario.with_rate(scn, args.rate)
    to_stdout = output.writes_stdout(args.out)
    size_option = "sim.duration" if args.duration is None else "--duration"
    if args.out is not None:
        output.check_output(args.out, "--out", stdout=True)
    if scn.plant is not None:
        ncol = len(column_units(scn.plant.model, scn.plant.n_coords))
        trace = max(2, TRACE_BYTES // (8 * ncol))
        check_size(scn, duration=args.duration, trace_rows=trace, option=size_option)
    else:
        trace = 2
    cfg = None if scn.controller is None or scn.controller.kind == "none" else quantize(scn)
    progress = sys.stderr.isatty() and not args.json and not to_stdout
    if args.out is None:
        res = simulate(scn, cfg, duration=args.duration, substeps=args.substeps,
                       trace_rows=trace, progress=progress, size_option=size_option)
    else:
        tx = output.Transaction()
        try:
            fh = tx.open(args.out, "--out", stdout=True)
            res = simulate(scn, cfg, duration=args.duration, substeps=args.substeps, out=fh,
                           trace_rows=trace, progress=progress, size_option=size_option)
            if res.diverged:
                tx.abort()
            else:
                tx.commit()
        except BaseException:
            tx.abort()
            raise
    summary = res.summary()
    info = sys.stderr if to_stdout else sys.stdout
    if res.diverged:
        what = (
            "the controller returned a non-finite command"
            if res.status == "controller_fault"
            else f"a state became non-finite or left +-{scn.sim.bound:g}"
        )
        kept = "; the rows written to standard output end there" if to_stdout else \
            ", no output file written"
        msg = f"sim: {scn.name} diverged at t = {res.t_end:.6g} s ({what}); {summary['rows']} " \
              f"rows computed{kept}"
        if args.json:
            summary["message"] = msg
            print(json.dumps(summary, indent=2), file=info)
        print(msg, file=sys.stderr)
        return 1
    if args.out:
        summary["out"] = args.out
    if args.json:
        print(json.dumps(summary, indent=2), file=info)
        return 0
    print(
        f"sim: {scn.name}: {summary['rows']} periods at {_fmt(res.rate)} Hz, t_end = "
        f"{_fmt(res.t_end)} s, status {res.status}", file=info
    )
    print(f"  wall {res.wall_s * 1e3:.3g} ms ({res.speed:.4g}x real time)", file=info)
    fin = summary.get("final", {})
    if fin:
        print("  final: " + ", ".join(f"{k} = {_fmt(v)}" for k, v in fin.items() if k != "t"),
              file=info)
    if summary.get("faults"):
        print(f"  firmware faults latched: 0x{summary['faults']:02x}", file=info)
    if args.out and not to_stdout:
        print(f"  wrote {args.out}", file=info)
    return 0
