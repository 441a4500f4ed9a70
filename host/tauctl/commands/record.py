"""``tauctl record``: write LCM traffic to an lcm-logger-compatible log."""

from __future__ import annotations

import argparse
import json
import sys

from . import _args as A

__all__ = ["add_subparser"]


def add_subparser(subparsers) -> None:
    p = subparsers.add_parser(
        "record", help="record LCM traffic to an lcm-logger-compatible log",
        description="Record every message on the matching channels into an LCM event log "
        "(the lcm-logger format; plays in lcm-logplayer, replays with `tauctl replay`). Prints "
        "`ready` on stderr once subscribed (every message published after that is recorded) and "
        "`channel NAME` when a channel's first message is in the log. "
        "The log appears under its name when the recording ends (Ctrl-C, SIGTERM, --duration).",
    )
    p.add_argument("--out", type=A.output, required=True, metavar="LOG",
                   help="log file to write")
    p.add_argument("--duration", type=A.nonneg, default=None, metavar="S",
                   help="stop after S seconds (default: until Ctrl-C)")
    p.add_argument("--channels", type=A.regex, default=".*", metavar="REGEX",
                   help="channels to record (regex, default all)")
    p.add_argument("--url", type=A.nonempty, default=None, help="LCM provider URL")
    p.add_argument("--mcap", type=A.output, default=None, metavar="OUT.mcap",
                   help="also write the recording as MCAP when it ends (as tauctl export does)")
    p.add_argument("--force", action="store_true", help="overwrite an existing log")
    p.add_argument("--json", action="store_true", help="print the summary as JSON")
    p.set_defaults(func=_run)


def _ready() -> None:
    # The handshake for scripts and tests: everything published after this line is recorded.
    print("ready", file=sys.stderr, flush=True)


def _channel(name: str) -> None:
    # Written when a channel's first message is in the log: a publisher that sends a marker on
    # a new channel knows, when this line names it, that everything before it was recorded.
    print(f"channel {name}", file=sys.stderr, flush=True)


def _run(args: argparse.Namespace) -> int:
    from ..lcm_link import stop_on_sigterm
    from ..output import check_output
    from ..record import record

    check_output(args.out, "--out", overwrite=args.force,
                 exists_hint=" (use --force to overwrite)")
    if args.mcap is not None:
        from ..mcap_export import check_output as check_mcap

        check_mcap(args.mcap, args.force)  # before recording, not after
    with stop_on_sigterm():
        st = record(args.out, url=args.url, duration=args.duration, channels=args.channels,
                    overwrite=args.force, on_ready=_ready, on_channel=_channel)
    summary = {"path": st.path, "events": st.events, "bytes": st.bytes,
               "seconds": round(st.seconds, 3), "channels": st.channels,
               "telemetry_drops": st.telemetry_drops}
    if args.mcap is not None and st.events:
        from ..mcap_export import export_mcap

        ex = export_mcap(st.path, args.mcap, overwrite=args.force)
        summary["mcap"] = ex.path
    if args.json:
        print(json.dumps(summary, indent=2))
    else:
        chans = ", ".join(f"{k} {v}" for k, v in sorted(st.channels.items())) or "none"
        print(f"recorded {st.events} events ({st.bytes} bytes) in {st.seconds:.1f} s to "
              f"{st.path}: {chans}; telemetry drops {st.telemetry_drops}")
    return 0
