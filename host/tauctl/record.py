"""LCM logs: record live traffic (lcm-logger format), read logs back, identify from recorded data.

A log is the LCM event-log format that ``lcm-logger`` writes and ``lcm.EventLog`` reads, so a log
recorded by :func:`record` plays in ``lcm-logplayer`` and a log from ``lcm-logger`` replays here.
Both directions go through :mod:`tauctl.lcm_log`, which checks every event header against the
file, so a damaged log is reported (where, how much) instead of crashing the reader.

:func:`read_log` turns the telemetry of a log into uniformly sampled arrays (by control-loop
tick, so the publication jitter of a live run does not matter); :func:`identify_log` runs the
identification of :mod:`tauctl.identify` on them: dominant roots by matrix pencil and the 2 %
settling time of the recorded step response.
"""

from __future__ import annotations

import math
import re
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from . import identify
from . import lcm_types as T
from .errors import LinkError, ModelError, ScenarioError
from .lcm_link import Decoder, Link, SequenceTracker, now_us, resolve_field, with_recv_buffer
from .lcm_log import LogReader, LogWriter

__all__ = [
    "RecordStats",
    "record",
    "LogData",
    "read_log",
    "ReplayResult",
    "identify_log",
]


# --------------------------------------------------------------------------- recording


@dataclass
class RecordStats:
    path: str
    events: int = 0
    bytes: int = 0
    channels: dict[str, int] = field(default_factory=dict)
    seconds: float = 0.0
    telemetry_drops: int = 0


def _channel_regex(channels: str) -> str:
    try:
        re.compile(channels)
    except re.error as exc:
        raise ScenarioError("--channels", "a regular expression", f"{channels} ({exc})") from exc
    return channels


def record(
    out: str | Path,
    url: str | None = None,
    duration: float | None = None,
    channels: str = ".*",
    overwrite: bool = False,
    max_events: int | None = None,
    stop: Callable[[], bool] | None = None,
    on_event: Callable[[RecordStats], None] | None = None,
    on_ready: Callable[[], None] | None = None,
    on_channel: Callable[[str], None] | None = None,
) -> RecordStats:
    """Write every LCM message on ``channels`` (a regex) to the log ``out`` until ``duration``
    seconds pass, ``max_events`` are written, ``stop()`` is true, or Ctrl-C (the log is then
    closed cleanly and stays valid). Timestamps are the receive wall clock [us], as lcm-logger.

    ``on_ready()`` is called once the subscription is in place: every message published after
    it returns and before the stop is recorded (the messages already queued when the stop comes
    are written before the log is closed). ``on_channel(name)`` is called after the first
    message of each channel has been written. The log is written beside ``out`` and renamed
    into place when the recording ends; on an error nothing is left under either name.
    """
    if duration is not None and not (math.isfinite(duration) and duration >= 0):
        raise ScenarioError("--duration", "a finite number of seconds >= 0", duration)
    channels = _channel_regex(channels)
    out = Path(out)
    link = Link(with_recv_buffer(url))  # a bad URL fails here, before any file exists
    try:
        log = LogWriter(out, overwrite=overwrite)
    except LinkError:
        link.close()
        raise
    st = RecordStats(path=str(out))
    seq = SequenceTracker()
    fp_tel = T.telemetry_t._get_packed_fingerprint()

    def handler(ch: str, data: bytes) -> None:
        log.write_event(now_us(), ch, data)
        st.events += 1
        st.bytes += len(data)
        first = ch not in st.channels
        st.channels[ch] = st.channels.get(ch, 0) + 1
        if ch == T.CHANNEL_TELEMETRY and data[:8] == fp_tel and len(data) >= 32:
            seq.update(int.from_bytes(data[24:32], "big", signed=True))
            st.telemetry_drops = seq.drops
        if first and on_channel is not None:
            on_channel(ch)
        if on_event is not None:
            on_event(st)

    t0 = time.monotonic()
    with log:
        try:
            # A deep queue: the recorder must not lose messages while the disk write is going on.
            link.subscribe_raw(channels, handler, queue=100000)
            if on_ready is not None:
                on_ready()
            try:
                while True:
                    if duration is not None and time.monotonic() - t0 >= duration:
                        break
                    if max_events is not None and st.events >= max_events:
                        break
                    if stop is not None and stop():
                        break
                    left = 0.05 if duration is None else duration - (time.monotonic() - t0)
                    link.handle(min(0.05, max(0.0, left)))
            except KeyboardInterrupt:
                pass
            # What liblcm has already queued when the stop comes is kept.
            end = time.monotonic() + 1.0
            while ((max_events is None or st.events < max_events) and time.monotonic() < end
                   and link.handle(0.0)):
                pass
        except KeyboardInterrupt:
            pass
        finally:
            st.seconds = time.monotonic() - t0
            link.close()
    return st


# --------------------------------------------------------------------------- reading


@dataclass
class LogData:
    """Telemetry of one log, sorted by tick, duplicates removed."""

    path: str
    channel: str
    events: int                      # valid events in the log (all channels)
    messages: int                    # well-formed telemetry messages used
    malformed: dict[str, int]        # telemetry messages skipped, by reason
    drops: int                       # missing sequence numbers
    tick: np.ndarray                 # control-period index of each sample
    utime: np.ndarray                # sample time [us]
    setpoint: np.ndarray
    u_sat: np.ndarray
    status: np.ndarray
    faults: np.ndarray
    msgs: list                       # the decoded telemetry_t, same order
    params: object | None            # the last params_t in the log (None if there was none)
    params_history: list = field(default_factory=list)
    rate_hz: float = math.nan        # control-loop rate (params_t, else from utime/tick)
    truncated_tail: bool = False     # the log ends inside an event (logger killed mid-write)
    damage: list = field(default_factory=list)   # lcm_log.Damage: regions skipped, in order
    foreign: dict[str, int] = field(default_factory=dict)  # events on other channels
    wrong_type: dict[str, int] = field(default_factory=dict)  # tauctl channels, other types

    @property
    def t(self) -> np.ndarray:
        """Sample times [s] from the tick and the loop rate (exactly uniform when no drops)."""
        return self.tick / self.rate_hz

    @property
    def damaged_bytes(self) -> int:
        return sum(d.length for d in self.damage)

    def problems(self) -> list[str]:
        """One line per thing a reader should know: damage, foreign channels, wrong types."""
        out = [d.describe() for d in self.damage]
        if self.foreign:
            out.append("events on other channels (not read): "
                       + ", ".join(f"{c} {n}" for c, n in sorted(self.foreign.items())))
        for ch, n in sorted(self.wrong_type.items()):
            out.append(f"{n} events on {ch} are not the tauctl type of that channel "
                       "(wrong fingerprint)")
        return out

    def series(self, spec: str) -> np.ndarray:
        name, idx = resolve_field(spec, self.params)
        if idx is None:
            return np.array([float(getattr(m, name)) for m in self.msgs])
        sizes = {len(getattr(m, name)) for m in self.msgs}
        if self.msgs and idx >= min(sizes):
            most = max(sizes)
            raise ScenarioError("--field", f"an index below {min(sizes)} for {name}[] "
                                f"(the log's messages have {min(sizes)}"
                                + (f"..{most}" if most != min(sizes) else "")
                                + " entries)", spec)
        return np.array([float(getattr(m, name)[idx]) for m in self.msgs])


def read_log(path: str | Path | LogReader, channel: str = T.CHANNEL_TELEMETRY) -> LogData:
    """Read the telemetry of an LCM log (recorded by ``tauctl record`` or ``lcm-logger``).

    The log is parsed by :class:`tauctl.lcm_log.LogReader` (never by liblcm): damaged regions
    are skipped and listed in ``damage``, events on channels other than tauctl's are counted in
    ``foreign``, and messages of another type on a tauctl channel in ``wrong_type``.
    """
    reader = path if isinstance(path, LogReader) else LogReader(path)
    path = reader.path
    dec = Decoder(T.telemetry_t)
    pdec = Decoder(T.params_t)
    rdec = Decoder(T.param_response_t)
    ours = {channel: dec, T.CHANNEL_PARAMS: pdec, T.CHANNEL_PARAM_RESPONSE: rdec}
    by_tick: dict[int, object] = {}
    params_hist: list = []
    foreign: dict[str, int] = {}
    seq = SequenceTracker()
    with reader as log:
        for ev in log:
            d = ours.get(ev.channel)
            if d is None:
                # param requests are tauctl's too; LCM_SELF_TEST is liblcm's udpm self-test
                if ev.channel not in (T.CHANNEL_PARAM_REQUEST, "LCM_SELF_TEST"):
                    foreign[ev.channel] = foreign.get(ev.channel, 0) + 1
                continue
            m = d(ev.data)
            if m is None:
                continue
            if d is dec:
                seq.update(m.sequence)
                by_tick.setdefault(int(m.tick), m)
            elif d is pdec:
                params_hist.append(m)
            elif m.accepted:
                params_hist.append(m.params)
        events, damage, size = log.events, list(log.damage), log.size
    if events == 0:
        what = f"; {damage[0].describe()}" if damage else ""
        raise LinkError(f"{path} holds no LCM events ({size} bytes{what})")
    wrong = {ch: d.malformed["fingerprint"] for ch, d in ours.items()
             if d.malformed["fingerprint"]}
    ticks = sorted(by_tick)
    msgs = [by_tick[k] for k in ticks]
    params = params_hist[-1] if params_hist else None
    tick = np.array(ticks, dtype=float)
    utime = np.array([m.utime for m in msgs], dtype=float)
    rate = float(params.rate_hz) if params is not None and params.rate_hz > 0 else math.nan
    if not math.isfinite(rate) and len(ticks) >= 2 and utime[-1] > utime[0]:
        rate = 1e6 * (tick[-1] - tick[0]) / (utime[-1] - utime[0])
    return LogData(
        path=str(path), channel=channel, events=events, messages=len(msgs),
        malformed=dict(dec.malformed), drops=seq.drops, tick=tick, utime=utime,
        setpoint=np.array([m.setpoint for m in msgs], dtype=float),
        u_sat=np.array([m.u_sat for m in msgs], dtype=float),
        status=np.array([m.status for m in msgs], dtype=np.int64),
        faults=np.array([m.faults for m in msgs], dtype=np.int64),
        msgs=msgs, params=params, params_history=params_hist, rate_hz=rate,
        truncated_tail=bool(damage) and damage[-1].tail, damage=damage, foreign=foreign,
        wrong_type=wrong,
    )


# --------------------------------------------------------------------------- identification


@dataclass(frozen=True)
class ReplayResult:
    field: str
    samples: int                    # samples in the identified window (after the stride)
    dt: float                       # sample spacing of the identified data [s]
    stride: int
    order: int                      # modes fitted (chosen from the singular values if auto)
    sv_gap: float                   # singular value ratio s[order-1] / s[order] of the pencil
    gaps_filled: int                # samples interpolated across drops
    t_step: float                   # the setpoint step (or t_start) [s]
    t_fit: float                    # start of the identified window [s]
    step: float                     # setpoint change at t_step (0 for a free response)
    roots: list                     # identify.IdentifiedRoot, rightmost first
    settling_time: float            # 2 % settling time after t_step [s] (inf: not settled)
    rise_time: float                # 10-90 % rise time [s] (nan without a step)
    final: float                    # value the response settles to
    overshoot: float                # peak overshoot, fraction of the step (nan without a step)

    def as_dict(self) -> dict:
        return {
            "field": self.field, "samples": self.samples, "dt": self.dt, "stride": self.stride,
            "order": self.order, "sv_gap": _num(self.sv_gap), "gaps_filled": self.gaps_filled,
            "t_step": self.t_step, "t_fit": self.t_fit, "step": self.step,
            "roots": [{"re": r.s.real, "im": r.s.imag, "amplitude": r.amplitude}
                      for r in self.roots],
            "settling_time": _num(self.settling_time), "rise_time": _num(self.rise_time),
            "final": self.final, "overshoot": _num(self.overshoot),
        }


def _num(x: float):
    return x if math.isfinite(x) else (None if math.isnan(x) else str(x))


def _last_step(r: np.ndarray) -> tuple[int, float]:
    d = np.diff(r)
    idx = np.nonzero(np.abs(d) > 1e-12 * max(1.0, float(np.max(np.abs(r)))))[0]
    if idx.size == 0:
        return 0, 0.0
    k = int(idx[-1]) + 1
    return k, float(r[k] - r[k - 1])


MAX_FIT_SAMPLES = 1500  # the pencil's SVD grows as N^3: decimate longer windows (auto stride)
MAX_AUTO_ORDER = 12


def _auto_order(dy: np.ndarray, dt: float, max_order: int) -> tuple[int, float]:
    """The order at the largest drop of the pencil's singular values (noise floor after it)."""
    _, _, sv = identify.matrix_pencil(dy, dt, 1)
    sv = sv[: max_order + 1]
    sv = np.maximum(sv, sv[0] * 1e-300)
    ratios = sv[:-1] / sv[1:]
    k = int(np.argmax(ratios))
    return k + 1, float(ratios[k])


def _check_options(order, band, t_start, skip, stride) -> None:
    """The options of identify_log, checked before any work (each error names its option)."""
    if order is not None and (isinstance(order, bool) or not isinstance(order, int) or order < 1):
        raise ScenarioError("--order", "an integer >= 1", order)
    if not (isinstance(band, int | float) and math.isfinite(band) and 0 < band < 1):
        raise ScenarioError("--band", "a fraction of the step in (0, 1), e.g. 0.02", band)
    if t_start is not None and not (math.isfinite(t_start) and t_start >= 0):
        raise ScenarioError("--t-start", "a finite time >= 0 [s]", t_start)
    if skip is not None and not (math.isfinite(skip) and skip >= 0):
        raise ScenarioError("--skip", "a finite time >= 0 [s]", skip)
    if stride is not None and (isinstance(stride, bool) or not isinstance(stride, int)
                               or stride < 1):
        raise ScenarioError("--stride", "an integer >= 1", stride)


def identify_log(
    data: LogData,
    field_spec: str = "measured[0]",
    order: int | None = None,
    band: float = 0.02,
    t_start: float | None = None,
    skip: float | None = None,
    stride: int | None = None,
) -> ReplayResult:
    """Dominant roots and settling time of a recorded response.

    The response starts at the last setpoint step (or ``t_start``). The roots are fitted from
    ``skip`` seconds later (default three times the longest controller delay in the log's
    params_t): during the first delay intervals a delayed loop's response is not yet a sum of its
    characteristic modes. The constant the response settles to is removed by differencing (the
    first difference of a sum of exponentials keeps the exponents), so ``order`` counts the modes
    only (2 per oscillatory pair, 1 per real root); ``None`` picks it at the largest drop of the
    pencil's singular values. Samples lost on the link are filled by linear interpolation on
    the tick grid and counted. The settling time (``band``, 2 %) is measured from the step.
    """
    _check_options(order, band, t_start, skip, stride)
    if data.messages < 8:
        raise ModelError(f"replay: {data.path} holds {data.messages} telemetry samples, need >= 8")
    if not math.isfinite(data.rate_hz) or data.rate_hz <= 0:
        raise ModelError("replay: the log has no params_t and no usable time base")
    y = data.series(field_spec)
    tick = data.tick
    steps = np.diff(tick)
    dstep = float(np.median(steps)) if steps.size else 1.0
    grid = np.arange(tick[0], tick[-1] + 0.5 * dstep, dstep)
    gaps = int(grid.size - tick.size)
    if gaps:
        y = np.interp(grid, tick, y)
        r = np.interp(grid, tick, data.setpoint)
    else:
        r = data.setpoint
    t = grid / data.rate_hz
    if not np.all(np.isfinite(y)):
        raise ModelError(f"replay: {field_spec} has non-finite samples (diverged run?)")
    if t_start is None:
        k, step = _last_step(r)
        t0 = float(t[k])
    else:
        t0, step = float(t_start), 0.0
        k = int(np.searchsorted(t, t0 - 1e-12))
    if skip is None:
        p = data.params
        delays = list(p.delay_seconds) if p is not None and p.n_delays else []
        skip = 3.0 * max(delays) if delays else 0.0
    kf = int(np.searchsorted(t, t0 + skip - 1e-12))
    tf, yf_ = t[kf:], y[kf:]
    if stride is None:
        stride = max(1, math.ceil(tf.size / MAX_FIT_SAMPLES))
    tf, yf_ = tf[::stride], yf_[::stride]
    max_order = MAX_AUTO_ORDER if order is None else order
    if tf.size < 3 * max_order + 4:
        raise ModelError(f"replay: only {tf.size} samples to fit after t = {t0 + skip:g} s "
                         f"(stride {stride})")
    dy = np.diff(yf_)
    dt = float(tf[1] - tf[0])
    gap = math.nan
    if order is None:
        order, gap = _auto_order(dy, dt, max_order)
    roots = identify.dominant_roots(tf[:-1], dy, order)
    tw, yw = t[k:], y[k:]
    final = float(yw[-1])
    initial = float(y[k - 1]) if k > 0 else float(yw[0])
    try:
        ts = identify.settling_time(tw, yw, band=band, final=final, initial=initial, t0=t0)
    except ModelError:
        ts = math.nan
    if step != 0.0:
        try:
            tr = identify.rise_time(tw, yw, final=final, initial=initial)
        except ModelError:
            tr = math.nan
        span = final - initial
        over = float(np.max((yw - final) / span)) if span != 0 else math.nan
    else:
        tr, over = math.nan, math.nan
    return ReplayResult(field=field_spec, samples=int(tf.size), dt=dt, stride=stride,
                        order=order, sv_gap=gap, gaps_filled=gaps, t_step=t0,
                        t_fit=float(tf[0]), step=step, roots=list(roots), settling_time=ts,
                        rise_time=tr, final=final, overshoot=over)
