"""`tauctl replay`: a recorded live run gives back the closed loop's dominant roots and settling
time, from a log written by `tauctl record` and from one written by lcm-logger at the same time.

Provenance of the reference: the exact sampled-data spectrum of the same scenario
(`tauctl spectrum --model sampled`), the prediction verify checks its identified roots against
(within 1 % in real and imaginary part, docs/verification.md).
"""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import threading
from pathlib import Path

import numpy as np
import pytest
from handshake import wait_until
from tauctl import identify
from tauctl.lcm_link import Link, private_url
from tauctl.lcm_log import LogReader
from tauctl.record import identify_log, read_log, record
from test_lcm_link import LOGGER_ARGS, feed_logger, logger_handshake

ROOT = Path(__file__).resolve().parents[2]
SCENARIO = ROOT / "scenarios" / "szaksz2021-pd-stable.toml"  # szaksz-stepan-2021 Sec. 3
LCM_LOGGER = Path("/usr/bin/lcm-logger")  # Debian liblcm-bin


def _tauctl(*args: str, timeout: float = 60.0) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "tauctl", *args], capture_output=True,
                          text=True, timeout=timeout)


@pytest.fixture(scope="module")
def logs(tmp_path_factory):
    """One live run (3 s simulated at 3x, telemetry every 10th of 10 kHz periods) recorded by
    tauctl record; the same events then fed to lcm-logger. Every step waits on a handshake:
    the recorder's on_ready before the run, a marker it has written after the run, and marker
    handshakes between chunks for lcm-logger (test_lcm_link.feed_logger)."""
    if not SCENARIO.exists():
        pytest.skip(f"{SCENARIO} is not shipped")
    tmp = tmp_path_factory.mktemp("replay")
    url = private_url(7)
    ours, theirs = tmp / "tauctl.lcmlog", tmp / "lcm-logger.lcmlog"
    ready, done = threading.Event(), threading.Event()
    stats: dict = {}
    seen: set = set()
    rec = threading.Thread(target=lambda: stats.update(st=record(
        ours, url=url, duration=600.0, stop=done.is_set, on_ready=ready.set,
        on_channel=seen.add)))
    rec.start()
    try:
        assert ready.wait(60)
        run = _tauctl("run", str(SCENARIO), "--url", url, "--speed", "3", "--decimation", "10",
                      "--json")
        with Link(url) as tx:
            wait_until(lambda: "TAU_TEST_END" in seen, 60, "the recorder to write the marker",
                       poll=lambda: (tx.publish("TAU_TEST_END", b"end"), tx.handle(0.02)))
    finally:
        done.set()
        rec.join(60)
    assert run.returncode == 0, run.stderr
    summary = json.loads(run.stdout)
    if LCM_LOGGER.exists():
        logger = subprocess.Popen([str(LCM_LOGGER), *LOGGER_ARGS, f"--lcm-url={url}", "-f",
                                   str(theirs)])
        try:
            logger_handshake(url, theirs, "TAU_TEST_START")
            with LogReader(ours) as r:
                feed_logger(url, theirs, [(ev.channel, ev.data) for ev in r
                                          if not ev.channel.startswith("TAU_TEST")], chunk=25)
        finally:
            logger.send_signal(signal.SIGINT)
            logger.wait(timeout=30)
    return {"ours": ours, "theirs": theirs if LCM_LOGGER.exists() else None, "run": summary,
            "stats": stats["st"]}


@pytest.fixture(scope="module")
def replays(logs):
    """`tauctl replay --json` of our log (the CLI, as a user runs it); lcm-logger's log through
    the same functions in-process (read_log + identify_log, what the command calls)."""
    proc = _tauctl("replay", str(logs["ours"]), "--json")
    assert proc.returncode == 0, proc.stderr
    out = {"ours": json.loads(proc.stdout)}
    if logs["theirs"] is not None:
        data = read_log(logs["theirs"])
        out["theirs"] = identify_log(data).as_dict() | {"telemetry": data.messages}
    return out


def _sampled_roots() -> list[complex]:
    out = _tauctl("spectrum", str(SCENARIO), "--model", "sampled", "--json", "--count", "6")
    assert out.returncode == 0, out.stderr
    return [complex(r["re"], r["im"]) for r in json.loads(out.stdout)["roots"]]


def test_recorded_log_holds_every_published_message(logs):
    data = read_log(logs["ours"])
    assert logs["run"]["published"] == 3000
    assert data.messages == 3000 and data.drops == 0 and not data.truncated_tail
    np.testing.assert_array_equal(data.tick, np.arange(0, 30000, 10))
    assert data.params.scenario == "szaksz2021-pd-stable" and data.rate_hz == 10000.0


def test_replay_reproduces_the_sampled_data_roots(replays):
    res = replays["ours"]
    assert res["telemetry"] == 3000 and res["drops"] == 0 and res["gaps_filled"] == 0
    assert res["t_step"] == pytest.approx(0.1)          # the scenario's step at t0 = 0.1 s
    found = [complex(r["re"], r["im"]) for r in res["roots"]]
    pairs = identify.match_roots(_sampled_roots()[:4], found)
    for pred, ident in pairs:
        assert ident is not None
        # verify's tolerance (1 % in real and imaginary part) is met with a wide margin
        assert abs(ident.real - pred.real) <= 0.01 * abs(pred.real), (pred, ident)
        assert abs(ident.imag - pred.imag) <= 0.01 * max(abs(pred.imag), 1.0), (pred, ident)
    assert res["order"] >= 4


def test_replay_settling_time_matches_the_simulation(replays):
    """The 2 % settling time from the log equals the one of `tauctl sim`'s rows of the same
    run, at the log's sample spacing (10 periods = 1 ms)."""
    from tauctl import scenario, simulate
    from tauctl.quantize import quantize

    res = replays["ours"]
    sc = scenario.load(SCENARIO)
    sim = simulate.simulate(sc, quantize(sc))
    t, y = sim.t[::10], sim.col("meas_x1")[::10]
    k = int(np.searchsorted(t, 0.1 - 1e-12))
    ts = identify.settling_time(t[k:], y[k:], final=float(y[-1]), initial=float(y[k - 1]),
                                t0=0.1)
    assert 0.0 < res["settling_time"] < 2.9
    assert res["settling_time"] == pytest.approx(ts, abs=1e-3)


@pytest.mark.skipif(not LCM_LOGGER.exists(), reason="liblcm-bin not installed (make setup)")
def test_a_log_written_by_lcm_logger_replays_to_the_same_result(replays):
    a, b = replays["ours"], replays["theirs"]
    assert b["telemetry"] == a["telemetry"] == 3000
    for ra, rb in zip(a["roots"], b["roots"], strict=True):
        assert (ra["re"], ra["im"]) == (rb["re"], rb["im"])   # the same bytes, the same result
    assert a["settling_time"] == b["settling_time"]


def test_replay_errors_are_reported_not_raised(tmp_path):
    bad = tmp_path / "not-a-log"
    bad.write_bytes(b"\x00" * 100)
    out = _tauctl("replay", str(bad))
    assert out.returncode == 2 and out.stderr.startswith("error:")
    out = _tauctl("replay", str(tmp_path / "missing.lcmlog"))
    assert out.returncode == 2 and "does not exist" in out.stderr
