"""Scenario files: TOML loader and validator (schema 1, docs/scenarios.md).

``load(path) -> Scenario`` reads a scenario, checks every field (type, range, units implied by the
schema), fills the documented defaults, and returns frozen dataclasses. Every problem raises
:class:`tauctl.errors.ScenarioError` naming the field and what was expected, e.g.
``controller.tau: expected a finite number >= 0, got -1``. Unknown keys are errors too (a typo
must not silently fall back to a default).

Two forms:

- a closed loop: ``[plant]`` + ``[controller]`` + ``[loop]`` (+ optional sensor, actuator,
  reference, initial, sim, provenance);
- a bare linear DDE for analysis only: ``[system]`` with ``A0`` and ``[[system.delay]]`` tables
  with ``tau`` and ``A`` (``kind = "dde"`` optional). It needs nothing else: ``schema`` defaults
  to the current version and ``name`` to the file's stem.

Plant parameters are SI and named as in the papers (and in the C simulator's parameter structs);
missing ones take the papers' values (:data:`PLANT_DEFAULTS`).
"""

from __future__ import annotations

import dataclasses
import math
import os
import re
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from types import MappingProxyType
from typing import Any

from .errors import ScenarioError

__all__ = [
    "Scenario",
    "Provenance",
    "Plant",
    "Sensor",
    "Actuator",
    "Controller",
    "Loop",
    "Reference",
    "Initial",
    "Sim",
    "Timing",
    "Uncertainty",
    "Distribution",
    "DdeSystem",
    "load",
    "loads",
    "from_dict",
    "PLANT_DEFAULTS",
    "PLANTS_PATH",
    "PLANT_MODELS",
    "CONTROLLER_KINDS",
    "n_coords",
    "with_controller_params",
    "with_rate",
]

SCHEMA = 1
_NAME_RE = re.compile(r"^[a-z0-9_-]+$")

# ----------------------------------------------------------------------------- paper defaults
#: The papers' plant parameters, one table per paper (protocol/plants.toml; the firmware and the
#: simulator defaults are generated from the same file). ``TAUCTL_PLANTS`` overrides the path.
PLANTS_PATH = Path(
    os.environ.get("TAUCTL_PLANTS",
                   Path(__file__).resolve().parents[2] / "protocol" / "plants.toml")
)
_PLANT_META = {"paper", "where", "model"}


def _plant_table(doc: Mapping, paper: str, model: str) -> dict[str, float]:
    try:
        tab = doc[paper]
        if tab["model"] != model:
            raise KeyError(paper)
        return {k: float(v["value"]) for k, v in tab.items() if k not in _PLANT_META}
    except (KeyError, TypeError) as exc:
        raise ScenarioError(f"{PLANTS_PATH}: [{paper}]: expected the {model} table of the "
                            f"paper ({exc})") from exc


def _plant_defaults() -> Mapping[str, Mapping[str, float]]:
    try:
        doc = tomllib.loads(PLANTS_PATH.read_text())
    except (OSError, tomllib.TOMLDecodeError) as exc:
        raise ScenarioError(f"cannot read the plant table {PLANTS_PATH}: {exc}") from exc
    ms = _plant_table(doc, "gupta2020", "motion_stage")
    mt, w0, x0 = ms["mt"], ms["omega0"], ms["X0"]
    return MappingProxyType({
        "two_mass": MappingProxyType(_plant_table(doc, "szaksz2021", "two_mass")),
        "flexible_joint": MappingProxyType(_plant_table(doc, "ochoa2019", "flexible_joint")),
        # Table 1 made dimensional through Eq. (10) (sim_motion_stage_from_table does the same)
        "motion_stage": MappingProxyType({
            "mt": mt,
            "sigma0": ms["sigma0"] * mt * w0**2,
            "sigma1": ms["sigma1"] * mt * w0,
            "sigma2": ms["sigma2"] * mt * w0,
            "fc": ms["fc"] * mt * x0 * w0**2,
            "fs": ms["fs"] * mt * x0 * w0**2,
            "a_t": ms["a"] / (w0 * x0),
        }),
        "two_link_arm": MappingProxyType(_plant_table(doc, "araujo2021", "two_link_arm")),
        "linear": MappingProxyType({}),
    })


#: Default plant parameters [SI], per model (docs/scenarios.md gives the provenance).
PLANT_DEFAULTS: Mapping[str, Mapping[str, float]] = _plant_defaults()

#: Parameters that must be > 0 (the rest must be >= 0), per model.
_PLANT_POSITIVE = {
    "two_mass": {"m1", "m2"},
    "flexible_joint": {"l", "m", "J1", "J2", "ks", "N", "km", "Rm"},
    "motion_stage": {"mt", "sigma0", "fc", "fs"},
    "two_link_arm": {"Jm", "m1", "m2", "l1", "l2", "J1", "J2"},
}
#: Parameters that may take any finite sign.
_PLANT_SIGNED = {"two_link_arm": {"c12", "c21"}}

PLANT_MODELS = ("two_mass", "flexible_joint", "motion_stage", "two_link_arm", "linear")
CONTROLLER_KINDS = ("pd", "pr", "pid_tdf", "fblin_pr", "fblin_fs", "receptance", "none")
_REFERENCE_KINDS = ("step", "rest_to_rest", "square", "ramp", "none")
_N_COORDS = {"two_mass": 2, "flexible_joint": 2, "motion_stage": 1, "two_link_arm": 2}


# ----------------------------------------------------------------------------- dataclasses
@dataclass(frozen=True)
class Provenance:
    """Where the numbers come from: ``paper`` (its key in docs/references.md), ``where``."""

    paper: str = ""
    where: str = ""
    notes: str = ""


@dataclass(frozen=True)
class Plant:
    """Plant model and its SI parameters (defaults filled; ``given`` lists the explicit ones).

    For ``model = "linear"``: params has M, C, K (tuples of row tuples), B (tuple), measured (int).
    """

    model: str
    params: Mapping[str, Any]
    given: frozenset[str] = frozenset()

    def __getitem__(self, key: str) -> Any:
        return self.params[key]

    @property
    def n_coords(self) -> int:
        """Number of generalized coordinates q."""
        if self.model == "linear":
            return len(self.params["M"])
        return _N_COORDS[self.model]


@dataclass(frozen=True)
class Sensor:
    """Sensing: encoder resolution, noise, transport delay, velocity estimation.

    Attributes
    ----------
    encoder_cpr : float
        Counts per revolution (rotary) or per metre (linear); 0 = ideal.
    noise_std : float
        Measurement noise standard deviation [rad or m].
    seed : int
        Noise seed.
    delay : float
        Transport delay on sensing [s].
    velocity : str
        ``"difference"``: the firmware estimates rates from position differences (tau_vel);
        ``"exact"``: rates are sampled directly (tachometer).
    velocity_beta : float
        First-order filter coefficient of the difference estimator, in (0, 1]; 1 = no filter.
    """

    encoder_cpr: float = 0.0
    noise_std: float = 0.0
    seed: int = 1
    delay: float = 0.0
    velocity: str = "difference"
    velocity_beta: float = 1.0


@dataclass(frozen=True)
class Actuator:
    """Transport delay on actuation [s] and saturation limit [N, N·m or V] (0 = none)."""

    delay: float = 0.0
    limit: float = 0.0


@dataclass(frozen=True)
class Controller:
    """Control law and its physical-unit gains (``params``, defaults filled)."""

    kind: str
    params: Mapping[str, Any]

    def __getitem__(self, key: str) -> Any:
        return self.params[key]

    def get(self, key: str, default: Any = None) -> Any:
        return self.params.get(key, default)


@dataclass(frozen=True)
class Loop:
    """Control loop rate [Hz] and the one-period computation delay (as on hardware)."""

    rate: float
    computation_delay: bool = True
    delay_compensation: int = 0  # samples taken off every controller delay line (see docs)

    @property
    def period(self) -> float:
        """Ts = 1 / rate [s]."""
        return 1.0 / self.rate


@dataclass(frozen=True)
class Reference:
    """Reference trajectory (amplitude [rad or m], times [s], ramp velocity [rad/s or m/s])."""

    kind: str = "step"
    amplitude: float = 0.0
    t0: float = 0.0
    period: float = 2.0
    duration: float = 1.0
    hold: float = 0.0
    velocity: float = 0.0
    rise: float = 0.0  # ramp: the offset added at t0 + hold rises over this long (0 = a step)


@dataclass(frozen=True)
class Initial:
    """Initial generalized coordinates and rates."""

    q: tuple[float, ...] = ()
    qd: tuple[float, ...] = ()


@dataclass(frozen=True)
class Verify:
    """[verify]: what `tauctl verify` must find for this scenario.

    expect = "settle" (stable, settles as the linear model predicts), "limit_cycle" (a stable
    oscillation whose amplitude the Hopf analysis predicts), "unstable" (the paper's unstable or
    non-robust design: the loop must not settle) or "stick_slip" (friction-induced oscillation on
    the unstable side of a Hopf point)."""

    expect: str = "settle"
    ms_max: float = 0.0  # prescribed sensitivity peak of a receptance design (Eq. 12); 0 = none


@dataclass(frozen=True)
class Sim:
    """Simulation length [s], integrator sub-steps per period, divergence bound on |state|."""

    duration: float = 5.0
    substeps: int = 10
    bound: float = 1.0e3


#: Largest timing jitter in loop periods (SIM_JITTER_MAX_PERIODS, sim/sim_timing.h).
JITTER_MAX_PERIODS = 256


@dataclass(frozen=True)
class Timing:
    """[timing]: what a real control task adds to the simulated loop (sim/sim_timing.h).

    Attributes
    ----------
    sense_jitter : float
        Each sample is taken later than scheduled by a draw uniform in [0, sense_jitter] [s].
    act_jitter : float
        Each command takes effect later than scheduled by a draw uniform in [0, act_jitter] [s];
        the actuator holds the newest command that has arrived.
    miss_prob : float
        Probability that a period's control step does not run, in [0, 1).
    seed : int
        Timing seed (independent of the noise seed).
    """

    sense_jitter: float = 0.0
    act_jitter: float = 0.0
    miss_prob: float = 0.0
    seed: int = 1

    @property
    def active(self) -> bool:
        return self.sense_jitter > 0.0 or self.act_jitter > 0.0 or self.miss_prob > 0.0


UNCERTAIN_KINDS = ("uniform", "normal", "values")


@dataclass(frozen=True)
class Distribution:
    """One uncertain field of [uncertainty] and how its value is drawn.

    Attributes
    ----------
    field : str
        The scenario field, e.g. ``plant.m``, ``sensor.delay``, ``controller.f[1]``,
        ``plant.K[0][1]``.
    kind : str
        ``"uniform"`` on [lo, hi], ``"normal"`` (mean nominal, std ``sigma``, truncated to the
        field's domain) or ``"values"`` (one of ``values``, equally likely).
    nominal : float
        The scenario's value of the field.
    lo, hi : float
        Uniform bounds [field units].
    sigma : float
        Normal standard deviation [field units].
    values : tuple of float
        The listed values.
    domain : (float, bool) or None
        Lower bound of the field's valid values and whether it is excluded (> rather than >=);
        None for signed fields.
    upper : float or None
        Upper bound of the field's valid values (inclusive), None if unbounded.
    """

    field: str
    kind: str
    nominal: float
    lo: float = 0.0
    hi: float = 0.0
    sigma: float = 0.0
    values: tuple[float, ...] = ()
    domain: tuple[float, bool] | None = None
    upper: float | None = None

    def inside(self, x: float) -> bool:
        """x lies in the field's valid values."""
        if self.domain is not None:
            lo, open_ = self.domain
            if x < lo or (open_ and x == lo):
                return False
        return self.upper is None or x <= self.upper

    def draw(self, rng) -> float:
        """One value from ``rng`` (a numpy Generator)."""
        if self.kind == "uniform":
            return float(rng.uniform(self.lo, self.hi))
        if self.kind == "values":
            return float(self.values[int(rng.integers(len(self.values)))])
        while True:  # truncated normal; the load check keeps >= 84 % of the mass inside
            x = float(rng.normal(self.nominal, self.sigma))
            if self.inside(x):
                return x

    def describe(self) -> str:
        """The distribution in words (reports)."""
        if self.kind == "uniform":
            return f"uniform [{self.lo:.6g}, {self.hi:.6g}]"
        if self.kind == "normal":
            return f"normal, sigma {self.sigma:.6g}"
        return "one of " + ", ".join(f"{v:.6g}" for v in self.values)


@dataclass(frozen=True)
class Uncertainty:
    """[uncertainty]: the seed and the distribution of each uncertain field (sorted by field).

    ``document`` is the scenario's TOML document without [uncertainty]: a sample is that
    document with the drawn values written in, validated like any scenario file
    (:func:`tauctl.robust.sample_scenario`)."""

    seed: int
    fields: tuple[Distribution, ...]
    document: Mapping[str, Any] = field(default_factory=dict, compare=False, repr=False)


@dataclass(frozen=True)
class DdeSystem:
    """A bare linear DDE x' = A0 x + sum_k A_k x(t - tau_k) (analysis only)."""

    A0: tuple[tuple[float, ...], ...]
    delays: tuple[tuple[float, tuple[tuple[float, ...], ...]], ...]

    def to_dde(self):
        from .dde import DDE

        return DDE(self.A0, self.delays)


@dataclass(frozen=True)
class Scenario:
    """One scenario file: kind "closed_loop", or "dde" (then only ``system`` is set)."""

    schema: int
    name: str
    description: str
    kind: str
    provenance: Provenance | None = None
    plant: Plant | None = None
    sensor: Sensor = field(default_factory=Sensor)
    actuator: Actuator = field(default_factory=Actuator)
    controller: Controller | None = None
    loop: Loop | None = None
    reference: Reference = field(default_factory=Reference)
    initial: Initial = field(default_factory=Initial)
    sim: Sim = field(default_factory=Sim)
    verify: Verify = field(default_factory=Verify)
    timing: Timing = field(default_factory=Timing)
    uncertainty: Uncertainty | None = None
    system: DdeSystem | None = None
    path: str | None = None


def with_controller_params(sc: Scenario, params: Mapping[str, Any]) -> Scenario:
    """The scenario with some controller parameters replaced (lists become tuples), the rest as
    it is. The values are not validated again: this is for analyses that vary a loaded
    scenario's gains or delays (sensitivity, design, sweeps)."""
    if sc.controller is None:
        raise ScenarioError("controller", "a closed-loop scenario with a controller")
    p = dict(sc.controller.params)
    for k, v in params.items():
        p[k] = tuple(v) if isinstance(v, list) else v
    return dataclasses.replace(
        sc, controller=dataclasses.replace(sc.controller, params=MappingProxyType(p))
    )


def with_rate(sc: Scenario, rate: float) -> Scenario:
    """The scenario with its loop running at ``rate`` [Hz] (a benchmark's common rate, a
    rate sweep); quantize it again for the firmware configuration at that rate."""
    if sc.loop is None:
        raise ScenarioError("loop", "a closed-loop scenario with a loop rate")
    if not (isinstance(rate, (int, float)) and math.isfinite(rate) and rate > 0):
        raise ScenarioError("loop.rate", "a finite rate > 0 [Hz]", rate)
    return dataclasses.replace(sc, loop=dataclasses.replace(sc.loop, rate=float(rate)))


def n_coords(s: Scenario) -> int:
    """Number of generalized coordinates of a closed-loop scenario's plant."""
    if s.plant is None:
        raise ScenarioError("plant", "a closed-loop scenario (this one is a bare DDE)")
    return s.plant.n_coords


# ----------------------------------------------------------------------------- primitives
def _raise(fieldname: str, expected: str, got: Any = ...) -> None:
    if got is ...:
        raise ScenarioError(fieldname, expected)
    raise ScenarioError(fieldname, expected, _Got(got))


class _Got:
    """Shows a value the way it appears in TOML (numbers plain, strings quoted)."""

    def __init__(self, v: Any) -> None:
        self.v = v

    def __repr__(self) -> str:
        v = self.v
        if isinstance(v, bool):
            return "true" if v else "false"
        if isinstance(v, (int, float)):
            if isinstance(v, float) and math.isnan(v):
                return "nan"
            if isinstance(v, float) and math.isinf(v):
                return "inf" if v > 0 else "-inf"
            return repr(v)
        if isinstance(v, str):
            return '"' + v + '"'
        if isinstance(v, dict):
            return "a table"
        if isinstance(v, list):
            return "an array of " + str(len(v))
        return repr(v)


def _number(
    tab: Mapping,
    key: str,
    where: str,
    default: Any = ...,
    *,
    lo: float | None = None,
    lo_open: bool = False,
    hi: float | None = None,
    hi_open: bool = False,
    signed: bool = False,
) -> float:
    fname = f"{where}.{key}" if where else key
    if key not in tab:
        if default is ...:
            _raise(fname, _range_text(lo, lo_open, hi, hi_open, signed) + " (required)")
        return default
    v = tab[key]
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        _raise(fname, _range_text(lo, lo_open, hi, hi_open, signed), v)
    x = float(v)
    ok = math.isfinite(x)
    if ok and lo is not None:
        ok = x > lo if lo_open else x >= lo
    if ok and hi is not None:
        ok = x < hi if hi_open else x <= hi
    if not ok:
        _raise(fname, _range_text(lo, lo_open, hi, hi_open, signed), v)
    return x


def _range_text(lo, lo_open, hi, hi_open, signed) -> str:
    if lo is None and hi is None:
        return "a finite number"
    parts = []
    if lo is not None:
        parts.append(("> " if lo_open else ">= ") + _g(lo))
    if hi is not None:
        parts.append(("< " if hi_open else "<= ") + _g(hi))
    return "a finite number " + " and ".join(parts)


def _g(x: float) -> str:
    return f"{x:g}"


def _integer(
    tab: Mapping,
    key: str,
    where: str,
    default: Any = ...,
    *,
    lo: int | None = None,
    hi: int | None = None,
) -> int:
    fname = f"{where}.{key}" if where else key
    text = (
        "an integer"
        + (f" >= {lo}" if lo is not None else "")
        + (f" and <= {hi}" if hi is not None else "")
    )
    if key not in tab:
        if default is ...:
            _raise(fname, text + " (required)")
        return default
    v = tab[key]
    if isinstance(v, bool) or not isinstance(v, int):
        if isinstance(v, float) and v.is_integer():
            v = int(v)
        else:
            _raise(fname, text, tab[key])
    if (lo is not None and v < lo) or (hi is not None and v > hi):
        _raise(fname, text, v)
    return int(v)


def _boolean(tab: Mapping, key: str, where: str, default: bool) -> bool:
    fname = f"{where}.{key}"
    if key not in tab:
        return default
    v = tab[key]
    if not isinstance(v, bool):
        _raise(fname, "true or false", v)
    return v


def _string(
    tab: Mapping,
    key: str,
    where: str,
    default: Any = ...,
    *,
    choices: tuple[str, ...] | None = None,
) -> str:
    fname = f"{where}.{key}" if where else key
    text = ("one of " + ", ".join(f'"{c}"' for c in choices)) if choices else "a string"
    if key not in tab:
        if default is ...:
            _raise(fname, text + " (required)")
        return default
    v = tab[key]
    if not isinstance(v, str) or (choices and v not in choices):
        _raise(fname, text, v)
    return v


def _vector(
    tab: Mapping,
    key: str,
    where: str,
    n: int | None = None,
    default: Any = ...,
    lo: float | None = None,
) -> tuple[float, ...]:
    fname = f"{where}.{key}" if where else key
    text = (
        "an array of "
        + (f"{n} " if n is not None else "")
        + ("finite numbers" if lo is None else f"finite numbers >= {_g(lo)}")
    )
    if key not in tab:
        if default is ...:
            _raise(fname, text + " (required)")
        return default
    v = tab[key]
    if not isinstance(v, list) or (n is not None and len(v) != n) or len(v) == 0:
        _raise(fname, text, v)
    out = []
    for i, x in enumerate(v):
        if isinstance(x, bool) or not isinstance(x, (int, float)) or not math.isfinite(float(x)):
            _raise(f"{fname}[{i}]", "a finite number", x)
        if lo is not None and float(x) < lo:
            _raise(f"{fname}[{i}]", f"a finite number >= {_g(lo)}", x)
        out.append(float(x))
    return tuple(out)


def _matrix(
    tab: Mapping, key: str, where: str, n: int | None = None
) -> tuple[tuple[float, ...], ...]:
    fname = f"{where}.{key}" if where else key
    shape = f"{n}x{n}" if n is not None else "square"
    text = f"a {shape} matrix (array of rows) of finite numbers"
    if key not in tab:
        _raise(fname, text + " (required)")
    v = tab[key]
    if not isinstance(v, list) or len(v) == 0:
        _raise(fname, text, v)
    size = len(v) if n is None else n
    if len(v) != size:
        _raise(fname, text, v)
    rows = []
    for i, row in enumerate(v):
        if not isinstance(row, list) or len(row) != size:
            _raise(f"{fname}[{i}]", f"a row of {size} finite numbers", row)
        out = []
        for j, x in enumerate(row):
            if (
                isinstance(x, bool)
                or not isinstance(x, (int, float))
                or not math.isfinite(float(x))
            ):
                _raise(f"{fname}[{i}][{j}]", "a finite number", x)
            out.append(float(x))
        rows.append(tuple(out))
    return tuple(rows)


def _table(doc: Mapping, key: str, required: bool = False) -> Mapping:
    if key not in doc:
        if required:
            _raise(key, "a table [" + key + "] (required)")
        return {}
    v = doc[key]
    if not isinstance(v, dict):
        _raise(key, "a table [" + key + "]", v)
    return v


def _no_extra(tab: Mapping, where: str, allowed: set[str] | tuple[str, ...], what: str) -> None:
    for k in tab:
        if k not in allowed:
            names = ", ".join(sorted(allowed))
            _raise(
                f"{where}.{k}" if where else k,
                f"a known {what} field ({names}); this key is unknown",
            )


# ----------------------------------------------------------------------------- sections
def _provenance(doc: Mapping) -> Provenance | None:
    if "provenance" not in doc:
        return None
    tab = _table(doc, "provenance")
    _no_extra(tab, "provenance", {"paper", "where", "notes"}, "provenance")
    return Provenance(
        paper=_string(tab, "paper", "provenance", ""),
        where=_string(tab, "where", "provenance", ""),
        notes=_string(tab, "notes", "provenance", ""),
    )


def _plant(doc: Mapping) -> Plant:
    tab = _table(doc, "plant", required=True)
    model = _string(tab, "model", "plant", choices=PLANT_MODELS)
    if model == "linear":
        _no_extra(tab, "plant", {"model", "M", "C", "K", "B", "measured"}, "linear plant")
        m = _matrix(tab, "M", "plant")
        n = len(m)
        if n > 8:
            _raise("plant.M", "at most 8 coordinates (the simulator's limit)", f"{n}x{n}")
        c = _matrix(tab, "C", "plant", n) if "C" in tab else tuple((0.0,) * n for _ in range(n))
        k = _matrix(tab, "K", "plant", n)
        b = _vector(tab, "B", "plant", n)
        measured = _integer(tab, "measured", "plant", 0, lo=0, hi=n - 1)
        _check_mass(m)
        params = {"M": m, "C": c, "K": k, "B": b, "measured": measured}
        return Plant(model, MappingProxyType(params), frozenset(tab) - {"model"})
    defaults = PLANT_DEFAULTS[model]
    _no_extra(tab, "plant", set(defaults) | {"model"}, f"{model} parameter")
    params = dict(defaults)
    for key in defaults:
        if key in tab:
            if key in _PLANT_SIGNED.get(model, set()):
                params[key] = _number(tab, key, "plant", signed=True)
            elif key in _PLANT_POSITIVE.get(model, set()):
                params[key] = _number(tab, key, "plant", lo=0.0, lo_open=True)
            else:
                params[key] = _number(tab, key, "plant", lo=0.0)
    if model == "motion_stage" and params["fs"] < params["fc"]:
        _raise("plant.fs", f"a static friction >= fc = {params['fc']:g} N", params["fs"])
    return Plant(model, MappingProxyType(params), frozenset(tab) - {"model"})


def _check_mass(m: tuple[tuple[float, ...], ...]) -> None:
    import numpy as np

    arr = np.array(m, dtype=float)
    cond = np.linalg.cond(arr)
    if not np.isfinite(cond) or cond > 1e12:
        _raise("plant.M", "a nonsingular mass matrix", f"condition number {cond:.3g}")


def _sensor(doc: Mapping) -> Sensor:
    tab = _table(doc, "sensor")
    keys = {"encoder_cpr", "noise_std", "seed", "delay", "velocity", "velocity_beta"}
    _no_extra(tab, "sensor", keys, "sensor")
    return Sensor(
        encoder_cpr=_number(tab, "encoder_cpr", "sensor", 0.0, lo=0.0),
        noise_std=_number(tab, "noise_std", "sensor", 0.0, lo=0.0),
        seed=_integer(tab, "seed", "sensor", 1, lo=0),
        delay=_number(tab, "delay", "sensor", 0.0, lo=0.0),
        velocity=_string(tab, "velocity", "sensor", "difference", choices=("difference", "exact")),
        velocity_beta=_number(tab, "velocity_beta", "sensor", 1.0, lo=0.0, lo_open=True, hi=1.0),
    )


def _actuator(doc: Mapping) -> Actuator:
    tab = _table(doc, "actuator")
    _no_extra(tab, "actuator", {"delay", "limit"}, "actuator")
    return Actuator(
        delay=_number(tab, "delay", "actuator", 0.0, lo=0.0),
        limit=_number(tab, "limit", "actuator", 0.0, lo=0.0),
    )


_GAIN = dict(signed=True)


def _controller(doc: Mapping, plant: Plant) -> Controller:
    tab = _table(doc, "controller", required=True)
    kind = _string(tab, "kind", "controller", choices=CONTROLLER_KINDS)
    w = "controller"
    p: dict[str, Any] = {}
    nq = plant.n_coords
    default_channel = plant.params["measured"] if plant.model == "linear" else 0

    def channel() -> None:
        p["channel"] = _integer(tab, "channel", w, default_channel, lo=0, hi=nq - 1)

    if kind == "pd":
        allowed = {"kind", "kp", "kd", "tau", "saturation", "Q", "channel"}
        _no_extra(tab, w, allowed, "pd controller")
        p["kp"] = _number(tab, "kp", w, **_GAIN)
        p["kd"] = _number(tab, "kd", w, **_GAIN)
        p["tau"] = _number(tab, "tau", w, lo=0.0)
        p["saturation"] = _string(tab, "saturation", w, "tanh", choices=("clamp", "tanh"))
        p["Q"] = _number(tab, "Q", w, 0.0, lo=0.0)
        channel()
    elif kind in ("pr", "fblin_pr"):
        allowed = {"kind", "kp", "kr", "alpha1", "alpha2", "tau", "u_min", "u_max"}
        _no_extra(tab, w, allowed, f"{kind} controller")
        for key in ("kp", "kr", "alpha1", "alpha2"):
            p[key] = _number(tab, key, w, **_GAIN)
        p["tau"] = _number(tab, "tau", w, lo=0.0)
        _limits(tab, w, p)
        if kind == "fblin_pr" and plant.model != "flexible_joint":
            _raise(
                "controller.kind",
                "a plant with a feedback linearisation (plant.model = "
                '"flexible_joint") for "fblin_pr"',
                kind,
            )
        if kind == "pr":
            _pr_plant_check(plant)
    elif kind == "fblin_fs":
        _no_extra(tab, w, {"kind", "beta", "u_min", "u_max"}, "fblin_fs controller")
        p["beta"] = _vector(tab, "beta", w, 4)
        _limits(tab, w, p)
        if plant.model != "flexible_joint":
            _raise(
                "controller.kind",
                "a plant with a feedback linearisation (plant.model = "
                '"flexible_joint") for "fblin_fs"',
                kind,
            )
    elif kind == "pid_tdf":
        allowed = {
            "kind",
            "kp",
            "ki",
            "kd",
            "K0",
            "T",
            "u_min",
            "u_max",
            "d_filter_hz",
            "anti_windup",
            "kb",
            "channel",
        }
        _no_extra(tab, w, allowed, "pid_tdf controller")
        for key in ("kp", "ki", "kd", "K0"):
            p[key] = _number(tab, key, w, **_GAIN)
        p["T"] = _number(tab, "T", w, lo=0.0)
        _limits(tab, w, p)
        p["d_filter_hz"] = _number(tab, "d_filter_hz", w, 0.0, lo=0.0)
        p["anti_windup"] = _string(
            tab, "anti_windup", w, "conditional", choices=("conditional", "backcalc", "none")
        )
        p["kb"] = _number(tab, "kb", w, 0.0, lo=0.0, hi=1.0)
        channel()
    elif kind == "receptance":
        _no_extra(
            tab, w, {"kind", "f", "g", "tau_f", "tau_g", "u_min", "u_max"}, "receptance controller"
        )
        p["f"] = _vector(tab, "f", w, nq)
        p["g"] = _vector(tab, "g", w, nq)
        p["tau_f"] = _number(tab, "tau_f", w, lo=0.0)
        p["tau_g"] = _number(tab, "tau_g", w, lo=0.0)
        _limits(tab, w, p)
    else:  # none
        _no_extra(tab, w, {"kind"}, "none controller")
    return Controller(kind, MappingProxyType(p))


def _pr_plant_check(plant: Plant) -> None:
    # Eq. (4)/(42) on the plant state x: needs at least 4 states (x1, x3, x4 are used).
    n_states = 2 * plant.n_coords + (1 if plant.model == "motion_stage" else 0)
    if n_states < 4:
        _raise(
            "controller.kind",
            'a plant with at least 4 states for "pr" (Eq. 4 uses x1, x3, x4)',
            "pr",
        )


def _limits(tab: Mapping, w: str, p: dict) -> None:
    p["u_min"] = _number(tab, "u_min", w, 0.0)
    p["u_max"] = _number(tab, "u_max", w, 0.0)
    if p["u_min"] > p["u_max"]:
        _raise(f"{w}.u_min", f"a number <= controller.u_max = {p['u_max']:g}", p["u_min"])


def _loop(doc: Mapping) -> Loop:
    tab = _table(doc, "loop", required=True)
    _no_extra(tab, "loop", {"rate", "computation_delay", "delay_compensation"}, "loop")
    return Loop(
        rate=_number(tab, "rate", "loop", lo=0.0, lo_open=True),
        computation_delay=_boolean(tab, "computation_delay", "loop", True),
        delay_compensation=_integer(tab, "delay_compensation", "loop", 0, lo=0, hi=64),
    )


def _reference(doc: Mapping) -> Reference:
    tab = _table(doc, "reference")
    keys = {"kind", "amplitude", "t0", "period", "duration", "hold", "velocity", "rise"}
    _no_extra(tab, "reference", keys, "reference")
    return Reference(
        kind=_string(tab, "kind", "reference", "step", choices=_REFERENCE_KINDS),
        amplitude=_number(tab, "amplitude", "reference", 0.0),
        t0=_number(tab, "t0", "reference", 0.0, lo=0.0),
        period=_number(tab, "period", "reference", 2.0, lo=0.0, lo_open=True),
        duration=_number(tab, "duration", "reference", 1.0, lo=0.0, lo_open=True),
        hold=_number(tab, "hold", "reference", 0.0, lo=0.0),
        velocity=_number(tab, "velocity", "reference", 0.0),
        rise=_number(tab, "rise", "reference", 0.0, lo=0.0),
    )


def _initial(doc: Mapping, nq: int) -> Initial:
    tab = _table(doc, "initial")
    _no_extra(tab, "initial", {"q", "qd"}, "initial")
    zeros = (0.0,) * nq
    return Initial(
        q=_vector(tab, "q", "initial", nq, zeros), qd=_vector(tab, "qd", "initial", nq, zeros)
    )


VERIFY_EXPECT = ("settle", "limit_cycle", "unstable", "stick_slip", "non_robust")


def _verify(doc: Mapping) -> Verify:
    tab = _table(doc, "verify")
    _no_extra(tab, "verify", {"expect", "ms_max"}, "verify")
    expect = _string(tab, "expect", "verify", "settle")
    if expect not in VERIFY_EXPECT:
        _raise("verify.expect", "one of " + ", ".join(VERIFY_EXPECT), expect)
    ms_max = _number(tab, "ms_max", "verify", 0.0, lo=0.0)
    if expect == "non_robust" and ms_max <= 1.0:
        _raise("verify.ms_max", 'a sensitivity peak > 1 for expect = "non_robust"', ms_max)
    return Verify(expect=expect, ms_max=ms_max)


def _sim(doc: Mapping) -> Sim:
    tab = _table(doc, "sim")
    _no_extra(tab, "sim", {"duration", "substeps", "bound"}, "sim")
    return Sim(
        duration=_number(tab, "duration", "sim", 5.0, lo=0.0, lo_open=True),
        substeps=_integer(tab, "substeps", "sim", 10, lo=1),
        bound=_number(tab, "bound", "sim", 1.0e3, lo=0.0, lo_open=True),
    )


def _timing(doc: Mapping, loop: Loop) -> Timing:
    tab = _table(doc, "timing")
    _no_extra(tab, "timing", {"sense_jitter", "act_jitter", "miss_prob", "seed"}, "timing")
    out = {}
    for key in ("sense_jitter", "act_jitter"):
        out[key] = _number(tab, key, "timing", 0.0, lo=0.0)
        if out[key] * loop.rate > JITTER_MAX_PERIODS:
            _raise(
                f"timing.{key}",
                f"at most {JITTER_MAX_PERIODS} loop periods "
                f"({JITTER_MAX_PERIODS / loop.rate:g} s at {loop.rate:g} Hz)",
                tab[key],
            )
    return Timing(
        sense_jitter=out["sense_jitter"],
        act_jitter=out["act_jitter"],
        miss_prob=_number(tab, "miss_prob", "timing", 0.0, lo=0.0, hi=1.0, hi_open=True),
        seed=_integer(tab, "seed", "timing", 1, lo=0),
    )


_CONTROLLER_UNCERTAIN = {
    "pd": ("kp", "kd", "tau", "Q"),
    "pr": ("kp", "kr", "alpha1", "alpha2", "tau"),
    "fblin_pr": ("kp", "kr", "alpha1", "alpha2", "tau"),
    "fblin_fs": ("beta",),
    "pid_tdf": ("kp", "ki", "kd", "K0", "T", "d_filter_hz", "kb"),
    "receptance": ("f", "g", "tau_f", "tau_g"),
    "none": (),
}
_CONTROLLER_DELAYS = {"tau", "T", "tau_f", "tau_g"}
_INDEX_RE = re.compile(r"^([A-Za-z_][A-Za-z0-9_]*)((?:\[[0-9]+\])*)$")


def _uncertainty(doc: Mapping, sc: Scenario) -> Uncertainty:
    import copy

    tab = _table(doc, "uncertainty")
    _no_extra(
        tab, "uncertainty", {"seed", "plant", "sensor", "actuator", "controller"}, "uncertainty"
    )
    seed = _integer(tab, "seed", "uncertainty", 1, lo=0)
    dists: list[Distribution] = []
    for section in ("plant", "sensor", "actuator", "controller"):
        if section not in tab:
            continue
        sub = tab[section]
        where = f"uncertainty.{section}"
        if not isinstance(sub, dict):
            _raise(where, f"a table [{where}]", sub)
        for key, spec in sub.items():
            nominal, domain, upper = _uncertain_field(sc, section, key, where)
            dists.append(
                _distribution(f"{section}.{key}", f"{where}.{key}", spec, nominal, domain, upper)
            )
    if not dists:
        _raise(
            "uncertainty",
            "at least one uncertain field ([uncertainty.plant], .sensor, .actuator or .controller)",
        )
    rest = {k: copy.deepcopy(v) for k, v in doc.items() if k != "uncertainty"}
    return Uncertainty(seed, tuple(sorted(dists, key=lambda d: d.field)), rest)


def _uncertain_field(sc: Scenario, section: str, key: str, where: str):
    """(nominal, domain, upper) of an uncertain field; an unknown field is an error."""
    fname = f"{where}.{key}"
    m = _INDEX_RE.match(key)
    name, idx = (
        (m.group(1), [int(i) for i in re.findall(r"[0-9]+", m.group(2))]) if m else (key, [])
    )
    if section in ("sensor", "actuator"):
        if key != "delay":
            _raise(fname, f"a known uncertain {section} field (delay); this key is unknown")
        return float(getattr(sc, section).delay), (0.0, False), None
    if section == "plant":
        pl = sc.plant
        if pl.model == "linear":
            shape = {"M": 2, "C": 2, "K": 2, "B": 1}
            if name not in shape or len(idx) != shape[name]:
                _raise(
                    fname,
                    "an entry of the linear plant (M[i][j], C[i][j], K[i][j], B[i]); this key "
                    "is unknown",
                )
            v = pl.params[name]
            try:
                for i in idx:
                    v = v[i]
            except IndexError:
                _raise(fname, f"an index inside the {len(pl.params['M'])}-coordinate plant")
            return float(v), None, None
        if idx or key not in pl.params:
            names = ", ".join(sorted(pl.params))
            _raise(fname, f"a {pl.model} parameter ({names}); this key is unknown")
        if key in _PLANT_SIGNED.get(pl.model, set()):
            return float(pl.params[key]), None, None
        open_ = key in _PLANT_POSITIVE.get(pl.model, set())
        return float(pl.params[key]), (0.0, open_), None
    ctl = sc.controller
    allowed = _CONTROLLER_UNCERTAIN[ctl.kind]
    vectors = {"f", "g", "beta"}
    if name not in allowed or (name in vectors) != bool(idx) or len(idx) > 1:
        names = ", ".join(f"{a}[i]" if a in vectors else a for a in allowed) or "none"
        _raise(
            fname, f"a gain or delay of the {ctl.kind} controller ({names}); this key is unknown"
        )
    if idx:
        vec = ctl.params[name]
        if idx[0] >= len(vec):
            _raise(fname, f"an index below {len(vec)} ({name} has {len(vec)} entries)")
        return float(vec[idx[0]]), None, None
    if name in _CONTROLLER_DELAYS or name in ("Q", "d_filter_hz"):
        return float(ctl.params[name]), (0.0, False), None
    if name == "kb":
        return float(ctl.params[name]), (0.0, False), 1.0
    return float(ctl.params[name]), None, None


def _domain_text(domain, upper) -> str:
    parts = []
    if domain is not None:
        parts.append(("> " if domain[1] else ">= ") + _g(domain[0]))
    if upper is not None:
        parts.append("<= " + _g(upper))
    return " and ".join(parts)


def _distribution(field_: str, fname: str, spec: Any, nominal: float, domain, upper):
    probe = Distribution(field_, "values", nominal, domain=domain, upper=upper)
    if isinstance(spec, list):
        if not spec:
            _raise(fname, "a non-empty array of values", spec)
        vals = []
        for i, x in enumerate(spec):
            ok = not isinstance(x, bool) and isinstance(x, (int, float))
            if not ok or not math.isfinite(float(x)) or not probe.inside(float(x)):
                rng = _domain_text(domain, upper)
                _raise(f"{fname}[{i}]", "a finite number" + (f" {rng}" if rng else ""), x)
            vals.append(float(x))
        return Distribution(
            field_, "values", nominal, values=tuple(vals), domain=domain, upper=upper
        )
    if not isinstance(spec, dict):
        _raise(
            fname,
            'a distribution: { dist = "uniform", rel = ... } or { dist = "uniform", abs = ... }, '
            '{ dist = "normal", sigma = ... } or { dist = "normal", rel = ... }, or an array of '
            "values",
            spec,
        )
    kind = _string(spec, "dist", fname, choices=("uniform", "normal"))
    scale_keys = ("rel", "abs") if kind == "uniform" else ("rel", "sigma")
    _no_extra(spec, fname, {"dist", *scale_keys}, f"{kind} distribution")
    given = [k for k in scale_keys if k in spec]
    if len(given) != 1:
        _raise(
            fname,
            f"exactly one of {' or '.join(scale_keys)} for a {kind} distribution",
            "both" if given else "neither",
        )
    key = given[0]
    width = _number(spec, key, fname, lo=0.0, lo_open=True)
    if key == "rel":
        if nominal == 0.0:
            _raise(f"{fname}.rel", "an absolute width (abs or sigma): the nominal value is 0")
        width *= abs(nominal)
    if kind == "uniform":
        d = Distribution(
            field_,
            kind,
            nominal,
            lo=nominal - width,
            hi=nominal + width,
            domain=domain,
            upper=upper,
        )
        if not (d.inside(d.lo) and d.inside(d.hi)):
            _raise(
                f"{fname}.{key}",
                f"a range inside the field's valid values ({_domain_text(domain, upper)})",
                f"[{d.lo:.6g}, {d.hi:.6g}]",
            )
        return d
    d = Distribution(field_, kind, nominal, sigma=width, domain=domain, upper=upper)
    room = math.inf
    if domain is not None:
        room = nominal - domain[0]
    if upper is not None:
        room = min(room, upper - nominal)
    if not d.inside(nominal) or width > room:
        _raise(
            f"{fname}.{key}",
            f"a sigma <= the distance from the nominal {nominal:.6g} to the field's bound "
            f"({_domain_text(domain, upper)})",
            f"sigma {width:.6g}",
        )
    return d


def _system(doc: Mapping) -> DdeSystem:
    tab = _table(doc, "system", required=True)
    _no_extra(tab, "system", {"kind", "A0", "delay"}, "system")
    _string(tab, "kind", "system", "dde", choices=("dde",))
    a0 = _matrix(tab, "A0", "system")
    n = len(a0)
    raw = tab.get("delay", [])
    if not isinstance(raw, list):
        _raise("system.delay", "an array of tables [[system.delay]] with tau and A", raw)
    delays = []
    for i, d in enumerate(raw):
        where = f"system.delay[{i}]"
        if not isinstance(d, dict):
            _raise(where, "a table with tau and A", d)
        _no_extra(d, where, {"tau", "A"}, "delay")
        tau = _number(d, "tau", where, lo=0.0)
        a = _matrix(d, "A", where, n)
        delays.append((tau, a))
    return DdeSystem(a0, tuple(delays))


# ----------------------------------------------------------------------------- entry points
_TOP_CLOSED = {
    "schema",
    "name",
    "description",
    "provenance",
    "plant",
    "sensor",
    "actuator",
    "controller",
    "loop",
    "reference",
    "initial",
    "sim",
    "verify",
    "timing",
    "uncertainty",
}
_TOP_DDE = {"schema", "name", "description", "provenance", "system"}


def from_dict(doc: Mapping, path: str | None = None) -> Scenario:
    """Validate a parsed TOML document."""
    if not isinstance(doc, Mapping):
        _raise("scenario", "a TOML table", doc)
    bare = "system" in doc
    # A bare DDE needs only [system]: the schema defaults to the current one and the name to
    # the file's stem (an explicit schema is still checked, so an unknown version is an error).
    schema = _integer(doc, "schema", "", SCHEMA if bare else ..., lo=SCHEMA, hi=SCHEMA)
    stem = Path(path).stem if (bare and path) else ...
    name = _string(doc, "name", "", stem)
    if not _NAME_RE.match(name):
        what = "a name of [a-z0-9_-] characters"
        if "name" not in doc:
            what += " (the default is the file's stem; give name explicitly)"
        _raise("name", what, name)
    description = _string(doc, "description", "", "")
    prov = _provenance(doc)
    if bare:
        _no_extra(
            doc,
            "",
            _TOP_DDE,
            "top-level (a bare DDE has only schema, name, description, provenance, system)",
        )
        return Scenario(
            schema, name, description, "dde", provenance=prov, system=_system(doc), path=path
        )
    _no_extra(doc, "", _TOP_CLOSED, "top-level")
    plant = _plant(doc)
    controller = _controller(doc, plant)
    loop = _loop(doc)
    sc = Scenario(
        schema=schema,
        name=name,
        description=description,
        kind="closed_loop",
        provenance=prov,
        plant=plant,
        sensor=_sensor(doc),
        actuator=_actuator(doc),
        controller=controller,
        loop=loop,
        reference=_reference(doc),
        initial=_initial(doc, plant.n_coords),
        sim=_sim(doc),
        verify=_verify(doc),
        timing=_timing(doc, loop),
        path=path,
    )
    if "uncertainty" in doc:
        sc = dataclasses.replace(sc, uncertainty=_uncertainty(doc, sc))
    return sc


def loads(text: str, path: str | None = None) -> Scenario:
    """Parse and validate scenario TOML text."""
    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(path or "scenario", "valid TOML", str(exc)) from exc
    return from_dict(doc, path)


def load(path: str | Path) -> Scenario:
    """Read and validate a scenario file."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except OSError as exc:
        raise ScenarioError(str(p), "a readable scenario file", exc.strerror or str(exc)) from exc
    except UnicodeDecodeError as exc:
        raise ScenarioError(str(p), "UTF-8 text", str(exc)) from exc
    return loads(text, str(p))
