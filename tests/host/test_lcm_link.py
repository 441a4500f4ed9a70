"""LCM link: udpm round trip on loopback, drops from sequence numbers, malformed messages,
the headless monitor, and logs (tauctl record, lcm-logger, truncated logs).

Every test uses a udpm group and port private to this process (lcm_link.private_url, ttl=0), and
every loop is bounded by a deadline.
"""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import lcm
import numpy as np
import pytest
from handshake import Lines, wait_until
from tauctl import lcm_types as T
from tauctl.lcm_link import Decoder, Link, SequenceTracker, private_url, resolve_field
from tauctl.monitor import Monitor, fault_names, run_headless, status_names
from tauctl.record import read_log, record


def telemetry(seq: int, n_meas: int = 2) -> object:
    m = T.telemetry_t()
    m.utime = 1000 * seq
    m.wall_utime = time.time_ns() // 1000
    m.sequence = seq
    m.tick = seq
    m.setpoint = 0.1
    m.n_measured = n_meas
    m.measured = [0.01 * seq + i for i in range(n_meas)]
    m.n_delayed = 1
    m.delayed = [0.5 * seq]
    m.n_plant = 0
    m.plant = []
    m.u_raw = -2.5 * seq
    m.u_sat = max(-1.0, -2.5 * seq)
    m.u_q31 = -(1 << 30)
    m.status = (1 << 0) | (1 << 8)
    m.faults = 0
    m.state = T.telemetry_t.STATE_RUNNING
    return m


def params(version: int = 0) -> object:
    p = T.params_t()
    p.scenario, p.controller, p.rate_hz, p.decimation, p.speed = "unit", "pd", 1000.0, 1, 1.0
    p.version, p.applied_tick = version, 0
    p.n_gains, p.gain_names, p.gain_values = 2, ["kp", "kd"], [12.5, 0.25]
    p.n_fw, p.fw_names, p.fw_mantissa, p.fw_shift = 2, ["pd.kp", "pd.kd"], [25, 1], [1, 2]
    p.pos_fs, p.vel_fs, p.u_fs = 0.125, 312.5, 2000.0
    p.n_delays, p.delay_names, p.delay_samples, p.delay_seconds = 1, ["tau"], [7], [0.007]
    p.n_measured, p.measured_names = 2, ["x1", "v1"]
    p.n_delayed, p.delayed_names = 1, ["x1(t-tau)"]
    p.n_plant, p.plant_names = 0, []
    return p


@pytest.fixture
def url():
    return private_url()


def _spin_until(link: Link, cond, timeout: float = 3.0) -> bool:
    return link.spin(timeout, until=cond, poll=0.02)


# --------------------------------------------------------------------------- round trip


def test_udpm_round_trip_preserves_every_field(url):
    got: list = []
    with Link(url) as rx, Link(url) as tx:
        rx.subscribe(T.CHANNEL_TELEMETRY, T.telemetry_t, lambda c, m: got.append(m))
        resp: list = []
        rx.subscribe(T.CHANNEL_PARAM_RESPONSE, T.param_response_t, lambda c, m: resp.append(m))
        sent = telemetry(42)
        tx.publish(T.CHANNEL_TELEMETRY, sent)
        r = T.param_response_t()
        r.request_id, r.accepted, r.error, r.message, r.applied_tick = 7, False, -2, "kp < 0", -1
        r.params = params(3)
        tx.publish(T.CHANNEL_PARAM_RESPONSE, r)
        assert _spin_until(rx, lambda: got and resp)
    m = got[0]
    for f in ("utime", "wall_utime", "sequence", "tick", "setpoint", "u_raw", "u_sat", "u_q31",
              "status", "faults", "state", "n_measured", "n_delayed"):
        assert getattr(m, f) == getattr(sent, f), f
    assert list(m.measured) == list(sent.measured) and list(m.delayed) == list(sent.delayed)
    q = resp[0]
    assert (q.request_id, q.accepted, q.error, q.message, q.applied_tick) == (7, False, -2,
                                                                             "kp < 0", -1)
    assert list(q.params.gain_names) == ["kp", "kd"] and q.params.version == 3
    assert list(q.params.delay_samples) == [7]


def test_round_trip_across_processes(url, tmp_path):
    """A publisher in another process (another liblcm instance) reaches this one (subscribed
    before the publisher starts)."""
    code = (
        "import sys\n"
        "from tauctl import lcm_types as T\n"
        "from tauctl.lcm_link import Link\n"
        "link = Link(sys.argv[1])\n"
        "for i in range(50):\n"
        "    m = T.telemetry_t(); m.sequence = i; m.tick = i; m.setpoint = 0.25\n"
        "    link.publish('TAU_TELEMETRY', m)\n"
    )
    got: list = []
    with Link(url) as rx:
        # a queue for the whole burst (liblcm keeps 30 messages per subscription by default)
        rx.subscribe(T.CHANNEL_TELEMETRY, T.telemetry_t, lambda c, m: got.append(m.sequence),
                     queue=1000)
        proc = subprocess.Popen([sys.executable, "-c", code, url])
        try:
            _spin_until(rx, lambda: len(got) >= 50, timeout=10.0)
        finally:
            proc.wait(timeout=10)
    assert got == list(range(50))


# --------------------------------------------------------------------------- sequence numbers


def test_sequence_tracker_counts_gaps_duplicates_and_restarts():
    s = SequenceTracker()
    for q in [5, 6, 7, 10, 11, 11, 9, 15, 0, 1, 2]:
        s.update(q)
    assert s.drops == 2 + 3          # 8, 9 missing; then 12, 13, 14
    assert s.duplicates == 2         # 11 again, 9 late
    assert s.restarts == 1           # back to 0
    assert s.gaps == [(7, 10), (11, 15)]
    assert s.received == 11


def test_monitor_detects_dropped_sequence_numbers_over_udpm(url):
    skipped = set(range(20, 27)) | {40}
    with Link(url) as rx, Link(url) as tx:
        mon = Monitor(rx, fields=("measured[0]", "u_sat"))
        for i in range(60):
            if i not in skipped:
                tx.publish(T.CHANNEL_TELEMETRY, telemetry(i))
        _spin_until(rx, lambda: mon.seq.received >= 60 - len(skipped))
    snap = mon.snapshot()
    assert snap["received"] == 60 - len(skipped)
    assert snap["drops"] == len(skipped)
    assert mon.seq.gaps == [(19, 27), (39, 41)]
    assert snap["latest"]["tick"] == 59
    assert snap["latest"]["values"]["u_sat"] == -1.0
    assert snap["drop_fraction"] == pytest.approx(8 / 60)


# --------------------------------------------------------------------------- malformed messages


def _malformed_payloads() -> dict[str, bytes]:
    good = telemetry(3).encode()
    neg = bytearray(good)
    # n_plant = -1: the int8 after utime, wall_utime, sequence, tick, source, setpoint,
    # n_measured + 2 doubles, n_delayed + 1 double. It decodes (range(-1) is empty) but is invalid.
    neg[8 + 8 * 4 + 1 + 8 + 1 + 16 + 1 + 8] = 0xFF
    return {
        "truncated_mid_array": good[:-30],
        "truncated_header": good[:5],
        "empty": b"",
        "trailing_bytes": good + b"\x00\x01\x02",
        "other_type": params().encode(),
        "random": bytes(np.random.default_rng(1).integers(0, 256, 97, dtype=np.uint8)),
        "negative_count": bytes(neg),
    }


def test_decoder_counts_each_malformed_kind_and_never_raises():
    dec = Decoder(T.telemetry_t)
    bad = _malformed_payloads()
    for data in bad.values():
        assert dec(data) is None
    assert dec.malformed == {"fingerprint": 2, "truncated": 3, "trailing": 1, "invalid": 1}
    assert dec.malformed_total == len(bad)
    assert dec(telemetry(4).encode()).sequence == 4 and dec.decoded == 1


def test_monitor_skips_malformed_messages_between_good_ones(url):
    bad = list(_malformed_payloads().values())
    with Link(url) as rx, Link(url) as tx:
        mon = Monitor(rx)
        for i in range(30):
            tx.publish(T.CHANNEL_TELEMETRY, telemetry(i))
            tx.publish(T.CHANNEL_TELEMETRY, bad[i % len(bad)])
        tx.publish(T.CHANNEL_PARAMS, b"\x00garbage")
        _spin_until(rx, lambda: mon.seq.received >= 30 and mon.snapshot()["malformed"] >= 31)
    snap = mon.snapshot()
    assert snap["received"] == 30 and snap["drops"] == 0
    assert snap["malformed"] == 31   # 30 on the telemetry channel, 1 on TAU_PARAMS
    assert snap["latest"]["sequence"] == 29


# --------------------------------------------------------------------------- monitor views


def test_status_and_fault_bits_are_named_from_the_firmware_headers():
    assert status_names(1 | (1 << 8)) == ["SAT_OUT", "ENABLED"]
    assert fault_names(1 << 6) == ["ESTOP"]
    assert fault_names(1 << 16) == ["DIVERGED"]
    assert status_names(1 << 30) == ["bit30"]


def test_fields_resolve_by_name_once_params_are_known():
    p = params()
    assert resolve_field("x1(t-tau)", p) == ("delayed", 0)
    assert resolve_field("v1", p) == ("measured", 1)
    assert resolve_field("plant[3]") == ("plant", 3)
    with pytest.raises(Exception, match="unknown telemetry field"):
        resolve_field("nonsense")


def test_headless_monitor_prints_rate_drops_values_and_status(url):
    """Handshakes only: the publisher starts when the monitor is subscribed, sends its second
    half after the first status line, and the monitor stops after the second line."""
    lines: list[str] = []
    printed = threading.Condition()

    class Out:
        def write(self, s):
            with printed:
                lines.append(s)
                printed.notify_all()

        def flush(self):
            pass

    def n_status() -> int:
        return sum("rate" in ln for ln in lines)

    ready, done = threading.Event(), threading.Event()

    def publish():
        ready.wait(30)
        with Link(url) as tx:
            for half in (range(0, 150), range(150, 300)):
                tx.publish(T.CHANNEL_PARAMS, params())
                for i in half:
                    if i != 100:
                        tx.publish(T.CHANNEL_TELEMETRY, telemetry(i))
                with printed:  # one status line printed after this half
                    want = n_status() + 1
                    assert printed.wait_for(lambda w=want: n_status() >= w, timeout=30)
        done.set()

    with Link(url) as rx:
        th = threading.Thread(target=publish)
        th.start()
        try:
            snap = run_headless(rx, fields=("x1", "u_sat"), duration=60.0, interval=0.05,
                                out=Out(), on_ready=ready.set, stop=done.is_set)
        finally:
            done.set()
            th.join(30)
    text = "".join(lines)
    assert text.count("rate") >= 2
    assert "RUNNING" in text and "SAT_OUT|ENABLED" in text and "x1=" in text
    assert snap["received"] == 299 and snap["drops"] == 1
    assert snap["latest"]["tick"] == 299
    assert snap["params"]["gains"] == {"kp": 12.5, "kd": 0.25}


def test_monitor_cli_headless_json_and_clean_ctrl_c(url):
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    cmd = [sys.executable, "-m", "tauctl", "monitor", "--headless", "--url", url,
           "--interval", "0.05"]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env=env)
    try:
        out, err = Lines(proc.stdout), Lines(proc.stderr)
        err.wait("ready")                       # subscribed
        with Link(url) as tx:
            for i in range(300):
                tx.publish(T.CHANNEL_TELEMETRY, telemetry(i))
        out.wait(lambda ln: "RUNNING" in ln)    # a status line with the messages in it
        proc.send_signal(signal.SIGINT)
        proc.wait(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0, err.text()
    assert "Traceback" not in err.text()
    assert "summary:" in out.text() and "RUNNING" in out.text()

    res = subprocess.run(cmd[:-2] + ["--duration", "0.5", "--json"], capture_output=True,
                         text=True, timeout=60)
    snap = json.loads(res.stdout)
    assert res.returncode == 0 and snap["received"] == 0 and snap["latest"] is None


def test_monitor_plots_render_offscreen(url, tmp_path, monkeypatch):
    from tauctl.monitor import run_gui

    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    png = tmp_path / "mon.png"
    ready, done = threading.Event(), threading.Event()

    def publish():
        ready.wait(30)
        with Link(url) as tx:
            for i in range(1000):
                tx.publish(T.CHANNEL_TELEMETRY, telemetry(i))
        done.set()

    th = threading.Thread(target=publish)
    with Link(url) as rx:
        th.start()
        try:
            snap = run_gui(rx, fields=("measured[0]", "u_sat"), duration=60.0, save=png,
                           on_ready=ready.set, stop=done.is_set)
        finally:
            done.set()
            th.join(30)
    # drawing holds the receiver for whole frames while the burst arrives: what is missing is
    # counted as drops (sequence numbers), never silently lost
    assert snap["received"] > 50 and snap["received"] + snap["drops"] <= 1000
    assert png.stat().st_size > 5000


# --------------------------------------------------------------------------- logs


def _publish_series(url: str, n: int, ready: threading.Event | None = None) -> threading.Thread:
    """Publish params and n telemetry messages once ``ready`` is set (the recorder subscribed)."""
    def run():
        if ready is not None:
            assert ready.wait(60)
        with Link(url) as tx:
            tx.publish(T.CHANNEL_PARAMS, params())
            for i in range(n):
                tx.publish(T.CHANNEL_TELEMETRY, telemetry(i))

    th = threading.Thread(target=run)
    th.start()
    return th


def test_record_writes_a_log_that_read_log_and_lcm_eventlog_read(url, tmp_path):
    out = tmp_path / "run.lcmlog"
    ready = threading.Event()
    th = _publish_series(url, 200, ready)
    st = record(out, url=url, max_events=201, duration=60.0, on_ready=ready.set)
    th.join(30)
    assert st.events == 201 and st.channels == {T.CHANNEL_PARAMS: 1, T.CHANNEL_TELEMETRY: 200}
    assert st.telemetry_drops == 0
    data = read_log(out)
    assert data.messages == 200 and data.drops == 0 and data.params.scenario == "unit"
    np.testing.assert_array_equal(data.tick, np.arange(200))
    np.testing.assert_allclose(data.series("x1"), 0.01 * np.arange(200), rtol=0, atol=0)
    chans = [e.channel for e in lcm.EventLog(str(out), "r")]
    assert chans.count(T.CHANNEL_TELEMETRY) == 200
    with pytest.raises(Exception, match="exists"):
        record(out, url=url, duration=0.1)


# Debian's lcm-logger (liblcm-bin 1.3.1) writes its queue out on SIGINT. The PyPI wheel's
# 1.5.3 logger keeps the events received since its last timestamp-driven flush in memory and
# drops them at exit (lcm-proj/lcm#584), so it loses the tail of a burst; docs/lcm.md says so.
LCM_LOGGER = Path("/usr/bin/lcm-logger")


LOGGER_ARGS = ["-q", "--flush-interval=10"]  # flush every 10 ms: the handshakes read the file


def logger_handshake(url: str, log: Path, marker: str, timeout: float = 60.0) -> None:
    """Publish ``marker`` (a channel) until lcm-logger has written it to ``log``: the logger is
    subscribed, and every message published before the marker has left its queue."""
    from tauctl.lcm_log import LogReader

    def logged() -> bool:
        if not log.exists():
            return False
        with LogReader(log) as r:
            return any(ev.channel == marker for ev in r)

    with Link(url) as tx:
        wait_until(logged, timeout, f"lcm-logger to log {marker}",
                   poll=lambda: (tx.publish(marker, b"marker"), tx.handle(0.02)))


def feed_logger(url: str, log: Path, events, chunk: int = 20) -> None:
    """Publish (channel, data) events to a running lcm-logger in chunks smaller than its
    subscription queue, each closed by a marker handshake: none can be dropped."""
    with Link(url) as tx:
        for k in range(0, len(events), chunk):
            for ch, data in events[k:k + chunk]:
                tx.publish(ch, data)
            logger_handshake(url, log, f"TAU_TEST_MARK_{k // chunk}")


@pytest.mark.skipif(not LCM_LOGGER.exists(), reason="liblcm-bin not installed (make setup)")
def test_logs_written_by_lcm_logger_read_the_same(url, tmp_path):
    out = tmp_path / "logger.lcmlog"
    logger = subprocess.Popen([str(LCM_LOGGER), *LOGGER_ARGS, f"--lcm-url={url}", "-f", str(out)])
    try:
        logger_handshake(url, out, "TAU_TEST_START")
        feed_logger(url, out, [(T.CHANNEL_PARAMS, params().encode())]
                    + [(T.CHANNEL_TELEMETRY, telemetry(i).encode()) for i in range(150)])
    finally:
        logger.send_signal(signal.SIGINT)
        logger.wait(timeout=30)
    data = read_log(out)
    assert data.messages == 150 and data.drops == 0
    assert list(data.params.gain_names) == ["kp", "kd"]
    assert math.isclose(data.rate_hz, 1000.0)
    assert all(c.startswith("TAU_TEST_") or c == "LCM_SELF_TEST" for c in data.foreign)


def test_read_log_survives_a_truncated_tail_and_garbage_events(tmp_path):
    path = tmp_path / "synthetic.lcmlog"
    log = lcm.EventLog(str(path), "w", overwrite=True)
    for i in range(50):
        log.write_event(i, T.CHANNEL_TELEMETRY, telemetry(i).encode())
        if i % 10 == 0:
            log.write_event(i, T.CHANNEL_TELEMETRY, telemetry(i).encode()[:-9])
    log.close()
    full = path.read_bytes()
    path.write_bytes(full[:-40])   # the logger was killed inside the last event
    data = read_log(path)
    assert data.messages == 49 and data.malformed["truncated"] == 5
    assert data.truncated_tail
    np.testing.assert_array_equal(data.tick, np.arange(49))
    path.write_bytes(full)
    assert not read_log(path).truncated_tail and read_log(path).messages == 50


def test_record_cli_stops_cleanly_on_sigterm(url, tmp_path):
    """`kill PID` ends `tauctl record` like Ctrl-C: the log is closed and complete. The
    publisher starts on the recorder's `ready` line; SIGTERM follows its `channel` line for a
    marker published after the last message."""
    out = tmp_path / "cli.lcmlog"
    proc = subprocess.Popen([sys.executable, "-m", "tauctl", "record", "--out", str(out),
                             "--url", url, "--json"], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    try:
        err = Lines(proc.stderr)
        err.wait("ready")
        _publish_series(url, 100).join(30)
        # a marker on a new channel, until the recorder says it wrote one: all before it is in
        with Link(url) as tx:
            wait_until(lambda: "channel TAU_TEST_END" in err.lines, 60, "the end marker",
                       poll=lambda: (tx.publish("TAU_TEST_END", b"end"), tx.handle(0.02)))
        proc.send_signal(signal.SIGTERM)
        res = proc.stdout.read()
        proc.wait(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0, err.text()
    st = json.loads(res)
    assert st["channels"][T.CHANNEL_TELEMETRY] == 100
    assert read_log(out).messages == 100
    assert [p.name for p in tmp_path.iterdir()] == ["cli.lcmlog"]  # no temporary file left
