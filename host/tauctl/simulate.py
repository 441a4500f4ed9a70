"""Closed-loop simulation: a scenario's plant in C with the real firmware loop in the loop.

:func:`simulate` takes a scenario (:class:`~tauctl.scenario.Scenario`) and its firmware
configuration (:func:`tauctl.quantize.quantize`, the one source of firmware numbers, also used
by ``tauctl quantize`` and the sampled spectrum), builds one ``tausim_job_t`` -- plant
parameters, initial state, loop settings, and a ``tau_loop_cfg_t`` with the gains in firmware
formats -- runs it in the native library (:mod:`tauctl.native`), and returns the rows as a
:class:`SimResult`. Nothing is simulated in Python.

To the quantizer's numbers this module adds only the simulated board: which coordinate each
encoder reads, the virtual encoder of an ideal sensor, the setpoint scaling, and
``tau_fblin_cfg_design`` for the linearising laws (:func:`build_job`, which the simulated LCM
driver uses too).
"""

from __future__ import annotations

import ctypes as C
import errno
import math
import os
import stat
import threading
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import IO, Any

import numpy as np

from . import budget
from .errors import BudgetError, OutputError, QuantizationError, ScenarioError, SimulationError
from .native import (
    ARM_FIELDS,
    CTRL_FIRMWARE,
    CTRL_ZERO,
    ERRS,
    LOOP_KIND,
    PD_SAT,
    PID_AW,
    PLANT_KIND,
    Q31_MAX,
    REF_KIND,
    RUN_CTRL_FAULT,
    RUN_DIVERGED,
    RUN_OK,
    STAGES,
    STOP_CANCEL,
    STOP_WRITE,
    FblinPlant,
    FblinScales,
    Gain,
    Job,
    Result,
    Stream,
    load_library,
)
from .output import deferred_signals
from .quantize import FirmwareConfig
from .scenario import Scenario

__all__ = [
    "SimResult",
    "simulate",
    "build_job",
    "check_size",
    "csv_header",
    "column_units",
    "state_names",
    "coord_names",
    "STATUS_FAULT_SHIFT",
    "MAX_PERIODS",
    "TRACE_BYTES",
]

STATUS_FAULT_SHIFT = 16  # tausim_fw.h: latched loop faults ride in bits 16..23 of `status`
#: Most periods one run may have (duration x rate): about 10 min to 1 h of computing.
MAX_PERIODS = 2**32
#: Default size of the bounded in-memory trace of a streamed run (``trace_rows="bounded"``).
TRACE_BYTES = 32 * 1024**2
_CHUNK_ROWS = 4096  # rows per write(2) and between checks of a cancel
_CSV_ROW_EST = 24  # bytes per number in a CSV row, for the disk-space estimate

# ----------------------------------------------------------------------------- names
_STATE_NAMES = {
    "two_mass": ("x1", "x1_dot", "x2", "x2_dot"),
    "flexible_joint": ("theta1", "theta1_dot", "theta2", "theta2_dot"),
    "motion_stage": ("X", "X_dot", "z"),
    "two_link_arm": ("theta1", "theta2", "theta1_dot", "theta2_dot"),
}
_COORD_NAMES = {
    "two_mass": ("x1", "x2"),
    "flexible_joint": ("theta1", "theta2"),
    "motion_stage": ("X",),
    "two_link_arm": ("theta1", "theta2"),
}
_ROTARY = {"flexible_joint", "two_link_arm"}


_UNITS = {  # coordinate, rate, input
    "two_mass": ("m", "m/s", "N"),
    "flexible_joint": ("rad", "rad/s", "V"),
    "motion_stage": ("m", "m/s", "N"),
    "two_link_arm": ("rad", "rad/s", "N m"),
    "linear": ("SI", "SI/s", "SI"),
}


def column_units(model: str, n: int = 0) -> tuple[str, ...]:
    """Unit of each column of a run of this plant (as :attr:`SimResult.columns`; ``status`` is
    a bit field, "")."""
    q, qd, u = _UNITS[model]
    states = []
    for name in state_names(model, n):
        states.append(qd if name.endswith("_dot") else q)
    return ("s", *states, *(q for _ in coord_names(model, n)), q, u, u, "")


def csv_header(model: str, n: int = 0) -> str:
    """The header line of ``tauctl sim --out`` for this plant: each column with its unit in
    brackets (``t [s],x1 [m],…,u_applied [N],status,status_flags``)."""
    names = (("t",) + state_names(model, n) + tuple(f"meas_{c}" for c in coord_names(model, n))
             + ("ref", "u_cmd", "u_applied", "status"))
    units = column_units(model, n)
    cols = [f"{c} [{u}]" if u else c for c, u in zip(names, units, strict=True)]
    return ",".join(cols + ["status_flags"]) + "\n"


def state_names(model: str, n: int = 0) -> tuple[str, ...]:
    """Names of the plant state columns (linear: q0.., q0_dot..)."""
    if model == "linear":
        return tuple(f"q{i}" for i in range(n)) + tuple(f"q{i}_dot" for i in range(n))
    return _STATE_NAMES[model]


def coord_names(model: str, n: int = 0) -> tuple[str, ...]:
    """Names of the generalized coordinates."""
    if model == "linear":
        return tuple(f"q{i}" for i in range(n))
    return _COORD_NAMES[model]


# ----------------------------------------------------------------------------- result
@dataclass(frozen=True)
class SimResult:
    """Rows of one closed-loop run (one row per control period).

    Attributes
    ----------
    name : str
        Scenario name.
    columns : tuple of str
        Column names of :attr:`data`: ``t`` [s], the plant states (SI), ``meas_<coord>`` (the
        sampled coordinates the controller saw, after delay, noise and quantization), ``ref``
        (r(t_k)), ``u_cmd`` (command computed at t_k, plant input units), ``u_applied`` (the held
        input entering the period), ``status`` (loop status | faults << 16).
    data : numpy.ndarray
        ``(n_rows, len(columns))`` float64; on divergence the rows up to the failing period.
    status : str
        ``"ok"``, ``"diverged"`` or ``"controller_fault"``.
    t_end : float
        Simulated time reached [s].
    wall_s : float
        Wall-clock time of the native loop [s].
    cpu_s : float
        CPU time of the native loop [s] (what the loop costs on an idle core).
    rate : float
        Control loop rate used [Hz].
    firmware : dict
        The firmware quantities used: loop kind, full scales, integer delays, gains (m, s).
    rows : int
        Periods computed (rows of the whole run; :attr:`data` holds all of them, or every
        :attr:`stride`-th one when the trace was bounded).
    stride : int
        Row i of :attr:`data` is period i * stride (1: every period).
    last : numpy.ndarray
        The last row of the run (also when it is not in a decimated :attr:`data`).
    u_cmd_max_abs : float or None
        Largest finite |u_cmd| over every period.
    status_or : int
        OR of the status column over every period.
    units : tuple of str
        Unit of each column (:func:`column_units`).
    """

    name: str
    columns: tuple[str, ...]
    data: np.ndarray
    status: str
    t_end: float
    wall_s: float
    cpu_s: float
    rate: float
    firmware: Mapping[str, Any] = field(default_factory=dict)
    rows: int = -1
    stride: int = 1
    last: np.ndarray | None = None
    u_cmd_max_abs: float | None = None
    status_or: int = 0
    units: tuple[str, ...] = ()

    @property
    def diverged(self) -> bool:
        return self.status != "ok"

    def col(self, name: str) -> np.ndarray:
        """One column by name."""
        return self.data[:, self.columns.index(name)]

    @property
    def t(self) -> np.ndarray:
        return self.data[:, 0]

    @property
    def speed(self) -> float:
        """Simulated seconds per wall-clock second."""
        return self.t_end / self.wall_s if self.wall_s > 0 else math.inf

    def summary(self) -> dict[str, Any]:
        """A JSON-able summary (no rows)."""
        rows = self.rows if self.rows >= 0 else int(self.data.shape[0])
        out: dict[str, Any] = {
            "scenario": self.name,
            "status": self.status,
            "rows": rows,
            "t_end": self.t_end,
            "rate": self.rate,
            "wall_s": self.wall_s,
            "cpu_s": self.cpu_s,
            "realtime_factor": self.speed,
            "columns": list(self.columns),
            "units": dict(zip(self.columns, self.units, strict=True)) if self.units else {},
        }
        if self.stride != 1:
            out["trace"] = {"rows": int(self.data.shape[0]), "stride": self.stride}
        if rows:
            last = self.last if self.last is not None else self.data[-1]
            out["final"] = {c: float(last[i]) for i, c in enumerate(self.columns) if c != "status"}
            out["u_cmd_max_abs"] = self.u_cmd_max_abs
            out["faults"] = int((self.status_or >> STATUS_FAULT_SHIFT) & 0xFF)
        out["firmware"] = dict(self.firmware)
        return out



# ----------------------------------------------------------------------------- job building
def _plant_params(scn: Scenario, job: Job) -> None:
    pl = scn.plant
    assert pl is not None
    pp = job.plant
    pp.kind = PLANT_KIND[pl.model]
    p = pl.params
    if pl.model == "two_mass":
        for k in ("m1", "m2", "k", "C"):
            setattr(pp.two_mass, k, p[k])
        pp.two_mass.Q = 0.0  # the actuator limit is applied by the runner (act_limit)
    elif pl.model == "flexible_joint":
        for k in ("l", "m", "J1", "J2", "ks", "N", "km", "Rm", "g"):
            setattr(pp.flexible_joint, k, p[k])
        pp.flexible_joint.V_max = 0.0
    elif pl.model == "motion_stage":
        for k in ("mt", "sigma0", "sigma1", "sigma2", "fc", "fs", "a_t"):
            setattr(pp.motion_stage, k, p[k])
        pp.motion_stage.u_max = 0.0
    elif pl.model == "two_link_arm":
        for k in ARM_FIELDS[:-1]:
            setattr(pp.two_link_arm, k, p[k])
        pp.two_link_arm.Tm_max = 0.4  # the motor's torque limit (araujo-2021 Sec. 4.3.2)
    else:
        n = len(p["M"])
        pp.linear.n = n
        for i in range(n):
            pp.linear.B[i] = p["B"][i]
            for j in range(n):
                pp.linear.M[i * n + j] = p["M"][i][j]
                pp.linear.C[i * n + j] = p["C"][i][j]
                pp.linear.K[i * n + j] = p["K"][i][j]
        pp.linear.u_max = 0.0


def _run_cfg(scn: Scenario, job: Job, rate: float, duration: float, substeps: int) -> None:
    r = job.run
    r.rate_hz = rate
    r.duration = duration
    r.substeps = substeps
    r.computation_delay = 1 if scn.loop.computation_delay else 0
    r.sense_delay = scn.sensor.delay
    r.act_delay = scn.actuator.delay
    r.act_limit = scn.actuator.limit
    r.encoder_cpr = scn.sensor.encoder_cpr
    r.encoder_rotary = 1 if scn.plant.model in _ROTARY else 0
    r.noise_std = scn.sensor.noise_std
    r.seed = scn.sensor.seed
    r.bound = scn.sim.bound
    tm = scn.timing
    r.timing.sense_jitter = tm.sense_jitter
    r.timing.act_jitter = tm.act_jitter
    r.timing.miss_prob = tm.miss_prob
    r.timing.seed = tm.seed
    ref = scn.reference
    r.ref.kind = REF_KIND[ref.kind]
    for k in ("amplitude", "t0", "period", "duration", "hold", "velocity", "rise"):
        setattr(r.ref, k, getattr(ref, k))
    q = scn.initial.q
    qd = scn.initial.qd
    for i in range(len(q)):
        job.q0[i] = q[i]
        job.qd0[i] = qd[i]


def _gain(lib: C.CDLL, v: float, name: str, s_min: int = 0) -> Gain:
    g = Gain()
    err = lib.tau_gain_from_double(float(v), s_min, C.byref(g))
    if err != 0:
        raise QuantizationError(f"{name} = {v:g} is not representable as a scaled gain m*2^-s")
    return g


def _cfg_gain(qg) -> Gain:
    """A quantized gain (tauctl.quantize.QuantizedGain) as the controller config holds it."""
    g = Gain()
    g.m, g.s = qg.cfg_sign * qg.m, qg.s
    return g


def _encoders(scn: Scenario) -> tuple[list[int], int]:
    """Plant coordinate read by each of the two encoder channels (-1: none), and the loop's
    channel for the single-axis laws."""
    pl, ctl = scn.plant, scn.controller
    nq = pl.n_coords
    kind = ctl.kind
    if pl.model == "linear":
        if kind == "receptance":
            if nq > 2:
                raise ScenarioError(
                    "controller.f",
                    "at most 2 coordinates for the firmware receptance law (2 encoders)",
                    f"{nq} coordinates",
                )
            return [0, 1 if nq > 1 else -1], 0
        ch = ctl["channel"] if kind in ("pd", "pid_tdf") else pl.params["measured"]
        others = [i for i in range(nq) if i != ch]
        return [ch, others[0] if others else -1], 0
    enc = [0, 1 if nq > 1 else -1]
    return enc, (ctl["channel"] if kind in ("pd", "pid_tdf") else 0)


def _loop_config(lib: C.CDLL, sc: Scenario, job: Job, fwc: FirmwareConfig) -> dict[str, Any]:
    """Fill job.loop (tau_loop_cfg_t) and job.map from the quantizer's configuration: its full
    scales, gains on each controller's grid, integer delays and Q31 limits; here only the board
    side is added (encoder channels, the virtual encoder of an ideal sensor, setpoint scaling)
    and, for the linearising controllers, ``tau_fblin_cfg_design`` at the quantizer's z scales."""
    rate = sc.loop.rate
    pl, ctl = sc.plant, sc.controller
    kind = ctl.kind
    Ts = 1.0 / rate
    period_us = max(1, round(1e6 * Ts))
    cfg, m = job.loop, job.map
    lib.tau_loop_cfg_default(C.byref(cfg), period_us)
    enc, channel = _encoders(sc)
    rotary = pl.model in _ROTARY
    span = 2.0 * math.pi if rotary else 1.0
    sc_ = fwc.scales
    z = tuple(sc_.z)
    pos_c, vel_c = [], []
    for c in range(2):
        j = enc[c] if enc[c] >= 0 else 0
        if z:  # tau_fblin reads x = (x1, x2, x3, x4) in (P, W, P, W)
            pos_c.append(z[0])
            vel_c.append(z[1])
        else:
            pos_c.append(sc_.pos[j])
            vel_c.append(sc_.vel[j])
    cpr = sc.sensor.encoder_cpr
    for c in range(2):
        m.enc_coord[c] = enc[c]
        cpu = cpr / span if cpr > 0 else 2.0**31 / pos_c[c]  # ideal: a count per Q31 LSB
        m.counts_per_unit[c] = cpu
        cfg.enc_offset[c] = 0
        cfg.enc_scale[c] = _gain(lib, 2.0**31 / (cpu * pos_c[c]), f"enc_scale[{c}]")
        cfg.vel_scale[c] = _gain(lib, 2.0**31 / (cpu * vel_c[c] * Ts), f"vel_scale[{c}]")
        cfg.pos_limit[c] = Q31_MAX
        cfg.vel_limit[c] = Q31_MAX
    if sc.sensor.velocity == "exact":
        raise ScenarioError(
            "sensor.velocity",
            '"difference" (the firmware loop estimates rates from encoder counts; it has no '
            "tachometer input)",
            "exact",
        )
    q = fwc.q31
    cfg.vel_alpha = q["vel_alpha"]
    cfg.n_analog = 0
    m.n_analog = 0
    for i in range(5):
        cfg.ref_limit[i] = Q31_MAX
    cfg.u_ff_limit = Q31_MAX
    cfg.watchdog_ticks = 0  # nobody feeds the command watchdog in a simulation
    cfg.kind = LOOP_KIND[kind]
    cfg.channel = channel
    u_fs = sc_.u
    m.u_ff = 0.0
    m.u_fs = u_fs
    m.period_us = period_us
    if "u_min" in q:  # the loop clamps the actuator command too (pd saturates itself at Q)
        cfg.u_min, cfg.u_max = q["u_min"], q["u_max"]
    else:
        cfg.u_min, cfg.u_max = -Q31_MAX, Q31_MAX

    # setpoint: which reference derivative feeds r[i], in which full scale
    tracks1 = pl.model in ("two_mass", "two_link_arm")
    src, fs = [-1] * 5, [1.0] * 5
    if kind in ("pd", "pid_tdf"):
        src[:2], fs[:2] = (
            [0, 1],
            [
                pos_c[0 if pl.model == "linear" else channel],
                vel_c[0 if pl.model == "linear" else channel],
            ],
        )
    elif kind in ("pr", "receptance"):
        src[:4] = [0, 1, 0 if tracks1 else -1, 1 if tracks1 else -1]
        fs[:4] = [pos_c[0], vel_c[0], pos_c[1], vel_c[1]]
    elif kind in ("fblin_pr", "fblin_fs"):
        src, fs = [0, 1, 2, 3, 4], list(z)
    for i in range(5):
        m.sp_src[i] = src[i]
        m.sp_fs[i] = fs[i]

    g, d, c = fwc.gains, fwc.delays, cfg.ctrl
    if kind == "pd":
        c.pd.kp, c.pd.kd = _cfg_gain(g["kp"]), _cfg_gain(g["kd"])
        c.pd.q = q["Q"]
        c.pd.delay = d["tau"].samples
        c.pd.sat = PD_SAT[fwc.options.get("saturation", "clamp")]
    elif kind in ("pr", "fblin_pr"):
        c.pr.n_states = 4
        c.pr.k[0] = _cfg_gain(g["kp"])
        c.pr.k[1] = Gain(0, g["kp"].s)
        c.pr.k[2] = _cfg_gain(g["alpha1"])
        c.pr.k[3] = _cfg_gain(g["alpha2"])
        c.pr.n_delayed = 1
        c.pr.d[0].r = _cfg_gain(g["kr"])
        c.pr.d[0].src = 0
        c.pr.d[0].delay = d["tau"].samples
        if kind == "pr":
            c.pr.u_min, c.pr.u_max = q["u_min"], q["u_max"]
        else:  # the PR output is u in Z5; the voltage is clamped by tau_fblin's v_max
            c.pr.u_min, c.pr.u_max = -Q31_MAX, Q31_MAX
    elif kind == "pid_tdf":
        c.pid.kp, c.pid.kd = _cfg_gain(g["kp"]), _cfg_gain(g["kd"])
        c.pid.ki, c.pid.k0 = _cfg_gain(g["ki"]), _cfg_gain(g["K0"])
        c.pid.delay = d["T"].samples
        c.pid.u_min, c.pid.u_max = q["u_min"], q["u_max"]
        c.pid.d_beta = q["d_beta"]
        c.pid.kb = q["kb"]
        c.pid.aw = PID_AW.get(str(fwc.options.get("anti_windup")), 0)
    elif kind == "receptance":
        n = sum(1 for k in g if k.startswith("f["))
        c.rec.n = n
        for i in range(n):
            c.rec.f[i] = _cfg_gain(g[f"f[{i}]"])
            c.rec.g[i] = _cfg_gain(g[f"g[{i}]"])
        c.rec.delay_f = d["tau_f"].samples
        c.rec.delay_g = d["tau_g"].samples
        c.rec.u_min, c.rec.u_max = q["u_min"], q["u_max"]
    elif kind == "fblin_fs":
        for i in range(4):
            c.fs.beta[i] = _cfg_gain(g[f"beta[{i}]"])
    if kind in ("fblin_pr", "fblin_fs"):
        p = pl.params
        fp = FblinPlant()
        err = lib.tau_fblin_plant_from_physical(
            p["J1"], p["J2"], p["m"], p["l"], p["g"], p["ks"], p["N"], p["km"], p["Rm"], C.byref(fp)
        )
        if err != 0:
            raise QuantizationError(f"tau_fblin_plant_from_physical: {ERRS.get(err, err)}")
        fsc = FblinScales(z[0], z[1], z[2], z[3], z[4], u_fs)
        v_max = u_fs * max(abs(q["u_min"]), abs(q["u_max"])) / 2.0**31
        err = lib.tau_fblin_cfg_design(C.byref(fp), C.byref(fsc), v_max, C.byref(c.fblin))
        if err != 0:
            raise QuantizationError(
                f"tau_fblin_cfg_design: {ERRS.get(err, err)} (a linearising coefficient does not "
                f"fit its format at the z scales {z})"
            )
    out = fwc.to_dict()
    # What the firmware really runs, in the form the sampled model takes (tauctl verify).
    out["physical_gains"] = fwc.physical_gains()
    out["delay_samples"] = fwc.delay_samples()
    out["board"] = {
        "enc_coord": enc,
        "counts_per_unit": [m.counts_per_unit[0], m.counts_per_unit[1]],
        "pos_fs": pos_c,
        "vel_fs": vel_c,
        "u_fs": u_fs,
        "setpoint_src": src,
    }
    return out


def build_job(
    sc: Scenario,
    cfg: FirmwareConfig | None,
    *,
    duration: float | None = None,
    substeps: int | None = None,
) -> tuple[Job, dict[str, Any]]:
    """The native job of a closed-loop scenario run with the firmware configuration ``cfg``.

    Returns the ``tausim_job_t`` mirror and the firmware record (``SimResult.firmware``: the
    configuration as JSON plus the simulated board's side). ``cfg`` is None only for
    ``controller.kind = "none"``.

    Raises
    ------
    ScenarioError
        For a bare-DDE scenario, a configuration quantized for another controller or rate, or a
        setting the firmware loop cannot realise.
    QuantizationError
        When a board-side conversion cannot be represented in the firmware formats.
    """
    if sc.kind != "closed_loop" or sc.plant is None:
        raise ScenarioError(
            "plant", "a closed-loop scenario for tauctl sim (this one is a bare DDE)"
        )
    kind = sc.controller.kind
    if kind != "none":
        if cfg is None:
            raise ScenarioError("cfg", f"the firmware configuration of the {kind} controller")
        if cfg.controller != kind:
            raise ScenarioError("cfg.controller", f"{kind!r} (the scenario's law)", cfg.controller)
        if not math.isclose(cfg.rate_hz, sc.loop.rate, rel_tol=1e-12):
            raise ScenarioError(
                "cfg.rate_hz",
                f"the scenario's loop rate {sc.loop.rate:g} Hz (quantize the scenario at the "
                "rate it runs)",
                cfg.rate_hz,
            )
    duration = float(duration if duration is not None else sc.sim.duration)
    substeps = int(substeps if substeps is not None else sc.sim.substeps)
    job = Job()
    _plant_params(sc, job)
    _run_cfg(sc, job, float(sc.loop.rate), duration, substeps)
    fw: dict[str, Any] = {"loop_kind": "none"}
    if kind == "none":
        job.controller = CTRL_ZERO
    else:
        job.controller = CTRL_FIRMWARE
        fw = _loop_config(load_library(), sc, job, cfg)
    return job, fw


def check_size(
    sc: Scenario,
    *,
    duration: float | None = None,
    trace_rows: int | None = None,
    out: IO | None = None,
    option: str = "--duration",
) -> int:
    """Refuse up front a run too long to compute, keep or write: more than :data:`MAX_PERIODS`
    periods, all rows in memory beyond the memory budget (:mod:`tauctl.budget`), or a CSV larger
    than the free space where it goes. ``option`` names the input in the message. Returns the
    number of periods."""
    rate = float(sc.loop.rate)
    dur = float(duration if duration is not None else sc.sim.duration)
    periods = round(dur * rate) if math.isfinite(dur * rate) else math.inf
    got = f"{dur:g} s ({periods:.4g} periods at {rate:g} Hz)"
    if not periods <= MAX_PERIODS:
        raise BudgetError(option, f"a run of at most {MAX_PERIODS} periods (duration x rate)",
                          f"{got}, about {periods * 1e-6 / 3600:.3g} h of computing at 1 us "
                          "per period")
    nq = sc.plant.n_coords if sc.plant is not None else 0
    ncol = len(column_units(sc.plant.model, nq)) if sc.plant is not None else 1
    if trace_rows is None:
        budget.check(option, budget.array_bytes(periods, ncol), got=got,
                     what="the rows of the whole run in memory")
    if out is not None:
        try:
            fd = out.fileno()
            regular = stat.S_ISREG(os.fstat(fd).st_mode)
            vfs = os.fstatvfs(fd)
            free = vfs.f_bavail * vfs.f_frsize
        except (OSError, AttributeError, ValueError):
            regular, free = False, None
        need = periods * (_CSV_ROW_EST * (ncol + 1))
        if regular and free is not None and need > free:
            raise BudgetError(option, f"a CSV that fits the {budget.format_size(free)} free "
                              f"where {_out_name(out)} goes", f"{got}, which needs an estimated "
                              f"{budget.format_size(need)}")
    return int(periods)


def _out_name(out: IO) -> str:
    """The path a user gave for an output file (tauctl.output's files say it), else its name."""
    name = getattr(out, "path", None) or getattr(out, "name", None)
    return str(name) if name is not None else "the output"


def simulate(
    sc: Scenario,
    cfg: FirmwareConfig | None,
    *,
    duration: float | None = None,
    substeps: int | None = None,
    out: IO | None = None,
    out_name: str = "--out",
    trace_rows: int | None = None,
    progress: bool = False,
    size_option: str | None = None,
) -> SimResult:
    """Run a closed-loop scenario natively with its firmware configuration; return its rows.

    Parameters
    ----------
    sc : Scenario
        A closed-loop scenario (:func:`tauctl.scenario.load`).
    cfg : FirmwareConfig or None
        :func:`tauctl.quantize.quantize` of ``sc`` (None for ``controller.kind = "none"``). To
        run at another loop rate, quantize :func:`tauctl.scenario.with_rate` of the scenario.
    duration : float, optional
        Override of the simulated time [s].
    substeps : int, optional
        Override of the integrator sub-steps per control period.
    out : file, optional
        Stream every row as CSV into this open file (:func:`tauctl.output.open_output`; its
        ``fileno()`` is written by the native loop in chunks, so a run of any length needs
        constant memory). The header (:func:`csv_header`) is written first. ``out_name`` names
        it in error messages.
    trace_rows : int, optional
        Keep at most this many rows in memory (uniformly decimated: :attr:`SimResult.stride`);
        None keeps every row, checked against the memory budget first.
    progress : bool
        A progress bar on standard error while the loop runs.
    size_option : str, optional
        The input named when the run is too long (default ``sim.duration``, or ``duration``
        when overridden; the CLI says ``--duration``).

    Raises
    ------
    ScenarioError
        See :func:`build_job`.
    BudgetError
        When the run is longer than :data:`MAX_PERIODS`, or its rows do not fit the memory
        budget (``trace_rows=None``) or the CSV the free disk space (:func:`check_size`).
    OutputError
        When writing ``out`` fails (the caller's transaction then leaves nothing behind).
    QuantizationError
        When a board-side conversion cannot be represented in the firmware formats.
    SimulationError
        When the library is missing or out of date, or rejects the job.
    KeyboardInterrupt
        Ctrl-C or SIGTERM (the native loop stops within one chunk of rows).
    """
    lib = load_library()
    job, fw = build_job(sc, cfg, duration=duration, substeps=substeps)
    if trace_rows is not None and trace_rows < 2:
        raise ScenarioError("trace_rows", "an integer >= 2 (or None: every row)", trace_rows)
    rate = float(sc.loop.rate)
    res = Result()
    n_rows = C.c_int64()
    err = lib.tausim_shape(C.byref(job), C.byref(res), C.byref(n_rows))
    if err != 0:
        raise SimulationError(
            f"the simulator rejected the {STAGES.get(res.stage, 'job')}: {ERRS.get(err, err)}"
        )
    check_size(sc, duration=duration, trace_rows=trace_rows, out=out,
               option=size_option or ("sim.duration" if duration is None else "duration"))
    ncol = res.n_cols
    pl = sc.plant
    nq = pl.n_coords
    cols = (
        ("t",)
        + state_names(pl.model, nq)
        + tuple(f"meas_{c}" for c in coord_names(pl.model, nq))
        + ("ref", "u_cmd", "u_applied", "status")
    )
    assert len(cols) == ncol, (cols, ncol)
    cap = max(1, n_rows.value) if trace_rows is None else min(max(1, n_rows.value), trace_rows)
    cap = max(cap, 2)
    buf = np.zeros((cap, ncol), dtype=np.float64)
    st = Stream()
    st.fd = -1
    st.chunk_rows = _CHUNK_ROWS
    st.trace = buf.ctypes.data_as(C.POINTER(C.c_double))
    st.trace_cap = cap
    if out is not None:
        try:
            out.write(csv_header(pl.model, nq))
            out.flush()
            st.fd = out.fileno()
        except (OutputError, BrokenPipeError):
            raise
        except OSError as exc:  # a plain file object (the output module raises OutputError)
            raise OutputError(out_name, _out_name(out), f"cannot write: {exc}") from exc
    err = _run_native(lib, job, st, res, n_rows.value, progress, sc.name)
    if err != 0:
        raise SimulationError(
            f"the simulator rejected the {STAGES.get(res.stage, 'job')}: {ERRS.get(err, err)}"
        )
    if st.stopped == STOP_WRITE:
        if st.os_errno == errno.EPIPE:  # the reader went away (| head): not an error of ours
            raise BrokenPipeError(st.os_errno, os.strerror(st.os_errno))
        raise OutputError(out_name, _out_name(out), f"cannot write: {os.strerror(st.os_errno)}")
    if st.stopped == STOP_CANCEL:  # pragma: no cover - _run_native re-raises the interrupt
        raise KeyboardInterrupt
    status = {RUN_OK: "ok", RUN_DIVERGED: "diverged", RUN_CTRL_FAULT: "controller_fault"}[
        res.run.status
    ]
    fw = dict(fw, missed_periods=int(res.run.n_missed)) if sc.timing.active else fw
    data = buf[: st.trace_rows]
    if data.shape[0] < buf.shape[0] // 2:
        data = data.copy()  # do not keep a mostly empty buffer alive
    rows = int(st.rows_done)
    last = np.array(st.last[:ncol]) if rows else None
    return SimResult(
        name=sc.name,
        columns=cols,
        data=data,
        status=status,
        t_end=res.run.t_end,
        wall_s=res.wall_s,
        cpu_s=res.cpu_s,
        rate=rate,
        firmware=fw,
        rows=rows,
        stride=int(st.trace_stride),
        last=last,
        u_cmd_max_abs=float(st.u_cmd_max_abs) if rows else None,
        status_or=int(st.status_or),
        units=column_units(pl.model, nq),
    )


def _run_native(lib: C.CDLL, job: Job, st: Stream, res: Result, n_rows: int, progress: bool,
                name: str) -> int:
    """tausim_run_stream on a worker thread, so that Ctrl-C and SIGTERM reach the main thread
    at once: they set the stream's cancel flag, the loop stops within one chunk of rows, and the
    interrupt is re-raised here."""
    from .progress import progress_bar

    out: list[int] = []
    # Completion is an Event of our own, not Thread.join/is_alive: on Python 3.11 a join()
    # interrupted by a signal can mark a still running thread as stopped (the tstate lock is
    # released on the way out), and the interpreter would then exit under the native loop.
    finished = threading.Event()

    def work() -> None:
        try:
            out.append(lib.tausim_run_stream(C.byref(job), C.byref(st), C.byref(res)))
        finally:
            finished.set()

    th = threading.Thread(target=work, name="tausim", daemon=True)
    bar = progress_bar(n_rows, progress, f"sim {name}", unit="period")
    done = 0
    started = False
    try:
        with deferred_signals(True):  # started, and known to be, before any interrupt lands
            th.start()
            started = True
        while not finished.wait(0.1):
            if bar is not None:
                now = int(st.rows_done)
                bar.update(now - done)
                done = now
    except BaseException:
        st.cancel = 1
        while started and not finished.is_set():  # the loop writes into this frame's buffers
            try:
                finished.wait()
            except BaseException:  # a second Ctrl-C: the stop is already under way
                continue
        raise
    finally:
        if bar is not None:
            bar.close()
    return out[0] if out else -1
