"""The native simulator library: ctypes mirrors of its C structs, its constants, and loading.

``build/native/libtausim.so`` (``make sim-lib``) holds the plant models and the sampled-data
runner (``sim/``), the firmware (``firmware/src``), the simulator board (``firmware/port/native``)
and the firmware-in-the-loop harness (``sim/harness``). This module only describes and loads it:
the mirrors of the C structs are checked member by member against the offsets and sizes that the
library reports (``tausim_layout_*``), so a change on the C side fails loudly at load. Turning a
scenario into a job is :mod:`tauctl.simulate`'s work.

The package never runs ``make``: a missing or out-of-date library is a
:class:`~tauctl.errors.SimulationError` naming the make target that builds it.
"""

from __future__ import annotations

import ctypes as C
import os
import threading
from pathlib import Path

from .errors import SimulationError

__all__ = [
    "ROOT",
    "SOURCE_DIRS",
    "library_path",
    "load_library",
    "require_built",
    "stale_sources",
    "check_layout",
    "MIRRORS",
    "Gain",
    "LoopCfg",
    "Job",
    "Result",
    "FblinPlant",
    "FblinScales",
    "PLANT_KIND",
    "REF_KIND",
    "LOOP_KIND",
    "CTRL_ZERO",
    "CTRL_FIRMWARE",
    "RUN_OK",
    "RUN_DIVERGED",
    "RUN_CTRL_FAULT",
    "RUN_STOPPED",
    "STOP_NONE",
    "STOP_CANCEL",
    "STOP_WRITE",
    "Stream",
    "MAX_COLS",
    "status_flags",
    "STAGES",
    "ERRS",
    "Q31_MAX",
    "PD_SAT",
    "PID_AW",
    "NMAX",
    "ARM_FIELDS",
]

ROOT = Path(__file__).resolve().parents[2]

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
NMAX = 8  # SIM_LINEAR_MAX_N = SIM_MAX_COORDS


class Gain(C.Structure):
    _fields_ = [("m", _I32), ("s", _I8)]


class PdCfg(C.Structure):
    _fields_ = [("kp", Gain), ("kd", Gain), ("q", _I32), ("delay", _U32), ("sat", _U8)]


class PrDelayed(C.Structure):
    _fields_ = [("r", Gain), ("src", _U8), ("delay", _U32)]


class PrCfg(C.Structure):
    _fields_ = [
        ("n_states", _U8),
        ("n_delayed", _U8),
        ("k", Gain * 8),
        ("d", PrDelayed * 4),
        ("u_min", _I32),
        ("u_max", _I32),
    ]


class PidCfg(C.Structure):
    _fields_ = [
        ("kp", Gain),
        ("kd", Gain),
        ("ki", Gain),
        ("k0", Gain),
        ("delay", _U32),
        ("u_min", _I32),
        ("u_max", _I32),
        ("d_beta", _I32),
        ("kb", _I32),
        ("aw", _U8),
    ]


class RecCfg(C.Structure):
    _fields_ = [
        ("n", _U8),
        ("f", Gain * 8),
        ("g", Gain * 8),
        ("delay_f", _U32),
        ("delay_g", _U32),
        ("u_min", _I32),
        ("u_max", _I32),
    ]


FBLIN_GAINS = (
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


class FblinCfg(C.Structure):
    _fields_ = [(n, Gain) for n in FBLIN_GAINS] + [("v_max", _I32)]


class FsCfg(C.Structure):
    _fields_ = [("beta", Gain * 4)]


class CtrlCfg(C.Structure):
    _fields_ = [
        ("pd", PdCfg),
        ("pr", PrCfg),
        ("pid", PidCfg),
        ("rec", RecCfg),
        ("fblin", FblinCfg),
        ("fs", FsCfg),
    ]


class LoopCfg(C.Structure):
    _fields_ = [
        ("enc_offset", _I32 * 2),
        ("enc_scale", Gain * 2),
        ("vel_scale", Gain * 2),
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
        ("ctrl", CtrlCfg),
    ]


class TwoMass(C.Structure):
    _fields_ = [(n, _D) for n in ("m1", "m2", "k", "C", "Q")]


class FlexibleJoint(C.Structure):
    _fields_ = [(n, _D) for n in ("l", "m", "J1", "J2", "ks", "N", "km", "Rm", "g", "V_max")]


class MotionStage(C.Structure):
    _fields_ = [(n, _D) for n in ("mt", "sigma0", "sigma1", "sigma2", "fc", "fs", "a_t", "u_max")]


ARM_FIELDS = (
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


class TwoLinkArm(C.Structure):
    _fields_ = [(n, _D) for n in ARM_FIELDS]


class Linear(C.Structure):
    _fields_ = [
        ("n", C.c_int),
        ("M", _D * (NMAX * NMAX)),
        ("C", _D * (NMAX * NMAX)),
        ("K", _D * (NMAX * NMAX)),
        ("B", _D * NMAX),
        ("u_max", _D),
    ]


class PlantParams(C.Structure):
    _fields_ = [
        ("kind", C.c_int),
        ("two_mass", TwoMass),
        ("flexible_joint", FlexibleJoint),
        ("motion_stage", MotionStage),
        ("two_link_arm", TwoLinkArm),
        ("linear", Linear),
    ]


class Ref(C.Structure):
    _fields_ = [("kind", C.c_int)] + [
        (n, _D) for n in ("amplitude", "t0", "period", "duration", "hold", "velocity", "rise")
    ]


class Timing(C.Structure):
    _fields_ = [("sense_jitter", _D), ("act_jitter", _D), ("miss_prob", _D), ("seed", _U64)]


class RunCfg(C.Structure):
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
        ("ref", Ref),
        ("timing", Timing),
    ]


class RunResult(C.Structure):
    _fields_ = [("status", C.c_int), ("n_rows", _I64), ("t_end", _D), ("n_missed", _I64)]


class FwMap(C.Structure):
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


class Job(C.Structure):
    _fields_ = [
        ("plant", PlantParams),
        ("q0", _D * NMAX),
        ("qd0", _D * NMAX),
        ("run", RunCfg),
        ("controller", _I32),
        ("loop", LoopCfg),
        ("map", FwMap),
    ]


class Result(C.Structure):
    _fields_ = [
        ("run", RunResult),
        ("err", _I32),
        ("stage", _I32),
        ("n_states", _I32),
        ("n_coords", _I32),
        ("n_cols", _I32),
        ("wall_s", _D),
        ("cpu_s", _D),
    ]


MAX_COLS = 1 + 16 + NMAX + 4  # SIM_MAX_COLS = 1 + SIM_MAX_STATES + SIM_MAX_COORDS + 4


class Stream(C.Structure):
    """tausim_stream_t: where a streamed run's rows go (sim/harness/tausim.h)."""

    _fields_ = [
        ("fd", _I32),
        ("chunk_rows", _I32),
        ("trace", C.POINTER(_D)),
        ("trace_cap", _I64),
        ("cancel", _I32),
        ("stopped", _I32),
        ("rows_done", _I64),
        ("trace_rows", _I64),
        ("trace_stride", _I64),
        ("os_errno", _I32),
        ("status_or", _U32),
        ("u_cmd_max_abs", _D),
        ("last", _D * MAX_COLS),
    ]


class FblinPlant(C.Structure):
    _fields_ = [(n, _D) for n in ("k1", "k2", "k3", "k4", "d")]


class FblinScales(C.Structure):
    _fields_ = [(n, _D) for n in ("pos", "vel", "z3", "z4", "u", "out")]


# C type name -> mirror, for the layout check (tausim.c exports these names)
MIRRORS: dict[str, type[C.Structure]] = {
    "tau_gain_t": Gain,
    "tau_pd_cfg_t": PdCfg,
    "tau_pr_delayed_t": PrDelayed,
    "tau_pr_cfg_t": PrCfg,
    "tau_pid_tdf_cfg_t": PidCfg,
    "tau_receptance_cfg_t": RecCfg,
    "tau_fblin_cfg_t": FblinCfg,
    "tau_fblin_fs_cfg_t": FsCfg,
    "tau_loop_ctrl_cfg_t": CtrlCfg,
    "tau_loop_cfg_t": LoopCfg,
    "sim_two_mass_t": TwoMass,
    "sim_flexible_joint_t": FlexibleJoint,
    "sim_motion_stage_t": MotionStage,
    "sim_two_link_arm_t": TwoLinkArm,
    "sim_linear_t": Linear,
    "sim_plant_params_t": PlantParams,
    "sim_ref_t": Ref,
    "sim_run_cfg_t": RunCfg,
    "sim_timing_t": Timing,
    "sim_run_result_t": RunResult,
    "tausim_fw_map_t": FwMap,
    "tausim_job_t": Job,
    "tausim_result_t": Result,
    "tausim_stream_t": Stream,
}

# ----------------------------------------------------------------------------- constants (C)
PLANT_KIND = {
    "two_mass": 0,
    "flexible_joint": 1,
    "motion_stage": 2,
    "two_link_arm": 3,
    "linear": 4,
}
REF_KIND = {"none": 0, "step": 1, "square": 2, "rest_to_rest": 3, "ramp": 4}
LOOP_KIND = {
    "none": 0,
    "pd": 1,
    "pr": 2,
    "pid_tdf": 3,
    "fblin_pr": 4,
    "fblin_fs": 5,
    "receptance": 6,
}
CTRL_ZERO, CTRL_FIRMWARE = 0, 1
RUN_OK, RUN_DIVERGED, RUN_CTRL_FAULT, RUN_STOPPED = 0, 1, 2, 3
STOP_NONE, STOP_CANCEL, STOP_WRITE = 0, 1, 2
STAGES = {1: "plant parameters", 2: "run settings", 3: "firmware configuration"}
ERRS = {
    -1: "TAU_ERR_NULL",
    -2: "TAU_ERR_RANGE",
    -3: "TAU_ERR_CAPACITY",
    -4: "TAU_ERR_CONFIG",
    -5: "TAU_ERR_STATE",
    -6: "TAU_ERR_FORMAT",
}
Q31_MAX = 2**31 - 1
PD_SAT = {"clamp": 0, "tanh": 1}
PID_AW = {"conditional": 0, "backcalc": 1}


# ----------------------------------------------------------------------------- library
def library_path() -> Path:
    """Where the simulator library lives (``TAUCTL_SIMLIB`` overrides)."""
    env = os.environ.get("TAUCTL_SIMLIB")
    return Path(env) if env else ROOT / "build" / "native" / "libtausim.so"


#: Source folders the library is built from (a newer file there means it must be rebuilt).
SOURCE_DIRS = (
    "sim",
    "sim/harness",
    "firmware/src",
    "firmware/port/native",
    "firmware/include/tau",
    "protocol",  # the DBC and the plant tables generate code the library is built from
)


_SOURCE_SUFFIXES = (".c", ".h", ".lcm", ".dbc", ".toml")


def stale_sources(path: Path, dirs: tuple[str, ...] = SOURCE_DIRS) -> list[Path]:
    """The sources under ``dirs`` newer than ``path`` (all of them if it does not exist)."""
    out: list[Path] = []
    for d in dirs:
        folder = ROOT / d
        if folder.is_dir():
            out += [f for f in folder.iterdir() if f.suffix in _SOURCE_SUFFIXES]
    if not path.exists():
        return out
    t = path.stat().st_mtime
    return [f for f in out if f.stat().st_mtime > t]


def require_built(path: Path, target: str, what: str, dirs: tuple[str, ...]) -> None:
    """Refuse a missing or out-of-date native artefact, naming the make target that builds it.

    The package never builds anything itself: ``make`` (``make setup``, ``make test``) does."""
    if not path.exists():
        raise SimulationError(f"{what} {path} is missing: build it with `make {target}`")
    newer = stale_sources(path, dirs)
    if newer:
        rel = ", ".join(str(f.relative_to(ROOT)) for f in newer[:3])
        more = f" and {len(newer) - 3} more" if len(newer) > 3 else ""
        raise SimulationError(
            f"{what} {path} is older than its sources ({rel}{more}): rebuild it with "
            f"`make {target}`"
        )


_LOCK = threading.Lock()
_LIB: C.CDLL | None = None


def load_library() -> C.CDLL:
    """Load the simulator library (built by ``make sim-lib``; a missing or out-of-date one is an
    error naming that target) and check the ctypes mirrors against the compiled layout."""
    global _LIB
    with _LOCK:
        if _LIB is not None:
            return _LIB
        path = library_path()
        if "TAUCTL_SIMLIB" not in os.environ:
            require_built(path, "sim-lib", "the simulator library", SOURCE_DIRS)
        try:
            lib = C.CDLL(str(path))
        except OSError as exc:
            raise SimulationError(f"cannot load the simulator library {path}: {exc}") from exc
        lib.tausim_run.argtypes = [
            C.POINTER(Job),
            C.POINTER(_D),
            _I64,
            C.POINTER(Result),
        ]
        lib.tausim_run.restype = _I32
        lib.tausim_run_stream.argtypes = [C.POINTER(Job), C.POINTER(Stream), C.POINTER(Result)]
        lib.tausim_run_stream.restype = _I32
        lib.tausim_status_flag.argtypes = [_I32]
        lib.tausim_status_flag.restype = C.c_char_p
        lib.tausim_shape.argtypes = [C.POINTER(Job), C.POINTER(Result), C.POINTER(_I64)]
        lib.tausim_shape.restype = _I32
        lib.tausim_layout_count.restype = _I32
        lib.tausim_layout_name.argtypes = [_I32]
        lib.tausim_layout_name.restype = C.c_char_p
        lib.tausim_layout_offset.argtypes = [_I32]
        lib.tausim_layout_offset.restype = _I64
        lib.tausim_layout_size.argtypes = [_I32]
        lib.tausim_layout_size.restype = _I64
        lib.tau_gain_from_double.argtypes = [_D, C.c_int, C.POINTER(Gain)]
        lib.tau_gain_from_double.restype = _I32
        lib.tau_loop_cfg_default.argtypes = [C.POINTER(LoopCfg), _U32]
        lib.tau_loop_cfg_default.restype = None
        lib.tau_fblin_plant_from_physical.argtypes = [_D] * 9 + [C.POINTER(FblinPlant)]
        lib.tau_fblin_plant_from_physical.restype = _I32
        lib.tau_fblin_scales_default.argtypes = [C.POINTER(FblinScales)]
        lib.tau_fblin_scales_default.restype = None
        lib.tau_fblin_cfg_design.argtypes = [
            C.POINTER(FblinPlant),
            C.POINTER(FblinScales),
            _D,
            C.POINTER(FblinCfg),
        ]
        lib.tau_fblin_cfg_design.restype = _I32
        lib.tau_fblin_fs_design.argtypes = [
            C.POINTER(_D * 4),
            C.POINTER(FblinScales),
            C.POINTER(FsCfg),
        ]
        lib.tau_fblin_fs_design.restype = _I32
        check_layout(lib)
        _LIB = lib
        return lib


def status_flags() -> dict[int, str]:
    """Bit -> name of the status column's flags, as the CSV's status_flags column prints them
    (``tausim_status_flag``: the firmware's TAU_STATUS_* / TAU_LOOP_STATUS_* names and the
    latched faults in bits 16..23 as FAULT_*)."""
    lib = load_library()
    out = {}
    for b in range(32):
        name = lib.tausim_status_flag(b)
        if name is not None:
            out[b] = name.decode()
    return out


def check_layout(lib: C.CDLL) -> None:
    problems = []
    for i in range(lib.tausim_layout_count()):
        name = lib.tausim_layout_name(i).decode()
        off, size = lib.tausim_layout_offset(i), lib.tausim_layout_size(i)
        tname, _, member = name.partition(".")
        mirror = MIRRORS.get(tname)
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
            "the simulator library's struct layout differs from host/tauctl/native.py "
            "(update the mirrors): " + "; ".join(problems[:8])
        )


