"""Firmware-in-the-loop verification: does the simulated firmware do what the analysis predicts?

For each closed-loop scenario (docs/verification.md has the method and the tolerances):

(a) the continuous closed-loop DDE spectrum (the papers' model, :func:`tauctl.models.closed_loop`);
(b) the exact sampled-data spectrum at the scenario's rate with the firmware's own quantized gains
    and integer delays (:func:`tauctl.sampled.sampled_spectrum`);
(c) the native firmware closed loop (:func:`tauctl.simulate.simulate`), once in the linear regime
    (ideal sensor, amplitude scaled by ``LINEAR_SCALE``) and once as the scenario states it;
(d) the dominant roots identified from the linear-regime response by the matrix-pencil method;
(e) the 2 % settling time (and the 10–90 % rise time of steps) of the scenario run, against the
    linear model's prediction of the same response.

Pass/fail: identified vs sampled roots within 1 % in real and in imaginary part; sampled vs
continuous within the bound ``BOUND_FACTOR |s_eq - s_c| + 0.005 |s_c|`` where s_eq are the roots of
the continuous loop with the sampling-equivalent delay added (computation delay + Ts/2 of ZOH +
Ts/2 of delay-line rounding), which is how
far sampling at this rate is expected to move them (Åström & Wittenmark, Computer-Controlled
Systems, Sec. 7.2: a ZOH acts like a delay of Ts/2 below Nyquist); settling time within 5 % of the
linear prediction. Scenarios the papers predict to be unstable or to oscillate are checked for
that instead (their roots still are).
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from . import identify, models, sampled, simulate, spectrum, timing
from .errors import TauctlError
from .quantize import RANGE_HEADROOM, FirmwareConfig, Ranges, quantize
from .scenario import Scenario, with_controller_params

__all__ = [
    "Check",
    "ScenarioVerdict",
    "verify_scenario",
    "expected_text",
    "output_quantity",
    "linear_regime",
    "ROOT_RTOL",
    "SETTLING_RTOL",
    "LINEAR_SCALE",
    "slide_experiment",
]

ROOT_RTOL = 0.01  # identified vs sampled roots, real and imaginary part (docs/verification.md)
SETTLING_RTOL = 0.05  # settling time vs the linear prediction (docs/verification.md)
# A root is "observable" in an experiment when identification recovers it from the exact linear
# prediction to well within the judged tolerance.
OBS_RTOL = ROOT_RTOL / 4
LINEAR_SCALE = 0.01  # amplitude factor of the linear-regime run
# The sampled loop differs from the continuous one by the sampling-equivalent delay to first
# order; 25 % on top covers the second-order difference between a ZOH and a pure delay.
BOUND_FACTOR = 1.25
# The identification experiment on a friction stage's ramp (docs/verification.md): the run slides
# SLIDE_SETTLE / |Re s1| first (the start-up, stick-to-slide included, has died out), then the
# slide speeds up by SLIDE_SPEEDUP of its speed for 1 / |Re s1|; the roots are identified from the
# return to steady sliding. Roots down to SLIDE_BAND |Re s1| are fitted (not judged beyond the
# usual 3 |Re s1|), so that the window opens right after the pulse, while the integrator's mode is
# still large.
SLIDE_SETTLE = 20.0
# The start-up window is used unless the stage velocity in it drops below this fraction of the
# sliding speed (it then nearly sticks: gupta2020-pid-tdf-stable 0.88, the Ms-minimal design 0.14).
SLIDE_MIN_SPEED = 0.5
SLIDE_SPEEDUP = 0.05
SLIDE_BAND = 10.0
HOPF_SWEEP = (1.02, 1.05, 1.1, 1.2)  # Kp / Kp_cr of the gap-vs-kp statement
N_ROOTS = 8  # rightmost roots reported


@dataclass(frozen=True)
class Check:
    """One pass/fail comparison, with the numbers behind it."""

    name: str
    passed: bool
    detail: str

    def as_dict(self) -> dict:
        return {"name": self.name, "passed": self.passed, "detail": self.detail}


@dataclass
class ScenarioVerdict:
    """Everything verify found for one scenario."""

    name: str
    provenance: str
    continuous: list[complex] = field(default_factory=list)
    continuous_mult: list[int] = field(default_factory=list)
    sampled: list[complex] = field(default_factory=list)
    equivalent: list[complex] = field(default_factory=list)
    identified: list[complex] = field(default_factory=list)
    settling_sim: float | None = None
    settling_pred: float | None = None
    rise_sim: float | None = None
    rise_pred: float | None = None
    quantization: dict[str, Any] = field(default_factory=dict)
    jitter_margin: float | None = None  # [s], Kao-Lincoln bound on the sampled loop
    delay_margin: float | None = None  # [s], constant extra actuation delay
    margins: dict[str, Any] = field(default_factory=dict)
    checks: list[Check] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)
    figures: list[tuple[Path, str]] = field(default_factory=list)
    wall_s: float = 0.0
    # what the paper predicts for this design (scenario [verify] expect; "analysis" for a bare
    # DDE): settle, limit_cycle, unstable, stick_slip or non_robust
    expect: str = ""
    # kept for plots
    traces: dict[str, Any] = field(default_factory=dict, repr=False)

    @property
    def passed(self) -> bool:
        return all(c.passed for c in self.checks)

    @property
    def identified_dominant(self) -> complex | None:
        """The identified root nearest the dominant sampled root (for summaries)."""
        if not self.identified:
            return None
        if not self.sampled:
            return self.identified[0]
        return min(self.identified, key=lambda z: abs(z - self.sampled[0]))

    def failures(self) -> list[Check]:
        return [c for c in self.checks if not c.passed]

    def as_dict(self) -> dict:
        def roots(v: list[complex]) -> list[dict]:
            return [{"re": z.real, "im": z.imag} for z in v]

        return {
            "scenario": self.name,
            "provenance": self.provenance,
            "passed": self.passed,
            "roots": {
                "continuous": [
                    dict(r, multiplicity=m)
                    for r, m in zip(roots(self.continuous), self.continuous_mult, strict=True)
                ],
                "sampled": roots(self.sampled),
                "sampling_equivalent": roots(self.equivalent),
                "identified": roots(self.identified),
            },
            "settling_time": {"simulated": self.settling_sim, "predicted": self.settling_pred},
            "rise_time": {"simulated": self.rise_sim, "predicted": self.rise_pred},
            "quantization": self.quantization,
            "jitter_margin": self.jitter_margin,
            "delay_margin": _finite_or_inf(self.delay_margin),
            "margins": self.margins,
            "checks": [c.as_dict() for c in self.checks],
            "notes": self.notes,
            "expect": self.expect,
            "wall_s": self.wall_s,
        }


_EXPECTED_TEXT = {
    "settle": "settle",
    "limit_cycle": "limit cycle",
    "unstable": "unstable",
    "stick_slip": "stick-slip",
    "non_robust": "non-robust",
    "analysis": "analysis",
}


def expected_text(expect: str) -> str:
    """A ``[verify] expect`` value as a reader says it: settle, limit cycle, unstable,
    stick-slip, non-robust (analysis: a bare DDE, nothing simulated)."""
    return _EXPECTED_TEXT.get(expect, expect or "—")


# ----------------------------------------------------------------------------- helpers
def _finite_or_inf(x: float | None) -> float | str | None:
    if x is None or math.isfinite(x):
        return x
    return "inf"


def _output_coord(sc: Scenario) -> int:
    """Index of the coordinate whose response is judged (the controlled/tracked one)."""
    model = sc.plant.model
    p = sc.controller.params
    if "channel" in p:
        return int(p["channel"])
    if model == "two_link_arm" and sc.reference.kind == "none" and sc.initial.q:
        return int(np.argmax(np.abs(sc.initial.q)))
    return 0


def linear_regime(sc: Scenario, scale: float = LINEAR_SCALE) -> Scenario:
    """The scenario at small amplitude with an ideal sensor: the regime the linear model covers.

    The reference amplitude and the initial offsets are multiplied by ``scale``; the encoder is
    ideal and noise is off (quantization of the measurement is a nonlinearity the sampled model
    does not have). Firmware full scales follow the amplitude, so the relative fixed-point
    resolution is unchanged.
    """
    ref = dataclasses.replace(
        sc.reference,
        amplitude=sc.reference.amplitude * scale,
        velocity=sc.reference.velocity * scale,
    )
    ini = dataclasses.replace(
        sc.initial,
        q=tuple(x * scale for x in sc.initial.q),
        qd=tuple(x * scale for x in sc.initial.qd),
    )
    if sc.reference.kind == "rest_to_rest":
        # A smooth rest-to-rest move with feed-forward is tracked almost exactly, which leaves
        # too small a transient to identify from; a step of the same scaled size excites every
        # mode of the error dynamics at full amplitude.
        ref = dataclasses.replace(ref, kind="step", hold=0.0)
    if sc.reference.kind == "ramp":
        # A ramp's linear regime is the sliding equilibrium at the scenario's speed: keep the
        # speed, and start the stage already sliding at it (from rest it would stick first).
        # The experiment is a small position step on the slide, once the start-up has died out
        # (half the run): 1 % of the distance slid in 30 ms, so the velocity excursion stays
        # ~5 % of the sliding speed at the stage's 163 rad/s (gupta2020: 2.5e-6 m; a 10x smaller
        # step drowns its 2 % band in the fixed-point floor of the 0.1 m position scale).
        ref = dataclasses.replace(
            ref,
            velocity=sc.reference.velocity,
            amplitude=scale * sc.reference.velocity * 0.03,
            hold=0.5 * sc.sim.duration,
        )
        ini = dataclasses.replace(
            ini, qd=tuple(sc.reference.velocity for _ in sc.initial.qd) or ini.qd
        )
    sen = dataclasses.replace(sc.sensor, encoder_cpr=0.0, noise_std=0.0)
    return dataclasses.replace(sc, reference=ref, initial=ini, sensor=sen)


def _fmt(z: complex | None) -> str:
    if z is None:
        return "—"
    sign = "+" if z.imag >= 0 else "−"
    return f"{z.real:.5g} {sign} {abs(z.imag):.5g}j"


def output_quantity(sc: Scenario) -> tuple[str, str]:
    """(name, unit) of the judged output (see :func:`_output`), for plots and tables."""
    model = sc.plant.model
    unit = "rad" if model in ("flexible_joint", "two_link_arm") else "m"
    if model == "flexible_joint":
        name = "h = θ1 + θ2"
    else:
        name = simulate.coord_names(model, len(sc.initial.q))[_output_coord(sc)]
        name = name.replace("theta", "θ")
        if model == "linear":
            unit = "SI"
    if sc.reference.kind == "ramp":
        name = f"tracking error {name} − r"
    return name, unit


def _response_signal(sc: Scenario, res: simulate.SimResult) -> tuple[np.ndarray, np.ndarray]:
    """(t, y) of the judged coordinate: position, or the tracking error for a ramp."""
    return res.t, _output(sc, lambda name: res.col(name), res.col("ref"))


def _output(sc: Scenario, col, ref: np.ndarray) -> np.ndarray:
    """The judged output from state columns: the tracked coordinate (for the flexible joint
    the linearising output h = theta1 + theta2, Ochoa Eq. 33), minus the reference for a ramp."""
    if sc.plant.model == "flexible_joint":
        y = col("theta1") + col("theta2")
    else:
        names = simulate.coord_names(sc.plant.model, len(sc.initial.q))
        y = col(names[_output_coord(sc)])
    if sc.reference.kind == "ramp":
        y = y - ref
    return y


def _on_slide(sc: Scenario) -> bool:
    """A friction stage tracking a ramp: its linear regime is steady sliding (Gupta Eqs. 5-9)."""
    return sc.plant.model == "motion_stage" and sc.reference.kind == "ramp"


def slide_experiment(sc: Scenario, samp: list[complex]) -> tuple[Scenario, Ranges]:
    """The identification experiment of a friction stage on a ramp, and its firmware ranges.

    The stage starts as the scenario states it (relaxed bristles, empty integrator: it nearly
    sticks before it slides), slides for SLIDE_SETTLE / |Re s1| (the slowest root tells how
    long the start-up takes to die out), then the ramp speeds up by SLIDE_SPEEDUP of its speed
    for 1 / |Re s1| and returns to it. That pulse loads the integrator (the slide at the higher
    speed needs more force), so it excites the integrator's real mode, which a position step
    barely does (a closed-loop root next to the PID's zero has a small residue in the response to
    the reference); the velocity excursion stays a few % of the sliding speed, where the LuGre
    bristle term v z is linear to that order. The run ends when the dominant roots have decayed
    by e^-8 after the pulse.

    Ranges: the experiment's excursions are known (the slide and an offset of SLIDE_SPEEDUP of
    its speed), so the firmware full scales are the linear regime's without the RANGE_HEADROOM
    the default keeps for divergence: at the default the fixed-point floor (the position's LSB
    over the whole slide) is a few % of the pulse's response.
    """
    lin = linear_regime(sc)
    dom = abs(samp[0].real)
    v = sc.reference.velocity
    rise = 1.0 / dom
    hold = SLIDE_SETTLE / dom
    ref = dataclasses.replace(
        lin.reference, velocity=v, hold=hold, rise=rise, amplitude=SLIDE_SPEEDUP * v * rise
    )
    start, end, _stride, _inc, _order = _slide_window(dataclasses.replace(lin, reference=ref), samp)
    ex = dataclasses.replace(
        lin, reference=ref, sim=dataclasses.replace(lin.sim, duration=end + 10 * sc.loop.period)
    )
    dflt = quantize(ex).scales
    ranges = Ranges(
        pos=[x / RANGE_HEADROOM for x in dflt.pos], vel=[x / RANGE_HEADROOM for x in dflt.vel]
    )
    return ex, ranges


def _startup_sticks(lin: Scenario, lrun: simulate.SimResult, v: ScenarioVerdict) -> bool:
    """Whether the start-up window of the linear-regime run reaches into the stick-to-slide
    transition: the stage velocity there drops below SLIDE_MIN_SPEED of the sliding speed (the
    linearisation about steady sliding no longer describes it)."""
    if lrun.diverged:
        return True
    start, end, _stride, _inc = _identify_window(lin, v.sampled)
    sel = (lrun.t >= start) & (lrun.t <= end)
    if not np.any(sel):
        return True
    vmin = float(np.min(lrun.col("X_dot")[sel]))
    if vmin >= SLIDE_MIN_SPEED * lin.reference.velocity:
        return False
    v.notes.append(
        f"start-up window {start:.4g} … {end:.4g} s: stage velocity down to {vmin:.3g} m/s "
        f"(< {SLIDE_MIN_SPEED:.0%} of the sliding speed {lin.reference.velocity:.3g} m/s), "
        "in the stick-to-slide transition: the roots are identified from the slide experiment"
    )
    return True


def _slide_window(
    sc: Scenario, samp: list[complex]
) -> tuple[float, float, int, list[complex], int]:
    """The window of :func:`slide_experiment`: from the pulse's end, once roots left of
    SLIDE_BAND |Re s1| have decayed by e^-8, until the dominant ones have; the roots judged (the
    usual 3 |Re s1| band) and the pencil order (every root of the SLIDE_BAND band, plus the
    drift)."""
    ts = sc.loop.period
    ref = sc.reference
    dom = samp[0].real
    included = [z for z in samp if z.real >= dom - 3.0 * abs(dom)]
    fitted = [z for z in samp if z.real >= dom - SLIDE_BAND * abs(dom)]
    fast = [z for z in samp if z.real < dom - SLIDE_BAND * abs(dom)]
    wait = 8.0 / abs(fast[0].real) if fast else 0.0
    start = ref.t0 + ref.hold + ref.rise + wait + 10 * ts
    end = start + 8.0 / abs(dom)
    wmax = max(abs(z.imag) for z in included) + abs(dom)
    stride = max(1, int((2 * math.pi / max(wmax, 1e-9)) / (24 * ts)))
    stride = min(stride, max(1, int((end - start) / ts / 400)))
    return start, end, stride, included, len(fitted) + 2


def _identify_window(sc: Scenario, samp: list[complex]) -> tuple[float, float, int, list[complex]]:
    """Start, end and stride of the identification window, and the roots it can observe.

    Roots whose real part lies more than 3 |Re s1| left of the dominant one have died out
    (e^-8) when the window opens; the dominant ones are then observed until they decay to
    e^-8 (3e-4, above the fixed-point floor of the velocity estimate), or, when growing, until
    they have grown 5-fold (inside the firmware ranges).
    The window closes before the reference moves again.
    """
    ts = sc.loop.period
    ref = sc.reference
    start = ref.t0 if ref.kind != "none" else 0.0
    if ref.kind == "rest_to_rest":
        start += ref.duration
    dom = samp[0].real
    thr = dom - 3.0 * max(abs(dom), 1e-9)
    included = [z for z in samp if z.real >= thr]
    fast = [z for z in samp if z.real < thr]
    wait = 8.0 / abs(fast[0].real) if fast and fast[0].real < 0 else 0.0
    start += wait + 10 * ts
    # growth: 5-fold at most, inside the range headroom the simulator gives the quantizer
    span = 8.0 / abs(dom) if dom < -1e-9 else (math.log(5.0) / dom if dom > 1e-9 else 20.0)
    end = min(start + span, sc.sim.duration)
    if ref.kind == "rest_to_rest" and ref.hold > 0:
        end = min(end, ref.t0 + ref.duration + ref.hold)
    wmax = max(abs(z.imag) for z in included) + abs(dom)
    stride = max(1, int((2 * math.pi / max(wmax, 1e-9)) / (24 * ts)))
    stride = min(stride, max(1, int((end - start) / ts / 400)))
    return start, end, stride, included


_DELAY_FIELDS = {
    "pd": ("tau",),
    "pr": ("tau",),
    "fblin_pr": ("tau",),
    "pid_tdf": ("T",),
    "receptance": ("tau_f", "tau_g"),
}


def _rate_equivalent(sc: Scenario) -> Scenario:
    """The analysed loop with every controller delay lengthened by Ts/2, the most an integer
    delay line of round(tau fs) samples can add; closed_loop(sampling_delay=True) then adds the
    computation delay and the ZOH's Ts/2. Its roots show how far the rate alone may move the
    spectrum; a firmware delay other than the analysed one moves it further and fails."""
    p = dict(sc.controller.params)
    for key in _DELAY_FIELDS.get(sc.controller.kind, ()):
        p[key] = p[key] + 0.5 * sc.loop.period
    return dataclasses.replace(sc, controller=dataclasses.replace(sc.controller, params=p))


def _cluster_mean(center: complex, m: int, pool: list[complex]) -> complex | None:
    """Mean of the m roots of `pool` nearest `center` (None if the pool has fewer)."""
    if len(pool) < m:
        return None
    near = sorted(pool, key=lambda z: abs(z - center))[:m]
    return complex(np.mean(near))


# ----------------------------------------------------------------------------- main
def verify_scenario(
    sc: Scenario, *, expect: str | None = None, on_step: Callable[[str], None] | None = None
) -> ScenarioVerdict:
    """Run (a)–(e) for one closed-loop scenario; see the module docstring.

    ``on_step(text)``, if given, is called as each long step starts (for progress displays)."""
    t_wall = time.perf_counter()
    step = on_step or (lambda _text: None)
    prov = ""
    if sc.provenance is not None:
        prov = f"{sc.provenance.paper}, {sc.provenance.where}".strip(", ")
    v = ScenarioVerdict(sc.name, prov)
    if sc.provenance is not None and sc.provenance.notes:
        v.traces["paper"] = sc.provenance.notes
    if sc.kind != "closed_loop":
        v.expect = "analysis"
        step("continuous spectrum")
        dde = models.closed_loop(sc)
        spec = spectrum.rightmost_roots(dde, count=N_ROOTS)
        v.continuous = [r.value for r in spec.roots]
        v.continuous_mult = [r.multiplicity for r in spec.roots]
        v.checks.append(
            Check(
                "completeness certificate",
                bool(spec.certificate.ok),
                f"argument-principle count {spec.certificate.count} = roots found "
                f"{spec.certificate.found} right of Re s = {spec.certificate.min_re:.4g}",
            )
        )
        v.notes.append("bare DDE: analysis only (no plant to simulate)")
        v.wall_s = time.perf_counter() - t_wall
        return v

    # The one firmware configuration: what the header holds, what the simulator runs and what
    # the sampled model analyses (data flows quantize -> {simulate, sampled}, never back).
    v.expect = expect or sc.verify.expect
    v.traces["output"] = output_quantity(sc)
    step("quantize")
    cfg = quantize(sc)
    v.quantization = {
        "gains": {
            k: {
                "value": g.value,
                "quantized": g.physical_quantized,
                "rel_err": g.rel_err,
                "physical": g.physical,
                "unit": g.unit,
            }
            for k, g in cfg.gains.items()
        },
        "delays": {k: d.to_dict() for k, d in cfg.delays.items()},
    }

    # (a) continuous, and the rate-equivalent continuous loop for the bound
    step("continuous spectra")
    spec_c = spectrum.rightmost_roots(models.closed_loop(sc), count=N_ROOTS)
    v.continuous = [r.value for r in spec_c.roots]
    v.continuous_mult = [r.multiplicity for r in spec_c.roots]
    spec_e = spectrum.rightmost_roots(
        models.closed_loop(_rate_equivalent(sc), sampling_delay=True), count=N_ROOTS + 4
    )
    v.equivalent = [r.value for r in spec_e.roots]

    # (b) sampled, with the firmware's gains and delays
    step("sampled spectrum")
    spec_s = sampled.sampled_spectrum(sc, cfg, count=N_ROOTS + 4)
    v.sampled = [r.value for r in spec_s.roots]
    samp_all = [r.value for r in spec_s.roots for _ in range(r.multiplicity)]
    # timing margins of the loop as implemented, next to its roots
    if spec_s.stable:
        mg = timing.margins(sc, cfg)
        if not mg.note:  # else not computed (a delay line beyond the dense analysis)
            v.jitter_margin, v.delay_margin = mg.jitter, mg.delay
        v.margins = mg.as_dict()
    eq_all = [r.value for r in spec_e.roots for _ in range(r.multiplicity)]

    # sampled vs continuous within the rate-derived bound; an m-fold continuous root is
    # compared through the mean of the m nearest sampled (and equivalent) roots, since any
    # perturbation splits it by O(eps^(1/m)) while the cluster mean moves by O(eps).
    rows = []
    dom_re = v.continuous[0].real
    for pc, m in zip(v.continuous, v.continuous_mult, strict=True):
        if pc.real < dom_re - 0.5 * abs(dom_re) - 1e-9:
            continue  # judge the dominant part of the spectrum
        ps = _cluster_mean(pc, m, samp_all)
        pe = _cluster_mean(pc, m, eq_all)
        if ps is None or pe is None:
            rows.append((math.inf, 0.0, pc, ps, m))
            continue
        bound = BOUND_FACTOR * abs(pe - pc) + 0.005 * abs(pc)
        rows.append((abs(ps - pc), bound, pc, ps, m))
    ok = bool(rows) and all(d <= b for d, b, *_ in rows)
    detail = "; ".join(
        f"{_fmt(pc)}{f' (x{m}, cluster mean)' if m > 1 else ''} -> {_fmt(ps)}: "
        f"|Δ| {d:.3g} ≤ {b:.3g}"
        for d, b, pc, ps, m in rows
    )
    v.checks.append(Check("sampled vs continuous (rate-derived bound)", ok, detail))

    # (c) the scenario run; (c, d) the linear-regime run, whose dominant roots are identified
    step("firmware run")
    run = simulate.simulate(sc, cfg)
    lin = linear_regime(sc)
    cfg_lin = quantize(lin)
    step("linear-regime run")
    lrun = simulate.simulate(lin, cfg_lin)
    ident_sc, ident_cfg, ident_run = lin, cfg_lin, lrun
    if _on_slide(sc) and v.sampled and v.sampled[0].real < 0 and _startup_sticks(lin, lrun, v):
        step("slide experiment")
        ident_sc, ranges = slide_experiment(sc, v.sampled)
        ident_cfg = quantize(ident_sc, ranges)
        ident_run = simulate.simulate(ident_sc, ident_cfg)
        v.traces["slide"] = ident_run
    step("identification")
    if ident_run.diverged:
        v.checks.append(Check("linear-regime run", False, f"simulation {ident_run.status}"))
    else:
        _identify_and_compare(v, ident_sc, ident_run, ident_cfg)

    # (e) settling time against the linear prediction of the same response, or the nonlinear
    # behaviour the paper predicts
    expect = v.expect
    step("settling" if expect in ("settle", "non_robust") else expect.replace("_", " "))
    if expect in ("settle", "non_robust"):
        _settling(v, sc, run, cfg, lin, lrun, cfg_lin)
    else:
        _nonlinear(v, sc, run, cfg, expect, step)
    if sc.controller.kind == "receptance":
        step("Nyquist")
        _robustness(v, sc, expect)
    step("stability chart")
    _chart(v, sc)
    v.traces["run"] = run
    v.traces["lin"] = lrun
    v.wall_s = time.perf_counter() - t_wall
    return v


def _window_data(sc: Scenario, col, ref: np.ndarray, sel: np.ndarray) -> np.ndarray:
    """The identification channels: every plant state (the linearising output h for the
    flexible joint, which carries every mode of the z loop), minus the ramp for a ramp."""
    names = simulate.state_names(sc.plant.model, len(sc.initial.q))
    if sc.plant.model == "flexible_joint":
        ys = (col("theta1") + col("theta2"))[sel][:, None]
    else:
        ys = np.column_stack([col(n) for n in names])[sel]
    if sc.reference.kind == "ramp":
        ys = ys - np.outer(ref[sel], [1.0 if n == names[0] else 0.0 for n in names])
    return ys


def _pencil(ts: np.ndarray, ys: np.ndarray, order: int, stride: int, dom: float) -> list[complex]:
    scale = np.max(np.abs(ys - ys[-1]), axis=0)
    scale[scale == 0] = 1.0
    got = identify.dominant_roots(ts, ys / scale, order=order, stride=stride, min_amplitude=1e-6)
    return [r.s for r in got if abs(r.s) > 1e-6 * max(1.0, abs(dom))]


def _window_note(
    sc: Scenario, res: simulate.SimResult, start: float, end: float, sel: np.ndarray
) -> str:
    """Where the identification looks. For a friction stage on a ramp, also the stage's velocity
    there: the sampled model is the loop linearised about steady sliding (Gupta Eqs. 5-9), so a
    window in which the velocity strays far from the sliding speed is not in its regime."""
    text = f"identification window {start:.4g} … {end:.4g} s"
    if sc.plant.model == "motion_stage" and sc.reference.kind == "ramp":
        xd = res.col("X_dot")[sel]
        text += (
            f": stage velocity {float(np.min(xd)):.3g} … {float(np.max(xd)):.3g} m/s there "
            f"(steady sliding at {sc.reference.velocity:.3g} m/s, about which the sampled model "
            "is linearised)"
        )
    return text


def _identify_and_compare(
    v: ScenarioVerdict, sc: Scenario, res: simulate.SimResult, cfg: FirmwareConfig
) -> None:
    """Identify the dominant roots from the firmware's linear-regime response and compare them
    with the sampled model's. The same identification is first run on the sampled model's own
    predicted response (noise-free, exact): the roots it recovers to 0.25 % are the ones this
    experiment observes, and only those are judged (a root the experiment barely excites
    cannot be identified from any data and says nothing about the firmware)."""
    samp = list(v.sampled)
    if not samp:
        return
    if _on_slide(sc) and sc.reference.rise > 0:
        start, end, stride, included, order = _slide_window(sc, samp)
        v.notes.append(
            f"slide experiment: {sc.reference.hold:.4g} s of sliding, then the ramp speeds up "
            f"by {sc.reference.amplitude / sc.reference.rise:.3g} m/s for "
            f"{sc.reference.rise:.4g} s (position full scale {cfg.scales.pos[0]:g} m)"
        )
    else:
        start, end, stride, included = _identify_window(sc, samp)
        order = len(included) + (2 if sc.reference.kind == "ramp" else 1)
    dom = samp[0].real
    t = res.t
    sel = (t >= start) & (t <= end)
    if sel.sum() < 50:
        v.checks.append(Check("identification window", False, f"only {sel.sum()} samples"))
        return
    v.traces["identification_window"] = (start, end)
    v.notes.append(_window_note(sc, res, start, end, sel))
    ident = _pencil(t[sel], _window_data(sc, res.col, res.col("ref"), sel), order, stride, dom)
    v.identified = ident
    targets = _targets(v, included)
    observable = targets
    try:
        pred = sampled.predict(sc, cfg)
        psel = (pred.t >= start) & (pred.t <= end)
        sn = simulate.state_names(sc.plant.model, len(sc.initial.q))
        pid = _pencil(
            pred.t[psel],
            _window_data(sc, lambda n: pred.x[:, sn.index(n)], pred.ref, psel),
            order,
            stride,
            dom,
        )
        observable = [g for g in targets if _target_ok(g, _estimate(g, pid), OBS_RTOL)]
        missed = [g for g in targets if g not in observable]
        if missed:
            v.notes.append(
                "not observable in this experiment (not recovered from the exact linear "
                "prediction either): " + ", ".join(_gfmt(g) for g in missed)
            )
    except TauctlError as exc:
        v.notes.append(f"identification not calibrated on the prediction: {exc}")
    if not observable:
        v.checks.append(Check("identified vs sampled roots", False, "no observable root"))
        return
    rows = [(g, _estimate(g, ident)) for g in observable]
    detail = "; ".join(f"{_gfmt(g)} vs {_fmt(q)}" for g, q in rows)
    if sc.verify.expect == "stick_slip":
        # Started from rest, a loop on the unstable side of a friction Hopf point slips into
        # stick-slip within its first oscillation: there is no linear-regime window to judge.
        v.notes.append(
            "stick-slip scenario: identification reported, not judged (the response leaves the "
            "linear regime at once): " + detail
        )
        return
    ok = all(_target_ok(g, q, ROOT_RTOL) for g, q in rows)
    v.checks.append(
        Check(
            f"identified vs sampled roots (±{ROOT_RTOL:.0%} re and im, linear regime)", ok, detail
        )
    )


def _targets(v: ScenarioVerdict, included: list[complex]) -> list[tuple[complex, ...]]:
    """The roots to identify, as groups: one root each, except the roots an m-fold continuous
    root splits into under sampling, which form one group judged by its mean (the split itself
    is O(eps^(1/m)) and ill-conditioned; the mean is not)."""
    used: list[complex] = []
    groups: list[tuple[complex, ...]] = []
    for pc, m in zip(v.continuous, v.continuous_mult, strict=True):
        if m < 2:
            continue
        near = sorted(included, key=lambda z: abs(z - pc))[:m]
        if len(near) == m and all(abs(z - pc) <= 0.5 * abs(pc) for z in near):
            groups.append(tuple(near))
            used.extend(near)
    singles = [(z,) for z in included if z not in used]
    return singles + groups


def _estimate(group: tuple[complex, ...], ident: list[complex]) -> complex | None:
    """The identified counterpart of a group: the nearest root, or the mean of the m nearest."""
    return _cluster_mean(complex(np.mean(group)), len(group), ident)


def _target_ok(group: tuple[complex, ...], q: complex | None, rtol: float) -> bool:
    if q is None:
        return False
    p = complex(np.mean(group))
    scale_im = abs(p.imag) if abs(p.imag) > 1e-9 * abs(p) else abs(p)
    return abs(q.real - p.real) <= rtol * abs(p.real) + 1e-12 and abs(q.imag - p.imag) <= (
        rtol * scale_im + 1e-9
    )


def _gfmt(group: tuple[complex, ...]) -> str:
    if len(group) == 1:
        return _fmt(group[0])
    members = ", ".join(_fmt(z) for z in group)
    return f"mean of {len(group)} ({members}) = {_fmt(complex(np.mean(group)))}"


def _settle_pair(v: ScenarioVerdict, sc: Scenario, res: simulate.SimResult, pred) -> dict:
    """Settling (and rise) time of the simulated and the predicted response, same definition."""
    t, y = _response_signal(sc, res)
    sn = simulate.state_names(sc.plant.model, len(sc.initial.q))
    yp = _output(sc, lambda name: pred.x[:, sn.index(name)], pred.ref)
    tp = pred.t
    ref = sc.reference
    t0 = ref.t0 if ref.kind != "none" else 0.0
    if ref.kind == "rest_to_rest" and ref.hold > 0:
        # judge the outbound move only: the window closes when the return move starts
        t_end = ref.t0 + ref.duration + ref.hold
        t, y = t[t < t_end], y[t < t_end]
        tp, yp = tp[tp < t_end], yp[tp < t_end]
    kw: dict[str, Any] = {"t0": t0}
    y0 = float(yp[np.searchsorted(tp, t0)])
    if ref.kind in ("step", "rest_to_rest"):
        kw.update(initial=y0, final=float(ref.amplitude))
    elif ref.kind == "none":
        kw.update(initial=y0, final=0.0)
    elif ref.kind == "ramp" and ref.hold > 0 and ref.amplitude != 0:
        # the step on the slide: settling of the tracking error from just after the step
        t_step = ref.t0 + ref.hold
        kw["t0"] = t_step
        k = int(np.searchsorted(tp, t_step))
        kw.update(initial=float(yp[k]), final=float(yp[-1]))
    else:
        # ramp / square: the tracking error's band is 2 % of its largest predicted excursion
        fin = float(yp[-1])
        kw.update(initial=fin + float(np.max(np.abs(yp - fin))), final=fin)
    # A band narrower than the sensor can resolve cannot be met by any loop: widen it to two
    # encoder counts.
    band, widened = 0.02, False
    cpr = sc.sensor.encoder_cpr
    if cpr > 0 and "final" in kw:
        res_u = (2 * math.pi if sc.plant.model in ("flexible_joint", "two_link_arm") else 1.0) / cpr
        span = abs(kw["final"] - kw["initial"])
        if span > 0 and 2 * res_u / span > band:
            band, widened = 2 * res_u / span, True
    kw["band"] = band
    out = {"t": t, "y": y, "tp": tp, "yp": yp, "band": band, "widened": widened}
    out.update({k: kw[k] for k in ("t0", "initial", "final") if k in kw})  # for the report
    out["ts_p"] = identify.settling_time(tp, yp, **kw)
    out["ts_s"] = identify.settling_time(t, y, **kw)
    if ref.kind == "step":
        out["tr_p"] = identify.rise_time(tp, yp, initial=kw["initial"], final=kw["final"])
        out["tr_s"] = identify.rise_time(t, y, initial=kw["initial"], final=kw["final"])
    return out


def _settling(v, sc, run, cfg, lin, lrun, cfg_lin) -> None:
    """Settling time against the linear prediction. The scenario run is judged when it stays in
    the linear regime (no output saturation, a sensor fine enough for the 2 % band); otherwise
    the linear-regime run is judged and the scenario run's numbers are reported beside it."""
    t, y = _response_signal(sc, run)
    v.traces["y"] = (t, y)
    stable_pred = all(z.real < 0 for z in v.sampled)
    if run.diverged:
        v.checks.append(
            Check(
                "scenario run",
                not stable_pred,
                f"simulation {run.status} at t = {run.t_end:.4g} s (sampled loop "
                f"{'stable' if stable_pred else 'unstable'})",
            )
        )
        return
    if not stable_pred:
        v.notes.append("sampled loop unstable: no settling time; see the nonlinear checks")
        return
    try:
        pred = sampled.predict(sc, cfg)
        sp = _settle_pair(v, sc, run, pred)
    except TauctlError as exc:
        v.checks.append(Check("linear prediction", False, f"unavailable: {exc}"))
        return
    v.traces["pred"] = (sp["tp"], sp["yp"])
    v.traces["scenario"] = sp
    v.settling_pred, v.settling_sim = sp["ts_p"], sp["ts_s"]
    v.rise_pred, v.rise_sim = sp.get("tr_p"), sp.get("tr_s")
    saturated = bool(np.any(run.col("status").astype(np.int64) & 0x1))
    reasons = []
    if saturated:
        reasons.append("the actuator command saturated")
    sliding_lost = False
    if sc.reference.kind == "ramp" and sc.plant.model == "motion_stage":
        vmin = float(np.min(run.col("X_dot")))
        if vmin <= 0.0 < sc.reference.velocity:
            # LuGre: the linear model holds about steady sliding only; a velocity reversal
            # means the stage stuck (Gupta Eqs. 5-9), and no amplitude scaling avoids it.
            sliding_lost = True
            reasons.append(f"the stage velocity reverses (min {vmin:.3g} m/s): stick, not slide")
    if sp["widened"]:
        reasons.append(f"the encoder resolves only {sp['band']:.2%} of the response")
    judged, which = sp, "scenario run"
    if reasons:
        v.notes.append(
            f"scenario run outside the linear regime ({'; '.join(reasons)}): settling "
            f"{sp['ts_s']:.4g} s simulated vs {sp['ts_p']:.4g} s predicted "
            f"({sp['band']:.2%} band), reported, not judged"
        )
        if sliding_lost:
            t_step = lin.reference.t0 + lin.reference.hold
            after = lrun.t >= t_step
            vmin_step = float(np.min(lrun.col("X_dot")[after])) if np.any(after) else 0.0
            if not (lin.reference.hold > 0 and vmin_step > 0.0):
                v.settling_sim = v.settling_pred = None  # reported in the note, not judged
                v.notes.append(
                    "settling not judged: the start-up leaves the sliding regime the linear "
                    "model describes, and the step on the slide did not stay sliding either"
                )
                return
            v.notes.append(
                f"linear-regime experiment: a {lin.reference.amplitude:.3g} m step on the slide "
                f"at t = {t_step:.3g} s (velocity stays >= {vmin_step:.3g} m/s)"
            )
        try:
            judged = _settle_pair(v, lin, lrun, sampled.predict(lin, cfg_lin))
        except TauctlError as exc:
            v.checks.append(Check("linear prediction (linear regime)", False, f"{exc}"))
            return
        which = "linear-regime run"
        v.notes.append("the linear-regime run's settling time is judged instead")
    v.traces["judged"] = dict(judged, which=which)
    ts_s, ts_p = judged["ts_s"], judged["ts_p"]
    v.settling_sim, v.settling_pred = ts_s, ts_p
    ok = math.isfinite(ts_p) and abs(ts_s - ts_p) <= SETTLING_RTOL * ts_p
    v.checks.append(
        Check(
            f"settling time ({judged['band']:.2%} band) within {SETTLING_RTOL:.0%} of the "
            f"linear prediction ({which})",
            ok,
            f"simulated {ts_s:.5g} s, predicted {ts_p:.5g} s",
        )
    )


MS_RTOL = 0.01  # the papers print gains to 3-4 digits; that alone moves Ms by up to ~0.4 %


def _robustness(v: ScenarioVerdict, sc: Scenario, expect: str) -> None:
    """Nyquist of the receptance loop gain (Araujo Eq. 11) and its sensitivity peak Ms =
    1 / min |1 + L(jw)| against the design's prescribed Ms (Eq. 12)."""
    from .receptance import StateSpaceReceptance, loop_gain, nyquist_metrics

    rec = StateSpaceReceptance.from_plant(models.linear_plant(sc))
    p = sc.controller.params
    w = np.concatenate([[0.0], np.logspace(-2, 3.5, 20000)])
    L = loop_gain(rec.hb_grid(w), w, np.asarray(p["f"]), np.asarray(p["g"]), p["tau_f"], p["tau_g"])
    dist, _cross = nyquist_metrics(L)
    ms = 1.0 / dist
    v.traces["nyquist"] = (L, sc.verify.ms_max)
    v.notes.append(f"Nyquist: min |1 + L(jw)| = {dist:.4g}, Ms = {ms:.4g}")
    ms_max = sc.verify.ms_max
    if ms_max <= 0:
        return
    if expect == "non_robust":
        v.checks.append(
            Check(
                f"non-robust as the paper reports: Ms above the prescribed {ms_max:g}",
                ms > ms_max * (1 + MS_RTOL),
                f"Ms = {ms:.4g}",
            )
        )
    elif expect == "settle":
        v.checks.append(
            Check(
                f"robust: Ms within {MS_RTOL:.0%} of the prescribed {ms_max:g} or below",
                ms <= ms_max * (1 + MS_RTOL),
                f"Ms = {ms:.4g}",
            )
        )


def _chart(v: ScenarioVerdict, sc: Scenario) -> None:
    """The paper's stability chart around the operating point (dimensionless), for the report."""
    from . import charts

    try:
        p, c = sc.plant.params, sc.controller.params
        if sc.controller.kind == "pd" and sc.plant.model == "two_mass":
            tau = c["tau"]
            alpha, mu = tau * math.sqrt(p["k"] / p["m2"]), p["m2"] / p["m1"]
            op = (c["kp"] * tau**2 / p["m1"], c["kd"] * tau / p["m1"])
            ch = charts.pd_chart(alpha, mu, kp_range=(-0.25, 1.0), kd_range=(-0.5, 2.5), n=61)
        elif sc.controller.kind == "pid_tdf" and sc.plant.model == "motion_stage":
            mt = p["mt"]
            w0 = math.sqrt(c["kp"] / mt)  # kp* = mt w0^2 (Gupta Eq. 10)
            plant = charts.PidTdfPlant(zeta=c["kd"] / (2 * mt * w0), ki=c["ki"] / (mt * w0**3))
            op = (c["T"] * w0, c["K0"] / (mt * w0**2))
            ch = charts.pid_tdf_chart(plant, T_range=(0.0, 6.0), K0_range=(0.0, 1.2), n=61)
        else:
            return
    except TauctlError as exc:
        v.notes.append(f"stability chart not drawn: {exc}")
        return
    v.traces["chart"] = (ch, op)


def _late_amplitude(t: np.ndarray, y: np.ndarray, frac: float = 0.25) -> float:
    """Half the peak-to-peak of y over the last `frac` of the run."""
    sel = t >= t[-1] - frac * (t[-1] - t[0])
    return float(0.5 * (np.max(y[sel]) - np.min(y[sel])))


def _sampled_kp_cr(sc: Scenario, cfg: FirmwareConfig, kp_guess: float) -> float:
    """Critical proportional gain of the sampled loop (rightmost root on the imaginary axis),
    other gains and the delays as the firmware has them."""
    from scipy.optimize import brentq

    gains, delays = cfg.physical_gains(), cfg.delay_samples()

    def absc(kp: float) -> float:
        loop = sampled.sampled_loop(sc, {**gains, "kp": kp}, delays)
        return sampled.loop_spectrum(loop, count=2).roots[0].re

    lo, hi = 0.8 * kp_guess, 1.25 * kp_guess
    return float(brentq(absc, lo, hi, xtol=1e-9 * kp_guess, rtol=1e-12))


def _hopf_check(
    v: ScenarioVerdict, sc: Scenario, run, cfg: FirmwareConfig, t, y, step: Callable[[str], None]
) -> None:
    """Limit-cycle amplitude of the saturated PD against the Hopf analysis (Szaksz–Stepan
    Eqs. 44-49), at the same distance past the critical gain of the loop as implemented."""
    from .hopf import PdPhysical, pd_hopf_amplitude

    p, c = sc.plant.params, sc.controller.params
    phys = PdPhysical(p["m1"], p["m2"], p["k"], c["tau"], c["kd"], c["Q"])
    hop = phys.hopf()
    h = hop["dimensionless"]
    to_dl = c["tau"] ** 2 / p["m1"]
    kp_fw = float(cfg.physical_gains()["kp"])
    kpcr_s = _sampled_kp_cr(sc, cfg, hop["Kp_cr"])
    a_paper = float(phys.amplitude(kp_fw)[0])
    h_s = dataclasses.replace(h, kp_cr=kpcr_s * to_dl)
    a_pred = float(pd_hopf_amplitude(h_s, kp_fw * to_dl)[0])
    a_sim = _late_amplitude(t, y)
    err = abs(a_sim - a_pred) / a_pred if a_pred > 0 else math.inf
    v.notes.append(
        f"Hopf: continuous Kp_cr = {hop['Kp_cr']:.6g} N/m, sampled-loop Kp_cr = {kpcr_s:.6g} N/m "
        f"({kpcr_s / hop['Kp_cr'] - 1:+.3%}); Kp = {kp_fw:.6g} N/m = {kp_fw / kpcr_s:.5f} x the "
        f"sampled Kp_cr. Amplitude of Eq. (48) at the paper's Kp_cr: {a_paper:.5g} m; at the "
        f"sampled Kp_cr: {a_pred:.5g} m."
    )
    v.checks.append(
        Check(
            "limit-cycle amplitude vs Hopf prediction (Szaksz–Stepan Eq. 48), within 2 %",
            (not run.diverged) and err <= 0.02,
            f"A1 simulated {a_sim:.5g} m, predicted {a_pred:.5g} m ({err:.2%}) at "
            f"Kp/Kp_cr = {kp_fw / kpcr_s:.5f}",
        )
    )
    v.traces["hopf"] = (a_sim, a_pred)
    # How the gap grows with kp: the same comparison further past the bifurcation.
    sweep = []
    for k, f in enumerate(HOPF_SWEEP, start=1):
        step(f"Hopf gap vs kp {k}/{len(HOPF_SWEEP)} (Kp/Kp_cr = {f:g})")
        kp = f * kpcr_s
        sc2 = with_controller_params(sc, {"kp": kp})
        cfg2 = quantize(sc2)
        r2 = simulate.simulate(sc2, cfg2)
        t2, y2 = _response_signal(sc, r2)
        a_s = _late_amplitude(t2, y2) if not r2.diverged else math.inf
        a_p = float(pd_hopf_amplitude(h_s, float(cfg2.physical_gains()["kp"]) * to_dl)[0])
        sweep.append((f, a_s, a_p, (a_s - a_p) / a_p))
    v.traces["hopf_sweep"] = sweep
    v.notes.append(
        "Hopf gap vs kp (Kp/Kp_cr: simulated / predicted A1): "
        + "; ".join(
            f"{f:.2f}: {a:.4g} / {b:.4g} m ({e:+.1%})"
            if math.isfinite(a)
            else f"{f:.2f}: the run left the small cycle (diverged) / {b:.4g} m"
            for f, a, b, e in sweep
        )
    )


def _nonlinear(
    v: ScenarioVerdict,
    sc: Scenario,
    run: simulate.SimResult,
    cfg: FirmwareConfig,
    expect: str,
    step: Callable[[str], None],
) -> None:
    t, y = _response_signal(sc, run)
    v.traces["y"] = (t, y)
    unstable_pred = any(z.real > 0 for z in v.sampled)
    if expect == "limit_cycle":
        _hopf_check(v, sc, run, cfg, t, y, step)
        return
    if expect in ("unstable", "stick_slip"):
        # The paper's unstable side: the equilibrium must be unstable in the sampled model and
        # the simulated response must not settle (it grows, saturates or slips).
        a_late = _late_amplitude(t, y, 0.2)
        a_first = float(np.max(np.abs(y[t <= t[0] + 0.2 * (t[-1] - t[0])] - y[-1])))
        settled = (not run.diverged) and a_late < 0.02 * max(a_first, 1e-30)
        v.checks.append(
            Check(
                f"{expect}: sampled loop has a root with Re s > 0",
                unstable_pred,
                f"rightmost sampled root {_fmt(v.sampled[0]) if v.sampled else '—'}",
            )
        )
        v.checks.append(
            Check(
                f"{expect}: the firmware loop does not settle",
                not settled,
                f"late oscillation amplitude {a_late:.4g} vs early {a_first:.4g}"
                + (f"; run {run.status}" if run.diverged else ""),
            )
        )
        return
    raise TauctlError(f"verify.expect: unknown expectation {expect!r}")
