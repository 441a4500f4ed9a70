"""tauctl export / record --mcap: LCM logs as MCAP, read back with the `mcap` Python package and
with @mcap/core (the MCAP project's TypeScript reader) as an independent reader.

The reference for "exact" is the LCM log itself: for every event, the MCAP message turned back
into LCM bytes (tauctl.mcap_export.lcm_bytes for JSON channels, the raw payload for the rest)
equals the event's payload byte for byte, with its channel, log time and event number.
"""

from __future__ import annotations

import base64
import json
import math
import os
import shutil
import signal
import struct
import subprocess
import sys
from pathlib import Path

import pytest
from handshake import Lines, wait_until
from mcap.reader import make_reader
from tauctl import lcm_types as T
from tauctl.errors import LinkError
from tauctl.lcm_link import Link, private_url
from tauctl.lcm_log import LogReader, LogWriter
from tauctl.mcap_export import export_mcap, json_schema, lcm_bytes

ROOT = Path(__file__).resolve().parents[2]
NODE_MODULES = ROOT / "build" / "mcap-node" / "node_modules"
T0 = 1_700_000_000_000_000  # log timestamps [us]


def _params(version: int = 0):
    p = T.params_t()
    p.scenario, p.controller, p.rate_hz, p.decimation, p.speed = "szaksz2021-pd-stable", "pd", \
        10000.0, 10, 3.0
    p.version = version
    p.n_gains, p.gain_names, p.gain_values = 3, ["kp", "kd", "tau"], [2000.0, 100.0, 0.01]
    p.n_fw, p.fw_names, p.fw_mantissa, p.fw_shift = 1, ["pd.kp"], [-(2**31) + 1], [-7]
    p.n_delays, p.delay_names, p.delay_samples, p.delay_seconds = 1, ["pd"], [100], [0.01]
    p.pos_fs, p.vel_fs, p.u_fs = 0.125, 312.5, 2000.0
    p.n_measured, p.measured_names = 2, ["x1", "x1_dot"]
    p.n_delayed, p.delayed_names = 1, ["F(t-tau)"]
    p.n_plant, p.plant_names = 1, ["x1 ünïcode"]
    return p


def _telemetry(k: int):
    m = T.telemetry_t()
    m.utime, m.wall_utime, m.sequence, m.tick = 100 * k, T0 + 100 * k - 7, k, 10 * k
    m.source, m.setpoint = 1, 0.01
    m.n_measured, m.measured = 2, [math.pi * 1e-3 * k, -1e-300 * k]
    m.n_delayed, m.delayed = 1, [[math.nan, math.inf, -math.inf, 5e-324][k % 4]]
    m.n_plant, m.plant = 1, [0.1 + 0.2]
    m.u_raw = math.nan
    m.u_sat, m.u_q31, m.status, m.faults, m.state = -2.5 * k, -(2**31), 2**31 - 1, 65536, 2
    return m


def _events() -> list[tuple[int, str, bytes]]:
    """Every tauctl type, the awkward values (NaN, ±inf, subnormals, int extremes, unicode),
    a foreign channel, a truncated telemetry and a params_t on the telemetry channel."""
    req = T.param_request_t()
    req.utime, req.request_id, req.client = T0 - 5, 2**62, 'tune "quoted" \\ client'
    req.n, req.names, req.values = 2, ["kp", "tau"], [1e308, -0.0]
    resp = T.param_response_t()
    resp.request_id, resp.accepted, resp.error, resp.message = 2**62, True, 0, ""
    resp.applied_tick, resp.params = 1234, _params(1)
    ev = [(T0, T.CHANNEL_PARAMS, _params().encode()),
          (T0 + 1, T.CHANNEL_PARAM_REQUEST, req.encode()),
          (T0 + 2, T.CHANNEL_PARAM_RESPONSE, resp.encode()),
          (T0 + 3, "OTHER_ROBOT", b"\x00\xffraw"),
          (T0 + 4, T.CHANNEL_TELEMETRY, _telemetry(0).encode()[:-3]),
          (T0 + 5, T.CHANNEL_TELEMETRY, _params().encode())]
    ev += [(T0 + 100 * k, T.CHANNEL_TELEMETRY, _telemetry(k).encode()) for k in range(1, 60)]
    return ev


@pytest.fixture
def log(tmp_path) -> Path:
    path = tmp_path / "run.lcmlog"
    with LogWriter(path) as w:
        for ts, ch, data in _events():
            w.write_event(ts, ch, data)
    return path


def _check_round_trip(records, log: Path) -> None:
    """records: (topic, schema name or None, encoding, log_time, publish_time, sequence, data)."""
    with LogReader(log) as r:
        evs = {ev.number: ev for ev in r}
    assert len(records) == len(evs)
    for topic, schema, enc, log_time, pub, seq, data in records:
        ev = evs[seq]
        assert topic == ev.channel and log_time == ev.timestamp * 1000
        if schema is None:
            assert enc == "lcm" and data == ev.data
            continue
        assert enc == "json" and schema.startswith("tauctl.")
        assert lcm_bytes(schema, data) == ev.data, (seq, schema)
        if schema == "tauctl.telemetry_t":
            assert pub == json.loads(data)["wall_utime"] * 1000
        elif schema == "tauctl.param_request_t":
            assert pub == json.loads(data)["utime"] * 1000
        else:
            assert pub == log_time


def test_every_event_round_trips_exactly_through_the_mcap_python_reader(log, tmp_path):
    out = tmp_path / "run.mcap"
    st = export_mcap(log, out)
    # raw: the foreign channel and the truncated telemetry; the params_t published on the
    # telemetry channel is a whole params_t, so it is a JSON message of its own type there
    assert st.events == len(_events()) and st.raw_messages == 2
    with open(out, "rb") as f:
        reader = make_reader(f)
        recs = [(c.topic, s.name if s else None, c.message_encoding, m.log_time, m.publish_time,
                 m.sequence, m.data) for s, c, m in reader.iter_messages(log_time_order=False)]
        meta = {m.name: m.metadata for m in reader.iter_metadata()}
        schemas = reader.get_summary().schemas
    _check_round_trip(recs, log)
    assert meta["tauctl"]["events"] == str(len(_events()))
    sc = meta["tauctl.scenario"]  # the last params in effect: the accepted response's, v1
    assert sc["scenario"] == "szaksz2021-pd-stable" and sc["version"] == "1"
    assert json.loads(sc["gains"]) == {"kp": 2000.0, "kd": 100.0, "tau": 0.01}
    assert {s.name for s in schemas.values()} == {"tauctl.params_t", "tauctl.param_request_t",
                                                 "tauctl.param_response_t", "tauctl.telemetry_t"}


def test_json_messages_follow_their_schemas_from_the_lcm_files(log, tmp_path):
    sch = json_schema(T.telemetry_t)
    assert list(sch["properties"]) == list(T.telemetry_t.__slots__) == sch["required"]
    # descriptions and units come from the comments in protocol/lcm/telemetry.lcm
    assert "[us]" in sch["properties"]["utime"]["description"]
    assert sch["properties"]["measured"]["type"] == "array"
    assert sch["properties"]["u_q31"] == {"type": "integer", "minimum": -(2**31),
                                         "maximum": 2**31 - 1, "lcm_type": "int32_t",
                                         "description": sch["properties"]["u_q31"]["description"]}
    nested = json_schema(T.param_response_t)["properties"]["params"]
    assert nested["title"] == "tauctl.params_t"
    out = tmp_path / "run.mcap"
    export_mcap(log, out)
    with open(out, "rb") as f:
        for s, _c, m in make_reader(f).iter_messages():
            if s is None:
                continue
            obj, props = json.loads(m.data), json.loads(s.data)["properties"]
            assert list(obj) == list(props)
            for k, v in obj.items():  # non-finite doubles are the schema's strings
                if isinstance(v, str) and props[k].get("anyOf"):
                    assert v in ("NaN", "Infinity", "-Infinity")


@pytest.mark.skipif(shutil.which("node") is None, reason="node is not installed")
def test_an_independent_reader_at_mcap_core_reads_the_same(log, tmp_path):
    if not NODE_MODULES.is_dir():
        pytest.fail("@mcap/core is not installed: run `make mcap-node` (make test does)")
    out = tmp_path / "run.mcap"
    export_mcap(log, out)
    proc = subprocess.run(["node", str(ROOT / "tests" / "mcap-node" / "read_mcap.js"), str(out)],
                          capture_output=True, text=True, timeout=120,
                          env=dict(os.environ, NODE_PATH=str(NODE_MODULES)))
    assert proc.returncode == 0, proc.stderr
    lines = [json.loads(ln) for ln in proc.stdout.splitlines()]
    recs = [(d["topic"], d["schema"], d["encoding"], int(d["log_time"]), int(d["publish_time"]),
             d["sequence"], base64.b64decode(d["data"])) for d in lines if d["kind"] == "message"]
    _check_round_trip(recs, log)
    meta = {d["name"]: d["metadata"] for d in lines if d["kind"] == "metadata"}
    assert meta["tauctl.scenario"]["scenario"] == "szaksz2021-pd-stable"
    assert [d["message_count"] for d in lines if d["kind"] == "statistics"] == [
        str(len(_events()))]


def test_a_damaged_log_exports_what_is_valid_and_says_where_the_damage_was(log, tmp_path):
    raw = bytearray(log.read_bytes())
    struct.pack_into(">I", raw, 24, 0x7FFFFFFF)  # the first event's data length
    log.write_bytes(bytes(raw))
    st = export_mcap(log, tmp_path / "d.mcap")
    assert st.events == len(_events()) - 1 and len(st.damage) == 1
    with open(tmp_path / "d.mcap", "rb") as f:
        meta = {m.name: m.metadata for m in make_reader(f).iter_metadata()}
    assert json.loads(meta["tauctl"]["damaged_regions"])[0]["offset"] == 0


def _tauctl(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "tauctl", *args], capture_output=True,
                          text=True, timeout=600)


def test_export_cli_writes_atomically_and_refuses_what_it_must_not_replace(log, tmp_path):
    out = tmp_path / "o.mcap"
    res = _tauctl("export", str(log), "--mcap", str(out), "--json")
    assert res.returncode == 0, res.stderr
    assert json.loads(res.stdout)["events"] == len(_events())
    for target, word in ((out, "exists"), (tmp_path, "directory"),
                         (tmp_path / "no" / "x.mcap", "does not exist")):
        res = _tauctl("export", str(log), "--mcap", str(target))
        assert res.returncode == 2 and res.stderr.startswith("error: --mcap") and word in \
            res.stderr, res.stderr
    empty = tmp_path / "empty.lcmlog"
    empty.write_bytes(b"")
    res = _tauctl("export", str(empty), "--mcap", str(tmp_path / "e.mcap"))
    assert res.returncode == 2 and "no LCM events" in res.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["empty.lcmlog", "o.mcap", "run.lcmlog"]
    with pytest.raises(LinkError, match="--compression"):
        export_mcap(log, tmp_path / "c.mcap", compression="bz2")


def test_export_puts_the_scenarios_predicted_roots_in_the_metadata(log, tmp_path):
    scn = ROOT / "scenarios" / "szaksz2021-pd-stable.toml"
    res = _tauctl("export", str(log), "--mcap", str(tmp_path / "r.mcap"), "--scenario", str(scn))
    assert res.returncode == 0, res.stderr
    with open(tmp_path / "r.mcap", "rb") as f:
        meta = {m.name: m.metadata for m in make_reader(f).iter_metadata()}
    pred = meta["tauctl.predicted_roots"]
    roots = json.loads(pred["roots"])
    # the same roots as the spectrum command's contract (tauctl spectrum --model sampled --json)
    ref = json.loads(_tauctl("spectrum", str(scn), "--model", "sampled", "--json", "--count",
                             "8").stdout)["roots"]
    assert pred["model"] == "sampled" and roots == ref and roots[0]["re"] < 0


def test_record_mcap_writes_the_log_and_its_mcap(tmp_path):
    url = private_url(11)
    out, mc = tmp_path / "rec.lcmlog", tmp_path / "rec.mcap"
    proc = subprocess.Popen([sys.executable, "-m", "tauctl", "record", "--out", str(out),
                             "--mcap", str(mc), "--url", url, "--json"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        err = Lines(proc.stderr)
        err.wait("ready")
        with Link(url) as tx:
            for k in range(1, 40):
                tx.publish(T.CHANNEL_TELEMETRY, _telemetry(k))
            wait_until(lambda: "channel TAU_TEST_END" in err.lines, 60, "the end marker",
                       poll=lambda: (tx.publish("TAU_TEST_END", b"end"), tx.handle(0.02)))
        proc.send_signal(signal.SIGTERM)
        summary = json.loads(proc.stdout.read())
        proc.wait(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0, err.text()
    assert summary["mcap"] == str(mc) and summary["channels"][T.CHANNEL_TELEMETRY] == 39
    with open(mc, "rb") as f:
        recs = [(c.topic, s.name if s else None, c.message_encoding, m.log_time, m.publish_time,
                 m.sequence, m.data) for s, c, m in make_reader(f).iter_messages(
                     log_time_order=False)]
    _check_round_trip(recs, out)
