"""LCM event logs read defensively (tauctl.lcm_log): the format against liblcm's reader and
writer, every kind of damage reported where it is and skipped, the replay command's errors.

The format reference is LCM's own implementation: logs written here must read back identically
through ``lcm.EventLog``, and logs written by ``lcm.EventLog`` through :class:`LogReader`.
"""

from __future__ import annotations

import struct
import subprocess
import sys
from pathlib import Path

import lcm
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from tauctl import lcm_types as T
from tauctl.errors import LinkError, ScenarioError
from tauctl.lcm_log import HEADER, LogReader, LogWriter, encode_event
from tauctl.record import identify_log, read_log


def telemetry(seq: int) -> bytes:
    m = T.telemetry_t()
    m.utime, m.sequence, m.tick = 1000 * seq, seq, seq
    m.setpoint = 0.01 if seq >= 10 else 0.0
    m.n_measured, m.measured = 2, [0.01 * (1 - 0.9**seq) if seq >= 10 else 0.0, 0.0]
    m.n_delayed, m.delayed, m.n_plant, m.plant = 0, [], 0, []
    return m.encode()


def params() -> bytes:
    p = T.params_t()
    p.scenario, p.controller, p.rate_hz, p.decimation, p.speed = "unit", "pd", 1000.0, 1, 1.0
    p.n_measured, p.measured_names = 2, ["x1", "v1"]
    return p.encode()


def _events(n: int = 40) -> list[tuple[int, str, bytes]]:
    out = [(1_700_000_000_000_000, T.CHANNEL_PARAMS, params())]
    out += [(1_700_000_000_000_000 + 1000 * (i + 1), T.CHANNEL_TELEMETRY, telemetry(i))
            for i in range(n)]
    return out


def _log_bytes(events) -> bytes:
    return b"".join(encode_event(i, ts, ch, data) for i, (ts, ch, data) in enumerate(events))


def _offsets(events) -> list[int]:
    offs, o = [], 0
    for _ts, ch, data in events:
        offs.append(o)
        o += HEADER + len(ch) + len(data)
    return offs


# --------------------------------------------------------------------------- the format


def test_written_logs_read_back_identically_through_liblcm(tmp_path):
    evs = _events()
    path = tmp_path / "ours.lcmlog"
    with LogWriter(path) as w:
        for ts, ch, data in evs:
            w.write_event(ts, ch, data)
    theirs = [(e.eventnum, e.timestamp, e.channel, e.data) for e in lcm.EventLog(str(path), "r")]
    assert theirs == [(i, ts, ch, data) for i, (ts, ch, data) in enumerate(evs)]
    with LogReader(path) as r:
        ours = [(e.number, e.timestamp, e.channel, e.data) for e in r]
        assert r.damage == [] and r.events == len(evs)
    assert ours == theirs


def test_logs_written_by_liblcm_read_identically(tmp_path):
    path = tmp_path / "theirs.lcmlog"
    log = lcm.EventLog(str(path), "w", overwrite=True)
    for ts, ch, data in _events():
        log.write_event(ts, ch, data)
    log.close()
    with LogReader(path) as r:
        ours = [(e.timestamp, e.channel, e.data) for e in r]
    assert ours == [(e.timestamp, e.channel, e.data) for e in lcm.EventLog(str(path), "r")]
    assert path.read_bytes() == _log_bytes(_events())  # byte for byte the same format


def test_writer_is_atomic_and_refuses_what_it_must_not_replace(tmp_path):
    path = tmp_path / "x.lcmlog"
    w = LogWriter(path)
    w.write_event(1, "A", b"1")
    assert not path.exists()                      # only the temporary file beside it so far
    w.abort()
    assert list(tmp_path.iterdir()) == []         # nothing left
    with pytest.raises(RuntimeError), LogWriter(path) as w:
        w.write_event(1, "A", b"1")
        raise RuntimeError("fails while recording")
    assert list(tmp_path.iterdir()) == []
    with LogWriter(path) as w:
        w.write_event(1, "A", b"1")
    with pytest.raises(LinkError, match="exists"):
        LogWriter(path)
    with pytest.raises(LinkError, match="directory"):
        LogWriter(tmp_path)
    with pytest.raises(LinkError, match="does not exist"):
        LogWriter(tmp_path / "no" / "such.lcmlog")
    assert [p.name for p in tmp_path.iterdir()] == ["x.lcmlog"]


# --------------------------------------------------------------------------- damage


def _damaged(kind: str) -> tuple[bytes, int, int]:
    """A log with event 20 damaged in one way: (bytes, offset of the damage, events lost)."""
    evs = _events()
    raw = bytearray(_log_bytes(evs))
    off = _offsets(evs)[20]
    if kind == "huge_data_length":       # liblcm reads past its buffer here (SIGSEGV)
        struct.pack_into(">I", raw, off + 24, 0x7FFFFFFF)
    elif kind == "negative_data_length":
        struct.pack_into(">i", raw, off + 24, -5)
    elif kind == "zero_channel_length":
        struct.pack_into(">I", raw, off + 20, 0)
    elif kind == "huge_channel_length":
        struct.pack_into(">I", raw, off + 20, 100_000)
    elif kind == "bad_sync":
        raw[off] ^= 0xFF
    elif kind == "binary_channel":
        raw[off + HEADER] = 0x01
    elif kind == "garbage_inserted":
        raw[off:off] = b"\x00\x11" * 37
        return bytes(raw), off, 0              # nothing lost: only the garbage is skipped
    return bytes(raw), off, 1


@pytest.mark.parametrize("kind", ["huge_data_length", "negative_data_length",
                                  "zero_channel_length", "huge_channel_length", "bad_sync",
                                  "binary_channel", "garbage_inserted"])
def test_a_damaged_event_is_reported_where_it_is_and_the_rest_is_read(kind):
    raw, off, lost = _damaged(kind)
    with LogReader.from_buffer(raw) as r:
        evs = list(r)
        dmg = r.damage
    assert len(evs) == len(_events()) - lost
    assert len(dmg) == 1 and dmg[0].offset == off and dmg[0].after_event == 20
    assert not dmg[0].tail
    # every byte is accounted for: in an event or in the damaged region
    assert sum(HEADER + len(e.channel) + len(e.data) for e in evs) + dmg[0].length == len(raw)
    assert [e.number for e in evs] == [i for i in range(len(_events())) if not lost or i != 20]


def test_a_cut_off_last_event_is_a_truncated_tail():
    raw = _log_bytes(_events())
    last = _offsets(_events())[-1]
    for keep in (3, HEADER - 1, HEADER + 5, HEADER + 40):  # in the header, channel, data
        with LogReader.from_buffer(raw[:last + keep]) as r:
            assert len(list(r)) == len(_events()) - 1
            assert r.truncated_tail and len(r.damage) == 1
            assert (r.damage[0].offset, r.damage[0].length) == (last, keep)


def test_read_log_counts_foreign_channels_and_wrong_types(tmp_path):
    evs = _events()
    evs.insert(5, (1, "OTHER_ROBOT", b"\x01\x02"))
    evs.insert(9, (2, T.CHANNEL_TELEMETRY, params()))        # a params_t on the telemetry channel
    raw, _, _ = _damaged("huge_data_length")
    path = tmp_path / "mixed.lcmlog"
    path.write_bytes(_log_bytes(evs) + raw)
    data = read_log(path)
    assert data.foreign == {"OTHER_ROBOT": 1}
    assert data.wrong_type == {T.CHANNEL_TELEMETRY: 1}
    assert data.malformed["fingerprint"] == 1
    assert len(data.damage) == 1 and data.damage[0].offset == len(_log_bytes(evs)) + \
        _offsets(_events())[20]
    text = "\n".join(data.problems())
    assert "OTHER_ROBOT 1" in text and "wrong fingerprint" in text and "damaged region" in text


def _tauctl(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "tauctl", *args], capture_output=True,
                          text=True, timeout=60)


def test_replay_reports_a_damaged_log_and_still_answers(tmp_path):
    raw, off, _ = _damaged("huge_data_length")
    path = tmp_path / "damaged.lcmlog"
    path.write_bytes(raw)
    out = _tauctl("replay", str(path), "--order", "1", "--skip", "0")
    assert out.returncode == 0, out.stderr
    assert f"damaged region at byte {off} (after event 20)" in out.stdout
    assert "Traceback" not in out.stderr


@pytest.mark.parametrize("args, field", [
    (["--stride", "0"], "--stride"), (["--band=-1"], "--band"), (["--skip", "nan"], "--skip"),
    (["--field", "measured[99]"], "--field"), (["--order", "0"], "--order"),
    (["--t-start", "inf"], "--t-start"),
])
def test_replay_options_are_checked_with_errors_naming_them(tmp_path, args, field):
    path = tmp_path / "ok.lcmlog"
    path.write_bytes(_log_bytes(_events()))
    out = _tauctl("replay", str(path), *args)
    assert out.returncode == 2, out
    assert out.stderr.startswith(f"error: {field}: expected "), out.stderr
    assert "Traceback" not in out.stderr


def test_replay_of_a_directory_or_an_empty_file_says_so(tmp_path):
    out = _tauctl("replay", str(tmp_path))
    assert out.returncode == 2 and "got a directory" in out.stderr
    (tmp_path / "empty.lcmlog").write_bytes(b"")
    out = _tauctl("replay", str(tmp_path / "empty.lcmlog"))
    assert out.returncode == 2 and "holds no LCM events (0 bytes)" in out.stderr


def test_identify_log_checks_its_options_before_any_work():
    data = read_log(LogReader.from_buffer(_log_bytes(_events())))
    for kw in ({"stride": 0}, {"band": float("nan")}, {"skip": -1.0}, {"order": True}):
        with pytest.raises(ScenarioError):
            identify_log(data, **kw)


# --------------------------------------------------------------------------- any bytes at all


@settings(max_examples=300, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.too_slow])
@given(st.data())
def test_any_corruption_of_a_log_is_accounted_for_byte_by_byte(draw):
    """Whatever bytes are flipped, cut, inserted or deleted: the reader never raises, every
    event it yields is byte-identical to the file at its offset, and events plus damaged
    regions cover the file exactly, in order."""
    raw = bytearray(_log_bytes(_events(12)))
    for _ in range(draw.draw(st.integers(1, 6))):
        op = draw.draw(st.sampled_from(["flip", "insert", "delete", "cut"]))
        i = draw.draw(st.integers(0, max(0, len(raw) - 1)))
        if op == "flip" and raw:
            raw[i] ^= draw.draw(st.integers(1, 255))
        elif op == "insert":
            raw[i:i] = draw.draw(st.binary(min_size=1, max_size=40))
        elif op == "delete":
            del raw[i:i + draw.draw(st.integers(1, 40))]
        else:
            del raw[i:]
    raw = bytes(raw)
    with LogReader.from_buffer(raw) as r:
        pieces = [(e.offset, HEADER + len(e.channel) + len(e.data), e) for e in r]
        pieces += [(d.offset, d.length, None) for d in r.damage]
    pieces.sort(key=lambda p: p[0])
    pos = 0
    for off, n, ev in pieces:
        assert off == pos and n > 0
        if ev is not None:
            assert raw[off:off + n] == encode_event(ev.number, ev.timestamp, ev.channel, ev.data)
        pos += n
    assert pos == len(raw)
    try:
        read_log(LogReader.from_buffer(raw))
    except LinkError as exc:  # no events at all: an error that says so, not a crash
        assert "holds no LCM events" in str(exc)


def test_the_fuzz_target_runs_its_own_seeds():
    """tests/fuzz/fuzz_lcm_log.py's checks on its seed corpus (the target make fuzz-lcm runs)."""
    root = Path(__file__).resolve().parents[2]
    sys.path.insert(0, str(root / "tests" / "fuzz"))
    try:
        import fuzz_lcm_log
    finally:
        sys.path.pop(0)
    seeds = fuzz_lcm_log.seeds()
    assert len(seeds) >= 4
    for s in seeds:
        fuzz_lcm_log.check(s)
