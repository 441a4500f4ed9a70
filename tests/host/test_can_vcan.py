"""End-to-end CAN on real SocketCAN: the simulated driver (build/native/tauctl-driver-can, the
firmware's tau_loop + tau_can against a two-mass plant) and the host client on vcan0.

These tests need a kernel with AF_CAN and a vcan interface. This machine's kernel has neither,
so `make test-can` boots a small VM (tools/vcan-vm/vm.py) that creates vcan0 and runs this file
inside it with TAUCTL_VCAN=vcan0; elsewhere they are skipped with that reason.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import signal
import socket
import subprocess
import sys
import time
from itertools import pairwise
from pathlib import Path

import can
import pytest
from tauctl import can_link as C
from tauctl.commands import bridge as bridge_cmd
from tauctl.commands import can as can_cmd
from tauctl.errors import TauctlError
from tauctl.fixed import q31_strict, q31_to_double

ROOT = Path(__file__).resolve().parents[2]
CHANNEL = os.environ.get("TAUCTL_VCAN", "")
DRIVER = Path(os.environ.get("TAUCTL_CAN_DRIVER", ROOT / "build/native/tauctl-driver-can"))
NODE = 1


def _socketcan_ok() -> str | None:
    if not CHANNEL:
        return "needs a vcan interface: run `make test-can` (boots a VM with vcan0)"
    try:
        s = socket.socket(socket.AF_CAN, socket.SOCK_RAW, socket.CAN_RAW)
        s.bind((CHANNEL,))
        s.close()
    except OSError as exc:
        return f"SocketCAN interface {CHANNEL} unusable: {exc}"
    if not DRIVER.exists():
        return f"{DRIVER} not built (make can-driver)"
    return None


_why = _socketcan_ok()
if CHANNEL and _why:
    # inside the test VM nothing may be skipped: a missing interface or driver is a failure
    raise RuntimeError(_why)
pytestmark = pytest.mark.skipif(_why is not None, reason=_why or "")


@pytest.fixture(scope="module")
def driver():
    proc = subprocess.Popen([str(DRIVER), "--iface", CHANNEL, "--node", str(NODE)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    info: dict = {}
    try:
        with C.CanLink.open("socketcan", CHANNEL, NODE) as link:
            link.wait_heartbeat(5.0)  # up and talking
        yield info
    finally:
        proc.send_signal(signal.SIGTERM)
        out, err = proc.communicate(timeout=10)
        assert proc.returncode == 0, err
        info.update(json.loads(out.strip().splitlines()[-1]))
        print("driver counters:", json.dumps(info))
        # every class the tests provoked was counted by the firmware, nothing was dropped
        by_class = dict(zip(C.REJECT_CLASSES.values(), info["rejected_by_class"], strict=True))
        assert all(by_class[k] >= 1 for k in ("DLC", "ID", "FRAME", "NAN", "RANGE", "STATE"))
        assert info["tx_dropped"] == 0


@pytest.fixture
def link(driver):
    with C.CanLink.open("socketcan", CHANNEL, NODE) as lk:
        hb = lk.wait_heartbeat(2.0)
        if hb.faults:
            lk.clear_faults()
            lk.wait_heartbeat(2.0, lambda h: h.faults == 0)
        lk.take_rejections()
        yield lk
        lk.set_controller("none", False)


def _tauctl(capsys, module, argv: list[str]) -> tuple[int, str, str]:
    """Run one tauctl subcommand in-process as tauctl.cli.main does (exit 2 and `error: ...` on a
    TauctlError), with only that command's module loaded: importing every command (scipy,
    matplotlib) costs seconds under the VM's TCG emulation."""
    ap = argparse.ArgumentParser(prog="tauctl")
    module.add_subparser(ap.add_subparsers())
    args = ap.parse_args(argv)
    try:
        code = int(args.func(args) or 0)
    except TauctlError as exc:
        print(f"error: {exc}", file=sys.stderr)
        code = 2
    out = capsys.readouterr()
    return code, out.out, out.err


def _run_cli(capsys, *args: str) -> tuple[int, str, str]:
    return _tauctl(capsys, can_cmd, ["can", "--interface", "socketcan", "--channel", CHANNEL,
                                     "--node", str(NODE), "--timeout", "2", *args])


# The plant: two 1 kg masses, a 10 kN/m spring, 0.2 N Coulomb friction on the driven one; the
# driver's scales: position Q31 of 0.01 m, velocity Q31 of 1 m/s, actuator Q31 of 10 N.
# Firmware PD gains: kp = 1 (1000 N/m), kd = 4 (40 N·s/m: damping ratio ~0.45 on the rigid-body
# mode), clamp at Q = 0.9 of the actuator full scale. Friction leaves a static error of at most
# C / kp = 0.2 mm = 0.02 of full scale.
PD = ["--param", "pd_kp=1", "--param", "pd_kd=4", "--param", "pd_q=0.9", "--param", "pd_delay=0"]


def test_heartbeat_reports_idle_at_start(link):
    hb = link.wait_heartbeat(1.0)
    assert hb.node == NODE and hb.state == "IDLE" and hb.faults == 0


def test_cli_sets_gains_enables_and_streams_telemetry_that_tracks_the_setpoint(link, capsys):
    code, out, err = _run_cli(capsys, *PD, "--controller", "pd", "--enable", "--setpoint", "0.2",
                              "--telemetry-div", "10", "--stream", "60", "--count", "120",
                              "--json")
    assert code == 0, err
    rep = json.loads(out)
    assert rep["heartbeat"]["state"] == "RUNNING" and rep["heartbeat"]["controller"] == "pd"
    st = rep["stream"]
    # 120 bursts, one per 10 periods: 1.2 s of the driver's time, however slow the VM runs
    # (the 60 s only bound a broken run)
    assert st["samples"] == 120, st
    assert st["incomplete"] == 0
    ticks = [s["tick"] for s in rep["samples"]]
    assert all(b - a >= 10 and (b - a) % 10 == 0 for a, b in pairwise(ticks))
    # the collocated PD brings x1 (and x2 through the spring) to the setpoint, 0.2 of 0.01 m,
    # within the friction band C / kp = 0.02 (plus margin for the flexible mode's ripple)
    tail = rep["samples"][-len(rep["samples"]) // 5:]
    for axis in (0, 1):
        mean = sum(s["pos"][axis] for s in tail) / len(tail)
        assert abs(mean - 0.2) < 0.03, (axis, mean)
    assert rep["params"]["pd_kp"] == {"mantissa": 1 << 30, "shift": 30, "value": 1.0}


def test_malformed_frames_are_answered_with_error_frames(link):
    rej0 = link.wait_heartbeat(1.0).rejects
    link.send_raw(7, b"\x00" * 5)                         # Setpoint with DLC 5
    link.send_raw(20, b"")                                # undefined command
    link.send_raw(7, b"", rtr=True)                       # remote frame
    link.send_raw(7, (-(2**31)).to_bytes(4, "little", signed=True) + bytes(4))  # NaN code
    link.send_raw(4, bytes([9, 1]))                       # controller 9
    link.send_raw(7, bytes(8), node=NODE + 1)             # another node: ignored
    link.send_raw(7, bytes(8), extended=True)             # 29-bit: ignored
    # the handshake is the driver's own count: a heartbeat that counts the five rejections
    # follows their five Error frames on the bus, however slowly the VM runs the driver
    hb = link.wait_heartbeat(60.0, lambda h: h.rejects >= rej0 + 5)
    hb = link.settle(2.0)
    got = [(r.cls, r.rejected_id, r.detail) for r in link.take_rejections()]
    base = NODE << 5
    assert got == [("DLC", base | 7, 5), ("ID", base | 20, 20), ("FRAME", base | 7, 0),
                   ("NAN", base | 7, 1), ("RANGE", base | 4, 1)]
    assert hb.rejects == rej0 + 5
    assert hb.faults == 0  # a rejected frame changes nothing


def test_watchdog_trips_without_commands_stays_latched_and_clears(link, capsys):
    link.set_link(0, 100)
    link.set_controller("none", True)
    link.wait_heartbeat(2.0, lambda h: h.state == "RUNNING")
    # keep it fed every 20 ms for 0.2 s (the keep-alive of tauctl can); a host too loaded to
    # feed it within 100 of the driver's periods trips the watchdog while feeding: such a trial
    # does not count (the subject is the driver's watchdog, not the host's scheduling)
    for _attempt in range(3):
        tripped: list = []

        def seen(item, tripped=tripped):
            if isinstance(item, C.Heartbeat) and item.state == "FAULT":
                tripped.append(item)

        link.run(0.2, seen, every=(0.02, lambda: link.feed_forward(0.0)))
        if not tripped and link.heartbeat.state == "RUNNING":
            break
        link.clear_faults()
        link.wait_heartbeat(30.0, lambda h: h.faults == 0)
        link.set_controller("none", True)
        link.wait_heartbeat(30.0, lambda h: h.state == "RUNNING")
    else:
        pytest.fail("the watchdog tripped while being fed every 20 ms, in three trials")
    before = link.heartbeat            # the driver's tick shortly before the last feed
    t_last = time.monotonic()
    link.feed_forward(0.0)
    hb = link.wait_heartbeat(30.0, lambda h: h.state == "FAULT")
    dt = time.monotonic() - t_last
    assert hb.fault_names == ["WATCHDOG"]
    # 100 ms = 100 periods in the driver's loop: never earlier in wall time, and reported by a
    # heartbeat within 100 + 100 (heartbeat period) periods of the driver's own clock, however
    # slowly the VM runs it (the exact +-1 period bound is tested on the loop in test_tau_can.c)
    assert dt >= 0.09, dt
    assert 100 <= (hb.tick - before.tick) % 65536 <= 100 + 2 * 100 + 10, (before.tick, hb.tick)
    # latched: valid commands and enables do not release it
    link.run(0.2, every=(0.02, lambda: link.setpoint(0.0)))
    link.set_controller("none", True)
    hb = link.settle(2.0)
    assert hb.state == "FAULT" and "WATCHDOG" in hb.fault_names
    assert [r.cls for r in link.take_rejections()] == ["STATE"]
    code, out, err = _run_cli(capsys, "--clear", "--json")
    assert code == 0, err
    assert json.loads(out)["heartbeat"]["state"] == "IDLE"


# Open-loop feed-forwards below the 0.2 N friction (0.01 and 0.015 of 10 N) keep the block stuck,
# so the output can be watched without the plant running out of range.
def test_estop_over_the_cli_zeroes_the_output(link, capsys):
    link.set_link(20, 1000)
    link.set_controller("none", True)
    link.feed_forward(0.01)
    samples = link.samples(0.3, every=(0.05, lambda: link.feed_forward(0.01)))
    assert samples and samples[-1].output_q31 == q31_strict(0.01)
    code, out, err = _run_cli(capsys, "--estop", "--json")
    assert code == 0, err
    assert json.loads(out)["heartbeat"]["fault_names"] == ["ESTOP"]
    link.drain()  # what was sent while the CLI ran
    samples = link.samples(0.3)
    assert samples and all(s.output_q31 == 0 for s in samples)
    assert all(s.status & (1 << 9) for s in samples)  # TAU_LOOP_STATUS_FAULT
    code, out, err = _run_cli(capsys, "--controller", "none", "--enable")
    assert code == 2 and "STATE" in err
    code, out, err = _run_cli(capsys, "--clear")
    assert code == 0, err
    link.set_link(0, 100)


def test_bridge_republishes_telemetry_on_lcm(link, tmp_path, capsys):
    import lcm
    from tauctl import lcm_types as T

    log = tmp_path / "bridge.lcmlog"
    link.set_link(10, 60000)  # the driver keeps running while the bridge only listens
    link.set_controller("none", True)
    link.feed_forward(0.015)
    link.wait_heartbeat(2.0, lambda h: h.state == "RUNNING")
    code, out, err = _tauctl(capsys, bridge_cmd, [
        "bridge", "--interface", "socketcan", "--channel", CHANNEL, "--node", str(NODE),
        "--lcm-url", f"file://{log}?mode=w", "--count", "40", "--duration", "60",
        "--bitrate", "500000", "--pos-fs", "0.01", "--vel-fs", "1", "--u-fs", "10", "--json"])
    assert code == 0, err
    counts = json.loads(out)
    msgs = [T.telemetry_t.decode(ev.data) for ev in lcm.EventLog(str(log), "r")
            if ev.channel == T.CHANNEL_TELEMETRY]
    # stopped by the count (the 60 s only bound a broken run); vcan has no bit rate to check
    assert len(msgs) == counts["published"] == 40
    assert counts["heartbeats"] >= 2 and counts["rejections"] == 0  # 0.4 s at 100 ms
    assert [m.sequence for m in msgs] == list(range(len(msgs)))
    assert all(m.source == T.telemetry_t.SOURCE_CAN and m.state == 1 for m in msgs)
    assert all(b.tick - a.tick == 10 for a, b in pairwise(msgs))
    assert all(b.utime - a.utime == 10_000 for a, b in pairwise(msgs))
    # u = 0.015 of the 10 N full scale, as the firmware wrote it, and that Q31 times 10 N
    assert all(m.u_q31 == q31_strict(0.015) for m in msgs)
    assert all(m.u_sat == q31_to_double(q31_strict(0.015)) * 10 for m in msgs)
    assert all(m.n_measured == 4 and math.isnan(m.u_raw) for m in msgs)
    link.set_link(0, 100)


def test_cli_errors_name_the_problem(capsys):
    # no driver on node 42: the CLI says so (exit 2), it does not hang
    code, out, err = _tauctl(capsys, can_cmd, ["can", "--interface", "socketcan", "--channel",
                                               CHANNEL, "--node", "42", "--timeout", "0.3",
                                               "--clear"])
    assert code == 2
    assert "no heartbeat from node 42" in err


def test_python_can_sees_the_driver_frames_with_dbc_lengths(link):
    seen: dict[int, int] = {}
    bus = link.bus
    end = time.monotonic() + 0.5
    link.set_link(20, 1000)
    while time.monotonic() < end:
        m = bus.recv(0.05)
        if m is not None and m.arbitration_id >> 5 == NODE:
            seen[m.arbitration_id & 31] = len(m.data)
    db = C.database()
    assert seen, "no frames from the driver"
    for cmd, n in seen.items():
        assert db.get_message_by_frame_id(cmd).length == n
    assert isinstance(bus, can.BusABC)
    link.set_link(0, 100)


def test_version_of_a_simulated_driver_is_unknown(link, capsys):
    # The native driver has no image identity (tau_can_cfg_t.version NULL): tau_can.c answers
    # all nine parts, each zero.
    ver = link.version(2.0)
    assert not ver.known and ver.build_id == bytes(20) and ver.code_sha256 == bytes(32)
    code, out, _ = _run_cli(capsys, "version")
    assert code == 0 and "image identity unknown" in out
