"""The CAN protocol without a bus: the DBC's invariants, docs/can.md's generated tables, the host
number formats against the firmware's, the generated C codec against cantools (ctypes), the
telemetry assembler, the bridge's mapping, and the CLI's argument and error paths."""

from __future__ import annotations

import ctypes
import math
import subprocess
import sys
from pathlib import Path

import can
import cantools
import pytest
from cantools.database.can.c_source import camel_to_snake_case
from hypothesis import given, settings
from hypothesis import strategies as st
from tauctl import can_link as C
from tauctl.cli import main as cli
from tauctl.errors import LinkError, QuantizationError
from tauctl.fixed import gain_from_double

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "protocol"))
import render_doc  # noqa: E402

DB = C.database()
Q31 = 2.0**-31


# --------------------------------------------------------------------------- the DBC


def test_dbc_layout_follows_the_protocol_rules():
    ids = [m.frame_id for m in DB.messages]
    assert len(set(ids)) == len(ids) and all(0 <= i < 32 for i in ids)  # command numbers
    assert DB.get_message_by_name("Estop").frame_id == 0  # wins arbitration within a node
    for m in DB.messages:
        assert not m.is_extended_frame and m.length <= 8
        assert m.senders in (["Host"], ["Driver"])
        for s in m.signals:
            assert not s.is_float, f"{m.name}.{s.name}: the protocol has no float signals"
            assert s.byte_order == "little_endian"
            assert s.start + s.length <= 8 * m.length
            if s.scale == Q31 and "Host" in m.senders:
                # -2^31 is the NaN code of command signals: outside the DBC range
                assert round(s.minimum / Q31) == -(2**31 - 1), (m.name, s.name)
    # a mantissa of -2^31 is the NaN code too
    assert DB.get_message_by_name("SetParam").get_signal_by_name("Mantissa").minimum == -(2**31 - 1)


def test_docs_tables_are_rendered_from_the_dbc_and_the_handler():
    assert render_doc.main(["--check"]) == 0, "run: .venv/bin/python protocol/render_doc.py"
    doc = (ROOT / "docs" / "can.md").read_text()
    assert "missing in tau_can.c" not in doc
    # every DBC parameter is in the handler's table and vice versa
    assert set(render_doc.handler_params()) == set(C.param_names())


@pytest.mark.parametrize("msg", DB.messages, ids=lambda m: m.name)
def test_every_message_round_trips_through_cantools(msg):
    if not msg.signals:
        assert msg.encode({}) == b"" and msg.decode(b"") == {}
        return
    for pick in (lambda s: s.minimum, lambda s: s.maximum, lambda s: (s.minimum + s.maximum) / 2):
        phys = {s.name: pick(s) for s in msg.signals}
        raw = {s.name: round(v / s.scale) for s, v in zip(msg.signals, phys.values(), strict=True)}
        data = msg.encode(raw, scaling=False)
        assert len(data) == msg.length
        assert msg.decode(data, scaling=False, decode_choices=False) == raw
        back = msg.decode(msg.encode(phys), decode_choices=False)
        for s in msg.signals:
            # physical round trip to one LSB (cantools rounds the scaled value)
            assert math.isclose(back[s.name], phys[s.name], abs_tol=s.scale), s.name


# --------------------------------------------------------------------------- C codec (ctypes)

_CTYPES = {(8, False): ctypes.c_uint8, (16, False): ctypes.c_uint16, (32, False): ctypes.c_uint32,
           (64, False): ctypes.c_uint64, (8, True): ctypes.c_int8, (16, True): ctypes.c_int16,
           (32, True): ctypes.c_int32, (64, True): ctypes.c_int64}


def _ctype(sig):
    width = next(w for w in (8, 16, 32, 64) if sig.length <= w)
    return _CTYPES[(width, sig.is_signed)]


@pytest.fixture(scope="module")
def codec(tmp_path_factory):
    """The codec generated exactly as mk/can.mk does, built as a shared library."""
    d = tmp_path_factory.mktemp("codec")
    subprocess.run([sys.executable, "-m", "cantools", "generate_c_source",
                    "--no-floating-point-numbers", "--database-name", "tau_can_db", "-o", str(d),
                    str(C.DBC_PATH)], check=True, capture_output=True)
    so = d / "libcodec.so"
    subprocess.run(["cc", "-std=c99", "-O1", "-shared", "-fPIC", str(d / "tau_can_db.c"), "-o",
                    str(so)], check=True)
    lib = ctypes.CDLL(str(so))
    structs = {}
    for m in DB.messages:
        fields = [(camel_to_snake_case(s.name), _ctype(s)) for s in m.signals] or \
                 [("dummy", ctypes.c_uint8)]
        structs[m.name] = type(m.name, (ctypes.Structure,), {"_fields_": fields})
    return lib, structs


def _raw_range(sig):
    if sig.is_signed:
        return -(1 << (sig.length - 1)), (1 << (sig.length - 1)) - 1
    return 0, (1 << sig.length) - 1


@settings(max_examples=60, deadline=None)
@given(data=st.data())
def test_c_codec_packs_and_unpacks_like_cantools(codec, data):
    lib, structs = codec
    for m in DB.messages:
        name = camel_to_snake_case(m.name)
        pack = getattr(lib, f"tau_can_db_{name}_pack")
        unpack = getattr(lib, f"tau_can_db_{name}_unpack")
        raw = {s.name: data.draw(st.integers(*_raw_range(s))) for s in m.signals}
        obj = structs[m.name](**{camel_to_snake_case(k): v for k, v in raw.items()})
        buf = (ctypes.c_uint8 * 8)(*([0xA5] * 8))
        assert pack(buf, ctypes.byref(obj), ctypes.c_size_t(8)) == m.length
        assert bytes(buf[: m.length]) == m.encode(raw, scaling=False, strict=False), m.name
        payload = data.draw(st.binary(min_size=m.length, max_size=m.length))
        out = structs[m.name]()
        src = (ctypes.c_uint8 * max(m.length, 1)).from_buffer_copy(payload or b"\0")
        assert unpack(ctypes.byref(out), src, ctypes.c_size_t(m.length)) == 0
        want = m.decode(payload, scaling=False, decode_choices=False) if m.signals else {}
        assert {s.name: getattr(out, camel_to_snake_case(s.name)) for s in m.signals} == want
        # a short buffer is refused, never read past
        if m.length:
            assert unpack(ctypes.byref(out), src, ctypes.c_size_t(m.length - 1)) < 0


# --------------------------------------------------------------------------- number formats


class _Gain(ctypes.Structure):
    _fields_ = [("m", ctypes.c_int32), ("s", ctypes.c_int8)]


@pytest.fixture(scope="module")
def fixed(tmp_path_factory):
    d = tmp_path_factory.mktemp("fixed")
    so = d / "libfixed.so"
    subprocess.run(["cc", "-std=c99", "-O1", "-shared", "-fPIC", "-I",
                    str(ROOT / "firmware/include"), str(ROOT / "firmware/src/tau_fixed.c"),
                    "-o", str(so), "-lm"], check=True)
    lib = ctypes.CDLL(str(so))
    lib.tau_gain_from_double.argtypes = [ctypes.c_double, ctypes.c_int, ctypes.POINTER(_Gain)]
    lib.tau_gain_from_double.restype = ctypes.c_int32
    return lib


@settings(max_examples=400, deadline=None)
@given(v=st.one_of(st.floats(-2.0**30, 2.0**30, allow_nan=False),
                   st.floats(-1.0, 1.0, allow_nan=False),
                   st.sampled_from([0.0, 1.0, -1.0, 0.5, 2.0**-40, 2147483647.4, 3.0])))
def test_host_gain_quantization_equals_the_firmware(fixed, v):
    g = _Gain()
    err = fixed.tau_gain_from_double(v, 0, ctypes.byref(g))
    if err != 0:
        with pytest.raises(QuantizationError):
            gain_from_double(v, 0)
    else:
        assert gain_from_double(v, 0) == (g.m, g.s)


# --------------------------------------------------------------------------- frames and assembly


def _frames(node: int, tick: int, pos=(0, 0), vel=(0, 0), out=0, status=0, axis=(True, True)):
    res = []
    if axis[0]:
        res.append(C.encode(node, "TelemetryAxis0", {"Position": pos[0], "Velocity": vel[0]}))
    if axis[1]:
        res.append(C.encode(node, "TelemetryAxis1", {"Position": pos[1], "Velocity": vel[1]}))
    res.append(C.encode(node, "TelemetryOutput", {"Output": out, "Status": status,
                                                  "Tick": tick & 0xFFFF}))
    return res


def _assemble(asm, frames):
    out = []
    for f in frames:
        item = C.decode(f)
        if item is not None and not isinstance(item, C.Heartbeat | C.Rejection):
            s = asm.push(item)
            if s is not None:
                out.append(s)
    return out


def test_telemetry_assembler_unwraps_ticks_counts_gaps_and_incomplete_bursts():
    asm = C.TelemetryAssembler(node=3)
    frames = []
    for t in (65500, 65510, 65520, 65530, 4, 14, 44, 54):  # wraps past 65535; 24 and 34 lost
        frames += _frames(3, t, pos=(1 << 30, -(1 << 29)), out=12345, status=0x100)
    frames += _frames(3, 64, axis=(False, True))  # Axis0 lost: the sample is incomplete
    frames += _frames(4, 74)  # another node: ignored
    got = _assemble(asm, frames)
    assert [s.tick for s in got] == [65500, 65510, 65520, 65530, 65540, 65550, 65580, 65590]
    assert asm.gaps == 2 and asm.incomplete == 1
    assert got[0].pos == (0.5, -0.25) and got[0].output_q31 == 12345 and got[0].status == 0x100


def test_decode_keeps_only_driver_frames_of_dbc_length():
    hb = C.encode(2, "Heartbeat", {"Faults": 0x60, "State": 2, "Controller": 1, "LoopStatus": 2,
                                   "Rejects": 7, "Tick": 9})
    item = C.decode(hb)
    assert isinstance(item, C.Heartbeat)
    assert item.fault_names == ["WATCHDOG", "ESTOP"] and item.state == "FAULT"
    assert item.controller == "PD" and item.rejects == 7
    short = can.Message(arbitration_id=hb.arbitration_id, data=hb.data[:7], is_extended_id=False)
    assert C.decode(short) is None
    assert C.decode(C.encode(2, "Setpoint", {"Position": 0, "Velocity": 0})) is None  # a command
    ext = can.Message(arbitration_id=hb.arbitration_id, data=hb.data, is_extended_id=True)
    assert C.decode(ext) is None
    err = C.decode(C.encode(2, "Error", {"RejectedId": (2 << 5) | 7, "Class": 1, "Detail": 5,
                                         "ClassCount": 1, "Total": 1}))
    assert str(err) == "node 2 rejected Setpoint (id 0x047): DLC, detail 5"


def test_set_params_stage_all_and_commit_with_the_last():
    a = can.Bus(interface="virtual", channel="tauctl-test-params")
    b = can.Bus(interface="virtual", channel="tauctl-test-params")
    try:
        link = C.CanLink(a, node=5)
        link.set_params({"pd_kp": 1.0, "pd_kd": 0.25, "pd_delay": 3})
        msgs = [b.recv(1.0) for _ in range(3)]
        m = DB.get_message_by_name("SetParam")
        got = [m.decode(x.data, decode_choices=False) for x in msgs]
        assert all(x.arbitration_id == (5 << 5) | 5 for x in msgs)
        assert [g["Commit"] for g in got] == [0, 0, 1]
        assert [(g["Mantissa"], g["Shift"]) for g in got] == [(1 << 30, 30), (1 << 30, 32),
                                                               (3 << 29, 29)]
        with pytest.raises(LinkError, match="unknown parameter"):
            link.set_param("no_such", 1.0)
    finally:
        a.shutdown()
        b.shutdown()


# --------------------------------------------------------------------------- bridge


def test_bridge_maps_a_burst_to_telemetry_t():
    from tauctl.commands.bridge import Bridge

    got = []
    br = Bridge(7, got.append, rate=2000.0, pos_fs=(0.01, 0.02), vel_fs=(1.0, 2.0), u_fs=10.0)
    br.feed(C.encode(7, "Setpoint", {"Position": 1 << 30, "Velocity": 0}))
    br.feed(C.encode(7, "Heartbeat", {"Faults": 0, "State": 1, "Controller": 0, "LoopStatus": 1,
                                      "Rejects": 0, "Tick": 0}))
    for f in _frames(7, 100, pos=(1 << 30, 1 << 29), vel=(1 << 28, -(1 << 28)), out=1 << 27,
                     status=0x0101):
        br.feed(f)
    assert len(got) == 1
    m = got[0]
    assert m.tick == 100 and m.utime == 50_000 and m.sequence == 0  # 100 ticks at 2 kHz
    assert m.setpoint == 0.005 and m.measured == [0.005, 0.125, 0.005, -0.25]
    assert m.u_sat == 0.625 and m.u_q31 == 1 << 27 and math.isnan(m.u_raw)
    assert m.state == m.STATE_RUNNING and m.status == 0x0101 and m.source == m.SOURCE_CAN


# --------------------------------------------------------------------------- CLI


def test_cli_without_a_driver_says_so(capsys):
    code = cli(["can", "--interface", "virtual", "--channel", "tauctl-test-empty", "--node", "3",
                "--timeout", "0.2", "--clear"])
    assert code == 2
    assert "error: no heartbeat from node 3 within 0.2 s" in capsys.readouterr().err


@pytest.mark.parametrize("argv,msg", [
    (["--estop", "--clear"], "--estop cannot be combined"),
    (["--enable"], "--enable/--disable need --controller"),
    (["--setpoint", "1,2,3"], "expected POS or POS,VEL"),
])
def test_cli_rejects_inconsistent_commands(capsys, argv, msg):
    code = cli(["can", "--interface", "virtual", "--channel", "tauctl-test-args", *argv])
    assert code == 2
    assert msg in capsys.readouterr().err


def test_cli_help_lists_the_dbc_parameters(capsys):
    assert cli(["can", "--help"]) == 0
    out = capsys.readouterr().out
    assert "pd_kp" in out and "fs_beta3" in out


# --------------------------------------------------------------------------- version


def _fake_driver(bus, node, record, stop):
    """Answer Version requests as firmware/src/tau_can.c does (one VersionInfo per part, 6
    record bytes a part, zero-padded), with a heartbeat between answers."""
    ver = DB.get_message_by_name("Version")
    while not stop.is_set():
        bus.send(C.encode(node, "Heartbeat", {"Faults": 0, "State": 0, "Controller": 0,
                                              "LoopStatus": 0, "Rejects": 0, "Tick": 0}))
        msg = bus.recv(0.01)
        if msg is None or msg.arbitration_id != C.frame_id(node, "Version"):
            continue
        part = ver.decode(msg.data)["Part"]
        chunk = record[6 * part:6 * part + 6].ljust(6, b"\0")
        bus.send(C.encode(node, "VersionInfo", {"Part": part,
                                                "Data": int.from_bytes(chunk, "little")}))


def test_cli_version_prints_build_id_and_code_hash(capsys):
    import threading

    bid = bytes(range(0xA0, 0xA0 + 20))
    sha = bytes((0x10 + 3 * i) & 0xFF for i in range(32))
    drv = can.Bus(interface="virtual", channel="tauctl-test-version")
    stop = threading.Event()
    th = threading.Thread(target=_fake_driver, args=(drv, 4, bid + sha, stop), daemon=True)
    th.start()
    try:
        code = cli(["can", "--interface", "virtual", "--channel", "tauctl-test-version",
                    "--node", "4", "--timeout", "2", "version", "--json"])
    finally:
        stop.set()
        th.join(2)
        drv.shutdown()
    assert code == 0
    import json

    got = json.loads(capsys.readouterr().out)["version"]
    assert got == {"build_id": bid.hex(), "code_sha256": sha.hex(), "known": True}


def test_image_version_needs_every_part():
    with pytest.raises(LinkError, match=r"parts \[8\] missing"):
        C.ImageVersion.from_parts({k: 0 for k in range(8)})
    v = C.ImageVersion.from_parts({k: 0 for k in range(9)})
    assert not v.known and len(v.build_id) == 20 and len(v.code_sha256) == 32


# --------------------------------------------------------------------------- the bus DBC


def test_the_bus_dbc_decodes_every_nodes_frames_with_cantools(tmp_path):
    """protocol/gen_node_dbc.py: the source DBC once per node; `cantools decode` (the CLI, on
    candump lines) reads node 1's SetController (id 36) and node 63's Heartbeat (id 2017)."""
    import gen_node_dbc

    out = tmp_path / "nodes.dbc"
    assert gen_node_dbc.main([str(ROOT / "protocol" / "tauctl.dbc"), str(out)]) == 0
    bus = cantools.database.load_file(str(out), strict=True)
    assert len(bus.messages) == 64 * len(DB.messages)
    for node in (0, 1, 37, 63):
        for m in DB.messages:
            b = bus.get_message_by_frame_id(C.frame_id(node, m.name))
            assert b.name == gen_node_dbc.node_name(m.name, node) and b.length == m.length
            assert [(s.name, s.start, s.length, s.scale, s.minimum, s.maximum, s.choices)
                    for s in b.signals] == [(s.name, s.start, s.length, s.scale, s.minimum,
                                             s.maximum, s.choices) for s in m.signals]
    hb = DB.get_message_by_name("Heartbeat").encode(
        {"Faults": 0, "State": "RUNNING", "Controller": "PD", "LoopStatus": 0, "Rejects": 3,
         "Tick": 16})
    lines = (f"  vcan0  024   [2]  02 01\n"
             f"  vcan0  7E1   [8]  {' '.join(f'{x:02X}' for x in hb)}\n")
    proc = subprocess.run([sys.executable, "-m", "cantools", "decode", str(out)], input=lines,
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert "SetController_N1(" in proc.stdout and "Controller: PR" in proc.stdout
    assert "Heartbeat_N63(" in proc.stdout and "Rejects: 3" in proc.stdout
    assert "Unknown frame id" not in proc.stdout


# --------------------------------------------------------------------------- bit rate


def test_bitrate_is_checked_and_passed_to_interfaces_that_set_it(monkeypatch):
    for bad in (0, -1, 2_000_000, True):
        with pytest.raises(Exception, match="--bitrate: expected a classic-CAN bit rate"):
            C.open_bus("virtual", "x", bitrate=bad)
    seen: dict = {}
    real = can.Bus

    def spy(**kw):
        seen.update(kw)
        return real(interface="virtual", channel=kw["channel"])

    monkeypatch.setattr(C.can, "Bus", spy)
    C.open_bus("pcan", "PCAN_USBBUS1", bitrate=250000).shutdown()
    assert seen == {"interface": "pcan", "channel": "PCAN_USBBUS1", "bitrate": 250000}
    # SocketCAN sets the bit rate in the kernel: a different one is refused with the command
    seen.clear()
    monkeypatch.setattr(C, "socketcan_bitrate", lambda ch: 500000)
    with pytest.raises(LinkError, match=r"can0 runs at 500000 bit/s, not 1000000.*ip link set "
                                        r"can0 up type can bitrate 1000000"):
        C.open_bus("socketcan", "can0", bitrate=1000000)
    assert seen == {}
    C.open_bus("socketcan", "can0", bitrate=500000).shutdown()   # matches: opened, no kwarg
    assert "bitrate" not in seen


def test_cli_bitrate_errors_name_the_option():
    for cmd in (["can", "--interface", "virtual", "--channel", "x", "--clear"],
                ["bridge", "--interface", "virtual", "--channel", "x", "--duration", "0"]):
        proc = subprocess.run([sys.executable, "-m", "tauctl", *cmd, "--bitrate", "0"],
                              capture_output=True, text=True, timeout=120)
        assert proc.returncode == 2 and proc.stderr.startswith("error: --bitrate: expected"), \
            proc.stderr
