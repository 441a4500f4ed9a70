"""Host side of the CAN protocol (protocol/tauctl.dbc) on python-can and cantools.

The DBC is the single source: message numbers, lengths, signal layouts, the parameter names
(``SetParam.Index`` choices) and the rejection classes all come from it. Identifiers on the bus
are ``node << 5 | command`` (11-bit).

- :func:`database`, :func:`frame_id`, :func:`split_id`: the protocol;
- the firmware number formats come from :mod:`tauctl.fixed` (``q31_strict`` for commands, since
  -2^31 is the protocol's NaN code; ``gain_from_double`` for parameters);
- :func:`decode`: one ``can.Message`` into a :class:`Heartbeat`, :class:`Rejection` or a
  telemetry part, ``None`` for frames that are not the driver's;
- :class:`TelemetryAssembler`: joins TelemetryAxis0/1 + TelemetryOutput into one
  :class:`TelemetrySample` and unwraps the 16-bit tick;
- :class:`ImageVersion`: the image identity a driver answers on Version (GNU build id and the
  SHA-256 of its code), to compare with the image that was verified;
- :class:`CanLink`: commands to one driver node and bounded receive loops.
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path

import can
import cantools

from .errors import LinkError, ScenarioError
from .fixed import gain_from_double, q31_strict, q31_to_double

__all__ = [
    "DBC_PATH",
    "CMD_BITS",
    "STATES",
    "CONTROLLERS",
    "REJECT_CLASSES",
    "LOOP_FAULTS",
    "database",
    "frame_id",
    "split_id",
    "param_names",
    "param_index",
    "encode",
    "decode",
    "Heartbeat",
    "Rejection",
    "TelemetrySample",
    "TelemetryAssembler",
    "ImageVersion",
    "CanLink",
    "open_bus",
    "check_bitrate",
    "socketcan_bitrate",
    "MAX_BITRATE",
]

DBC_PATH = Path(
    os.environ.get("TAUCTL_DBC", Path(__file__).resolve().parents[2] / "protocol" / "tauctl.dbc")
)
CMD_BITS = 5
_CMD_MASK = (1 << CMD_BITS) - 1
#: Longest time the driver takes to handle a frame, as the host sees it [s] (one control period
#: natively; generous for a TCG VM): see CanLink.settle.
SETTLE_S = 0.05

#: TAU_LOOP_FAULT_* bit names (Heartbeat.Faults), bit 0 first (firmware/include/tau/tau_loop.h).
LOOP_FAULTS = ("SENSOR", "POS_RANGE", "VEL_RANGE", "ANALOG_RANGE", "SETPOINT", "WATCHDOG",
               "ESTOP", "CONFIG")


@lru_cache(maxsize=4)
def _load(path: str) -> cantools.database.can.Database:
    try:
        return cantools.database.load_file(path, strict=True)
    except (OSError, cantools.database.UnsupportedDatabaseFormatError) as exc:
        raise LinkError(f"cannot load the CAN database {path}: {exc}") from exc


def database() -> cantools.database.can.Database:
    """The protocol database (``TAUCTL_DBC`` overrides the path)."""
    return _load(str(DBC_PATH))


def _choices(message: str, signal: str) -> dict[int, str]:
    sig = database().get_message_by_name(message).get_signal_by_name(signal)
    return {int(k): str(v) for k, v in (sig.choices or {}).items()}


STATES = _choices("Heartbeat", "State")
CONTROLLERS = _choices("SetController", "Controller")
REJECT_CLASSES = _choices("Error", "Class")


def frame_id(node: int, message: str) -> int:
    """Bus identifier of `message` (a DBC message name) for `node` (0..63)."""
    if not 0 <= int(node) <= 63:
        raise LinkError(f"node: expected 0..63, got {node!r}")
    return (int(node) << CMD_BITS) | database().get_message_by_name(message).frame_id


def split_id(arbitration_id: int) -> tuple[int, int]:
    """(node, command) of an 11-bit identifier."""
    return arbitration_id >> CMD_BITS, arbitration_id & _CMD_MASK


def param_names() -> dict[str, int]:
    """Parameter name -> SetParam.Index, from the DBC value table."""
    return {v: k for k, v in _choices("SetParam", "Index").items()}


def param_index(name: str | int) -> int:
    """Index of a parameter given by name or number (LinkError if the DBC does not name it)."""
    names = param_names()
    if isinstance(name, int) or str(name).isdigit():
        idx = int(name)
        if idx not in names.values():
            raise LinkError(f"parameter index {idx} is not in the DBC's SetParam.Index table")
        return idx
    if name not in names:
        raise LinkError(f"unknown parameter {name!r}; known: {', '.join(sorted(names))}")
    return names[name]


# --------------------------------------------------------------------------- frames


def encode(node: int, message: str, raw: dict[str, int] | None = None, *, strict: bool = True
           ) -> can.Message:
    """A frame of `message` for `node` from raw signal values (no scaling)."""
    db = database()
    msg = db.get_message_by_name(message)
    try:
        data = msg.encode(raw or {}, scaling=False, strict=strict)
    except (cantools.database.EncodeError, KeyError, ValueError) as exc:
        raise LinkError(f"{message}: cannot encode {raw!r}: {exc}") from exc
    return can.Message(arbitration_id=frame_id(node, message), data=data, is_extended_id=False)


@dataclass(frozen=True)
class Heartbeat:
    """Heartbeat of one node. faults: TAU_LOOP_FAULT_* bits; loop_status: status bits 8..15."""

    node: int
    faults: int
    state: str
    controller: str
    loop_status: int
    rejects: int
    tick: int
    t: float = 0.0  # host receive time [s, time.monotonic]

    @property
    def fault_names(self) -> list[str]:
        return [n for i, n in enumerate(LOOP_FAULTS) if self.faults >> i & 1]

    @property
    def enabled(self) -> bool:
        return bool(self.loop_status & 1)


@dataclass(frozen=True)
class Rejection:
    """An Error frame: the driver rejected the frame with id `rejected_id`."""

    node: int
    rejected_id: int
    cls: str
    detail: int
    class_count: int
    total: int
    t: float = 0.0

    def __str__(self) -> str:
        _, cmd = split_id(self.rejected_id)
        try:
            name = database().get_message_by_frame_id(cmd).name
        except KeyError:
            name = f"command {cmd}"
        return (f"node {self.node} rejected {name} (id 0x{self.rejected_id:03x}): "
                f"{self.cls}, detail {self.detail}")


@dataclass(frozen=True)
class TelemetrySample:
    """One telemetry burst: positions/velocities [Q31 fractions of full scale], output, status."""

    node: int
    tick: int  # unwrapped loop tick (from the 16-bit field)
    pos: tuple[float, float]
    vel: tuple[float, float]
    output: float
    output_q31: int
    status: int
    t: float = 0.0


@dataclass(frozen=True)
class _Part:
    node: int
    name: str
    values: dict
    t: float


def decode(msg: can.Message, t: float | None = None) -> Heartbeat | Rejection | _Part | None:
    """Decode a frame the driver sends; None for anything else (other protocols, commands).
    t is the receive time stored in the result (default: now, time.monotonic)."""
    if msg.is_extended_id or msg.is_remote_frame or msg.is_error_frame:
        return None
    node, cmd = split_id(msg.arbitration_id)
    try:
        m = database().get_message_by_frame_id(cmd)
    except KeyError:
        return None
    if "Driver" not in m.senders or len(msg.data) != m.length:
        return None
    raw = m.decode(bytes(msg.data), decode_choices=False, scaling=False)
    t = time.monotonic() if t is None else t
    if m.name == "Heartbeat":
        return Heartbeat(node, raw["Faults"], STATES.get(raw["State"], str(raw["State"])),
                         CONTROLLERS.get(raw["Controller"], str(raw["Controller"])),
                         raw["LoopStatus"], raw["Rejects"], raw["Tick"], t)
    if m.name == "Error":
        cls = REJECT_CLASSES.get(raw["Class"], str(raw["Class"]))
        return Rejection(node, raw["RejectedId"], cls, raw["Detail"], raw["ClassCount"],
                         raw["Total"], t)
    return _Part(node, m.name, raw, t)


@dataclass
class TelemetryAssembler:
    """Join the three telemetry frames of a tick into a sample; unwrap the 16-bit tick.

    TelemetryAxis0 and TelemetryAxis1 carry no tick: they belong to the TelemetryOutput that
    follows them. A sample whose axis frames are missing is counted in `incomplete`, not emitted.
    """

    node: int
    incomplete: int = 0
    gaps: int = 0  # ticks missing between consecutive samples beyond the expected period
    _axis: dict = field(default_factory=dict)
    _tick: int | None = None
    _period: int | None = None

    def push(self, part: _Part) -> TelemetrySample | None:
        if part.node != self.node:
            return None
        if part.name in ("TelemetryAxis0", "TelemetryAxis1"):
            self._axis[part.name] = part.values
            return None
        if part.name != "TelemetryOutput":
            return None
        a0 = self._axis.pop("TelemetryAxis0", None)
        a1 = self._axis.pop("TelemetryAxis1", None)
        tick16 = part.values["Tick"]
        if self._tick is None:
            tick = tick16
        else:
            step = (tick16 - self._tick) & 0xFFFF
            tick = self._tick + step
            if self._period is None:
                self._period = step
            elif step > self._period:
                self.gaps += step // max(self._period, 1) - 1
        self._tick = tick
        if a0 is None or a1 is None:
            self.incomplete += 1
            return None
        out = part.values["Output"]
        return TelemetrySample(
            self.node, tick, (q31_to_double(a0["Position"]), q31_to_double(a1["Position"])),
            (q31_to_double(a0["Velocity"]), q31_to_double(a1["Velocity"])), q31_to_double(out), out,
            part.values["Status"], part.t)


#: Layout of the identity record answered on Version (firmware/include/tau/tau_can.h).
BUILD_ID_LEN = 20
CODE_SHA256_LEN = 32


@dataclass(frozen=True)
class ImageVersion:
    """Identity of the image a driver runs: GNU build id and SHA-256 of its code (all zero when
    the driver does not know its image, e.g. a simulated one)."""

    build_id: bytes
    code_sha256: bytes

    @property
    def known(self) -> bool:
        return any(self.build_id) or any(self.code_sha256)

    @classmethod
    def from_parts(cls, parts: dict[int, int]) -> ImageVersion:
        """Join VersionInfo.Data of every part (part -> raw Data) into the record."""
        n = _version_parts()
        missing = sorted(set(range(n)) - set(parts))
        if missing:
            raise LinkError(f"VersionInfo: parts {missing} missing")
        width = _version_part_bytes()
        rec = b"".join(int(parts[k]).to_bytes(width, "little") for k in range(n))
        return cls(rec[:BUILD_ID_LEN], rec[BUILD_ID_LEN:BUILD_ID_LEN + CODE_SHA256_LEN])


def _version_part_bytes() -> int:
    return database().get_message_by_name("VersionInfo").get_signal_by_name("Data").length // 8


def _version_parts() -> int:
    return int(database().get_message_by_name("Version").get_signal_by_name("Part").maximum) + 1


# --------------------------------------------------------------------------- the link


MAX_BITRATE = 1_000_000  # classic CAN [bit/s]; the protocol has no CAN FD frames


def check_bitrate(bitrate: int | None) -> int | None:
    """``bitrate`` as the bus option: None, or an integer in 1..1 000 000 bit/s."""
    if bitrate is None:
        return None
    if isinstance(bitrate, bool) or not isinstance(bitrate, int) or \
            not 0 < bitrate <= MAX_BITRATE:
        raise ScenarioError("--bitrate", f"a classic-CAN bit rate in 1..{MAX_BITRATE} bit/s "
                            "(e.g. 500000 or 1000000)", bitrate)
    return bitrate


def socketcan_bitrate(channel: str) -> int | None:
    """The bit rate a SocketCAN interface is configured for (``ip -details -json link show``),
    or None when it has none (vcan) or it cannot be read (no iproute2, no such interface)."""
    import json
    import shutil
    import subprocess

    ip = shutil.which("ip")
    if ip is None:
        return None
    try:
        proc = subprocess.run([ip, "-details", "-json", "link", "show", channel],
                              capture_output=True, text=True, timeout=10)
        info = json.loads(proc.stdout)[0]["linkinfo"]["info_data"]["bittiming"]
        return int(info["bitrate"])
    except (OSError, subprocess.SubprocessError, ValueError, LookupError, TypeError):
        return None


def open_bus(interface: str, channel: str, bitrate: int | None = None,
             **kwargs) -> can.BusABC:
    """A python-can bus; LinkError naming the interface when it cannot be opened.

    ``bitrate`` [bit/s] goes to the interfaces that set it themselves (pcan, kvaser, slcan,
    gs_usb, ixxat, ...). A SocketCAN interface gets its bit rate from the kernel
    (``ip link set can0 up type can bitrate 500000``, docs/can.md): there ``bitrate`` is checked
    against the interface's, and a different one is an error that gives the command to run.
    """
    bitrate = check_bitrate(bitrate)
    if bitrate is not None and interface == "socketcan":
        have = socketcan_bitrate(channel)
        if have is not None and have != bitrate:
            raise LinkError(
                f"--bitrate: {channel} runs at {have} bit/s, not {bitrate}; SocketCAN sets it "
                f"in the kernel: sudo ip link set {channel} down && sudo ip link set {channel} "
                f"up type can bitrate {bitrate}")
    elif bitrate is not None:
        kwargs["bitrate"] = bitrate
    try:
        return can.Bus(interface=interface, channel=channel, **kwargs)
    except (can.CanError, OSError, ValueError, ImportError, TypeError) as exc:
        raise LinkError(f"cannot open CAN interface {interface}:{channel}: {exc}") from exc


class CanLink:
    """Commands to one driver node over a python-can bus, and bounded receive loops.

    Parameters
    ----------
    bus : can.BusABC
        An open bus (see :func:`open_bus`); closed by :meth:`close` when ``own_bus``.
    node : int
        Driver node 0..63.
    """

    def __init__(self, bus: can.BusABC, node: int = 0, own_bus: bool = True) -> None:
        frame_id(node, "Estop")  # validates the node
        self.bus = bus
        self.node = int(node)
        self.own_bus = own_bus
        self.rejections: list[Rejection] = []
        self.heartbeat: Heartbeat | None = None
        self.assembler = TelemetryAssembler(self.node)
        self.last_send = time.monotonic()

    @classmethod
    def open(cls, interface: str, channel: str, node: int = 0, **kwargs) -> CanLink:
        return cls(open_bus(interface, channel, **kwargs), node)

    # ---------------------------------------------------------------- sending
    def send(self, msg: can.Message) -> None:
        try:
            self.bus.send(msg, timeout=0.2)
        except (can.CanError, OSError) as exc:
            raise LinkError(f"CAN send failed: {exc}") from exc
        self.last_send = time.monotonic()

    def settle(self, timeout: float = 1.0, latency: float = SETTLE_S,
               every: tuple[float, Callable[[], None]] | None = None) -> Heartbeat:
        """Wait until the driver has handled everything sent so far: the first heartbeat received
        `latency` s after the last command (the driver answers a bad frame at once, so its Error
        frame arrives before that heartbeat). Keep-alive frames sent by `every` while waiting
        do not move the mark. Returns the heartbeat."""
        mark = self.last_send + latency
        return self.wait_heartbeat(timeout + latency, after=mark, every=every)

    def send_message(self, message: str, raw: dict[str, int] | None = None) -> None:
        self.send(encode(self.node, message, raw))

    def send_raw(self, command: int, data: bytes = b"", *, rtr: bool = False,
                 extended: bool = False, node: int | None = None) -> None:
        """Any frame, valid or not (for tests and bus diagnostics)."""
        n = self.node if node is None else node
        self.send(can.Message(arbitration_id=(n << CMD_BITS) | command, data=data,
                              is_remote_frame=rtr, is_extended_id=extended,
                              dlc=len(data)))

    def estop(self) -> None:
        self.send_message("Estop")

    def clear_faults(self) -> None:
        self.send_message("ClearFaults")

    def set_controller(self, controller: str | int, enable: bool) -> None:
        names = {v.lower(): k for k, v in CONTROLLERS.items()}
        kind = controller if isinstance(controller, int) else names.get(str(controller).lower())
        if kind is None:
            raise LinkError(f"unknown controller {controller!r}; known: {', '.join(names)}")
        self.send_message("SetController", {"Controller": kind, "Enable": int(bool(enable))})

    def set_param(self, name: str | int, value: float | None = None, *,
                  mantissa: int | None = None, shift: int | None = None, commit: bool = True
                  ) -> tuple[int, int]:
        """Set one parameter, by value (quantized as ``tau_gain_from_double``, shift >= 0) or by
        raw mantissa/shift."""
        idx = param_index(name)
        if mantissa is None:
            if value is None:
                raise LinkError("set_param: give a value or a mantissa and shift")
            mantissa, shift = gain_from_double(float(value), 0, str(name))
        self.send_message("SetParam", {"Index": idx, "Shift": int(shift or 0),
                                       "Mantissa": int(mantissa), "Commit": int(bool(commit))})
        return int(mantissa), int(shift or 0)

    def set_params(self, values: dict[str | int, float]) -> None:
        """Stage every value and commit with the last: one period boundary for the whole set."""
        items = list(values.items())
        for i, (k, v) in enumerate(items):
            self.set_param(k, v, commit=(i == len(items) - 1))

    def set_link(self, telemetry_div: int, watchdog_ms: int) -> None:
        self.send_message("SetLink", {"TelemetryDivider": int(telemetry_div),
                                      "WatchdogMs": int(watchdog_ms)})

    def setpoint(self, position: float, velocity: float = 0.0) -> None:
        self.send_message("Setpoint", {"Position": q31_strict(position, "setpoint position"),
                                       "Velocity": q31_strict(velocity, "setpoint velocity")})

    def feed_forward(self, output: float) -> None:
        self.send_message("FeedForward", {"Output": q31_strict(output, "feed-forward")})

    def version(self, timeout: float = 1.0) -> ImageVersion:
        """Ask for every part of the image identity, one Version request at a time (the
        driver's transmit FIFO is short), and join the answers."""
        parts: dict[int, int] = {}
        for part in range(_version_parts()):
            self.send_message("Version", {"Part": part})

            def on(item, part=part):
                if isinstance(item, _Part) and item.name == "VersionInfo" and \
                        item.values["Part"] == part:
                    parts[part] = item.values["Data"]
                    return True
                return isinstance(item, Rejection)

            self.run(timeout, on)
            rej = self.take_rejections()
            if rej:
                raise LinkError("; ".join(str(r) for r in rej))
            if part not in parts:
                raise LinkError(f"no VersionInfo part {part} from node {self.node} "
                                f"within {timeout:g} s")
        return ImageVersion.from_parts(parts)

    # ---------------------------------------------------------------- receiving
    def poll(self, timeout: float) -> Heartbeat | Rejection | TelemetrySample | None:
        """Receive one frame of this node (waiting at most `timeout` s) and account for it."""
        try:
            msg = self.bus.recv(timeout=max(timeout, 0.0))
        except (can.CanError, OSError) as exc:
            raise LinkError(f"CAN receive failed: {exc}") from exc
        return None if msg is None else self._account(msg)

    def _account(self, msg: can.Message) -> Heartbeat | Rejection | TelemetrySample | None:
        """Decode a received frame and keep what it tells: the latest heartbeat, rejections,
        telemetry parts (a complete burst comes back as a sample)."""
        item = decode(msg)
        if item is None or item.node != self.node:
            return None
        if isinstance(item, Heartbeat):
            self.heartbeat = item
            return item
        if isinstance(item, Rejection):
            self.rejections.append(item)
            return item
        if item.name == "VersionInfo":
            return item
        return self.assembler.push(item)

    def run(self, duration: float, on_item: Callable[[object], bool | None] | None = None,
            every: tuple[float, Callable[[], None]] | None = None) -> None:
        """Receive for `duration` s; stop early when on_item returns True; call every[1] each
        every[0] s (the keep-alive that feeds the driver's watchdog)."""
        end = time.monotonic() + duration
        next_call = time.monotonic()
        while True:
            now = time.monotonic()
            if now >= end:
                return
            if every is not None and now >= next_call:
                every[1]()
                next_call = now + every[0]
            wait = end - now if every is None else min(end, next_call) - now
            item = self.poll(min(wait, 0.05))
            if item is not None and on_item is not None and on_item(item):
                return

    def wait_heartbeat(self, timeout: float = 1.0,
                       pred: Callable[[Heartbeat], bool] | None = None,
                       after: float | None = None,
                       every: tuple[float, Callable[[], None]] | None = None) -> Heartbeat:
        """The next heartbeat (satisfying pred, received at or after time.monotonic() `after`);
        LinkError on timeout. `every` as in :meth:`run` (a keep-alive while waiting)."""
        got: list[Heartbeat] = []

        def on(item):
            if (isinstance(item, Heartbeat) and (pred is None or pred(item)) and
                    (after is None or item.t >= after)):
                got.append(item)
                return True
            return None

        self.run(timeout, on, every)
        if not got:
            what = "heartbeat" if pred is None else "heartbeat in the expected state"
            last = f" (last: {self.heartbeat})" if self.heartbeat else ""
            raise LinkError(f"no {what} from node {self.node} within {timeout:g} s{last}")
        return got[0]

    def samples(self, duration: float,
                every: tuple[float, Callable[[], None]] | None = None,
                count: int | None = None) -> list[TelemetrySample]:
        """Telemetry samples received during `duration` s (or until `count` of them)."""
        out: list[TelemetrySample] = []

        def on(item):
            if isinstance(item, TelemetrySample):
                out.append(item)
            return count is not None and len(out) >= count

        self.run(duration, on, every)
        return out

    def drain(self, limit: int = 100000) -> int:
        """Handle every frame already received (heartbeats, rejections, telemetry), without
        waiting; returns how many were read. Use before sampling what happens from now on."""
        n = 0
        while n < limit:
            try:
                msg = self.bus.recv(timeout=0.0)
            except (can.CanError, OSError) as exc:
                raise LinkError(f"CAN receive failed: {exc}") from exc
            if msg is None:
                break
            n += 1
            self._account(msg)
        return n

    def take_rejections(self) -> list[Rejection]:
        r, self.rejections = self.rejections, []
        return r

    def close(self) -> None:
        if self.own_bus:
            try:
                self.bus.shutdown()
            except (can.CanError, OSError):
                pass

    def __enter__(self) -> CanLink:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

