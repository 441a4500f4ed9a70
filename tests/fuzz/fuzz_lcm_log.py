"""Fuzz target: arbitrary bytes as an LCM event log, through tauctl's log reader and read_log.

Run by ``make fuzz-lcm`` (atheris, libFuzzer's engine for Python: coverage of tauctl.lcm_log,
tauctl.record and tauctl.lcm_link is instrumented). For every input it checks what the reader
promises (tauctl/lcm_log.py): it never raises; each event it yields is byte-identical to the file
at its offset; events and damaged regions cover the input exactly, in order; read_log either
returns or raises the LinkError that says the log holds no events. A broken promise raises
AssertionError, which atheris reports as a crash with the input saved.

The seed corpus (``seeds()``) is made here from the generated LCM types: valid logs of each
tauctl type, one with a foreign channel, and damaged ones.
"""

from __future__ import annotations

import struct
import sys


def _tauctl():
    from tauctl import lcm_types as T
    from tauctl.errors import LinkError
    from tauctl.lcm_log import HEADER, LogReader, encode_event
    from tauctl.record import read_log
    return T, LinkError, HEADER, LogReader, encode_event, read_log


def check(data: bytes) -> None:
    _T, LinkError, HEADER, LogReader, encode_event, read_log = _tauctl()
    with LogReader.from_buffer(data) as r:
        pieces = [(e.offset, HEADER + len(e.channel) + len(e.data), e) for e in r]
        pieces += [(d.offset, d.length, None) for d in r.damage]
    pieces.sort(key=lambda p: p[0])
    pos = 0
    for off, n, ev in pieces:
        assert off == pos and n > 0, (off, pos, n)
        if ev is not None:
            assert data[off:off + n] == encode_event(ev.number, ev.timestamp, ev.channel,
                                                     ev.data)
        pos += n
    assert pos == len(data), (pos, len(data))
    try:
        read_log(LogReader.from_buffer(data))
    except LinkError as exc:
        assert "holds no LCM events" in str(exc), exc


def seeds() -> list[bytes]:
    T, _LinkError, HEADER, _LogReader, encode_event, _read_log = _tauctl()
    tel = T.telemetry_t()
    tel.n_measured, tel.measured, tel.n_delayed, tel.delayed = 2, [0.1, -0.2], 1, [0.3]
    tel.n_plant, tel.plant = 0, []
    par = T.params_t()
    par.scenario, par.controller, par.rate_hz = "seed", "pd", 1000.0
    par.n_gains, par.gain_names, par.gain_values = 1, ["kp"], [1.0]
    req = T.param_request_t()
    req.n, req.names, req.values = 1, ["kp"], [2.0]
    resp = T.param_response_t()
    resp.accepted, resp.message, resp.params = True, "", par
    evs = [(T.CHANNEL_PARAMS, par.encode()), (T.CHANNEL_PARAM_REQUEST, req.encode()),
           (T.CHANNEL_PARAM_RESPONSE, resp.encode())]
    for k in range(10):
        tel.sequence = tel.tick = k
        evs.append((T.CHANNEL_TELEMETRY, tel.encode()))
    good = b"".join(encode_event(i, 1000 * i, ch, d) for i, (ch, d) in enumerate(evs))
    huge = bytearray(good)
    struct.pack_into(">I", huge, 24, 0x7FFFFFFF)  # the first event's data length
    foreign = good + encode_event(99, 5, "OTHER", b"\x00" * 3)
    return [good, bytes(huge), foreign, good[:-7], good[:HEADER], b""]


def main() -> None:
    import os
    from pathlib import Path

    import atheris

    with atheris.instrument_imports(include=["tauctl"]):
        import tauctl.lcm_link  # noqa: F401
        import tauctl.lcm_log  # noqa: F401
        import tauctl.record  # noqa: F401
    args = sys.argv[1:]
    corpus = next((a for a in args if not a.startswith("-")), None)
    if corpus is not None and Path(corpus).is_dir() and not any(Path(corpus).iterdir()):
        for i, s in enumerate(seeds()):
            tmp = Path(corpus) / f".seed-{i}.tmp"
            tmp.write_bytes(s)
            os.replace(tmp, Path(corpus) / f"seed-{i}")
    atheris.Setup([sys.argv[0], *args], check)
    atheris.Fuzz()


if __name__ == "__main__":
    main()
