"""``tauctl run``: the simulated motor driver (firmware + plant live, LCM telemetry, tuning)."""

from __future__ import annotations

import argparse
import json
import sys

from . import _args as A

__all__ = ["add_subparser"]


def add_subparser(subparsers) -> None:
    p = subparsers.add_parser(
        "run", help="run a scenario as a live simulated driver publishing LCM telemetry",
        description="Run the scenario's firmware loop and plant natively in real time (or K "
        "times faster), publish telemetry_t on TAU_TELEMETRY and params_t on TAU_PARAMS, and "
        "apply param_request_t messages (TAU_PARAM_REQUEST) at a control-period boundary. "
        "Watch it with `tauctl monitor`, record it with `tauctl record` or lcm-logger.",
    )
    p.add_argument("scenario", metavar="SCENARIO")
    p.add_argument("--speed", type=A.number(0.0, 1e9), default=1.0, metavar="K",
                   help="simulated seconds per wall second (default 1 = real time; 0 = as fast "
                   "as possible)")
    p.add_argument("--decimation", type=A.integer(1, 10**9), default=None, metavar="N",
                   help="publish every N control periods (default: about 1 kHz of simulated "
                   "time, i.e. rate / 1000)")
    p.add_argument("--duration", type=A.nonneg, default=None, metavar="S",
                   help="simulated seconds (default: the scenario's sim.duration; 0 = until "
                   "Ctrl-C)")
    p.add_argument("--url", type=A.nonempty, default=None, help="LCM provider URL (default: "
                   "$LCM_DEFAULT_URL or liblcm's udpm default)")
    p.add_argument("--delay-headroom", type=A.integer(0, 65535), default=64, metavar="N",
                   help="delay lines hold at least N periods (and 4x the scenario's delays) so "
                   "that delays can be raised live (default 64)")
    p.add_argument("--json", action="store_true", help="print the summary as JSON")
    p.set_defaults(func=_run)


def _run(args: argparse.Namespace) -> int:
    from ..driver import Driver
    from ..lcm_link import stop_on_sigterm

    def started(d: Driver) -> None:
        if args.json:
            return
        s = d.setup.scn
        speed = "as fast as possible" if d.speed == 0 else f"{d.speed:g}x real time"
        dur = ("until Ctrl-C" if d.duration == 0 else
               f"{d.duration if d.duration is not None else s.sim.duration:g} s simulated")
        print(f"driver: {s.name} ({s.controller.kind} on {s.plant.model}), {s.loop.rate:g} Hz, "
              f"{speed}, {dur}; telemetry every {d.decimation} periods on "
              f"{args.url or 'the default LCM URL'}; Ctrl-C stops", file=sys.stderr, flush=True)

    def ready(_d: Driver) -> None:
        # The handshake for scripts and tests: the loop runs and parameter requests are heard.
        print("ready", file=sys.stderr, flush=True)

    log = None if args.json else (lambda m: print(m, file=sys.stderr, flush=True))
    drv = Driver(args.scenario, url=args.url, speed=args.speed, decimation=args.decimation,
                 duration=args.duration, delay_headroom=args.delay_headroom, on_start=started,
                 on_ready=ready, log=log)
    with stop_on_sigterm():
        summary = drv.run()
    if args.json:
        print(json.dumps(summary, indent=2))
    else:
        print(f"{summary['status']}: {summary['periods']} periods ({summary['t_end']:.6g} s "
              f"simulated) in {summary['wall_s']:.3f} s wall = {summary['speed']:.4g}x real time; "
              f"{summary['published']} telemetry messages, {summary['late']} late periods, "
              f"{len([c for c in summary['changes'] if c.get('accepted')])} live changes")
    return 1 if summary["status"] == "diverged" else 0
