"""``tauctl can``: command a driver over CAN (gains, setpoint, enable, estop, clear) and stream
its telemetry.

Actions run in this order, each only when asked for: wait for the node's heartbeat; `version`
(the image identity: GNU build id and SHA-256 of the image's code, to compare with the image
that was verified); --estop
(exclusive of the other commands); --clear (then wait until no fault is latched); SetLink
(--telemetry-div / --watchdog-ms, and --stream); --param / --param-raw (staged, committed together
with the last one, so they take effect at one period boundary); --controller with --enable or
--disable; --setpoint / --feed-forward; then --stream S seconds of telemetry. From the enable
on, the setpoint (or, without one, the enable itself) is re-sent every --keepalive-ms so that
the driver's command watchdog stays fed; when the command exits the feeding stops and the
driver trips its watchdog (default 100 ms) into the safe state, as it must when its host goes
away. Any Error frame the driver answers with is an error (exit 2) naming the rejected frame
and the class.
"""

from __future__ import annotations

import argparse
import json
import math

from ..errors import LinkError, ScenarioError
from . import _args as A

__all__ = ["add_subparser"]

DEFAULT_WATCHDOG_MS = 100
DEFAULT_STREAM_DIV = 10
_PARAMS = "{dbc-parameters}"
_CONTROLLERS = "{dbc-controllers}"


class _DbcHelp(argparse.RawDescriptionHelpFormatter):
    """Fills the DBC's parameter and controller names into the help only when it is printed, so
    that building the parser does not load the DBC (cantools)."""

    def _expand_help(self, action: argparse.Action) -> str:
        text = super()._expand_help(action)
        if _PARAMS in text or _CONTROLLERS in text:
            from ..can_link import CONTROLLERS, param_names

            text = text.replace(_PARAMS, ", ".join(param_names()))
            text = text.replace(_CONTROLLERS, ", ".join(v.lower() for v in CONTROLLERS.values()))
        return text


_param = A.name_value()


def _param_raw(text: str) -> tuple[str, int, int]:
    name, sep, val = text.partition("=")
    m, sep2, s = val.partition("/")
    if not sep or not sep2:
        raise argparse.ArgumentTypeError(f"expected NAME=MANTISSA/SHIFT, got {text!r}")
    try:
        return name.strip(), int(m, 0), int(s, 0)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(f"{text!r}: mantissa and shift must be integers") from exc


def _setpoint(text: str) -> list[float]:
    try:
        return A.numbers(lo=-1.0, hi=1.0, n=(1, 2))(text)
    except argparse.ArgumentTypeError:
        raise argparse.ArgumentTypeError(
            f"expected POS or POS,VEL: one or two finite fractions of full scale in [-1, 1], "
            f"got {text!r}") from None


def add_subparser(subparsers) -> None:
    p = subparsers.add_parser(
        "can",
        help="command a driver over CAN (gains, setpoint, enable, estop, clear), stream telemetry",
        description=__doc__,
        formatter_class=_DbcHelp,
    )
    bus = p.add_argument_group("bus")
    bus.add_argument("--interface", default="socketcan", help="python-can interface (default "
                     "%(default)s; also virtual, udp_multicast, ...)")
    bus.add_argument("--channel", default="can0", help="CAN channel (default %(default)s)")
    bus.add_argument("--node", type=A.integer(0, 63), default=0,
                     help="driver node 0..63 (default 0)")
    bus.add_argument("--bitrate", type=A.integer(1, 10_000_000), default=None, metavar="BIT/S",
                     help="bus bit rate for interfaces that set it (pcan, kvaser, slcan, gs_usb, "
                     "...); on socketcan it is checked against the interface's (docs/can.md)")
    bus.add_argument("--timeout", type=A.number(0.0, 3600.0, lo_open=True), default=1.0,
                     metavar="S",
                     help="wait for heartbeats and answers at most S s (default 1)")
    cmd = p.add_argument_group("commands")
    cmd.add_argument("--estop", action="store_true", help="send an emergency stop (alone)")
    cmd.add_argument("--clear", action="store_true", help="clear latched faults")
    cmd.add_argument("--telemetry-div", type=A.integer(0, 65535), default=None, metavar="N",
                     help="telemetry every N loop periods (0 = off)")
    cmd.add_argument("--watchdog-ms", type=A.integer(1, 60000), default=None, metavar="MS",
                     help=f"command watchdog timeout (1..60000, default {DEFAULT_WATCHDOG_MS})")
    cmd.add_argument("--param", type=_param, action="append", default=[], metavar="NAME=VALUE",
                     help="set a parameter (firmware value, quantized as tau_gain_from_double); "
                     "repeatable; names: " + _PARAMS)
    cmd.add_argument("--param-raw", type=_param_raw, action="append", default=[],
                     metavar="NAME=MANTISSA/SHIFT", help="set a parameter to mantissa * 2^-shift")
    cmd.add_argument("--controller", type=str.lower, default=None,
                     help=f"controller to select: {_CONTROLLERS}")
    en = cmd.add_mutually_exclusive_group()
    en.add_argument("--enable", action="store_true", help="enable the output")
    en.add_argument("--disable", action="store_true", help="disable the output")
    cmd.add_argument("--setpoint", type=_setpoint, default=None, metavar="POS[,VEL]",
                     help="reference position and velocity (Q31 fractions of full scale)")
    cmd.add_argument("--feed-forward", type=A.number(-1.0, 1.0), default=None, metavar="U",
                     help="feed-forward command (fraction of the actuator full scale)")
    st = p.add_argument_group("telemetry")
    st.add_argument("--stream", type=A.number(0.0, 86400.0), default=None, metavar="S",
                    help="stream telemetry for S seconds")
    st.add_argument("--count", type=A.integer(1, 10**12), default=None, metavar="N",
                    help="with --stream: stop after N telemetry samples")
    st.add_argument("--keepalive-ms", type=A.number(0.0, 60000.0), default=20.0, metavar="MS",
                    help="re-send the setpoint/feed-forward (or the enable) this often while the "
                    "command runs (default 20; 0 = never, the watchdog then trips)")
    p.add_argument("query", nargs="?", choices=["version"], default=None,
                   help="version: print the build id and code SHA-256 of the driver's image")
    p.add_argument("--json", action="store_true", help="print one JSON document at the end")
    p.set_defaults(func=_run)


def _hb_dict(hb) -> dict | None:
    if hb is None:
        return None
    return {"node": hb.node, "state": hb.state, "controller": hb.controller.lower(),
            "faults": hb.faults, "fault_names": hb.fault_names, "loop_status": hb.loop_status,
            "rejects": hb.rejects, "tick": hb.tick}


def _sample_dict(s) -> dict:
    return {"tick": s.tick, "pos": list(s.pos), "vel": list(s.vel), "output": s.output,
            "output_q31": s.output_q31, "status": s.status}


def _check_rejections(link, timeout: float, every=None) -> None:
    """Wait until the driver has handled everything sent, and fail on any Error frame."""
    link.settle(timeout, every=every)
    rej = link.take_rejections()
    if rej:
        raise LinkError("; ".join(str(r) for r in rej))


def _run(args: argparse.Namespace) -> int:
    from ..can_link import CONTROLLERS, CanLink

    kinds = [v.lower() for v in CONTROLLERS.values()]
    if args.controller is not None and args.controller not in kinds:
        raise ScenarioError("--controller", f"one of {', '.join(kinds)}", args.controller)
    others = (args.clear or args.param or args.param_raw or args.controller or args.enable or
              args.disable or args.setpoint is not None or args.feed_forward is not None or
              args.telemetry_div is not None or args.watchdog_ms is not None)
    if args.estop and others:
        raise LinkError("--estop cannot be combined with other commands (only with --stream)")
    if args.setpoint is not None and not 1 <= len(args.setpoint) <= 2:
        raise LinkError("--setpoint: expected POS or POS,VEL")
    if (args.enable or args.disable) and args.controller is None:
        raise LinkError("--enable/--disable need --controller (the kind to run)")
    if args.controller is not None and not (args.enable or args.disable):
        args.disable = True  # selecting alone leaves the output off
    report: dict = {"node": args.node, "interface": args.interface, "channel": args.channel}
    say = (lambda *a: None) if args.json else print

    if args.count is not None and not args.stream:
        raise ScenarioError("--count", "an integer >= 1 with --stream S", args.count)
    with CanLink.open(args.interface, args.channel, args.node, bitrate=args.bitrate) as link:
        hb = link.wait_heartbeat(args.timeout)
        say(f"node {args.node}: {hb.state}, controller {hb.controller.lower()}, "
            f"faults {hb.fault_names or 'none'}")
        if args.query == "version":
            ver = link.version(args.timeout)
            report["version"] = {"build_id": ver.build_id.hex(),
                                 "code_sha256": ver.code_sha256.hex(), "known": ver.known}
            if ver.known:
                say(f"build-id {ver.build_id.hex()}\ncode-sha256 {ver.code_sha256.hex()}")
            else:
                say(f"node {args.node}: image identity unknown (a simulated driver answers zeros)")
        if args.estop:
            link.estop()
            hb = link.wait_heartbeat(args.timeout, lambda h: "ESTOP" in h.fault_names)
            say(f"estop: node {args.node} is {hb.state} ({', '.join(hb.fault_names)})")
        if args.clear:
            link.clear_faults()
            hb = link.wait_heartbeat(args.timeout, lambda h: h.faults == 0)
            say("faults cleared")
        if args.telemetry_div is not None or args.watchdog_ms is not None or args.stream:
            div = args.telemetry_div
            if div is None:
                div = DEFAULT_STREAM_DIV if args.stream else 0
            link.set_link(div, args.watchdog_ms or DEFAULT_WATCHDOG_MS)
        staged = [(n, v, None, None) for n, v in args.param] + \
                 [(n, None, m, s) for n, m, s in args.param_raw]
        applied = {}
        for i, (name, val, m, s) in enumerate(staged):
            mm, ss = link.set_param(name, val, mantissa=m, shift=s, commit=i == len(staged) - 1)
            applied[name] = {"mantissa": mm, "shift": ss, "value": math.ldexp(mm, -ss)}
        if applied:
            report["params"] = applied
        if args.controller is not None:
            link.set_controller(args.controller, args.enable)

        def keepalive() -> None:
            """Feed the driver's watchdog: re-send the setpoint/feed-forward, or else the
            enable of the same controller (a no-op while it runs)."""
            if args.setpoint is not None:
                link.setpoint(*args.setpoint)
            if args.feed_forward is not None:
                link.feed_forward(args.feed_forward)
            if args.setpoint is None and args.feed_forward is None and args.enable:
                link.set_controller(args.controller, True)

        if args.setpoint is not None:
            link.setpoint(*args.setpoint)
        if args.feed_forward is not None:
            link.feed_forward(args.feed_forward)
        every = None
        if args.keepalive_ms > 0 and (args.enable or args.setpoint is not None or
                                      args.feed_forward is not None):
            every = (args.keepalive_ms / 1000.0, keepalive)
        _check_rejections(link, args.timeout, every)
        if args.enable:
            hb = link.wait_heartbeat(args.timeout, lambda h: h.state == "RUNNING", every=every)
            say(f"node {args.node}: RUNNING {hb.controller.lower()}")
        if args.stream:
            samples = link.samples(args.stream, every, count=args.count)
            for s in samples if not args.json else ():
                say(f"{s.tick:10d} pos {s.pos[0]:+.6f} {s.pos[1]:+.6f} vel {s.vel[0]:+.6f} "
                    f"{s.vel[1]:+.6f} u {s.output:+.6f} status 0x{s.status:04x}")
            span = samples[-1].t - samples[0].t if len(samples) > 1 else 0.0
            report["stream"] = {
                "samples": len(samples),
                "rate_hz": (len(samples) - 1) / span if span > 0 else 0.0,
                "gaps": link.assembler.gaps, "incomplete": link.assembler.incomplete,
            }
            if args.json:
                report["samples"] = [_sample_dict(s) for s in samples]
            say(f"stream: {len(samples)} samples, {report['stream']['rate_hz']:.1f} Hz, "
                f"{link.assembler.gaps} gaps")
            rej = link.take_rejections()
            if rej:
                raise LinkError("; ".join(str(r) for r in rej))
        report["heartbeat"] = _hb_dict(link.heartbeat)
    if args.json:
        print(json.dumps(report, indent=2))
    return 0
