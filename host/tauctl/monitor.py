"""Live telemetry monitor: message rate, drops, malformed messages, latest values and status.

:class:`Monitor` subscribes to a telemetry channel (plus TAU_PARAMS and TAU_PARAM_RESPONSE) and
keeps the statistics; :func:`run_headless` prints them once per interval; :func:`run_gui` shows
scrolling matplotlib plots of chosen fields (or renders them to a PNG with no display). Both stop
after ``duration`` seconds or on Ctrl-C, and return the final :meth:`Monitor.snapshot`.

Status and fault bits are named from the firmware headers (``TAU_STATUS_*`` in tau_err.h,
``TAU_LOOP_STATUS_*`` / ``TAU_LOOP_FAULT_*`` in tau_loop.h), so the names cannot drift from the
code that sets them.
"""

from __future__ import annotations

import math
import re
import sys
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from functools import cache
from pathlib import Path
from typing import TextIO

from . import lcm_types as T
from .errors import LinkError
from .lcm_link import Link, SequenceTracker, field_value, resolve_field

__all__ = ["Monitor", "run_headless", "run_gui", "bit_names", "status_names", "fault_names",
           "DEFAULT_FIELDS", "make_figure", "field_label", "field_unit"]

DEFAULT_FIELDS = ("setpoint", "measured[0]", "u_sat")
_STATES = {0: "IDLE", 1: "RUNNING", 2: "FAULT"}
_DEFINE_RE = re.compile(r"#define\s+([A-Z0-9_]+)\s+\(1u\s*<<\s*(\d+)\)")


@cache
def _header_bits(header: str, prefix: str) -> dict[int, str]:
    path = T.repo_root() / "firmware" / "include" / "tau" / header
    try:
        text = path.read_text()
    except OSError:
        return {}
    return {int(b): name[len(prefix):] for name, b in _DEFINE_RE.findall(text)
            if name.startswith(prefix)}


def bit_names(value: int, table: dict[int, str]) -> list[str]:
    """Names of the bits set in ``value`` (``bit<n>`` for a bit the table does not name)."""
    value = int(value) & 0xFFFFFFFF
    return [table.get(b, f"bit{b}") for b in range(32) if value >> b & 1]


def status_names(status: int) -> list[str]:
    table = dict(_header_bits("tau_err.h", "TAU_STATUS_"))
    table.update(_header_bits("tau_loop.h", "TAU_LOOP_STATUS_"))
    return bit_names(status, table)


def fault_names(faults: int) -> list[str]:
    table = dict(_header_bits("tau_loop.h", "TAU_LOOP_FAULT_"))
    table.update({16: "DIVERGED", 17: "DRIVER_LOOP"})
    return bit_names(faults, table)


@dataclass
class _Series:
    t: deque
    y: deque


@dataclass
class Monitor:
    """Statistics of one telemetry channel; feed it by spinning ``link``."""

    link: Link
    channel: str = T.CHANNEL_TELEMETRY
    fields: tuple[str, ...] = DEFAULT_FIELDS
    history: int = 20000                 # samples kept per plotted field
    seq: SequenceTracker = field(default_factory=SequenceTracker)
    latest: object | None = None
    params: object | None = None
    responses: list = field(default_factory=list)
    params_seen: int = 0

    def __post_init__(self) -> None:
        self._wall: deque = deque(maxlen=100000)   # receive times, for the rate
        self._series: dict[str, _Series] = {}
        self._refs: dict[str, tuple] = {}
        self.t_start = time.monotonic()
        self.dec = self.link.subscribe(self.channel, T.telemetry_t, self._on_telemetry,
                                       queue=10000)
        self.pdec = self.link.subscribe(T.CHANNEL_PARAMS, T.params_t, self._on_params)
        self.rdec = self.link.subscribe(T.CHANNEL_PARAM_RESPONSE, T.param_response_t,
                                        self._on_response)
        for f in self.fields:  # fail early on a field that can never resolve
            if not _maybe_named(f):
                resolve_field(f)

    # ------------------------------------------------------------------ handlers
    def _on_telemetry(self, _ch: str, msg) -> None:
        self.seq.update(msg.sequence)
        self._wall.append(time.monotonic())
        self.latest = msg
        t = msg.utime * 1e-6
        for f in self.fields:
            ref = self._ref(f)
            if ref is None:
                continue
            s = self._series.get(f)
            if s is None:
                s = self._series[f] = _Series(deque(maxlen=self.history),
                                              deque(maxlen=self.history))
            s.t.append(t)
            s.y.append(field_value(msg, ref))

    def _on_params(self, _ch: str, msg) -> None:
        self.params = msg
        self.params_seen += 1
        self._refs.clear()

    def _on_response(self, _ch: str, msg) -> None:
        self.responses.append(msg)
        del self.responses[:-8]
        if msg.accepted:
            self._on_params(_ch, msg.params)

    def _ref(self, spec: str):
        ref = self._refs.get(spec)
        if ref is None:
            try:
                ref = resolve_field(spec, self.params)
            except LinkError:
                return None
            self._refs[spec] = ref
        return ref

    # ------------------------------------------------------------------ views
    def rate(self, window: float = 1.0) -> float:
        """Messages per second received over the last ``window`` seconds."""
        now = time.monotonic()
        n = 0
        for w in reversed(self._wall):
            if now - w > window:
                break
            n += 1
        span = min(window, now - self.t_start)
        return n / span if span > 0 else 0.0

    @property
    def malformed(self) -> dict[str, int]:
        out = dict(self.dec.malformed)
        for d in (self.pdec, self.rdec):
            for k, v in d.malformed.items():
                out[k] += v
        return out

    def snapshot(self, window: float = 1.0) -> dict:
        m = self.latest
        mal = self.malformed
        snap = {
            "channel": self.channel,
            "elapsed": time.monotonic() - self.t_start,
            "rate_hz": self.rate(window),
            "received": self.seq.received,
            "drops": self.seq.drops,
            "duplicates": self.seq.duplicates,
            "restarts": self.seq.restarts,
            "drop_fraction": self.seq.drop_fraction,
            "malformed": sum(mal.values()),
            "malformed_by_reason": mal,
            "latest": None,
            "params": None,
        }
        if m is not None:
            snap["latest"] = {
                "sequence": m.sequence, "tick": m.tick, "t": m.utime * 1e-6,
                "state": _STATES.get(m.state, str(m.state)),
                "status": m.status, "status_names": status_names(m.status),
                "faults": m.faults, "fault_names": fault_names(m.faults),
                "values": {f: field_value(m, r) for f in self.fields
                           if (r := self._ref(f)) is not None},
            }
        if self.params is not None:
            p = self.params
            snap["params"] = {
                "scenario": p.scenario, "controller": p.controller, "version": p.version,
                "rate_hz": p.rate_hz, "decimation": p.decimation,
                "gains": dict(zip(p.gain_names, p.gain_values, strict=False)),
                "delays": dict(zip(p.delay_names, p.delay_seconds, strict=False)),
            }
        if self.responses:
            r = self.responses[-1]
            snap["last_response"] = {"request_id": r.request_id, "accepted": bool(r.accepted),
                                     "error": r.error, "message": r.message,
                                     "applied_tick": r.applied_tick}
        return snap

    def series(self, spec: str) -> tuple[list, list]:
        s = self._series.get(spec)
        return (list(s.t), list(s.y)) if s else ([], [])


def _maybe_named(spec: str) -> bool:
    """True if ``spec`` could be a params_t name (resolved once a params message arrives)."""
    try:
        resolve_field(spec)
        return True
    except LinkError:
        return bool(spec.strip())


def _fmt(v: float) -> str:
    return "nan" if isinstance(v, float) and math.isnan(v) else f"{v:.6g}"


def format_line(snap: dict) -> str:
    line = (f"t={snap['elapsed']:6.1f}s  rate {snap['rate_hz']:8.1f} Hz  rx {snap['received']}"
            f"  drops {snap['drops']} ({100 * snap['drop_fraction']:.2f}%)"
            f"  malformed {snap['malformed']}")
    lt = snap["latest"]
    if lt is None:
        return line + f"  (waiting for {snap['channel']})"
    st = "|".join(lt["status_names"]) or "-"
    fa = "|".join(lt["fault_names"]) or "-"
    vals = "  ".join(f"{k}={_fmt(v)}" for k, v in lt["values"].items())
    line += f"  {lt['state']}  tick {lt['tick']}  status {st}  faults {fa}  | {vals}"
    if snap.get("params"):
        line += f"  [v{snap['params']['version']}]"
    return line


def run_headless(
    link: Link,
    channel: str = T.CHANNEL_TELEMETRY,
    fields: tuple[str, ...] = DEFAULT_FIELDS,
    duration: float | None = None,
    interval: float = 1.0,
    out: TextIO | None = sys.stdout,
    on_ready: Callable[[], None] | None = None,
    stop: Callable[[], bool] | None = None,
) -> dict:
    """Print one status line per ``interval`` until ``duration``, ``stop()`` or Ctrl-C; return
    the snapshot. ``on_ready()`` is called once subscribed (every later message is counted)."""
    mon = Monitor(link, channel, tuple(fields))
    if on_ready is not None:
        on_ready()
    t0 = time.monotonic()
    next_print = t0 + interval
    try:
        while True:
            now = time.monotonic()
            if duration is not None and now - t0 >= duration:
                break
            if stop is not None and stop():
                break
            wait = min(next_print - now, 0.05)
            if duration is not None:
                wait = min(wait, t0 + duration - now)
            link.handle(max(0.0, wait))
            if time.monotonic() >= next_print:
                next_print += interval
                if out is not None:
                    print(format_line(mon.snapshot(interval)), file=out, flush=True)
    except KeyboardInterrupt:
        pass
    link.drain(10000)
    return mon.snapshot(interval)


def run_gui(
    link: Link,
    channel: str = T.CHANNEL_TELEMETRY,
    fields: tuple[str, ...] = DEFAULT_FIELDS,
    duration: float | None = None,
    window: float = 5.0,
    save: str | Path | None = None,
    fps: float = 20.0,
    on_ready: Callable[[], None] | None = None,
    stop: Callable[[], bool] | None = None,
) -> dict:
    """Scrolling plots of ``fields`` (one axis each, last ``window`` seconds of telemetry time).

    With a display, an interactive window that closes on Ctrl-C, on closing the window, or after
    ``duration``. With no display, ``save`` must be given: the same plots are rendered off-screen
    and the last frame is written there.
    """
    import os

    import matplotlib

    interactive = bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))
    if not interactive:
        if save is None:
            raise LinkError("no display for the monitor window: use --headless, or --save PNG")
        matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    mon = Monitor(link, channel, tuple(fields))
    if on_ready is not None:
        on_ready()
    fig, axes, lines, title = make_figure(fields, channel)
    if interactive:
        plt.show(block=False)
    t0 = time.monotonic()
    frame = 1.0 / fps
    try:
        while True:
            end = time.monotonic() + frame
            while time.monotonic() < end:
                link.handle(max(0.0, min(0.01, end - time.monotonic())))
            snap = mon.snapshot()
            _draw(mon, fields, axes, lines, window)
            title.set_text(_title(channel, snap))
            if interactive:
                if not plt.fignum_exists(fig.number):
                    break
                fig.canvas.draw_idle()
                fig.canvas.flush_events()
            if duration is not None and time.monotonic() - t0 >= duration:
                break
            if stop is not None and stop():
                break
    except KeyboardInterrupt:
        pass
    link.drain(10000)
    snap = mon.snapshot()
    _draw(mon, fields, axes, lines, window)
    title.set_text(_title(channel, snap))
    if save is not None:
        fig.savefig(save, dpi=SAVE_DPI)
    plt.close(fig)
    return snap


def _title(channel: str, snap: dict) -> str:
    lt = snap["latest"]
    state = lt["state"] if lt else "waiting"
    return (f"{channel}: {snap['rate_hz']:.0f} msg/s, drops {snap['drops']}, "
            f"malformed {snap['malformed']}, {state}")


# The window fits a 1280x800 screen with room for the title bar and a panel: 12 x 6.8 in at
# matplotlib's 100 dpi is 1200 x 680 px, whatever the number of fields.
WINDOW_IN = (12.0, 6.8)
SAVE_DPI = 200  # a saved frame at twice screen resolution


def make_figure(fields, channel: str = T.CHANNEL_TELEMETRY):
    """The monitor's figure: one axis per field, units on every axis (generic until a params_t
    names the plant), laid out so that no label is cut. Returns (fig, axes, lines, title)."""
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(len(fields), 1, sharex=True, squeeze=False, figsize=WINDOW_IN,
                             dpi=100, layout="constrained")
    axes = axes[:, 0]
    lines = []
    for ax, f in zip(axes, fields, strict=True):
        (ln,) = ax.plot([], [], lw=1.0)
        ax.set_ylabel(field_label(f), fontsize=9)
        ax.tick_params(labelsize=8)
        ax.grid(True, alpha=0.3)
        lines.append(ln)
    axes[-1].set_xlabel("telemetry time [s]")
    title = fig.suptitle(f"tauctl monitor — {channel}", fontsize=10)
    return fig, axes, lines, title


_ROTARY_HINT = ("theta", "q1", "q2")  # plant state names of the rotary plants (simulate.py)


def _plant_kind(params) -> str:
    """"rotary", "linear" (m, N) or "generic" (user matrices in SI units, or no params yet)."""
    names = list(getattr(params, "plant_names", []) or []) if params is not None else []
    if not names:
        return "generic"
    if any(n.startswith("theta") for n in names):
        return "rotary"
    if any(n.startswith("q") and n[1:2].isdigit() for n in names):
        return "generic"
    return "linear"


def _field_name(spec: str, params) -> str:
    """The params_t name of an indexed field (``measured[1]`` -> ``meas_x1_dot``), else spec."""
    if params is None:
        return spec.strip()
    try:
        arr, idx = resolve_field(spec, params)
    except LinkError:
        return spec.strip()
    if idx is None:
        return arr
    names = list(getattr(params, f"{arr}_names", []) or [])
    return names[idx] if idx < len(names) else spec.strip()


def field_unit(spec: str, params=None) -> str:
    """The unit of a telemetry field (telemetry.lcm): positions [rad] or [m] as the plant the
    latest params_t names is rotary or linear, velocities per second, the actuator and the
    delayed force terms [N·m] or [N]; "SI" for a user-matrix plant; "rad or m" (etc.) before a
    params_t has arrived. "" for a name that is not a signal (a gain)."""
    kind = _plant_kind(params)
    if params is None:
        pos, act = "rad or m", "N·m or N"
    else:
        pos = {"rotary": "rad", "linear": "m"}.get(kind, "SI")
        act = {"rotary": "N·m", "linear": "N"}.get(kind, "SI")
    name = _field_name(spec, params)
    base = name.split("(")[0]
    if base in ("u_raw", "u_sat", "F", "f.qd", "g.q"):
        return act
    if base == "setpoint":
        return pos
    if base.startswith(("measured[", "plant[", "delayed[")):
        return "SI"  # not named yet: a position or a rate
    base = base.removeprefix("meas_")
    order = 0  # time derivatives
    controller = getattr(params, "controller", "") if params is not None else ""
    if "(" in name and base.startswith("x") and base[1:].isdigit():
        k = int(base[1:])
        # delayed PR states x1..x4 are (q1, q1 rate, q2, q2 rate); the fblin ones are h and
        # its first three derivatives
        order = (k - 1) if controller == "fblin_pr" else (k - 1) % 2
    elif base.endswith("_dot"):
        base, order = base[: -len("_dot")], 1
    signal = base in ("alpha", "z") or base[:1] in ("x", "X", "q", "e") or base.startswith("theta")
    if not signal:
        return ""
    if order == 0:
        return pos
    per = "s" if order == 1 else f"s^{order}"
    return f"{pos}/{per}" if " " not in pos else f"({pos})/{per}"


def field_label(spec: str, params=None) -> str:
    """``name [unit]`` for an axis (the params_t name of an indexed field when known)."""
    shown = _field_name(spec, params) if params is not None else spec
    unit = field_unit(spec, params)
    return f"{shown} [{unit}]" if unit else shown


def _draw(mon: Monitor, fields, axes, lines, window: float) -> None:
    if getattr(mon, "_labelled", None) != mon.params_seen:
        for ax, f in zip(axes, fields, strict=True):
            ax.set_ylabel(field_label(f, mon.params), fontsize=9)
        mon._labelled = mon.params_seen
    for ax, ln, f in zip(axes, lines, fields, strict=True):
        t, y = mon.series(f)
        if not t:
            continue
        t1 = t[-1]
        k = 0
        while k < len(t) and t[k] < t1 - window:
            k += 1
        ts, ys = t[k:], y[k:]
        ln.set_data(ts, ys)
        ax.set_xlim(t1 - window, t1 + 0.02 * window)
        finite = [v for v in ys if math.isfinite(v)]
        if finite:
            lo, hi = min(finite), max(finite)
            pad = 0.1 * (hi - lo) or 0.1 * abs(hi) or 1e-3
            ax.set_ylim(lo - pad, hi + pad)
