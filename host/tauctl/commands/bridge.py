"""``tauctl bridge``: republish a CAN driver's telemetry on LCM (telemetry_t), so that a real
driver reaches ``tauctl monitor`` and ``tauctl record`` like the simulated one.

Each TelemetryAxis0 + TelemetryAxis1 + TelemetryOutput burst becomes one telemetry_t:
  utime        tick * 1e6 / --rate  (the driver's loop time; the 16-bit tick is unwrapped)
  tick         the unwrapped loop tick
  source       SOURCE_CAN
  setpoint     the last Setpoint.Position seen on the bus for this node, times --pos-fs[0]
               (NaN until one is seen)
  measured     [pos0, vel0, pos1, vel1], each Q31 fraction times its full scale (--pos-fs,
               --vel-fs)
  u_sat, u_q31 TelemetryOutput.Output times --u-fs, and its raw Q31
  u_raw        NaN: the output before the clamp is not on the bus
  status       TelemetryOutput.Status (bits 0..15)
  state        from the status bits of the same burst (bit 9 FAULT, bit 8 ENABLED)
  faults       from the latest Heartbeat (TAU_LOOP_FAULT_* bits, as Heartbeat.Faults; 0 until
               the first heartbeat)
The delayed signals and the plant state are not on the bus (0 entries).
"""

from __future__ import annotations

import argparse
import json
import math
import time

from ..errors import LinkError
from ..fixed import q31_to_double
from . import _args as A

__all__ = ["add_subparser", "Bridge"]

_STATUS_ENABLED = 1 << 8  # TAU_LOOP_STATUS_ENABLED (firmware/include/tau/tau_loop.h)
_STATUS_FAULT = 1 << 9  # TAU_LOOP_STATUS_FAULT


_POSITIVE_1_2 = A.numbers(lo=0.0, lo_open=True, n=(1, 2))


def _pair(text: str) -> tuple[float, float]:
    vals = _POSITIVE_1_2(text)
    if len(vals) == 1:
        vals = vals * 2
    return vals[0], vals[1]


def add_subparser(subparsers) -> None:
    p = subparsers.add_parser(
        "bridge", help="republish CAN telemetry from a driver to LCM (telemetry_t)",
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--interface", default="socketcan", help="python-can interface (default "
                   "%(default)s)")
    p.add_argument("--channel", default="can0", help="CAN channel (default %(default)s)")
    p.add_argument("--node", type=A.integer(0, 63), default=0,
                   help="driver node 0..63 (default 0)")
    p.add_argument("--bitrate", type=A.integer(1, 10_000_000), default=None, metavar="BIT/S",
                     help="bus bit rate for interfaces that set it (pcan, kvaser, slcan, gs_usb, "
                     "...); on socketcan it is checked against the interface's (docs/can.md)")
    p.add_argument("--lcm-url", type=A.nonempty, default=None, help="LCM provider URL (default: "
                   "$LCM_DEFAULT_URL or liblcm's udpm default)")
    p.add_argument("--lcm-channel", type=A.nonempty, default=None,
                   help="LCM channel (default TAU_TELEMETRY)")
    p.add_argument("--rate", type=A.rate_hz, default=1000.0, help="driver loop rate [Hz] "
                   "(default %(default)s)")
    p.add_argument("--pos-fs", type=_pair, default=(1.0, 1.0), metavar="P0[,P1]",
                   help="position full scales of encoders 0 and 1 [rad or m] (default 1)")
    p.add_argument("--vel-fs", type=_pair, default=(1.0, 1.0), metavar="V0[,V1]",
                   help="velocity full scales [rad/s or m/s] (default 1)")
    p.add_argument("--u-fs", type=A.positive, default=1.0, help="actuator full scale [N·m or N] "
                   "(default 1)")
    p.add_argument("--duration", type=A.nonneg, default=None, metavar="S",
                   help="stop after S seconds (default: until Ctrl-C)")
    p.add_argument("--count", type=A.integer(1, 10**12), default=None, metavar="N",
                   help="stop after N telemetry messages are published")
    p.add_argument("--json", action="store_true", help="print the final counts as JSON")
    p.set_defaults(func=_run)


class Bridge:
    """CAN frames of one node in, telemetry_t out (see the module docstring for the mapping)."""

    def __init__(self, node: int, publish, rate: float = 1000.0,
                 pos_fs: tuple[float, float] = (1.0, 1.0), vel_fs: tuple[float, float] = (1.0, 1.0),
                 u_fs: float = 1.0) -> None:
        from .. import can_link as C
        from .. import lcm_types as T  # the generated bindings (built on demand)

        if not rate > 0:
            raise LinkError(f"--rate: expected a positive loop rate, got {rate!r}")
        self.T = T
        self.C = C
        self.node = node
        self.publish = publish
        self.rate = rate
        self.pos_fs, self.vel_fs, self.u_fs = pos_fs, vel_fs, u_fs
        self.assembler = C.TelemetryAssembler(node)
        self.heartbeat = None  # the latest can_link.Heartbeat
        self.setpoint = math.nan
        self.published = 0
        self.heartbeats = 0
        self.rejections = 0
        self._setpoint_id = C.frame_id(node, "Setpoint")

    def feed(self, msg) -> None:
        C = self.C
        if (msg.arbitration_id == self._setpoint_id and not msg.is_extended_id and
                len(msg.data) == 8):
            raw = C.database().get_message_by_name("Setpoint").decode(bytes(msg.data),
                                                                        scaling=False)
            if raw["Position"] != -(2**31):
                self.setpoint = q31_to_double(raw["Position"]) * self.pos_fs[0]
            return
        item = C.decode(msg)
        if item is None or item.node != self.node:
            return
        if isinstance(item, C.Heartbeat):
            self.heartbeat = item
            self.heartbeats += 1
        elif isinstance(item, C.Rejection):
            self.rejections += 1
        else:
            s = self.assembler.push(item)
            if s is not None:
                self.publish(self.message(s))

    def message(self, s):
        """telemetry_t of one assembled can_link.TelemetrySample."""
        T = self.T
        m = T.telemetry_t()
        m.utime = int(round(s.tick * 1e6 / self.rate))
        m.wall_utime = time.time_ns() // 1000
        m.sequence = self.published
        m.tick = s.tick
        m.source = T.telemetry_t.SOURCE_CAN
        m.setpoint = self.setpoint
        m.measured = [s.pos[0] * self.pos_fs[0], s.vel[0] * self.vel_fs[0],
                      s.pos[1] * self.pos_fs[1], s.vel[1] * self.vel_fs[1]]
        m.n_measured = len(m.measured)
        m.delayed, m.n_delayed = [], 0
        m.plant, m.n_plant = [], 0
        m.u_raw = math.nan
        m.u_sat = s.output * self.u_fs
        m.u_q31 = s.output_q31
        m.status = s.status
        m.faults = self.heartbeat.faults if self.heartbeat else 0
        if s.status & _STATUS_FAULT:
            m.state = T.telemetry_t.STATE_FAULT
        elif s.status & _STATUS_ENABLED:
            m.state = T.telemetry_t.STATE_RUNNING
        else:
            m.state = T.telemetry_t.STATE_IDLE
        self.published += 1
        return m

    def counts(self) -> dict:
        return {"published": self.published, "heartbeats": self.heartbeats,
                "rejections": self.rejections, "gaps": self.assembler.gaps,
                "incomplete": self.assembler.incomplete,
                "state": self.heartbeat.state if self.heartbeat else None}


def _run(args: argparse.Namespace) -> int:
    from .. import can_link as C
    from .. import lcm_types as T
    from ..lcm_link import Link

    channel = args.lcm_channel or T.CHANNEL_TELEMETRY
    bus = C.open_bus(args.interface, args.channel, bitrate=args.bitrate)
    try:
        with Link(args.lcm_url) as link:
            br = Bridge(args.node, lambda m: link.publish(channel, m), args.rate, args.pos_fs,
                        args.vel_fs, args.u_fs)
            end = None if args.duration is None else time.monotonic() + args.duration
            try:
                while (end is None or time.monotonic() < end) and \
                        (args.count is None or br.published < args.count):
                    wait = 0.1 if end is None else max(0.0, min(0.1, end - time.monotonic()))
                    try:
                        msg = bus.recv(timeout=wait)
                    except OSError as exc:
                        raise LinkError(f"CAN receive failed: {exc}") from exc
                    if msg is not None:
                        br.feed(msg)
            except KeyboardInterrupt:
                pass
    finally:
        bus.shutdown()
    counts = br.counts()
    if args.json:
        print(json.dumps(counts, indent=2))
    else:
        print("bridge: " + ", ".join(f"{k} {v}" for k, v in counts.items()))
    return 0
