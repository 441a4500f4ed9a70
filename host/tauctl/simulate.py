"""Closed-loop simulation: a scenario's plant in C with the real firmware loop in the loop.

The native library ``build/native/libtausim.so`` (``make sim-lib``; built here on demand) holds
the plant models and the sampled-data runner (``sim/``), the firmware (``firmware/src``) and the
simulator HAL (``firmware/port/native``). :func:`simulate` turns a scenario
(:class:`~tauctl.scenario.Scenario`) into one ``tausim_job_t`` -- plant parameters, initial
state, loop settings, and a ``tau_loop_cfg_t`` with the gains in firmware formats -- runs it,
and returns the rows as a :class:`SimResult`. Nothing is simulated in Python.

Gains, delays and full scales come from :mod:`tauctl.quantize` when it provides
``loop_config``; until then a local conversion with ``tau_gain_from_double`` semantics is used
(:func:`_local_loop_config`, marked for replacement).

The ctypes mirrors of the C structs are checked member by member against the offsets and sizes
that the library reports (``tausim_layout_*``), so a change on the C side fails loudly at load.
"""

from __future__ import annotations

import ctypes as C
import math
import os
import subprocess
import tempfile
import threading
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .errors import QuantizationError, ScenarioError, SimulationError
from .scenario import Scenario

__all__ = [
    "SimResult",
    "simulate",
    "write_csv",
    "library_path",
    "load_library",
    "state_names",
    "coord_names",
    "STATUS_FAULT_SHIFT",
]

ROOT = Path(__file__).resolve().parents[2]
STATUS_FAULT_SHIFT = 16  # tausim_fw.h: latched loop faults ride in bits 16..23 of `status`

# ----------------------------------------------------------------------------- C mirrors
_I8, _U8, _I32, _U32, _I64, _U64, _D = (
    C.c_int8,
    C.c_uint8,
    C.c_int32,
    C.c_uint32,
    C.c_int64,
    C.c_uint64,
    C.c_double,
)
_NMAX = 8  # SIM_LINEAR_MAX_N = SIM_MAX_COORDS


class _Gain(C.Structure):
    _fields_ = [("m", _I32), ("s", _I8)]


class _PdCfg(C.Structure):
    _fields_ = [("kp", _Gain), ("kd", _Gain), ("q", _I32), ("delay", _U32), ("sat", _U8)]


class _PrDelayed(C.Structure):
    _fields_ = [("r", _Gain), ("src", _U8), ("delay", _U32)]


class _PrCfg(C.Structure):
    _fields_ = [
        ("n_states", _U8),
        ("n_delayed", _U8),
        ("k", _Gain * 8),
        ("d", _PrDelayed * 4),
        ("u_min", _I32),
        ("u_max", _I32),
    ]


class _PidCfg(C.Structure):
    _fields_ = [
        ("kp", _Gain),
        ("kd", _Gain),
        ("ki", _Gain),
        ("k0", _Gain),
        ("delay", _U32),
        ("u_min", _I32),
        ("u_max", _I32),
        ("d_beta", _I32),
        ("kb", _I32),
        ("aw", _U8),
    ]


class _RecCfg(C.Structure):
    _fields_ = [
        ("n", _U8),
        ("f", _Gain * 8),
        ("g", _Gain * 8),
        ("delay_f", _U32),
        ("delay_g", _U32),
        ("u_min", _I32),
        ("u_max", _I32),
    ]


_FBLIN_GAINS = (
    "ang",
    "z3_x3",
    "z3_s",
    "z4_x4",
    "z4_cw",
    "v_u",
    "v_x2",
    "v_x3",
    "v_sw2",
    "v_s",
    "v_sc",
    "v_x3c",
)


class _FblinCfg(C.Structure):
    _fields_ = [(n, _Gain) for n in _FBLIN_GAINS] + [("v_max", _I32)]


class _FsCfg(C.Structure):
    _fields_ = [("beta", _Gain * 4)]


class _CtrlCfg(C.Structure):
    _fields_ = [
        ("pd", _PdCfg),
        ("pr", _PrCfg),
        ("pid", _PidCfg),
        ("rec", _RecCfg),
        ("fblin", _FblinCfg),
        ("fs", _FsCfg),
    ]


class _LoopCfg(C.Structure):
    _fields_ = [
        ("enc_offset", _I32 * 2),
        ("enc_scale", _Gain * 2),
        ("vel_scale", _Gain * 2),
        ("vel_alpha", _I32),
        ("pos_limit", _I32 * 2),
        ("vel_limit", _I32 * 2),
        ("n_analog", _U8),
        ("analog_limit", _I32 * 4),
        ("ref_limit", _I32 * 5),
        ("u_ff_limit", _I32),
        ("u_min", _I32),
        ("u_max", _I32),
        ("watchdog_ticks", _U32),
        ("kind", C.c_int),
        ("channel", _U8),
        ("ctrl", _CtrlCfg),
    ]


class _TwoMass(C.Structure):
    _fields_ = [(n, _D) for n in ("m1", "m2", "k", "C", "Q")]


class _FlexibleJoint(C.Structure):
    _fields_ = [(n, _D) for n in ("l", "m", "J1", "J2", "ks", "N", "km", "Rm", "g", "V_max")]


class _MotionStage(C.Structure):
    _fields_ = [(n, _D) for n in ("mt", "sigma0", "sigma1", "sigma2", "fc", "fs", "a_t", "u_max")]


_ARM_FIELDS = (
    "ks",
    "Jm",
    "Jd",
    "m1",
    "m2",
    "l1",
    "l2",
    "J1",
    "J2",
    "m_enc",
    "m_b",
    "g",
    "c11",
    "c12",
    "c21",
    "c22",
    "Tm_max",
)


class _TwoLinkArm(C.Structure):
    _fields_ = [(n, _D) for n in _ARM_FIELDS]


class _Linear(C.Structure):
    _fields_ = [
        ("n", C.c_int),
        ("M", _D * (_NMAX * _NMAX)),
        ("C", _D * (_NMAX * _NMAX)),
        ("K", _D * (_NMAX * _NMAX)),
        ("B", _D * _NMAX),
        ("u_max", _D),
    ]


class _PlantParams(C.Structure):
    _fields_ = [
        ("kind", C.c_int),
        ("two_mass", _TwoMass),
        ("flexible_joint", _FlexibleJoint),
        ("motion_stage", _MotionStage),
        ("two_link_arm", _TwoLinkArm),
        ("linear", _Linear),
    ]


class _Ref(C.Structure):
    _fields_ = [("kind", C.c_int)] + [
        (n, _D) for n in ("amplitude", "t0", "period", "duration", "hold", "velocity")
    ]


class _RunCfg(C.Structure):
    _fields_ = [
        ("rate_hz", _D),
        ("duration", _D),
        ("substeps", C.c_int),
        ("computation_delay", C.c_int),
        ("sense_delay", _D),
        ("act_delay", _D),
        ("act_limit", _D),
        ("encoder_cpr", _D),
        ("encoder_rotary", C.c_int),
        ("noise_std", _D),
        ("seed", _U64),
        ("bound", _D),
        ("ref", _Ref),
    ]


class _RunResult(C.Structure):
    _fields_ = [("status", C.c_int), ("n_rows", _I64), ("t_end", _D)]


class _FwMap(C.Structure):
    _fields_ = [
        ("enc_coord", _I32 * 2),
        ("counts_per_unit", _D * 2),
        ("n_analog", _I32),
        ("analog_coord", _I32 * 4),
        ("analog_fs", _D * 4),
        ("sp_src", _I32 * 5),
        ("sp_fs", _D * 5),
        ("u_ff", _D),
        ("u_fs", _D),
        ("period_us", _U32),
    ]


class _Job(C.Structure):
    _fields_ = [
        ("plant", _PlantParams),
        ("q0", _D * _NMAX),
        ("qd0", _D * _NMAX),
        ("run", _RunCfg),
        ("controller", _I32),
        ("loop", _LoopCfg),
        ("map", _FwMap),
    ]


class _Result(C.Structure):
    _fields_ = [
        ("run", _RunResult),
        ("err", _I32),
        ("stage", _I32),
        ("n_states", _I32),
        ("n_coords", _I32),
        ("n_cols", _I32),
        ("wall_s", _D),
        ("cpu_s", _D),
    ]


class _FblinPlant(C.Structure):
    _fields_ = [(n, _D) for n in ("k1", "k2", "k3", "k4", "d")]


class _FblinScales(C.Structure):
    _fields_ = [(n, _D) for n in ("pos", "vel", "z3", "z4", "u", "out")]


# C type name -> mirror, for the layout check (tausim.c exports these names)
_MIRRORS: dict[str, type[C.Structure]] = {
    "tau_gain_t": _Gain,
    "tau_pd_cfg_t": _PdCfg,
    "tau_pr_delayed_t": _PrDelayed,
    "tau_pr_cfg_t": _PrCfg,
    "tau_pid_tdf_cfg_t": _PidCfg,
    "tau_receptance_cfg_t": _RecCfg,
    "tau_fblin_cfg_t": _FblinCfg,
    "tau_fblin_fs_cfg_t": _FsCfg,
    "tau_loop_ctrl_cfg_t": _CtrlCfg,
    "tau_loop_cfg_t": _LoopCfg,
    "sim_two_mass_t": _TwoMass,
    "sim_flexible_joint_t": _FlexibleJoint,
    "sim_motion_stage_t": _MotionStage,
    "sim_two_link_arm_t": _TwoLinkArm,
    "sim_linear_t": _Linear,
    "sim_plant_params_t": _PlantParams,
    "sim_ref_t": _Ref,
    "sim_run_cfg_t": _RunCfg,
    "sim_run_result_t": _RunResult,
    "tausim_fw_map_t": _FwMap,
    "tausim_job_t": _Job,
    "tausim_result_t": _Result,
}

# ----------------------------------------------------------------------------- constants (C)
_PLANT_KIND = {
    "two_mass": 0,
    "flexible_joint": 1,
    "motion_stage": 2,
    "two_link_arm": 3,
    "linear": 4,
}
_REF_KIND = {"none": 0, "step": 1, "square": 2, "rest_to_rest": 3, "ramp": 4}
_LOOP_KIND = {
    "none": 0,
    "pd": 1,
    "pr": 2,
    "pid_tdf": 3,
    "fblin_pr": 4,
    "fblin_fs": 5,
    "receptance": 6,
}
_CTRL_ZERO, _CTRL_FIRMWARE = 0, 1
_RUN_OK, _RUN_DIVERGED, _RUN_CTRL_FAULT = 0, 1, 2
_STAGES = {1: "plant parameters", 2: "run settings", 3: "firmware configuration"}
_ERRS = {
    -1: "TAU_ERR_NULL",
    -2: "TAU_ERR_RANGE",
    -3: "TAU_ERR_CAPACITY",
    -4: "TAU_ERR_CONFIG",
    -5: "TAU_ERR_STATE",
    -6: "TAU_ERR_FORMAT",
}
_Q31_MAX = 2**31 - 1
_PD_SAT = {"clamp": 0, "tanh": 1}
_PID_AW = {"conditional": 0, "backcalc": 1}
_GAIN_ACC_SHIFT_MIN = 5
# The controllers' accumulator limits (firmware/include/tau/tau_{pd,pr,receptance,pid_tdf}.h):
_MANT_SUM_MAX = 3 << 29  # TAU_PD/PR/RECEPTANCE_MANT_SUM_MAX (receptance: per path)
_SHIFT_MAX = 59  # TAU_PD/PR/RECEPTANCE_SHIFT_MAX
_PID_MANT_SUM_MAX = 1 << 31  # TAU_PID_TDF_MANT_SUM_MAX
_PID_SHIFT_MAX = 28  # TAU_PID_TDF_SHIFT_MAX


# ----------------------------------------------------------------------------- library
def library_path() -> Path:
    """Where the simulator library lives (``TAUCTL_SIMLIB`` overrides)."""
    env = os.environ.get("TAUCTL_SIMLIB")
    return Path(env) if env else ROOT / "build" / "native" / "libtausim.so"


def _sources() -> list[Path]:
    out: list[Path] = []
    for d in ("sim", "firmware/src", "firmware/port/native", "firmware/include/tau"):
        p = ROOT / d
        if p.is_dir():
            out += [f for f in p.iterdir() if f.suffix in (".c", ".h")]
    return out


_LOCK = threading.Lock()
_LIB: C.CDLL | None = None


def _build(path: Path) -> None:
    try:
        proc = subprocess.run(
            ["make", "--no-print-directory", "-C", str(ROOT), "sim-lib"],
            capture_output=True,
            text=True,
            timeout=600,
        )
    except (OSError, subprocess.TimeoutExpired) as exc:
        raise SimulationError(f"could not run make to build {path}: {exc}") from exc
    if proc.returncode != 0 or not path.exists():
        tail = (proc.stderr or proc.stdout).strip().splitlines()[-12:]
        raise SimulationError(f"building {path} failed:\n" + "\n".join(tail))


def load_library() -> C.CDLL:
    """Load the simulator library, building it with ``make sim-lib`` when it is missing or older
    than its sources; check the ctypes mirrors against the compiled layout."""
    global _LIB
    with _LOCK:
        if _LIB is not None:
            return _LIB
        path = library_path()
        if "TAUCTL_SIMLIB" not in os.environ:
            stale = not path.exists()
            if not stale:
                t = path.stat().st_mtime
                stale = any(s.stat().st_mtime > t for s in _sources())
            if stale:
                _build(path)
        try:
            lib = C.CDLL(str(path))
        except OSError as exc:
            raise SimulationError(f"cannot load the simulator library {path}: {exc}") from exc
        lib.tausim_run.argtypes = [
            C.POINTER(_Job),
            C.POINTER(_D),
            _I64,
            C.POINTER(_Result),
        ]
        lib.tausim_run.restype = _I32
        lib.tausim_shape.argtypes = [C.POINTER(_Job), C.POINTER(_Result), C.POINTER(_I64)]
        lib.tausim_shape.restype = _I32
        lib.tausim_layout_count.restype = _I32
        lib.tausim_layout_name.argtypes = [_I32]
        lib.tausim_layout_name.restype = C.c_char_p
        lib.tausim_layout_offset.argtypes = [_I32]
        lib.tausim_layout_offset.restype = _I64
        lib.tausim_layout_size.argtypes = [_I32]
        lib.tausim_layout_size.restype = _I64
        lib.tau_gain_from_double.argtypes = [_D, C.c_int, C.POINTER(_Gain)]
        lib.tau_gain_from_double.restype = _I32
        lib.tau_loop_cfg_default.argtypes = [C.POINTER(_LoopCfg), _U32]
        lib.tau_loop_cfg_default.restype = None
        lib.tau_fblin_plant_from_physical.argtypes = [_D] * 9 + [C.POINTER(_FblinPlant)]
        lib.tau_fblin_plant_from_physical.restype = _I32
        lib.tau_fblin_scales_default.argtypes = [C.POINTER(_FblinScales)]
        lib.tau_fblin_scales_default.restype = None
        lib.tau_fblin_cfg_design.argtypes = [
            C.POINTER(_FblinPlant),
            C.POINTER(_FblinScales),
            _D,
            C.POINTER(_FblinCfg),
        ]
        lib.tau_fblin_cfg_design.restype = _I32
        lib.tau_fblin_fs_design.argtypes = [
            C.POINTER(_D * 4),
            C.POINTER(_FblinScales),
            C.POINTER(_FsCfg),
        ]
        lib.tau_fblin_fs_design.restype = _I32
        _check_layout(lib)
        _LIB = lib
        return lib


def _check_layout(lib: C.CDLL) -> None:
    problems = []
    for i in range(lib.tausim_layout_count()):
        name = lib.tausim_layout_name(i).decode()
        off, size = lib.tausim_layout_offset(i), lib.tausim_layout_size(i)
        tname, _, member = name.partition(".")
        mirror = _MIRRORS.get(tname)
        if mirror is None:
            problems.append(f"{tname}: no ctypes mirror")
            continue
        if not member:
            if C.sizeof(mirror) != size:
                problems.append(f"sizeof({tname}) = {size} in C, {C.sizeof(mirror)} here")
            continue
        desc = getattr(mirror, member, None)
        if desc is None:
            problems.append(f"{name}: missing from the mirror")
        elif desc.offset != off or desc.size != size:
            problems.append(
                f"{name}: offset/size {off}/{size} in C, {desc.offset}/{desc.size} here"
            )
    if problems:
        raise SimulationError(
            "the simulator library's struct layout differs from host/tauctl/simulate.py "
            "(update the mirrors): " + "; ".join(problems[:8])
        )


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
        d = self.data
        out: dict[str, Any] = {
            "scenario": self.name,
            "status": self.status,
            "rows": int(d.shape[0]),
            "t_end": self.t_end,
            "rate": self.rate,
            "wall_s": self.wall_s,
            "cpu_s": self.cpu_s,
            "realtime_factor": self.speed,
            "columns": list(self.columns),
        }
        if d.shape[0]:
            last = d[-1]
            out["final"] = {c: float(last[i]) for i, c in enumerate(self.columns) if c != "status"}
            u = self.col("u_cmd")
            u = u[np.isfinite(u)]
            out["u_cmd_max_abs"] = float(np.max(np.abs(u))) if u.size else None
            st = self.col("status").astype(np.int64)
            out["faults"] = int(np.bitwise_or.reduce(st >> STATUS_FAULT_SHIFT) & 0xFF)
        out["firmware"] = dict(self.firmware)
        return out


def write_csv(result: SimResult, path: str | Path) -> None:
    """Write the rows as CSV (header line, %.17g numbers, status as an integer), atomically:
    the file appears complete or not at all."""
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{p.name}.", dir=str(p.parent))
    try:
        with os.fdopen(fd, "w", encoding="utf-8", newline="") as f:
            f.write(",".join(result.columns) + "\n")
            si = result.columns.index("status")
            fmt = ["%.17g"] * len(result.columns)
            fmt[si] = "%d"
            np.savetxt(f, result.data, delimiter=",", fmt=fmt)
        os.replace(tmp, p)
    except BaseException:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        raise


# ----------------------------------------------------------------------------- job building
def _plant_params(scn: Scenario, job: _Job) -> None:
    pl = scn.plant
    assert pl is not None
    pp = job.plant
    pp.kind = _PLANT_KIND[pl.model]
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
        for k in _ARM_FIELDS[:-1]:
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


def _run_cfg(scn: Scenario, job: _Job, rate: float, duration: float, substeps: int) -> None:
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
    ref = scn.reference
    r.ref.kind = _REF_KIND[ref.kind]
    for k in ("amplitude", "t0", "period", "duration", "hold", "velocity"):
        setattr(r.ref, k, getattr(ref, k))
    q = scn.initial.q
    qd = scn.initial.qd
    for i in range(len(q)):
        job.q0[i] = q[i]
        job.qd0[i] = qd[i]


def _loop_config(lib: C.CDLL, scn: Scenario, job: _Job, rate: float) -> dict[str, Any]:
    """Fill job.loop / job.map: the quantizer's ``loop_config`` if it exists, else the local
    conversion."""
    try:
        from . import quantize  # host-design's quantizer
    except ImportError:
        quantize = None
    if quantize is not None and hasattr(quantize, "loop_config"):
        return quantize.loop_config(lib, scn, job, rate)  # pragma: no cover - when it lands
    return _local_loop_config(lib, scn, job, rate)


# --- TEMPORARY local quantization (replace with tauctl.quantize when it lands) -------------
# Semantics follow tau_gain_from_double (firmware/src/tau_fixed.c): value = m * 2^-s, round to
# nearest, |m| < 2^31; gains used in one accumulator share one shift, chosen as large as the
# largest gain allows, lowered until the mantissa sum rule of the controller holds.


def _gain(lib: C.CDLL, v: float, name: str, s_min: int = 0) -> _Gain:
    g = _Gain()
    err = lib.tau_gain_from_double(float(v), s_min, C.byref(g))
    if err != 0:
        raise QuantizationError(f"{name} = {v:g} (firmware units) is not representable as m*2^-s")
    return g


def _common(
    values: Mapping[str, float],
    *,
    s_max: int = _SHIFT_MAX,
    s_min: int = _GAIN_ACC_SHIFT_MIN,
    mant_sum_max: int = _MANT_SUM_MAX,
    min_bits: int = 24,
) -> dict[str, _Gain]:
    nz = {k: v for k, v in values.items() if v != 0.0}
    if any(not math.isfinite(v) for v in values.values()):
        bad = next(k for k, v in values.items() if not math.isfinite(v))
        raise QuantizationError(f"{bad} is not finite")
    if nz:
        s = min(s_max, min(math.floor(math.log2((2**31 - 1) / abs(v))) for v in nz.values()))
    else:
        s = s_max
    while s >= s_min and sum(abs(round(v * 2.0**s)) for v in nz.values()) >= mant_sum_max:
        s -= 1
    if s < s_min:
        big = max(nz, key=lambda k: abs(nz[k]))
        raise QuantizationError(
            f"{big} = {nz[big]:g} (firmware units) is too large for an accumulator gain "
            f"(|g| < 2^{31 - s_min}); choose larger full scales"
        )
    out = {}
    for k, v in values.items():
        m = round(v * 2.0**s)
        if v != 0.0 and abs(m) < 2 ** (min_bits - 1):
            raise QuantizationError(
                f"{k} = {v:g} (firmware units) keeps {abs(m).bit_length()} significant bits at "
                f"the common shift {s} (the firmware needs {min_bits}); the gains of one law "
                "span too many octaves"
            )
        g = _Gain()
        g.m, g.s = m, s
        out[k] = g
    return out


def _q31(x: float) -> int:
    """A fraction of full scale in Q31, saturated (x = 1 gives Q31_MAX)."""
    v = round(x * 2.0**31)
    return max(-_Q31_MAX, min(_Q31_MAX, v))


def _samples(tau: float, rate: float, name: str) -> int:
    """A delay [s] as ceil(tau * rate) periods (DESIGN.md: a ring buffer of ceil(tau f_s)
    samples; exact multiples kept to 1e-9), as tauctl.sampled.integer_delay does."""
    x = tau * rate
    k = int(math.ceil(x - 1e-9 * max(1.0, x)))
    if k > 65535:
        raise QuantizationError(
            f"{name} = {tau:g} s is {k} periods (> 65535, the delay line limit)"
        )
    return int(k)


def _local_loop_config(lib: C.CDLL, scn: Scenario, job: _Job, rate: float) -> dict[str, Any]:
    return _local_loop_config_at(lib, scn, job, rate)


def _local_loop_config_at(lib: C.CDLL, scn: Scenario, job: _Job, rate: float) -> dict[str, Any]:
    pl, ctl = scn.plant, scn.controller
    assert pl is not None and ctl is not None
    kind = ctl.kind
    Ts = 1.0 / rate
    period_us = max(1, round(1e6 * Ts))
    cfg = job.loop
    lib.tau_loop_cfg_default(C.byref(cfg), period_us)
    m = job.map
    nq = pl.n_coords
    rotary = pl.model in _ROTARY
    span = 2.0 * math.pi if rotary else 1.0

    # ---- which coordinates the two encoders read
    if pl.model == "linear":
        meas = pl.params["measured"]
        others = [i for i in range(nq) if i != meas]
        enc = [meas, others[0] if others else -1]
        if kind == "receptance":
            enc = [0, 1 if nq > 1 else -1]
            if nq > 2:
                raise ScenarioError(
                    "controller.f",
                    "at most 2 coordinates for the firmware receptance law (2 encoders)",
                    f"{nq} coordinates",
                )
    else:
        enc = [0, 1 if nq > 1 else -1]
    channel = 0
    if kind in ("pd", "pid_tdf"):
        ch = ctl["channel"]
        if pl.model == "linear":
            if ch != pl.params["measured"]:
                enc = [ch] + [i for i in range(nq) if i != ch][:1]
                enc += [-1] * (2 - len(enc))
        else:
            channel = ch
    for c in range(2):
        m.enc_coord[c] = enc[c]
    cfg.channel = channel

    # ---- full scales
    ref = scn.reference
    amp = abs(ref.amplitude)
    if ref.kind == "ramp":
        amp = max(amp, abs(ref.velocity) * (scn.sim.duration + ref.t0))
    q0 = max([abs(v) for v in scn.initial.q] + [0.0])
    if kind in ("fblin_pr", "fblin_fs"):
        sc = _FblinScales()
        lib.tau_fblin_scales_default(C.byref(sc))
        pos_fs = [sc.pos, sc.pos]
        vel_fs = [sc.vel, sc.vel]
    else:
        base = max(amp, q0)
        if base == 0.0:
            base = 0.5 if rotary else 0.125
        pos_fs_v = 2.0 ** math.ceil(math.log2(8.0 * base))  # >= 8x the expected excursion
        pos_fs = [pos_fs_v, pos_fs_v]
        # velocity full scale W = P w: range first (w = a quarter of the position full scale
        # per period), lowered until the law's position and velocity gains fit the firmware's
        # 24-bit rule together (all within 2^6 of each other)
        w = _velocity_ratio(ctl, rate)
        vel_fs = [pos_fs_v * w] * 2
    u_fs = _actuator_full_scale(scn, pos_fs, vel_fs)

    cpr = scn.sensor.encoder_cpr
    per_count = []
    for c in range(2):
        if cpr > 0:
            cpu = cpr / span
        else:
            cpu = 2.0**31 / pos_fs[c]  # ideal sensor: one count per Q31 LSB of position
        m.counts_per_unit[c] = cpu
        per_count.append(1.0 / cpu)
        cfg.enc_offset[c] = 0
        cfg.enc_scale[c] = _gain(lib, 2.0**31 * per_count[c] / pos_fs[c], "enc_scale")
        cfg.vel_scale[c] = _gain(lib, 2.0**31 * per_count[c] / (vel_fs[c] * Ts), "vel_scale")
        cfg.pos_limit[c] = _Q31_MAX
        cfg.vel_limit[c] = _Q31_MAX
    cfg.vel_alpha = _q31(scn.sensor.velocity_beta)
    if scn.sensor.velocity == "exact":
        raise ScenarioError(
            "sensor.velocity",
            '"difference" (the firmware loop estimates rates from encoder counts; it has no '
            "tachometer input yet)",
            "exact",
        )
    cfg.n_analog = 0
    m.n_analog = 0
    for i in range(5):
        cfg.ref_limit[i] = _Q31_MAX
    cfg.u_ff_limit = _Q31_MAX
    cfg.watchdog_ticks = 0  # no host feeding the watchdog in a simulation
    m.u_ff = 0.0
    m.u_fs = u_fs
    m.period_us = period_us

    lo, hi = -1.0, 1.0
    if ctl.get("u_max", 0.0) != 0.0 or ctl.get("u_min", 0.0) != 0.0:
        lo, hi = ctl["u_min"] / u_fs, ctl["u_max"] / u_fs
    cfg.u_min, cfg.u_max = _q31(max(-1.0, lo)), _q31(min(1.0, hi))
    cfg.kind = _LOOP_KIND[kind]

    # ---- setpoint mapping: which reference derivative feeds r[i]
    tracks1 = pl.model in ("two_mass", "two_link_arm")
    src = [-1] * 5
    fs = [1.0] * 5
    if kind in ("pd", "pid_tdf"):
        src[:2] = [0, 1]
        fs[:2] = [pos_fs[channel], vel_fs[channel]]
    elif kind in ("pr", "receptance"):
        src[:4] = [0, 1, 0 if tracks1 else -1, 1 if tracks1 else -1]
        fs[:4] = [pos_fs[0], vel_fs[0], pos_fs[1], vel_fs[1]]
    elif kind in ("fblin_pr", "fblin_fs"):
        src = [0, 1, 2, 3, 4]
        fs = [sc.pos, sc.vel, sc.z3, sc.z4, sc.u]
    for i in range(5):
        m.sp_src[i] = src[i]
        m.sp_fs[i] = fs[i]

    fw: dict[str, Any] = {
        "quantizer": "local (tau_gain_from_double semantics; tauctl.quantize not available)",
        "loop_kind": kind,
        "pos_fs": pos_fs,
        "vel_fs": vel_fs,
        "u_fs": u_fs,
        "counts_per_unit": [m.counts_per_unit[0], m.counts_per_unit[1]],
    }
    cd = 1 if scn.loop.computation_delay else 0
    c = cfg.ctrl
    if kind == "pd":
        P, W = pos_fs[channel], vel_fs[channel]
        Q = ctl["Q"]
        g = _common({"pd.kp": ctl["kp"] * P / u_fs, "pd.kd": ctl["kd"] * W / u_fs})
        c.pd.kp, c.pd.kd = g["pd.kp"], g["pd.kd"]
        c.pd.q = _q31(Q / u_fs) if Q > 0 else _Q31_MAX
        # the computation delay (one period, hardware) comes on top of the delay line
        c.pd.delay = _samples(ctl["tau"], rate, "controller.tau")
        # Q = 0: no saturation but the full scale, which is a clamp, not a tanh
        c.pd.sat = _PD_SAT[ctl["saturation"]] if Q > 0 else _PD_SAT["clamp"]
        fw["delay_samples"] = {"pd": c.pd.delay, "computation": cd}
        fw["gains"] = {k: (v.m, v.s) for k, v in g.items()}
    elif kind == "pid_tdf":
        P = pos_fs[channel]
        g = _common(
            {
                "pid.kp": ctl["kp"] * P / u_fs,
                "pid.kd": ctl["kd"] * P / (u_fs * Ts),
                "pid.k0": ctl["K0"] * P / u_fs,
            },
            mant_sum_max=_PID_MANT_SUM_MAX,
            s_max=_PID_SHIFT_MAX,
        )
        c.pid.kp, c.pid.kd, c.pid.k0 = g["pid.kp"], g["pid.kd"], g["pid.k0"]
        s0 = g["pid.kp"].s
        ki = ctl["ki"] * Ts * P / u_fs
        c.pid.ki = _gain(lib, ki, "pid.ki", s_min=s0) if ki != 0.0 else _Gain(0, s0)
        c.pid.delay = _samples(ctl["T"], rate, "controller.T")
        c.pid.u_min, c.pid.u_max = cfg.u_min, cfg.u_max
        fhz = ctl["d_filter_hz"]
        c.pid.d_beta = _q31(1.0 - math.exp(-2.0 * math.pi * fhz * Ts)) if fhz > 0 else _Q31_MAX
        aw = ctl["anti_windup"]
        c.pid.aw = _PID_AW.get(aw, 0)
        c.pid.kb = _q31(ctl["kb"]) if aw == "backcalc" else 0
        fw["delay_samples"] = {"pid_tdf": c.pid.delay}
        fw["gains"] = {k: (v.m, v.s) for k, v in g.items()} | {"pid.ki": (c.pid.ki.m, c.pid.ki.s)}
    elif kind in ("pr", "fblin_pr"):
        if kind == "pr":
            scales = [pos_fs[0], vel_fs[0], pos_fs[1], vel_fs[1]]
            out_fs = u_fs
        else:
            scales = [sc.pos, sc.vel, sc.z3, sc.z4]
            out_fs = sc.u
        g = _common(
            {
                "pr.k0": -ctl["kp"] * scales[0] / out_fs,
                "pr.k2": -ctl["alpha1"] * scales[2] / out_fs,
                "pr.k3": -ctl["alpha2"] * scales[3] / out_fs,
                "pr.r0": ctl["kr"] * scales[0] / out_fs,
            }
        )
        c.pr.n_states = 4
        c.pr.k[0], c.pr.k[2], c.pr.k[3] = g["pr.k0"], g["pr.k2"], g["pr.k3"]
        c.pr.k[1] = _Gain(0, g["pr.k0"].s)
        c.pr.n_delayed = 1
        c.pr.d[0].r = g["pr.r0"]
        c.pr.d[0].src = 0
        c.pr.d[0].delay = _samples(ctl["tau"], rate, "controller.tau")
        c.pr.u_min, c.pr.u_max = (
            (-_Q31_MAX, _Q31_MAX)
            if kind == "fblin_pr"
            else (
                cfg.u_min,
                cfg.u_max,
            )
        )
        fw["delay_samples"] = {"pr": c.pr.d[0].delay}
        fw["gains"] = {k: (v.m, v.s) for k, v in g.items()}
    elif kind == "receptance":
        n = min(nq, 2)
        vals = {}
        for i in range(n):
            vals[f"rec.f{i}"] = ctl["f"][i] * vel_fs[i] / u_fs
            vals[f"rec.g{i}"] = ctl["g"][i] * pos_fs[i] / u_fs
        g = _common(vals)
        c.rec.n = n
        for i in range(n):
            c.rec.f[i] = g[f"rec.f{i}"]
            c.rec.g[i] = g[f"rec.g{i}"]
        c.rec.delay_f = _samples(ctl["tau_f"], rate, "controller.tau_f")
        c.rec.delay_g = _samples(ctl["tau_g"], rate, "controller.tau_g")
        c.rec.u_min, c.rec.u_max = cfg.u_min, cfg.u_max
        fw["delay_samples"] = {"tau_f": c.rec.delay_f, "tau_g": c.rec.delay_g}
        fw["gains"] = {k: (v.m, v.s) for k, v in g.items()}
    if kind in ("fblin_pr", "fblin_fs"):
        p = pl.params
        fp = _FblinPlant()
        err = lib.tau_fblin_plant_from_physical(
            p["J1"], p["J2"], p["m"], p["l"], p["g"], p["ks"], p["N"], p["km"], p["Rm"], C.byref(fp)
        )
        if err != 0:
            raise QuantizationError(f"tau_fblin_plant_from_physical: {_ERRS.get(err, err)}")
        sc.out = u_fs
        v_max = min(u_fs, abs(ctl["u_max"]) if ctl.get("u_max", 0.0) else u_fs)
        err = lib.tau_fblin_cfg_design(C.byref(fp), C.byref(sc), v_max, C.byref(c.fblin))
        if err != 0:
            raise QuantizationError(
                f"tau_fblin_cfg_design: {_ERRS.get(err, err)} (a linearising coefficient does not "
                "fit its format at the default scales)"
            )
        if kind == "fblin_fs":
            beta = (_D * 4)(*ctl["beta"])
            err = lib.tau_fblin_fs_design(C.byref(beta), C.byref(sc), C.byref(c.fs))
            if err != 0:
                raise QuantizationError(f"tau_fblin_fs_design: {_ERRS.get(err, err)}")
        fw["fblin_scales"] = {
            "P": sc.pos,
            "W": sc.vel,
            "Z3": sc.z3,
            "Z4": sc.z4,
            "Z5": sc.u,
            "U": sc.out,
        }
    return fw


def _gain_groups(ctl) -> tuple[list[float], list[float]]:
    """|gains| of a law on positions and on velocities (those sharing one accumulator)."""
    if ctl.kind == "pd":
        return [abs(ctl["kp"])], [abs(ctl["kd"])]
    if ctl.kind == "receptance":
        return [abs(v) for v in ctl["g"]], [abs(v) for v in ctl["f"]]
    if ctl.kind == "pr":
        return [abs(ctl["kp"]), abs(ctl["kr"]), abs(ctl["alpha1"])], [abs(ctl["alpha2"])]
    return [], []


def _velocity_ratio(ctl, rate: float) -> float:
    """W / P [1/s], a power of two: the largest <= rate/4 for which the position gains (times P)
    and the velocity gains (times W) lie within 2^6 of each other, so that they keep the 24
    significant bits the firmware requires at one common shift; rate/4 when no such ratio exists
    (the quantization then names the gain that does not fit)."""
    a, b = _gain_groups(ctl)
    a = [v for v in a if v > 0]
    b = [v for v in b if v > 0]
    w = 2.0 ** math.floor(math.log2(rate / 4.0))
    if not a or not b:
        return w
    for _ in range(40):
        vals = a + [v * w for v in b]
        if max(vals) / min(vals) <= 64.0:  # 2^6: room for the power-of-two shift grid
            return w
        w *= 0.5
    return 2.0 ** math.floor(math.log2(rate / 4.0))


def _actuator_full_scale(scn: Scenario, pos_fs: Sequence[float], vel_fs: Sequence[float]) -> float:
    """The actuator full scale [plant input units]: the tightest stated limit, else a generous
    bound from the gains and the expected excursion."""
    ctl, pl = scn.controller, scn.plant
    cands = []
    if scn.actuator.limit > 0:
        cands.append(scn.actuator.limit)
    if pl.model == "two_link_arm":
        cands.append(0.4)
    if ctl.get("u_max", 0.0) or ctl.get("u_min", 0.0):
        cands.append(max(abs(ctl["u_min"]), abs(ctl["u_max"])))
    if ctl.kind == "pd" and ctl["Q"] > 0:
        cands.append(ctl["Q"])
    if cands:
        return float(min(cands))
    if ctl.kind in ("fblin_pr", "fblin_fs"):
        return 24.0  # tau_fblin_scales_default U
    # No limit anywhere: the largest command the law produces for an error of 1/8 of the
    # position full scale, times 4 headroom, rounded up to a power of two.
    P = pos_fs[0] / 8.0
    W = vel_fs[0] / 64.0
    if ctl.kind == "pd":
        est = abs(ctl["kp"]) * P + abs(ctl["kd"]) * W
    elif ctl.kind == "pid_tdf":
        est = (abs(ctl["kp"]) + 2 * abs(ctl["K0"])) * P + abs(ctl["kd"]) * W
    elif ctl.kind == "pr":
        est = (abs(ctl["kp"]) + abs(ctl["kr"]) + abs(ctl["alpha1"])) * P + abs(ctl["alpha2"]) * W
    elif ctl.kind == "receptance":
        est = sum(abs(x) for x in ctl["g"]) * P + sum(abs(x) for x in ctl["f"]) * W
    else:
        est = 1.0
    est = max(est * 4.0, 1e-6)
    return float(2.0 ** math.ceil(math.log2(est)))


# --- end of the temporary local quantization -----------------------------------------------


def simulate(
    scn: Scenario,
    *,
    rate: float | None = None,
    duration: float | None = None,
    substeps: int | None = None,
) -> SimResult:
    """Run a closed-loop scenario natively and return its rows.

    Parameters
    ----------
    scn : Scenario
        A closed-loop scenario (:func:`tauctl.scenario.load`).
    rate : float, optional
        Override of the loop rate [Hz] (the bench runs every scenario at 1 kHz).
    duration : float, optional
        Override of the simulated time [s].
    substeps : int, optional
        Override of the integrator sub-steps per control period.

    Raises
    ------
    ScenarioError
        For a bare-DDE scenario or a setting the firmware loop cannot realise.
    QuantizationError
        When a gain cannot be represented in the firmware formats.
    SimulationError
        When the library cannot be built or loaded, or rejects the job.
    """
    if scn.kind != "closed_loop" or scn.plant is None:
        raise ScenarioError(
            "plant", "a closed-loop scenario for tauctl sim (this one is a bare DDE)"
        )
    lib = load_library()
    rate = float(rate if rate is not None else scn.loop.rate)
    duration = float(duration if duration is not None else scn.sim.duration)
    substeps = int(substeps if substeps is not None else scn.sim.substeps)
    job = _Job()
    _plant_params(scn, job)
    _run_cfg(scn, job, rate, duration, substeps)
    fw: dict[str, Any] = {"loop_kind": "none"}
    if scn.controller.kind == "none":
        job.controller = _CTRL_ZERO
    else:
        job.controller = _CTRL_FIRMWARE
        fw = _loop_config(lib, scn, job, rate)

    res = _Result()
    n_rows = _I64()
    err = lib.tausim_shape(C.byref(job), C.byref(res), C.byref(n_rows))
    if err != 0:
        raise SimulationError(
            f"the simulator rejected the {_STAGES.get(res.stage, 'job')}: {_ERRS.get(err, err)}"
        )
    ncol = res.n_cols
    buf = np.zeros((max(1, n_rows.value), ncol), dtype=np.float64)
    err = lib.tausim_run(
        C.byref(job), buf.ctypes.data_as(C.POINTER(_D)), n_rows.value, C.byref(res)
    )
    if err != 0:
        raise SimulationError(
            f"the simulator rejected the {_STAGES.get(res.stage, 'job')}: {_ERRS.get(err, err)}"
        )
    pl = scn.plant
    nq = pl.n_coords
    cols = (
        ("t",)
        + state_names(pl.model, nq)
        + tuple(f"meas_{c}" for c in coord_names(pl.model, nq))
        + ("ref", "u_cmd", "u_applied", "status")
    )
    assert len(cols) == ncol, (cols, ncol)
    status = {_RUN_OK: "ok", _RUN_DIVERGED: "diverged", _RUN_CTRL_FAULT: "controller_fault"}[
        res.run.status
    ]
    data = buf[: res.run.n_rows].copy()
    return SimResult(
        name=scn.name,
        columns=cols,
        data=data,
        status=status,
        t_end=res.run.t_end,
        wall_s=res.wall_s,
        cpu_s=res.cpu_s,
        rate=rate,
        firmware=fw,
    )
