"""LCM logs as MCAP files, for the robotics viewers of today (Foxglove, Lichtblick, PlotJuggler).

MCAP has no LCM message encoding, so each tauctl type becomes a JSON-schema channel: the schema
is generated from the generated LCM bindings (field names, types and array lengths, which
lcm-gen takes from ``protocol/lcm/*.lcm``) with each field's description and unit taken from the
comment next to it in that ``.lcm`` file, so the ``.lcm`` files stay the one source. Every LCM
event becomes one MCAP message:

- channel topic = the LCM channel; schema ``tauctl.<type>`` (``jsonschema`` encoding) and JSON
  message encoding for the four tauctl types;
- ``log_time`` = the event's log timestamp (the receive time lcm-logger and ``tauctl record``
  write), in ns; ``publish_time`` = the sender's wall clock where the message carries one
  (``telemetry_t.wall_utime``, ``param_request_t.utime``), else the log time; ``sequence`` = the
  LCM event number;
- numbers are written exactly: integers as JSON integers, doubles with Python's shortest
  round-trip repr, non-finite doubles as the strings ``"NaN"``, ``"Infinity"``, ``"-Infinity"``
  (JSON has no such numbers);
- an event that is not a well-formed tauctl message (another channel, another type, a
  malformed payload) is kept byte for byte on a schemaless channel with message encoding
  ``lcm``, so nothing in the log is lost.

:func:`lcm_bytes` turns a JSON message back into the LCM bytes: for every event the round trip
gives the original payload exactly (tests check it with the ``mcap`` Python reader and with
``@mcap/core``). The file's metadata holds ``tauctl`` (source log, counts, damage),
``tauctl.scenario`` (the last ``params_t`` in the log: scenario, controller, rate, gains,
delays) and, when a scenario file is given, ``tauctl.predicted_roots`` (its sampled-data
spectrum from ``tauctl spectrum --model sampled --json``).
"""

from __future__ import annotations

import json
import math
import re
import struct
import subprocess
import sys
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

from . import lcm_types as T
from .errors import LinkError
from .lcm_log import LogReader
from .output import Transaction

__all__ = [
    "SCHEMA_PREFIX",
    "json_schema",
    "to_json",
    "lcm_bytes",
    "ExportStats",
    "check_output",
    "export_mcap",
]

SCHEMA_PREFIX = "tauctl."
_INT = {"int8_t": (-(2**7), 2**7 - 1), "int16_t": (-(2**15), 2**15 - 1),
        "int32_t": (-(2**31), 2**31 - 1), "int64_t": (-(2**63), 2**63 - 1), "byte": (0, 255)}
_FLOAT = ("float", "double")
_NONFINITE = {"NaN": math.nan, "Infinity": math.inf, "-Infinity": -math.inf}
_PUBLISH_FIELD = {"telemetry_t": "wall_utime", "param_request_t": "utime"}


def _type_name(cls: type) -> str:
    return cls.__name__


def _lcm_comments(type_name: str) -> dict[str, str]:
    """field -> the comment beside it in protocol/lcm/<type>.lcm (continuation lines joined)."""
    src = T.repo_root() / "protocol" / "lcm" / f"{type_name[:-2]}.lcm"
    out: dict[str, str] = {}
    if not src.exists():
        return out
    last = None
    for line in src.read_text(encoding="utf-8").splitlines():
        m = re.match(r"^\s*[\w.]+\s+(\w+)\s*(?:\[[^\]]*\])?\s*;\s*(?://\s*(.*))?$", line)
        if m:
            last = m.group(1)
            out[last] = (m.group(2) or "").strip()
            continue
        c = re.match(r"^\s*//\s*(.*)$", line)
        if c and last is not None and out.get(last):
            out[last] += " " + c.group(1).strip()
        elif line.strip():
            last = None
    return out


def json_schema(cls: type) -> dict:
    """The JSON Schema (draft 2020-12) of a generated LCM class: every field required."""
    comments = _lcm_comments(_type_name(cls))
    props: dict[str, dict] = {}
    for name, tn, dims in zip(cls.__slots__, cls.__typenames__, cls.__dimensions__, strict=True):
        if tn in _INT:
            lo, hi = _INT[tn]
            item: dict = {"type": "integer", "minimum": lo, "maximum": hi}
        elif tn in _FLOAT:
            item = {"anyOf": [{"type": "number"}, {"enum": list(_NONFINITE)}]}
        elif tn == "string":
            item = {"type": "string"}
        elif tn == "boolean":
            item = {"type": "boolean"}
        else:  # a nested tauctl type
            sub = getattr(T, tn.rsplit(".", 1)[-1])
            item = json_schema(sub)
            item.pop("$schema", None)
        for _d in reversed(dims or []):
            item = {"type": "array", "items": item}
        item = dict(item)
        item["lcm_type"] = tn.rsplit(".", 1)[-1] + ("[]" * len(dims or []))
        if comments.get(name):
            item["description"] = comments[name]
        props[name] = item
    return {"$schema": "https://json-schema.org/draft/2020-12/schema",
            "title": SCHEMA_PREFIX + _type_name(cls), "type": "object", "properties": props,
            "required": list(cls.__slots__), "additionalProperties": False}


def _plain(v):
    """A decoded LCM value as JSON data (non-finite doubles as strings)."""
    if isinstance(v, float):
        if v != v:
            return "NaN"
        if v in (math.inf, -math.inf):
            return "Infinity" if v > 0 else "-Infinity"
        return v
    if isinstance(v, list | tuple):
        return [_plain(x) for x in v]
    if hasattr(v, "__slots__"):
        return {k: _plain(getattr(v, k)) for k in v.__slots__}
    if isinstance(v, bytes):
        return list(v)
    return v


def to_json(msg) -> bytes:
    """The JSON message of a decoded LCM message (compact, exact)."""
    try:  # the common case: every double finite, so the C encoder does all the work
        return json.dumps({k: getattr(msg, k) for k in msg.__slots__}, allow_nan=False,
                          separators=(",", ":"), default=_plain).encode()
    except ValueError:
        return json.dumps(_plain(msg), separators=(",", ":")).encode()


def _from_plain(cls: type, obj: dict):
    msg = cls()
    for name, tn, dims in zip(cls.__slots__, cls.__typenames__, cls.__dimensions__, strict=True):
        v = obj[name]
        if tn in _FLOAT:
            conv: Callable = lambda x: _NONFINITE[x] if isinstance(x, str) else float(x)  # noqa: E731
        elif tn not in _INT and tn not in ("string", "boolean"):
            sub = getattr(T, tn.rsplit(".", 1)[-1])
            conv = lambda x, sub=sub: _from_plain(sub, x)  # noqa: E731
        else:
            conv = lambda x: x  # noqa: E731
        if dims:
            def deep(x, depth, conv=conv):
                return [deep(y, depth - 1) for y in x] if depth else conv(x)
            v = deep(v, len(dims))
        else:
            v = conv(v)
        setattr(msg, name, v)
    return msg


def lcm_bytes(schema_name: str, data: bytes) -> bytes:
    """The LCM payload of a JSON message of schema ``tauctl.<type>`` (the exact inverse)."""
    cls = getattr(T, schema_name.removeprefix(SCHEMA_PREFIX))
    return _from_plain(cls, json.loads(data)).encode()


# --------------------------------------------------------------------------- fast decoding

_FMT = {"int8_t": "b", "int16_t": "h", "int32_t": "i", "int64_t": "q", "byte": "B",
        "float": "f", "double": "d", "boolean": "b"}
_CANON_NAN = struct.pack(">d", math.nan)


def _num(x: float) -> str:
    """A double as JSON: repr (the shortest string that reads back to the same double, as
    json.dumps writes it), non-finite ones as the strings of _NONFINITE."""
    if x - x == 0.0:
        return repr(x)
    return '"NaN"' if x != x else ('"Infinity"' if x > 0 else '"-Infinity"')


def _compile(cls: type):
    """A decoder ``(data, offset) -> (json, offset, publish)`` for the LCM encoding of ``cls``
    (without the fingerprint), compiled from the class's field list: it writes the JSON text
    directly (field order of the .lcm type). It returns ``(None, 0, 0)`` unless the bytes are in
    the canonical form that the generated encoder writes back (booleans 0/1, strings
    NUL-terminated UTF-8, NaNs with the standard payload, non-negative lengths), so a message it
    accepts re-encodes to exactly its bytes. ``publish`` is the value of the class's
    publish-time field (_PUBLISH_FIELD), else 0."""
    bad = "return None, 0, 0"
    lines = ["def dec(data, o):", "    p = []"]
    group: list[tuple[str, str]] = []
    env: dict = {"unpack_from": struct.unpack_from, "CANON": _CANON_NAN, "num": _num,
                 "isfinite": math.isfinite, "jstr": json.encoder.encode_basestring_ascii,
                 "frepr": float.__repr__}
    first = [True]

    def key(n: str) -> str:
        k = ("{" if first[0] else ",") + json.dumps(n) + ":"
        first[0] = False
        return k

    def flush() -> None:
        if not group:
            return
        fmt = ">" + "".join(_FMT[t] for _n, t in group)
        lines.append(f"    ({', '.join('v_' + n for n, _t in group)},) = "
                     f"unpack_from({fmt!r}, data, o)")
        off = 0
        for n, t in group:
            if t == "boolean":
                lines.append(f"    if v_{n} == 0: p.append({key(n) + 'false'!r})")
                lines.append(f"    elif v_{n} == 1: p.append({key(n) + 'true'!r})")
                lines.append(f"    else: {bad}")
            elif t in ("double", "float"):
                if t == "double":
                    lines.append(f"    if v_{n} != v_{n} and data[o + {off}:o + {off + 8}] "
                                 f"!= CANON: {bad}")
                lines.append(f"    p.append({key(n)!r} + (frepr(v_{n}) if v_{n} - v_{n} == 0.0 "
                             f"else num(v_{n})))")
            else:
                lines.append(f"    p.append({key(n)!r} + str(v_{n}))")
            off += struct.calcsize(">" + _FMT[t])
        lines.append(f"    o += {struct.calcsize(fmt)}")
        group.clear()

    pub_name = _PUBLISH_FIELD.get(_type_name(cls))
    for name, tn, dims in zip(cls.__slots__, cls.__typenames__, cls.__dimensions__, strict=True):
        if not dims and tn in _FMT:
            group.append((name, tn))
            continue
        flush()
        if dims and len(dims) > 1:
            return None  # not used by tauctl's types: the generic path handles it
        if dims:
            d = dims[0]
            n_expr = f"v_{d}" if isinstance(d, str) else str(int(d))
            lines.append(f"    n = {n_expr}")
            lines.append(f"    if n < 0: {bad}")
        k = key(name)
        if tn in _FMT:  # an array of numbers
            size = struct.calcsize(">" + _FMT[tn])
            lines.append(f"    v = unpack_from('>%d{_FMT[tn]}' % n, data, o)")
            if tn == "boolean":
                lines.append(f"    if any(x not in (0, 1) for x in v): {bad}")
                lines.append(f"    p.append({k!r} + '[' + ','.join("
                             "'true' if x else 'false' for x in v) + ']')")
            elif tn in ("double", "float"):
                lines.append("    if all(map(isfinite, v)):")
                lines.append(f"        p.append({k!r} + '[' + ','.join(map(frepr, v)) + ']')")
                lines.append("    else:")
                if tn == "double":
                    lines.append("        for i, x in enumerate(v):")
                    lines.append("            if x != x and data[o + 8 * i:o + 8 * i + 8] != "
                                 f"CANON: {bad}")
                lines.append(f"        p.append({k!r} + '[' + ','.join(map(num, v)) + ']')")
            else:
                lines.append(f"    p.append({k!r} + '[' + ','.join(map(str, v)) + ']')")
            lines.append(f"    o += {size} * n")
            continue
        if tn == "string":
            one = ["(L,) = unpack_from('>i', data, o)",
                   f"if L <= 0 or data[o + 3 + L:o + 4 + L] != b'\\0': {bad}",
                   "raw = data[o + 4:o + 3 + L]",
                   f"if b'\\0' in raw: {bad}",
                   "try:", "    sv = jstr(raw.decode('utf-8'))",
                   "except UnicodeDecodeError:", f"    {bad}",
                   "o += 4 + L"]
        else:  # a nested tauctl type
            sub = _codec(getattr(T, tn.rsplit(".", 1)[-1]))
            if sub is None:
                return None
            env[f"sub_{name}"] = sub
            one = [f"sv, o, _ = sub_{name}(data, o)", f"if sv is None: {bad}"]
        if dims:
            lines.append("    v = []")
            lines.append("    for _i in range(n):")
            lines += ["        " + ln for ln in one]
            lines.append("        v.append(sv)")
            lines.append(f"    p.append({k!r} + '[' + ','.join(v) + ']')")
        else:
            lines += ["    " + ln for ln in one]
            lines.append(f"    p.append({k!r} + sv)")
    flush()
    lines.append("    p.append('}')" if not first[0] else "    p.append('{}')")
    lines.append(f"    return ''.join(p), o, {('v_' + pub_name) if pub_name else '0'}")
    exec("\n".join(lines), env)  # noqa: S102 (source built above from the class's field list)
    return env["dec"]


_CODECS: dict[type, object] = {}


def _codec(cls: type):
    if cls not in _CODECS:
        _CODECS[cls] = _compile(cls)
    return _CODECS[cls]


def _decode(cls: type, data: bytes) -> tuple[bytes, int] | None:
    """The JSON message of ``data`` (fingerprint checked by the caller) and its publish time
    field, or None when it is not exactly representable (the exporter keeps it raw)."""
    dec = _codec(cls)
    try:
        if dec is not None:
            text, end, pub = dec(data, 8)
            return (text.encode(), pub) if text is not None and end == len(data) else None
        msg = cls.decode(data)  # the generic path: decode and check the re-encoding
        if msg.encode() != data:
            return None
        pf = _PUBLISH_FIELD.get(_type_name(cls))
        return to_json(msg), (getattr(msg, pf) if pf else 0)
    except (struct.error, ValueError, UnicodeError, IndexError, TypeError, MemoryError):
        return None


# --------------------------------------------------------------------------- export


@dataclass
class ExportStats:
    path: str
    events: int = 0
    json_messages: int = 0
    raw_messages: int = 0
    channels: dict[str, int] = field(default_factory=dict)
    damage: list = field(default_factory=list)
    seconds: float = 0.0


def _predicted_roots(scenario: Path, count: int = 8) -> list[dict]:
    """The scenario's sampled-data roots through the CLI contract (tauctl spectrum --json)."""
    proc = subprocess.run([sys.executable, "-m", "tauctl", "spectrum", str(scenario), "--model",
                           "sampled", "--json", "--count", str(count)], capture_output=True,
                          text=True, timeout=600)
    if proc.returncode != 0:
        raise LinkError(f"--scenario {scenario}: the spectrum failed: "
                        f"{proc.stderr.strip().splitlines()[-1:] or proc.returncode}")
    return json.loads(proc.stdout)["roots"]


def _params_meta(p) -> dict[str, str]:
    def j(x) -> str:
        return json.dumps(_plain(list(x)))
    return {"scenario": p.scenario, "controller": p.controller, "rate_hz": repr(p.rate_hz),
            "version": str(p.version), "gains": json.dumps(dict(zip(
                p.gain_names, _plain(list(p.gain_values)), strict=False))),
            "delay_names": j(p.delay_names), "delay_samples": j(p.delay_samples),
            "pos_fs": repr(p.pos_fs), "vel_fs": repr(p.vel_fs), "u_fs": repr(p.u_fs),
            "measured_names": j(p.measured_names), "delayed_names": j(p.delayed_names),
            "plant_names": j(p.plant_names)}


def check_output(out: str | Path, overwrite: bool = False) -> Path:
    """``out`` as an MCAP target under the output policy of :mod:`tauctl.output` (a new file in
    an existing folder, a regular file to replace when ``overwrite``, a device written in
    place); OutputError naming --mcap otherwise."""
    from .output import check_output as check

    check(out, "--mcap", overwrite=overwrite, exists_hint=" (use --force to overwrite)")
    return Path(out)


def export_mcap(log: str | Path, out: str | Path, overwrite: bool = False,
                scenario: str | Path | None = None, compression: str = "zstd") -> ExportStats:
    """Convert the LCM log ``log`` into the MCAP file ``out`` (see the module docstring).

    ``out`` is written to a temporary file beside it and renamed when complete; an existing
    ``out`` is refused unless ``overwrite``, and never replaced if it is not a regular file.
    """
    import time

    from mcap.writer import CompressionType, Writer

    out = check_output(out, overwrite)
    roots = _predicted_roots(Path(scenario)) if scenario is not None else None
    try:
        comp = {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4,
                "none": CompressionType.NONE}[compression]
    except KeyError as exc:
        raise LinkError(f"--compression: expected zstd, lz4 or none, got {compression!r}") from exc

    t0 = time.monotonic()
    st = ExportStats(path=str(out))
    with Transaction() as tx, LogReader(log) as reader:  # the MCAP appears whole or not at all
        f = tx.open(out, "--mcap", binary=True, overwrite=overwrite,
                    exists_hint=" (use --force to overwrite)")
        w = Writer(f, compression=comp)
        w.start(profile="", library="tauctl")
        types = {cls._get_packed_fingerprint(): cls
                 for cls in (T.telemetry_t, T.params_t, T.param_request_t,
                             T.param_response_t)}
        schema_ids: dict[type, int] = {}
        chan_ids: dict[tuple, int] = {}
        last_params = None
        for ev in reader:
            data = ev.data
            cls = types.get(data[:8])
            dec = _decode(cls, data) if cls is not None else None
            if dec is not None:
                sid = schema_ids.get(cls)
                if sid is None:
                    sid = w.register_schema(name=SCHEMA_PREFIX + _type_name(cls),
                                            encoding="jsonschema",
                                            data=json.dumps(json_schema(cls)).encode())
                    schema_ids[cls] = sid
                key = (ev.channel, cls)
                payload, pub = dec
                st.json_messages += 1
                if cls is T.params_t and ev.channel == T.CHANNEL_PARAMS:
                    last_params = cls.decode(data)
                elif cls is T.param_response_t and ev.channel == T.CHANNEL_PARAM_RESPONSE:
                    resp = cls.decode(data)
                    last_params = resp.params if resp.accepted else last_params
            else:
                key, sid, payload, pub = (ev.channel, None), 0, data, 0
                st.raw_messages += 1
            cid = chan_ids.get(key)
            if cid is None:
                cid = w.register_channel(topic=ev.channel,
                                         message_encoding="json" if sid else "lcm",
                                         schema_id=sid or 0)
                chan_ids[key] = cid
            log_ns = ev.timestamp * 1000
            w.add_message(channel_id=cid, log_time=log_ns,
                          publish_time=pub * 1000 if pub > 0 else log_ns,
                          data=payload, sequence=ev.number & 0xFFFFFFFF)
            st.channels[ev.channel] = st.channels.get(ev.channel, 0) + 1
            st.events += 1
        st.damage = list(reader.damage)
        meta = {"source_log": Path(log).name, "events": str(st.events),
                "json_messages": str(st.json_messages), "raw_messages": str(st.raw_messages),
                "damaged_regions": json.dumps([{"offset": d.offset, "bytes": d.length,
                                                "after_event": d.after_event,
                                                "reason": d.reason} for d in st.damage])}
        w.add_metadata("tauctl", meta)
        if last_params is not None:
            w.add_metadata("tauctl.scenario", _params_meta(last_params))
        if roots is not None:
            w.add_metadata("tauctl.predicted_roots", {
                "scenario_file": Path(scenario).name, "model": "sampled",
                "roots": json.dumps(roots)})
        w.finish()
        if st.events == 0:
            raise LinkError(f"{log} holds no LCM events; nothing to export")
    st.seconds = time.monotonic() - t0
    return st
