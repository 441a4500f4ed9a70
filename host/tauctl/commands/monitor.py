"""``tauctl monitor``: live telemetry — scrolling plots, or a headless status line per second."""

from __future__ import annotations

import argparse
import json
import re
import sys

from ..errors import LinkError, ScenarioError
from . import _args as A

__all__ = ["add_subparser"]


def _ready() -> None:
    # The handshake for scripts and tests: every message published after this line is seen.
    print("ready", file=sys.stderr, flush=True)


# Kept here so that building the parser does not import lcm (tauctl.lcm_types and
# tauctl.monitor hold the same values; a test checks that they agree).
CHANNEL_TELEMETRY = "TAU_TELEMETRY"
DEFAULT_FIELDS = ("setpoint", "measured[0]", "u_sat")
SCALARS = ("setpoint", "u_raw", "u_sat", "u_q31", "status", "faults", "state", "tick",
           "sequence", "utime")
ARRAYS = ("measured[i]", "delayed[i]", "plant[i]")
# What a driver publishes in params_t: state names (x1, theta1_dot), meas_<coord>[_dot],
# delayed signals (x1(t-tau)).
_PARAM_NAME = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*(\([A-Za-z0-9_ +*/.-]+\))?$")
_ARRAY = re.compile(r"^(measured|delayed|plant)\[\d+\]$")


def add_subparser(subparsers) -> None:
    p = subparsers.add_parser(
        "monitor",
        help="watch live LCM telemetry (plots, or --headless rate/drops/values/status)",
        description="Watch a tauctl telemetry channel: message rate, drops (from sequence "
        "numbers), malformed messages (counted, skipped), the latest values and status bits.",
    )
    p.add_argument("--channel", type=A.nonempty, default=CHANNEL_TELEMETRY,
                   help=f"telemetry channel (default {CHANNEL_TELEMETRY})")
    p.add_argument("--fields", default=",".join(DEFAULT_FIELDS),
                   help="comma-separated fields: setpoint, u_raw, u_sat, measured[i], "
                   "delayed[i], plant[i], or a name from params_t (default %(default)s)")
    p.add_argument("--url", type=A.nonempty, default=None, help="LCM provider URL (default: "
                   "$LCM_DEFAULT_URL or liblcm's udpm default)")
    p.add_argument("--headless", action="store_true", help="print status lines, no window")
    p.add_argument("--duration", type=A.nonneg, default=None, metavar="S",
                   help="stop after S seconds (default: until Ctrl-C)")
    p.add_argument("--interval", type=A.number(0.01, 3600), default=1.0, metavar="S",
                   help="seconds between headless status lines (default 1)")
    p.add_argument("--window", type=A.number(0.01, 3600), default=5.0, metavar="S",
                   help="seconds of history in the plots (default 5)")
    p.add_argument("--save", type=A.output, default=None, metavar="PNG",
                   help="write the last plot frame to PNG (works with no display)")
    p.add_argument("--set", type=A.name_value(), action="append", default=[], metavar="NAME=VALUE",
                   help="live tuning: send one param_request_t with every --set (e.g. --set "
                   "kp=1500 --set tau=0.012), print the driver's answer, then monitor; with "
                   "--duration 0 only send")
    p.add_argument("--json", action="store_true", help="print the final summary as JSON")
    p.set_defaults(func=_run)


def _fields(text: str) -> tuple[str, ...]:
    """The --fields list: each a telemetry scalar, measured/delayed/plant[i], or a name the
    driver publishes in params_t; anything else is an error listing what is known."""
    fields = tuple(f.strip() for f in text.split(",") if f.strip())
    known = ", ".join(SCALARS + ARRAYS) + ", or a name the driver publishes in params_t " \
        "(x1, meas_x1, x1(t-tau), ...)"
    if not fields:
        raise ScenarioError("--fields", f"a comma-separated list of: {known}", text)
    for f in fields:
        name = f.split("[")[0]
        if "[" in f and not _ARRAY.match(f):
            raise ScenarioError("--fields", f"measured[i], delayed[i] or plant[i] with an index "
                                f"i >= 0 ({known})", f)
        if f in SCALARS or _ARRAY.match(f):
            continue
        if name in ("measured", "delayed", "plant"):
            raise ScenarioError("--fields", f"{name}[i] with an index ({known})", f)
        if not _PARAM_NAME.match(f):
            raise ScenarioError("--fields", f"names from: {known}", f)
    return fields


def _unresolved(fields: tuple[str, ...], snap: dict) -> list[str]:
    """Fields that never resolved although the driver's params_t and telemetry were seen."""
    lt = snap.get("latest")
    if not lt or snap.get("params") is None:
        return []
    return [f for f in fields if f not in lt.get("values", {})]


def _run(args: argparse.Namespace) -> int:
    from ..lcm_link import Link, request_params, stop_on_sigterm
    from ..monitor import format_line, run_gui, run_headless
    from ..output import Transaction

    fields = _fields(args.fields)
    sets = dict(args.set)
    rc = 0
    # --save: the PNG is written beside its name and renamed at the end (tauctl.output)
    with stop_on_sigterm(), Transaction() as tx, Link(args.url) as link:
        save = None if args.save is None else str(tx.path(args.save, "--save"))
        if sets:
            resp = request_params(link, sets, timeout=5.0, client="tauctl monitor")
            if resp is None:
                raise LinkError("no param_response_t within 5 s: is `tauctl run` running on this "
                                "LCM URL?")
            if resp.accepted:
                print(f"applied {sets} at tick {resp.applied_tick} (params v{resp.params.version})")
            else:
                print(f"rejected ({resp.error}): {resp.message}")
                rc = 1
            if args.duration == 0:
                return rc
        if args.headless:
            snap = run_headless(link, args.channel, fields, args.duration, args.interval,
                                out=None if args.json else sys.stdout, on_ready=_ready)
        else:
            snap = run_gui(link, args.channel, fields, args.duration, args.window, save,
                           on_ready=_ready)
    if args.json:
        print(json.dumps(snap, indent=2, default=str))
    else:
        print("summary: " + format_line(snap))
    bad = _unresolved(fields, snap)
    if bad:
        raise ScenarioError("--fields", ", ".join(SCALARS + ARRAYS) + " or a name in the "
                            "driver's params_t (none of these matched it)", ",".join(bad))
    return rc
