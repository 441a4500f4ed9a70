"""LCM event logs read and written directly, defensively: a damaged log is reported, never a crash.

The format is the one ``lcm-logger`` writes and ``lcm-logplayer`` plays (LCM's "event log"
format): a sequence of events, each a 28-byte big-endian header followed by its channel name and
its payload::

    uint32 sync        0xEDA1DA01
    int64  event number (lcm-logger counts from 0; gaps are allowed)
    int64  timestamp   [us since the Unix epoch: the receive time]
    int32  channel length (bytes, > 0)
    int32  data length    (bytes, >= 0)
    char   channel[channel length]     (no terminator)
    byte   data[data length]

liblcm's reader trusts both lengths (a data length of 0x7fffffff makes it read past the end of
its buffer), so tauctl does not hand a log to it. :class:`LogReader` checks every header against
the file before it touches the payload: the sync word, a channel length of 1..``MAX_CHANNEL``
printable ASCII bytes, a data length that fits in the rest of the file. An event that fails is a
damaged region: the reader reports where it starts (byte offset, and the number of good events
before it), searches forward for the next sync word whose header passes the same checks, and
counts the bytes it skipped. An event cut off by the end of the file (a logger killed while
writing) is reported as a truncated tail. The file is memory-mapped, so memory does not grow
with its size.

:class:`LogWriter` writes the same format (what ``lcm.EventLog(path, "w")`` writes), into a
temporary file beside the target that :meth:`LogWriter.close` renames into place: a failed or
interrupted recording leaves no half-written log under the target name.
"""

from __future__ import annotations

import mmap
import os
import struct
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import NamedTuple

from .errors import LinkError, OutputError
from .output import Transaction

__all__ = [
    "SYNC",
    "HEADER",
    "MAX_CHANNEL",
    "Event",
    "Damage",
    "LogReader",
    "LogWriter",
    "encode_event",
]

SYNC = 0xEDA1DA01
_HDR = struct.Struct(">IqqII")  # lengths read unsigned: a "negative" one fails the size check
HEADER = _HDR.size  # 28 bytes
_SYNC_BYTES = SYNC.to_bytes(4, "big")
#: Longest channel name accepted (liblcm's own limit is 63 bytes; other writers may differ).
MAX_CHANNEL = 255


class Event(NamedTuple):
    """One event of a log, with where it starts in the file."""

    offset: int        # byte offset of the event's header
    number: int        # event number from the header
    timestamp: int     # receive time [us since the Unix epoch]
    channel: str
    data: bytes


@dataclass(frozen=True)
class Damage:
    """A region of a log that is not a valid event."""

    offset: int        # byte offset where the bad data starts
    after_event: int   # good events read before it (so it is at event index after_event)
    length: int        # bytes skipped (to the next valid event, or to the end of the file)
    reason: str        # what failed first: "sync word", "channel length", "data length", ...
    tail: bool = False  # the region runs to the end of the file (a cut-off last event)

    def describe(self) -> str:
        where = f"byte {self.offset} (after event {self.after_event})"
        if self.tail:
            return f"truncated at {where}: {self.length} bytes of a cut-off event ({self.reason})"
        return f"damaged region at {where}: {self.length} bytes skipped ({self.reason})"


def _channel_ok(raw: bytes) -> bool:
    return all(0x20 < b < 0x7F for b in raw)


@dataclass
class LogReader:
    """Iterate over the valid events of an LCM log; damaged regions go to :attr:`damage`.

    >>> with LogReader("run.lcmlog") as log:       # doctest: +SKIP
    ...     for ev in log:
    ...         ...
    ...     print(log.events, log.damage)
    """

    path: str | Path | bytes
    events: int = 0
    damage: list[Damage] = field(default_factory=list)
    size: int = 0

    def __post_init__(self) -> None:
        self._channels: dict[bytes, str] = {}  # channel names seen, checked once
        if isinstance(self.path, bytes | bytearray | memoryview):  # from_buffer
            self._map, self._f = bytes(self.path), None
            self.size, self.path = len(self._map), Path("<buffer>")
            return
        self.path = Path(self.path)
        if self.path.is_dir():
            raise LinkError(f"log {self.path}: expected an LCM log file, got a directory")
        if not self.path.exists():
            raise LinkError(f"log {self.path} does not exist")
        try:
            self._f = open(self.path, "rb")  # noqa: SIM115 (closed in close())
        except OSError as exc:
            raise LinkError(f"cannot read log {self.path}: {exc.strerror or exc}") from exc
        try:
            self.size = os.fstat(self._f.fileno()).st_size
            self._map = (mmap.mmap(self._f.fileno(), 0, access=mmap.ACCESS_READ)
                         if self.size > 0 else b"")
        except (OSError, ValueError) as exc:
            self._f.close()
            raise LinkError(f"cannot read log {self.path}: {exc}") from exc

    @classmethod
    def from_buffer(cls, data: bytes) -> LogReader:
        """A reader over a log held in memory (tests and the fuzz target)."""
        return cls(bytes(data))

    @property
    def damaged_bytes(self) -> int:
        return sum(d.length for d in self.damage)

    @property
    def truncated_tail(self) -> bool:
        return bool(self.damage) and self.damage[-1].tail

    def _check(self, off: int) -> tuple[str | None, tuple]:
        """Why the event at ``off`` is invalid (None if it is valid), and its header."""
        buf, size = self._map, self.size
        if off + HEADER > size:
            return "header cut off by the end of the file", ()
        h = _HDR.unpack_from(buf, off)
        sync, _num, _ts, clen, dlen = h
        if sync != SYNC:
            return "sync word", h
        if not 0 < clen <= MAX_CHANNEL:
            return f"channel length {clen}", h
        if clen > size - off - HEADER:
            return f"channel length {clen} beyond the end of the file", h
        raw = buf[off + HEADER: off + HEADER + clen]
        if raw not in self._channels:
            if not _channel_ok(raw):
                return "channel name not printable ASCII", h
            self._channels[raw] = raw.decode("ascii")
        if dlen > size - off - HEADER - clen:
            return f"data length {dlen} beyond the end of the file", h
        return None, h

    def _resync(self, start: int) -> int:
        """Offset of the next valid event after ``start`` (one that ends at the end of the file
        or is followed by another sync word), or the file size."""
        buf, size = self._map, self.size
        pos = start + 1
        while True:
            pos = buf.find(_SYNC_BYTES, pos)
            if pos < 0:
                return size
            why, h = self._check(pos)
            if why is None:
                end = pos + HEADER + h[3] + h[4]
                if end == size or buf[end:end + 4] == _SYNC_BYTES:
                    return pos
            pos += 1

    def __iter__(self) -> Iterator[Event]:
        buf, size = self._map, self.size
        off = 0
        while off < size:
            why, h = self._check(off)
            if why is None:
                _sync, num, ts, clen, dlen = h
                ch = self._channels[buf[off + HEADER: off + HEADER + clen]]
                start = off + HEADER + clen
                self.events += 1
                yield Event(off, num, ts, ch, bytes(buf[start:start + dlen]))
                off = start + dlen
                continue
            nxt = self._resync(off)
            cut = "beyond the end of the file" in why or "cut off" in why
            self.damage.append(Damage(off, self.events, nxt - off, why,
                                      tail=nxt == size and cut))
            off = nxt

    def close(self) -> None:
        if isinstance(self._map, mmap.mmap):
            self._map.close()
        if self._f is not None:
            self._f.close()

    def __enter__(self) -> LogReader:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def encode_event(number: int, timestamp: int, channel: str, data: bytes) -> bytes:
    """One event in the log format (header, channel, data)."""
    ch = channel.encode("ascii")
    return _HDR.pack(SYNC, int(number), int(timestamp), len(ch), len(data)) + ch + bytes(data)


class LogWriter:
    """Write an LCM log: events numbered from 0, under the output policy of :mod:`tauctl.output`
    (a temporary beside the target, renamed on close with the umask's permissions; a device or
    FIFO written in place; a directory, socket or missing folder refused).

    ``overwrite=False`` refuses an existing target. :meth:`abort` (or an exception inside a
    ``with`` block) removes the temporary file and leaves the target as it was.
    """

    def __init__(self, path: str | Path, overwrite: bool = False, option: str = "log") -> None:
        self.path = Path(path)
        self._tx = Transaction()
        try:
            self._f = self._tx.open(path, option, binary=True, overwrite=overwrite,
                                    exists_hint=" (use --force to overwrite)")
        except OutputError as exc:
            raise LinkError(str(exc)) from exc
        self._done = False
        self.events = 0
        self.bytes = 0

    def write_event(self, timestamp: int, channel: str, data: bytes) -> None:
        rec = encode_event(self.events, timestamp, channel, data)
        try:
            self._f.write(rec)
        except OutputError as exc:
            raise LinkError(str(exc)) from exc
        self.events += 1
        self.bytes += len(rec)

    def close(self) -> None:
        """Flush and rename the log into place (nothing is left behind on failure)."""
        if self._done:
            return
        self._done = True
        try:
            self._tx.commit()
        except OutputError as exc:
            raise LinkError(f"cannot write log {self.path}: {exc.reason}") from exc

    def abort(self) -> None:
        self._done = True
        self._tx.abort()

    def __enter__(self) -> LogWriter:
        return self

    def __exit__(self, exc_type, *_exc) -> None:
        if exc_type is None or exc_type is KeyboardInterrupt:
            self.close()
        else:
            self.abort()
