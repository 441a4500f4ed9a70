"""LCM plumbing shared by the driver, the monitor, the recorder and replay.

- provider URLs (:func:`udpm_url`, :func:`private_url` for a private loopback group per process);
- :class:`Decoder`: decodes raw bytes into a tauctl type, *counts* malformed messages (wrong
  fingerprint, truncated, trailing bytes, non-finite lengths) and never raises;
- :class:`SequenceTracker`: drops, duplicates and publisher restarts from ``sequence`` numbers;
- :func:`field_value` / :func:`resolve_field`: the ``measured[0]`` / ``u_sat`` / ``q1`` field
  syntax the monitor and replay accept;
- :class:`Link`: one ``lcm.LCM`` with typed, counted subscriptions and bounded handling loops.
"""

from __future__ import annotations

import math
import os
import re
import struct
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import lcm

from . import lcm_types as T
from .errors import LinkError

__all__ = [
    "udpm_url",
    "private_url",
    "with_recv_buffer",
    "RECV_BUF_SIZE",
    "now_us",
    "Decoder",
    "SequenceTracker",
    "MALFORMED_REASONS",
    "field_value",
    "resolve_field",
    "numeric_fields",
    "Link",
    "request_params",
    "stop_on_sigterm",
]

DEFAULT_GROUP = "239.255.76.67"
DEFAULT_PORT = 7667


def udpm_url(group: str = DEFAULT_GROUP, port: int = DEFAULT_PORT, ttl: int = 0) -> str:
    """A udpm provider URL; ``ttl=0`` keeps every packet on this host."""
    return f"udpm://{group}:{int(port)}?ttl={int(ttl)}"


def private_url(salt: int = 0) -> str:
    """A loopback udpm URL private to this process (group and port derived from the pid).

    Tests and scripted runs use it so that concurrent runs on one machine never hear each other.
    """
    k = (os.getpid() * 7919 + int(salt) * 104729 + int(time.monotonic_ns() // 1000)) & 0xFFFFFF
    group = f"239.255.{(k >> 8) % 254 + 1}.{k % 254 + 1}"
    port = 20000 + (k * 31 + int(salt)) % 40000
    return with_recv_buffer(udpm_url(group, port, ttl=0))


RECV_BUF_SIZE = 4 << 20  # bytes: ~4000 telemetry messages held by the kernel while a reader waits


def with_recv_buffer(url: str | None, size: int = RECV_BUF_SIZE) -> str | None:
    """``url`` with a large kernel receive buffer (liblcm's ``recv_buf_size`` udpm option) unless
    it sets one: a reader that is briefly starved of CPU (a loaded host) then loses nothing.
    The kernel caps it at net.core.rmem_max. Other providers are returned unchanged."""
    base = url or os.environ.get("LCM_DEFAULT_URL") or udpm_url()
    if not base.startswith("udpm://") or "recv_buf_size=" in base:
        return url
    return base + ("&" if "?" in base else "?") + f"recv_buf_size={int(size)}"


def now_us() -> int:
    """Wall clock [us since the Unix epoch] (the LCM log timestamp convention)."""
    return time.time_ns() // 1000


# --------------------------------------------------------------------------- decoding

MALFORMED_REASONS = ("fingerprint", "truncated", "trailing", "invalid")


@dataclass
class Decoder:
    """Decode one tauctl LCM type from raw bytes; malformed input is counted, never raised.

    Reasons: ``fingerprint`` (another type, or a corrupted header), ``truncated`` (the bytes end
    inside a field), ``trailing`` (bytes left after the last field, or a string cut short: the
    message does not re-encode to its own length), ``invalid`` (a negative array length or any
    other inconsistency the generated decoder rejects).
    """

    cls: type
    decoded: int = 0
    malformed: dict[str, int] = field(default_factory=lambda: dict.fromkeys(MALFORMED_REASONS, 0))
    check_length: bool = True

    def __post_init__(self) -> None:
        self._fp = self.cls._get_packed_fingerprint()

    @property
    def malformed_total(self) -> int:
        return sum(self.malformed.values())

    def __call__(self, data: bytes):
        """The decoded message, or None (and one more count in ``malformed``)."""
        if len(data) < 8 or data[:8] != self._fp:
            reason = "truncated" if len(data) < 8 and self._fp.startswith(bytes(data)) else None
            self.malformed[reason or "fingerprint"] += 1
            return None
        try:
            msg = self.cls.decode(data)
        except struct.error as exc:
            # "unpack requires a buffer of N bytes": the data ended inside a field; anything
            # else (a negative array length makes a bad format) is an inconsistent message.
            self.malformed["truncated" if "requires a buffer" in str(exc) else "invalid"] += 1
            return None
        except Exception:  # the generated decoder raises ValueError, UnicodeError, MemoryError...
            self.malformed["invalid"] += 1
            return None
        if not _counts_ok(msg):
            self.malformed["invalid"] += 1
            return None
        if self.check_length:
            try:
                n = len(msg.encode())
            except Exception:
                self.malformed["invalid"] += 1
                return None
            if n != len(data):
                self.malformed["trailing" if n < len(data) else "truncated"] += 1
                return None
        self.decoded += 1
        return msg


def _counts_ok(msg) -> bool:
    """Every ``n_x`` length field matches its array (a negative length decodes to an empty list)."""
    for name in msg.__slots__:
        if name.startswith("n_") or name == "n":
            n = getattr(msg, name)
            if not isinstance(n, int) or n < 0:
                return False
    return True


# --------------------------------------------------------------------------- sequence numbers


@dataclass
class SequenceTracker:
    """Counts drops from a publisher's sequence numbers (+1 per message).

    A forward gap of g counts g - 1 drops. A repeated or older number counts as a duplicate /
    reordering, except a jump back to 0 or 1, which is a publisher restart (counters continue).
    """

    received: int = 0
    drops: int = 0
    duplicates: int = 0
    restarts: int = 0
    last: int | None = None
    gaps: list[tuple[int, int]] = field(default_factory=list)  # (after, before), the last 16

    def update(self, seq: int) -> int:
        """Account for message ``seq``; return the number of messages dropped just before it."""
        self.received += 1
        seq = int(seq)
        if self.last is None:
            self.last = seq
            return 0
        if seq == self.last + 1:
            self.last = seq
            return 0
        if seq > self.last + 1:
            lost = seq - self.last - 1
            self.drops += lost
            self.gaps.append((self.last, seq))
            del self.gaps[:-16]
            self.last = seq
            return lost
        if seq <= 1 < self.last:
            self.restarts += 1
            self.last = seq
            return 0
        self.duplicates += 1
        return 0

    @property
    def expected(self) -> int:
        """Messages the publisher sent in the observed span (received + dropped - duplicates)."""
        return self.received + self.drops - self.duplicates

    @property
    def drop_fraction(self) -> float:
        return self.drops / self.expected if self.expected else 0.0


# --------------------------------------------------------------------------- field access

_FIELD_RE = re.compile(r"^([A-Za-z_][A-Za-z0-9_]*)(?:\[(\d+)\])?$")
_NAMED_ARRAYS = (("measured", "measured_names"), ("delayed", "delayed_names"),
                 ("plant", "plant_names"))
_SCALARS = ("setpoint", "u_raw", "u_sat", "u_q31", "status", "faults", "state", "tick",
            "sequence", "utime")


def resolve_field(spec: str, params=None) -> tuple[str, int | None]:
    """``"u_sat"`` -> (u_sat, None); ``"measured[1]"`` -> (measured, 1); a name from a
    params_t (``"x1"``, ``"x1(t-tau)"``) -> its array and index. Raises LinkError otherwise."""
    spec = spec.strip()
    if params is not None:
        for arr, names in _NAMED_ARRAYS:
            lst = list(getattr(params, names))
            if spec in lst:
                return arr, lst.index(spec)
    m = _FIELD_RE.match(spec)
    if m:
        name, idx = m.group(1), m.group(2)
        if idx is None and name in _SCALARS:
            return name, None
        if idx is not None and name in {a for a, _ in _NAMED_ARRAYS}:
            return name, int(idx)
    known = ", ".join(_SCALARS) + ", measured[i], delayed[i], plant[i]"
    raise LinkError(f"unknown telemetry field {spec!r} (known: {known}, or a name from params_t)")


def field_value(msg, ref: tuple[str, int | None]) -> float:
    """The value of a resolved field in a telemetry_t (NaN when the array is shorter)."""
    name, idx = ref
    v = getattr(msg, name)
    if idx is None:
        return float(v)
    return float(v[idx]) if idx < len(v) else math.nan


def numeric_fields(msg, params=None) -> dict[str, float]:
    """Every numeric field of a telemetry_t as ``{label: value}`` (labels from params if given)."""
    out: dict[str, float] = {k: float(getattr(msg, k)) for k in ("setpoint", "u_raw", "u_sat")}
    for arr, names in _NAMED_ARRAYS:
        labels = list(getattr(params, names)) if params is not None else []
        for i, v in enumerate(getattr(msg, arr)):
            out[labels[i] if i < len(labels) else f"{arr}[{i}]"] = float(v)
    return out


# --------------------------------------------------------------------------- the link


class Link:
    """One LCM connection with typed, counted subscriptions.

    >>> link = Link(url)                       # doctest: +SKIP
    >>> dec = link.subscribe("TAU_TELEMETRY", T.telemetry_t, on_msg)
    >>> link.spin(duration=1.0)                # dispatch for one second (bounded)
    """

    def __init__(self, url: str | None = None) -> None:
        self.url = url or os.environ.get("LCM_DEFAULT_URL") or None
        try:
            self.lc = lcm.LCM(self.url) if self.url else lcm.LCM()
        except (RuntimeError, OSError, ValueError) as exc:
            raise LinkError(f"cannot open LCM provider {self.url or '(default)'}: {exc}") from exc
        self._subs: list = []
        self.decoders: dict[str, Decoder] = {}

    def publish(self, channel: str, msg) -> None:
        data = msg if isinstance(msg, bytes | bytearray) else msg.encode()
        self.lc.publish(channel, bytes(data))

    def subscribe(
        self,
        channel: str,
        cls: type,
        callback: Callable[[str, object], None],
        queue: int | None = None,
    ) -> Decoder:
        """Call ``callback(channel, msg)`` for each well-formed ``cls`` message on ``channel``.

        Malformed messages are counted in the returned Decoder and skipped. ``queue`` sets the
        per-subscription queue capacity of liblcm (messages kept while the handler is behind).
        """
        dec = self.decoders.get(channel) or Decoder(cls)
        self.decoders[channel] = dec

        def handler(ch: str, data: bytes) -> None:
            msg = dec(data)
            if msg is not None:
                callback(ch, msg)

        sub = self.lc.subscribe(channel, handler)
        if queue:
            sub.set_queue_capacity(int(queue))
        self._subs.append(sub)
        return dec

    def subscribe_raw(self, channel: str, callback: Callable[[str, bytes], None],
                      queue: int | None = None) -> None:
        sub = self.lc.subscribe(channel, callback)
        if queue:
            sub.set_queue_capacity(int(queue))
        self._subs.append(sub)

    def handle(self, timeout_s: float) -> bool:
        """Dispatch at most one message, waiting up to ``timeout_s``; True if one was handled."""
        ms = max(0, int(round(timeout_s * 1000)))
        try:
            return self.lc.handle_timeout(ms) > 0
        except OSError as exc:
            raise LinkError(f"LCM receive failed: {exc}") from exc

    def drain(self, max_messages: int = 100000) -> int:
        """Dispatch every message already queued (no waiting); returns how many."""
        n = 0
        while n < max_messages and self.handle(0.0):
            n += 1
        return n

    def spin(self, duration: float, until: Callable[[], bool] | None = None,
             poll: float = 0.05) -> bool:
        """Dispatch for at most ``duration`` seconds, or until ``until()`` is true (checked after
        each message and each ``poll`` timeout). Returns whether ``until`` became true."""
        end = time.monotonic() + duration
        while True:
            if until is not None and until():
                return True
            left = end - time.monotonic()
            if left <= 0:
                return False
            self.handle(min(poll, left))

    def close(self) -> None:
        for sub in self._subs:
            try:
                self.lc.unsubscribe(sub)
            except (ValueError, RuntimeError):
                pass
        self._subs.clear()
        self.lc = None  # liblcm closes its sockets when the object is released

    def __enter__(self) -> Link:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


# --------------------------------------------------------------------------- live tuning client


def request_params(
    link: Link,
    values: dict[str, float],
    timeout: float = 5.0,
    client: str = "tauctl",
    request_id: int | None = None,
    resend: float = 1.0,
):
    """Send a param_request_t and wait for the matching param_response_t (None on timeout).

    The request is re-sent every ``resend`` seconds until answered (a driver that is still
    starting has no subscriber yet); the driver applies a request id once and answers a duplicate
    with the outcome of the first.
    """
    rid = int(request_id if request_id is not None else time.time_ns() & 0x7FFFFFFFFFFF)
    got: list = []
    link.subscribe(T.CHANNEL_PARAM_RESPONSE, T.param_response_t,
                   lambda _c, m: got.append(m) if m.request_id == rid else None)
    req = T.param_request_t()
    req.request_id, req.client = rid, client
    req.names, req.values = list(values), [float(v) for v in values.values()]
    req.n = len(req.names)
    end = time.monotonic() + timeout
    next_send = 0.0
    while not got and time.monotonic() < end:
        if time.monotonic() >= next_send:
            req.utime = now_us()
            link.publish(T.CHANNEL_PARAM_REQUEST, req)
            next_send = time.monotonic() + resend
        link.handle(0.02)
    return got[0] if got else None


# --------------------------------------------------------------------------- clean stops


class stop_on_sigterm:
    """Within the block, SIGTERM raises KeyboardInterrupt (as Ctrl-C does), so that ``kill PID``
    stops a recorder, monitor or driver through the same clean path (logs closed, summary
    printed). A SIGINT that the parent shell set to ignored is re-armed as well."""

    def __enter__(self):
        import signal

        def _raise(_sig, _frm):
            raise KeyboardInterrupt

        self._old = {}
        for sig in (signal.SIGTERM, signal.SIGINT):
            try:
                self._old[sig] = signal.signal(sig, _raise)
            except ValueError:  # not the main thread: leave the handlers alone
                pass
        return self

    def __exit__(self, *exc):
        import signal

        for sig, old in self._old.items():
            signal.signal(sig, old)
        return False
