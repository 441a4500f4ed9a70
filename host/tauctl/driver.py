"""The simulated motor driver of ``tauctl run``: native firmware + plant, LCM telemetry, tuning.

Two processes, split where the knowledge lives:

- the native program ``build/native/tauctl-driver-lcm`` (``drivers/lcm/``) runs the
  control loop: the real firmware (``tau_loop``) behind the simulator HAL and the C plant, in
  real time or ``speed`` times faster, and publishes ``telemetry_t`` / ``params_t`` /
  ``param_response_t``;
- this module builds what needs the scenario: the ``tausim_job_t`` (the same one ``tauctl sim``
  runs: plant, run settings, quantized ``tau_loop_cfg_t`` and board map, from
  :mod:`tauctl.simulate`), the ``params_t`` description, and, for each ``param_request_t`` on
  TAU_PARAM_REQUEST, a re-validated (:mod:`tauctl.scenario`) and re-quantized configuration that
  it hands to the native loop, which applies it through the loop's shadow config at the next
  period boundary and answers on TAU_PARAM_RESPONSE.

So there is one scenario loader, one quantizer and one firmware build for ``sim``, ``verify`` and
``run``; the host never steps the loop, and Python timing never enters the control period.
"""

from __future__ import annotations

import copy
import ctypes as C
import json
import math
import os
import subprocess
import tempfile
import threading
import time
import tomllib
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from . import lcm_types as T
from . import scenario as scenario_mod
from . import simulate as sim
from .errors import QuantizationError, ScenarioError, SimulationError, TauctlError
from .lcm_link import Link
from .native import SOURCE_DIRS, require_built
from .quantize import quantize

__all__ = [
    "driver_path",
    "DriverSetup",
    "build_setup",
    "Driver",
    "tunable_gains",
    "fw_view",
    "ERR_RANGE",
    "ERR_CONFIG",
    "ERR_STATE",
]

ROOT = Path(__file__).resolve().parents[2]
ERR_RANGE, ERR_CONFIG, ERR_STATE = -2, -4, -5  # tau_err.h codes used in param_response_t.error
_MAGIC = 0x50554154  # "TAUP", tau_driver_lcm.c
_APPLY, _STOP = 1, 2


class _Hdr(C.Structure):  # frame_hdr_t in tau_driver_lcm.c (native layout, same machine)
    _fields_ = [("magic", C.c_uint32), ("kind", C.c_uint32), ("request_id", C.c_int64),
                ("params_len", C.c_uint32)]


def driver_path() -> Path:
    """The native driver (``TAUCTL_DRIVER_LCM`` overrides)."""
    env = os.environ.get("TAUCTL_DRIVER_LCM")
    return Path(env) if env else ROOT / "build" / "native" / "tauctl-driver-lcm"


DRIVER_SOURCE_DIRS = SOURCE_DIRS + ("drivers/lcm", "protocol/lcm")


def ensure_driver() -> Path:
    """The native driver, built by ``make driver-lcm`` (a missing or out-of-date one is an error
    naming that target; ``TAUCTL_DRIVER_LCM`` overrides the path)."""
    path = driver_path()
    if "TAUCTL_DRIVER_LCM" in os.environ:
        if not path.exists():
            raise SimulationError(f"TAUCTL_DRIVER_LCM={path} does not exist")
        return path
    require_built(path, "driver-lcm", "the simulated LCM driver", DRIVER_SOURCE_DIRS)
    return path


# --------------------------------------------------------------------------- job and params


def tunable_gains(ctl) -> dict[str, float]:
    """The numbers of a scenario's [controller] table; vector entries named ``f[0]``, ``f[1]``."""
    out: dict[str, float] = {}
    for k, v in ctl.params.items():
        if k == "channel" or isinstance(v, bool | str):
            continue
        if isinstance(v, int | float):
            out[k] = float(v)
        elif isinstance(v, tuple | list) and all(isinstance(x, int | float) for x in v):
            for i, x in enumerate(v):
                out[f"{k}[{i}]"] = float(x)
    return out


def fw_view(fw: Mapping) -> dict:
    """The firmware quantities the driver needs, from simulate's ``firmware`` dict (the
    quantizer's FirmwareConfig.to_dict(), or the older flat form): full scales, fblin scales,
    gains name -> (m, s, physical value in effect), delays name -> samples. ``pos_fs`` and
    ``vel_fs`` are per encoder channel (the board map's), as the loop's telemetry is."""
    if "scales" in fw:
        sc = fw["scales"]
        z = sc.get("z_fs", {})
        gains = {k: (int(g["m"]), int(g["s"]), float(g.get("physical_quantized", math.nan)))
                 for k, g in fw.get("gains", {}).items()}
        delays = {k: int(d["samples"]) for k, d in fw.get("delays", {}).items()}
        board = fw.get("board", {})
        return {"pos_fs": list(board.get("pos_fs", sc["pos_fs"])),
                "vel_fs": list(board.get("vel_fs", sc["vel_fs"])),
                "u_fs": float(sc["u_fs"]),
                "z_fs": [z.get(k, 1.0) for k in ("P", "W", "Z3", "Z4")],
                "gains": gains, "delays": delays}
    z = fw.get("fblin_scales", {})
    return {"pos_fs": list(fw.get("pos_fs", [1.0, 1.0])),
            "vel_fs": list(fw.get("vel_fs", [1.0, 1.0])), "u_fs": float(fw.get("u_fs", 1.0)),
            "z_fs": [z.get(k, 1.0) for k in ("P", "W", "Z3", "Z4")],
            "gains": {k: (int(m), int(s_), math.nan) for k, (m, s_) in fw.get("gains", {}).items()},
            "delays": {k: int(v) for k, v in fw.get("delay_samples", {}).items()
                       if k != "computation"}}


def _delayed_signals(kind: str, fv: Mapping, job) -> list[tuple[str, float]]:
    """(name, physical full scale) of each telemetry.delayed[] entry (tau_loop_telemetry_t)."""
    pos, vel, u = fv["pos_fs"], fv["vel_fs"], fv["u_fs"]
    pos = list(pos) + [pos[-1]] * (2 - len(pos))
    vel = list(vel) + [vel[-1]] * (2 - len(vel))
    if kind == "pd":
        return [("F(t-tau)", u)]
    if kind == "pid_tdf":
        return [("alpha(t-T)", pos[job.loop.channel])]
    if kind in ("pr", "fblin_pr"):
        scales = [pos[0], vel[0], pos[1], vel[1]] if kind == "pr" else fv["z_fs"]
        pr = job.loop.ctrl.pr
        return [(f"x{pr.d[j].src + 1}(t-tau)", scales[pr.d[j].src]) for j in range(pr.n_delayed)]
    if kind == "receptance":
        return [("f.qd(t-tau_f)", u), ("g.q(t-tau_g)", u)]
    return []


@dataclass
class DriverSetup:
    """Everything the native driver needs for one scenario (one configuration version)."""

    path: Path
    doc: dict                      # the parsed TOML, edited by live tuning
    scn: Any                       # tauctl.scenario.Scenario
    job: Any                       # tauctl.native.Job (ctypes)
    fw: dict                       # firmware quantities (simulate's `firmware` dict)
    gains: dict[str, float]
    delayed: list[tuple[str, float]]
    measured_names: list[str]
    plant_names: list[str]

    def params_msg(self, decimation: int, speed: float, version: int = 0):
        fv = fw_view(self.fw)
        rate = float(self.scn.loop.rate)
        p = T.params_t()
        p.utime, p.applied_tick, p.version = 0, 0, version
        p.scenario, p.controller = self.scn.name, self.scn.controller.kind
        p.rate_hz, p.decimation, p.speed = rate, int(decimation), speed
        # the values in effect: quantized gains, delays rounded to periods, else as stated
        eff = dict(self.gains)
        for k, (_m, _s, phys) in fv["gains"].items():
            if k in eff and math.isfinite(phys):
                eff[k] = phys
        for k, n in fv["delays"].items():
            if k in eff:
                eff[k] = n / rate
        p.gain_names, p.gain_values = list(eff), list(eff.values())
        p.n_gains = len(p.gain_names)
        p.fw_names = list(fv["gains"])
        p.fw_mantissa = [m for m, _, _ in fv["gains"].values()]
        p.fw_shift = [s_ for _, s_, _ in fv["gains"].values()]
        p.n_fw = len(p.fw_names)
        p.delay_names = list(fv["delays"])
        p.delay_samples = list(fv["delays"].values())
        p.delay_seconds = [n / rate for n in fv["delays"].values()]
        p.n_delays = len(p.delay_names)
        ch = self.job.loop.channel  # pos_fs / vel_fs of the channel the controller uses
        p.pos_fs = float(fv["pos_fs"][min(ch, len(fv["pos_fs"]) - 1)])
        p.vel_fs = float(fv["vel_fs"][min(ch, len(fv["vel_fs"]) - 1)])
        p.u_fs = fv["u_fs"]
        p.measured_names, p.n_measured = self.measured_names, len(self.measured_names)
        p.delayed_names = [n for n, _ in self.delayed]
        p.n_delayed = len(p.delayed_names)
        p.plant_names, p.n_plant = self.plant_names, len(self.plant_names)
        return p


def _build_job(scn) -> tuple[Any, dict]:
    """The tausim_job_t of ``tauctl sim`` for this scenario: quantized once, then the same
    :func:`tauctl.simulate.build_job`."""
    if scn.kind != "closed_loop" or scn.plant is None:
        raise ScenarioError("plant",
                            "a closed-loop scenario for tauctl run (this one is a bare DDE)")
    if scn.controller.kind == "none":
        raise ScenarioError("controller.kind", "a controller for tauctl run (the firmware loop "
                            "must run)", "none")
    return sim.build_job(scn, quantize(scn))


def build_setup(path: str | Path, doc: dict | None = None) -> DriverSetup:
    """Load (or re-validate an edited ``doc`` of) a scenario and build the driver's job."""
    path = Path(path)
    if doc is None:
        try:
            doc = tomllib.loads(path.read_text(encoding="utf-8"))
        except OSError as exc:
            raise ScenarioError(str(path), "a readable scenario file",
                                exc.strerror or str(exc)) from exc
        except tomllib.TOMLDecodeError as exc:
            raise ScenarioError(str(path), "valid TOML", str(exc)) from exc
    scn = scenario_mod.from_dict(doc, str(path))
    job, fw = _build_job(scn)
    pl = scn.plant
    coords = sim.coord_names(pl.model, pl.n_coords)
    meas: list[str] = []
    for c in range(2):
        j = job.map.enc_coord[c]
        if j >= 0:
            meas += [f"meas_{coords[j]}", f"meas_{coords[j]}_dot"]
    return DriverSetup(
        path=path, doc=doc, scn=scn, job=job, fw=dict(fw), gains=tunable_gains(scn.controller),
        delayed=_delayed_signals(scn.controller.kind, fw_view(fw), job), measured_names=meas,
        plant_names=list(sim.state_names(pl.model, pl.n_coords)),
    )


def _edited_doc(setup: DriverSetup, names, values) -> dict:
    """The scenario document with [controller] entries replaced (vector entries by index)."""
    doc = copy.deepcopy(setup.doc)
    ctl = doc.setdefault("controller", {})
    raw = dict(setup.scn.controller.params)
    for name, value in zip(names, values, strict=True):
        if name not in setup.gains:
            known = ", ".join(setup.gains) or "none"
            raise ScenarioError(f"controller.{name}", f"one of the tunable gains ({known})", name)
        if not math.isfinite(value):
            raise ScenarioError(f"controller.{name}", "a finite number", value)
        if "[" in name:  # f[0], beta[2] ...
            base, idx = name[:-1].split("[")
            vec = list(ctl.get(base, raw[base]))
            vec[int(idx)] = float(value)
            ctl[base] = vec
        else:
            ctl[name] = float(value)
    return doc


# --------------------------------------------------------------------------- the driver


@dataclass
class _Pending:
    request_id: int
    setup: DriverSetup
    sent: float


@dataclass
class Driver:
    """``tauctl run``: start the native loop, serve live tuning, return its summary.

    >>> Driver("scenarios/x.toml", url=u, speed=1.0).run()   # doctest: +SKIP
    """

    scenario: str | Path
    url: str | None = None
    speed: float = 1.0
    decimation: int | None = None
    duration: float | None = None          # simulated seconds; None = scenario's; 0 = forever
    delay_headroom: int = 64
    on_start: Callable[[Driver], None] | None = None
    on_ready: Callable[[Driver], None] | None = None   # the native loop runs, requests are heard
    log: Callable[[str], None] | None = None
    changes: list[dict] = field(default_factory=list)

    def __post_init__(self) -> None:
        self.setup = build_setup(self.scenario)
        rate = float(self.setup.scn.loop.rate)
        if self.decimation is None:
            self.decimation = max(1, round(rate / 1000.0))  # ~1 kHz of simulated time
        if self.decimation < 1:
            raise ScenarioError("--decimation", "an integer >= 1", self.decimation)
        if not (self.speed >= 0 and math.isfinite(self.speed)):
            raise ScenarioError("--speed", "a finite number >= 0 (0 = as fast as possible)",
                                self.speed)
        self.version = 0
        self._proc: subprocess.Popen | None = None
        self._pending: _Pending | None = None
        self._answered: dict[int, dict] = {}
        self._lock = threading.Lock()
        self.summary: dict = {}

    # ------------------------------------------------------------------ process
    def _args(self, tmp: Path) -> list[str]:
        s = self.setup
        job = tmp / "job.bin"
        job.write_bytes(b"TAUJOB1\0" + C.sizeof(s.job).to_bytes(4, "little") + bytes(s.job))
        par = tmp / "params.bin"
        par.write_bytes(s.params_msg(self.decimation, self.speed).encode())
        fv = fw_view(s.fw)
        args = [str(ensure_driver()), "--job", str(job), "--params", str(par),
                "--speed", repr(float(self.speed)), "--decimation", str(int(self.decimation)),
                "--pos-fs", ",".join(repr(float(v)) for v in fv["pos_fs"][:2]),
                "--vel-fs", ",".join(repr(float(v)) for v in fv["vel_fs"][:2]),
                "--delay-headroom", str(int(self.delay_headroom))]
        if s.delayed:
            args += ["--delayed-fs", ",".join(repr(float(v)) for _, v in s.delayed)]
        if self.duration is not None:
            args += ["--duration", repr(float(self.duration))]
        if self.url:
            args += ["--url", self.url]
        return args

    def _send(self, kind: int, request_id: int = 0, payload: bytes = b"", params: bytes = b""):
        h = _Hdr(_MAGIC, kind, request_id, len(params))
        assert self._proc is not None and self._proc.stdin is not None
        try:
            self._proc.stdin.write(bytes(h) + payload + params)
            self._proc.stdin.flush()
        except (BrokenPipeError, ValueError):
            pass

    def stop(self) -> None:
        """Ask the native loop to stop at the next period."""
        if self._proc is not None and self._proc.poll() is None:
            self._send(_STOP)

    # ------------------------------------------------------------------ tuning
    def _reject(self, link: Link, req, err: int, message: str) -> None:
        r = T.param_response_t()
        r.utime, r.request_id, r.accepted, r.error = 0, req.request_id, False, err
        r.message, r.applied_tick = message, -1
        r.params = self.setup.params_msg(self.decimation, self.speed, self.version)
        link.publish(T.CHANNEL_PARAM_RESPONSE, r)
        rec = {"request_id": req.request_id, "accepted": False, "error": err, "message": message}
        self.changes.append(rec)
        self._answered[req.request_id] = rec
        if self.log:
            self.log(f"param request {req.request_id} rejected: {message}")

    def _answer_again(self, link: Link, req) -> None:
        first = self._answered[req.request_id]
        r = T.param_response_t()
        r.request_id, r.accepted, r.error = req.request_id, bool(first["accepted"]), first["error"]
        r.message, r.applied_tick = first.get("message", ""), first.get("applied_tick", -1)
        r.params = self.setup.params_msg(self.decimation, self.speed, self.version)
        link.publish(T.CHANNEL_PARAM_RESPONSE, r)

    def _on_request(self, link: Link, req) -> None:
        if req.request_id in self._answered:  # a client re-sent it: answer, never re-apply
            self._answer_again(link, req)
            return
        names, values = list(req.names), [float(v) for v in req.values]
        if len(names) != len(values) or not names:
            self._reject(link, req, ERR_RANGE, "a request needs one value per name, at least one")
            return
        try:
            doc = _edited_doc(self.setup, names, values)
            new = build_setup(self.setup.path, doc)
        except (ScenarioError, QuantizationError) as exc:
            self._reject(link, req, ERR_RANGE, str(exc))
            return
        except TauctlError as exc:
            self._reject(link, req, ERR_CONFIG, str(exc))
            return
        if bytes(new.job.map) != bytes(self.setup.job.map):
            self._reject(link, req, ERR_CONFIG,
                         "the change moves the firmware full scales (u_fs "
                         f"{fw_view(self.setup.fw)['u_fs']:g} -> {fw_view(new.fw)['u_fs']:g}); "
                         "a live change must "
                         "keep them: give the "
                         "scenario an actuator.limit (or the controller's Q / u_max)")
            return
        params = new.params_msg(self.decimation, self.speed, self.version + 1).encode()
        self._pending = _Pending(req.request_id, new, time.monotonic())
        self._send(_APPLY, req.request_id, bytes(new.job.loop) + bytes(new.job.map), params)

    def _on_ack(self, ack: dict) -> None:
        p = self._pending
        if p is None or ack.get("request_id") != p.request_id:
            return
        if ack.get("accepted"):
            self.setup = p.setup
            self.version += 1
        rec = {k: ack[k] for k in ("request_id", "accepted", "error", "applied_tick", "message",
                                   "version") if k in ack}
        self.changes.append(rec)
        self._answered[p.request_id] = rec
        if self.log:
            self.log(f"param request {p.request_id} "
                     + (f"applied at tick {ack['applied_tick']}" if ack.get("accepted")
                        else f"rejected by the firmware: {ack.get('message')}"))
        self._pending = None

    # ------------------------------------------------------------------ run
    def run(self) -> dict:
        """Run until the simulated duration ends, the loop diverges, or Ctrl-C; the summary."""
        with tempfile.TemporaryDirectory(prefix="tauctl-run-") as tmp, Link(self.url) as link:
            args = self._args(Path(tmp))
            requests: list = []
            link.subscribe(T.CHANNEL_PARAM_REQUEST, T.param_request_t,
                           lambda _c, m: requests.append(m), queue=1000)
            self._proc = subprocess.Popen(args, stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                          stderr=subprocess.PIPE, text=False)
            lines: list[str] = []
            reader = threading.Thread(target=_read_lines, args=(self._proc.stdout, lines),
                                      daemon=True)
            reader.start()
            if self.on_start:
                self.on_start(self)
            seen = 0
            try:
                while self._proc.poll() is None:
                    link.handle(0.02)
                    while seen < len(lines):  # the loop's acknowledgements close a request
                        ack = _json(lines[seen])
                        seen += 1
                        if ack is not None and "ack" in ack:
                            self._on_ack(ack | {"request_id": ack["ack"]})
                        elif ack is not None and ack.get("ready") and self.on_ready:
                            self.on_ready(self)
                    if self._pending and time.monotonic() - self._pending.sent > 10.0:
                        raise SimulationError("the native loop did not acknowledge a change")
                    if requests and self._pending is None:
                        self._on_request(link, requests.pop(0))
            except KeyboardInterrupt:
                self.stop()
            finally:
                try:
                    self._proc.wait(timeout=10)
                except subprocess.TimeoutExpired:
                    self._proc.kill()
                    self._proc.wait()
                reader.join(2)
                err = self._proc.stderr.read().decode(errors="replace") if self._proc.stderr else ""
                self._proc.stdin.close()
        rc = self._proc.returncode
        summary: dict = {}
        for ln in lines:
            d = _json(ln)
            if d is not None and "ack" in d:
                if self._pending and d["ack"] == self._pending.request_id:
                    self._on_ack(d | {"request_id": d["ack"]})
            elif d is not None and "ready" not in d:
                summary = d
        if not summary:
            raise SimulationError(f"the native driver exited with status {rc}: {err.strip()}")
        summary.update({"scenario": self.setup.scn.name, "rate_hz": self.setup.scn.loop.rate,
                        "decimation": self.decimation, "requested_speed": self.speed,
                        "exit_status": rc, "changes": self.changes})
        if err.strip():
            summary["stderr"] = err.strip()
        self.summary = summary
        return summary


def _json(line: str) -> dict | None:
    try:
        d = json.loads(line)
    except json.JSONDecodeError:
        return None
    return d if isinstance(d, dict) else None


def _read_lines(stream, out: list[str]) -> None:
    for raw in iter(stream.readline, b""):
        out.append(raw.decode(errors="replace").strip())
