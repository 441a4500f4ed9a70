"""`tauctl run`: the native simulated driver publishes the closed loop of `tauctl sim` over LCM
and applies live parameter changes at a control-period boundary through the shadow config.

Loopback udpm only, a private group/port per test (lcm_link.private_url, ttl=0); every wait is
bounded. The scenario is the delayed collocated PD of szaksz-stepan-2021 (two-mass arm, stable
point, Sec. 3) at a 2 kHz loop so that every period can be published and checked.
"""

from __future__ import annotations

import json
import math
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from handshake import Lines
from tauctl import lcm_types as T
from tauctl.lcm_link import Link, private_url, request_params

SCENARIO = """\
schema = 1
name = "lcm-test-pd-2k"
description = "szaksz2021-pd-stable at a 2 kHz loop with kp halved (stable, sampled spectrum)"
[plant]
model = "two_mass"
m1 = 1.0
m2 = 1.0
k = 2500.0
C = 0.0
[controller]
kind = "pd"
kp = 1000.0
kd = 100.0
tau = 0.01
saturation = "tanh"
Q = 2000.0
[loop]
rate = 2000.0
computation_delay = true
[reference]
kind = "step"
amplitude = 0.01
t0 = 0.1
[initial]
q = [0.0, 0.0]
qd = [0.0, 0.0]
[sim]
duration = {duration}
substeps = 4
bound = 10.0
"""
RATE, N_DELAY, KD, Q = 2000.0, 20, 100.0, 2000.0  # tau = 0.01 s -> 20 periods at 2 kHz
STATUS_SWAPPED = 1 << 10  # TAU_LOOP_STATUS_SWAPPED (tau_loop.h)


@pytest.fixture
def scenario(tmp_path) -> Path:
    p = tmp_path / "pd2k.toml"
    p.write_text(SCENARIO.format(duration="2.0"))
    return p


def _run(scn: Path, url: str, *extra: str, during=None, timeout: float = 120.0):
    """Run `tauctl run --json` while collecting telemetry; ``during(link, msgs, proc)`` is called
    after each handled message (it may send requests, or SIGINT the run). The run's `ready`
    line on stderr is awaited first. Returns (summary, telemetry by tick, params seen)."""
    got: list = []
    params: list = []
    with Link(url) as rx:
        rx.subscribe(T.CHANNEL_TELEMETRY, T.telemetry_t, lambda c, m: got.append(m), queue=100000)
        rx.subscribe(T.CHANNEL_PARAMS, T.params_t, lambda c, m: params.append(m), queue=1000)
        proc = subprocess.Popen(
            [sys.executable, "-m", "tauctl", "run", str(scn), "--url", url, "--json", *extra],
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        err = Lines(proc.stderr)
        end = time.monotonic() + timeout
        try:
            err.wait(lambda ln: ln == "ready" or ln.startswith("error"), timeout)
            while proc.poll() is None and time.monotonic() < end:
                rx.handle(0.02)
                if during is not None:
                    during(rx, got, proc)
            out = proc.stdout.read()
            proc.wait(timeout=30)
            rx.drain()
        finally:
            if proc.poll() is None:
                proc.kill()
                proc.wait()
    assert proc.returncode == 0, err.text()
    return json.loads(out), {m.tick: m for m in got}, params


def test_driver_publishes_the_closed_loop_of_tauctl_sim(scenario):
    """Same firmware, same plant, same job: the published plant state and command equal the
    rows of `tauctl sim` bit for bit; every period is published, in order, once."""
    from tauctl import scenario as scn_mod
    from tauctl import simulate
    from tauctl.quantize import quantize

    # 4000 messages/s: the 4 MiB receive buffer of private_url holds more than a second of them
    summary, by_tick, params = _run(scenario, private_url(), "--speed", "2",
                                    "--decimation", "1", "--duration", "1.0")
    assert summary["status"] == "completed" and summary["periods"] == 2000
    assert summary["published"] == 2000
    ticks = np.array(sorted(by_tick))
    np.testing.assert_array_equal(ticks, np.arange(2000))
    seqs = [by_tick[k].sequence for k in ticks]
    assert seqs == list(range(2000))
    p = params[0]
    assert p.scenario == "lcm-test-pd-2k" and p.controller == "pd" and p.rate_hz == RATE
    assert list(p.delay_samples) == [N_DELAY] and list(p.plant_names)[:2] == ["x1", "x1_dot"]
    assert dict(zip(p.gain_names, p.gain_values, strict=True))["kp"] == 1000.0

    sc = scn_mod.load(scenario)
    ref = simulate.simulate(sc, quantize(sc), duration=1.0)
    plant = np.array([by_tick[k].plant for k in ticks])
    np.testing.assert_array_equal(plant, ref.data[:, 1:5])          # same code, same inputs
    u = np.array([by_tick[k].u_sat for k in ticks])
    np.testing.assert_array_equal(u, ref.col("u_cmd"))
    # measured = the firmware's Q31 position: the sampled coordinate to one LSB of pos_fs
    meas = np.array([by_tick[k].measured[0] for k in ticks])
    np.testing.assert_allclose(meas, ref.col("meas_x1"), rtol=0, atol=p.pos_fs * 2.0**-30)
    assert all(by_tick[k].state == T.telemetry_t.STATE_RUNNING for k in ticks)


def test_decimation_and_speed(scenario):
    summary, by_tick, _ = _run(scenario, private_url(), "--speed", "4", "--decimation", "8",
                               "--duration", "1.0")
    assert sorted(by_tick) == list(range(0, 2000, 8))
    assert summary["published"] == 250
    # 1 s simulated at 4x: never less than 0.25 s of wall time (the pacing uses absolute slots;
    # how much more it takes depends on the machine's load, which make bench measures)
    assert summary["wall_s"] > 0.24
    assert summary["speed"] == pytest.approx(1.0 / summary["wall_s"], rel=1e-3)


def test_live_parameter_change_is_applied_at_a_period_boundary(scenario):
    """kp 1000 -> 2000 while running. The response names the first period on the new gains;
    the loop reports the shadow-config swap in exactly that period; every force the PD pushes
    into its delay line from that period on uses the new kp, every earlier one the old kp, and
    they come out N = tau * rate periods later (tau_pd.h: the history is emitted unchanged)."""
    state: dict = {}

    def during(link, got, proc):
        if "resp" not in state and got and got[-1].tick >= 1000:
            state["resp"] = request_params(link, {"kp": 2000.0}, timeout=60.0, client="test")
            assert state["resp"] is not None, "no answer to the request"
        # run until stopped (--duration 0); stop once the telemetry past the change is in
        r = state.get("resp")
        if r is not None and "stopped" not in state and got and \
                got[-1].tick >= r.applied_tick + 4 * N_DELAY:
            proc.send_signal(signal.SIGINT)
            state["stopped"] = True

    summary, by, _ = _run(scenario, private_url(), "--speed", "1", "--decimation", "1",
                          "--duration", "0", during=during)
    r = state["resp"]
    assert r is not None and r.accepted and r.error == 0
    t_sw = r.applied_tick
    assert t_sw >= 1000 and summary["status"] == "stopped"
    assert r.params.version == 1
    assert dict(zip(r.params.gain_names, r.params.gain_values, strict=True))["kp"] == 2000.0
    assert [c["applied_tick"] for c in summary["changes"]] == [t_sw]
    window = range(t_sw - 2 * N_DELAY, t_sw + 3 * N_DELAY)
    missing = [k for k in window if k not in by]
    assert not missing, f"telemetry lost around the change: {missing[:10]}"
    swapped = [k for k in by if by[k].status & STATUS_SWAPPED]
    assert swapped == [0, t_sw]  # tick 0: the driver's start-up config (delay headroom)

    def force(k: int, kp: float) -> float:  # Szaksz-Stepan Eq. (3): F = Q tanh(p / Q)
        m = by[k]
        p = -(kp * (m.measured[0] - m.setpoint) + KD * m.measured[1])
        return Q * math.tanh(p / Q)

    telling = 0
    for k in range(t_sw - N_DELAY, t_sw + 2 * N_DELAY):
        out = by[k + N_DELAY].u_raw
        kp = 2000.0 if k >= t_sw else 1000.0
        other = 1000.0 if k >= t_sw else 2000.0
        # 1e-4 relative: fixed-point tanh and Q31 rounding (the two gains differ by 2x)
        assert out == pytest.approx(force(k, kp), rel=1e-4, abs=1e-6), k
        if force(k, other) != pytest.approx(force(k, kp), rel=1e-2):  # kp matters here
            assert out != pytest.approx(force(k, other), rel=1e-3), k
            telling += 1
    # where the change lands depends on when the request arrives; the error term keeps kp
    # visible in most of these 60 periods (the response is still moving after the step)
    assert telling >= 10, telling


def test_rejected_requests_change_nothing(scenario):
    """Unknown names and invalid values are refused by the host (scenario validation), a delay
    beyond the delay-line capacity by the firmware's own config check; a re-sent request id is
    answered again but never applied twice."""
    state: dict = {}

    def during(link, got, proc):
        if "done" in state or not got or got[-1].tick < 200:
            return
        state["unknown"] = request_params(link, {"nope": 1.0}, timeout=60.0)
        state["negative_tau"] = request_params(link, {"tau": -0.1}, timeout=60.0)
        state["too_long"] = request_params(link, {"tau": 10.0}, timeout=60.0)  # 20000 periods
        state["ok"] = request_params(link, {"kd": 90.0, "tau": 0.0105}, timeout=60.0,
                                     request_id=777)
        state["again"] = request_params(link, {"kd": 90.0, "tau": 0.0105}, timeout=60.0,
                                        request_id=777)
        state["done"] = True
        proc.send_signal(signal.SIGINT)  # run until stopped (--duration 0): stop when answered

    summary, by, _ = _run(scenario, private_url(), "--speed", "1", "--decimation", "4",
                          "--duration", "0", during=during)
    for key in ("unknown", "negative_tau", "too_long"):
        r = state[key]
        assert r is not None and not r.accepted and r.applied_tick == -1, key
        assert r.params.version == 0, key
    assert state["unknown"].error == -2 and "tunable" in state["unknown"].message
    assert "controller.tau" in state["negative_tau"].message
    assert state["too_long"].error < 0 and "firmware" in state["too_long"].message
    ok, again = state["ok"], state["again"]
    assert ok.accepted and again.accepted and again.applied_tick == ok.applied_tick
    delays = dict(zip(ok.params.delay_names, ok.params.delay_samples, strict=True))
    assert list(delays.values()) == [21]  # 0.0105 s at 2 kHz
    assert summary["param_changes"] == 1
    assert [c["accepted"] for c in summary["changes"]] == [False, False, False, True]
