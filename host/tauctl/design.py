"""Fixed-structure design: the gains (and delays) of a scenario's law that maximise the decay rate.

``design(sc, free=..., objective=..., ms_max=..., delay_margin=...)`` minimises the spectral
abscissa alpha(p) = max Re s over the characteristic roots of the closed loop, over the chosen
free parameters p of the scenario's controller, in two models:

1. **Continuous.** The DDE of :func:`tauctl.models.closed_loop`, its rightmost roots from the
   certified engine :func:`tauctl.spectrum.rightmost_roots`. The objective is the *true*
   rightmost root: a cluster that the engine reports as one multiple root (its mean) is resolved
   into its members (contour moments and a Hankel pencil, as the engine does), since near an
   optimum the mean hides a root to its right. The gradient of a simple root s with right and
   left null vectors v, w of Delta(s) is ds/dp = -(w* dDelta/dp v) / (w* Delta'(s) v), with
   dDelta/dp by central differences of the characteristic matrix (exact for the gains, which
   enter affinely; O(h^2 |s|^2) for the delays).
2. **Sampled.** The loop the firmware runs: for each candidate, ``cfg = quantize(sc')`` and the
   eigenvalues of the one-period map of :func:`tauctl.sampled.firmware_loop` (the rightmost
   individual eigenvalue, s = ln|z| / Ts). Integer delays are searched over a window around the
   continuous optimum; at each, the gains are refined from the continuous optimum with the
   eigenvalue gradient y* dPhi/dp x / (y* x) (Phi is affine in every gain, so dPhi/dp is exact).

Constraints: the firmware's formats and ranges (a point the quantizer refuses is infeasible, as
is a delay longer than the line), bounds on the parameters, optionally a sensitivity peak
Ms = 1 / min |1 + L(jw)| <= ms_max on the loop's Nyquist (L broken at the plant input:
1 + L = det Delta_closed / det Delta_open, which is Araujo et al. 2021 Eq. 11 for the receptance
law) and a delay margin >= delay_margin. Constraints enter as an exact penalty after the loop has
been stabilised by the abscissa alone (an unstable point has no meaningful Ms).

Method: BFGS with the weak Wolfe line search of Lewis and Overton (2013), which copes with the
non-smooth optimum where several roots share the largest real part, followed by gradient
sampling (Burke, Lewis and Overton 2005) with shrinking radii: the HANSO scheme that
TDS-STABIL (Michiels) uses for the spectral abscissa of delay systems. Several seeded starts
run in parallel processes; results depend on the seed only. The optimum's active roots (those
within ``active_rtol`` of the abscissa) are reported with their multiplicity.
"""

from __future__ import annotations

import math
import multiprocessing
import os
import re
from collections.abc import Callable, Mapping, Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import scipy.linalg
import scipy.optimize

from .errors import ModelError, QuantizationError, ScenarioError, TauctlError
from .fixed import DELAY_MAX_CAPACITY
from .models import closed_loop
from .numerics import single_thread_blas, union_groups
from .quantize import quantize
from .sampled import firmware_loop, sampled_loop, sampled_spectrum
from .scenario import Scenario, loads, with_controller_params
from .spectrum import disk_moments, ig_eigenvalues, refine_root, rightmost_roots

__all__ = [
    "LAW_PARAMETERS",
    "DEFAULT_FREE",
    "FreeParameter",
    "Design",
    "RootInfo",
    "StartResult",
    "design",
    "parse_free",
    "sampled_abscissa",
    "continuous_abscissa",
    "sensitivity_peak",
    "delay_margin",
    "write_design",
    "design_text",
    "fast_rightmost",
    "pd_design_chart",
]

#: The parameters of each law that a design may free (vectors by index, or all entries by name).
LAW_PARAMETERS: Mapping[str, tuple[str, ...]] = {
    "pd": ("kp", "kd", "tau"),
    "pr": ("kp", "kr", "alpha1", "alpha2", "tau"),
    "fblin_pr": ("kp", "kr", "alpha1", "alpha2", "tau"),
    "fblin_fs": ("beta",),
    "pid_tdf": ("kp", "ki", "kd", "K0", "T"),
    "receptance": ("f", "g", "tau_f", "tau_g"),
}
#: What ``free=None`` frees: the gains, and the law's own delay where it has one (PR's tau, the
#: PID+TDF's T); the receptance delays tau_f / tau_g only when asked.
DEFAULT_FREE: Mapping[str, tuple[str, ...]] = {
    "pd": ("kp", "kd"),
    "pr": ("kr", "tau"),
    "fblin_pr": ("kr", "tau"),
    "fblin_fs": ("beta",),
    "pid_tdf": ("kp", "ki", "kd", "K0", "T"),
    "receptance": ("f", "g"),
}
_DELAYS = ("tau", "T", "tau_f", "tau_g")
_VECTORS = ("beta", "f", "g")
_GAINS_OF = {
    "pd": ("kp", "kd"),
    "pr": ("kp", "kr", "alpha1", "alpha2"),
    "fblin_pr": ("kp", "kr", "alpha1", "alpha2"),
    "fblin_fs": ("beta",),
    "pid_tdf": ("kp", "ki", "kd", "K0"),
    "receptance": ("f", "g"),
}
#: Nyquist grid of the sensitivity peak: the receptance verification's (tauctl.verify), refined
#: around its minimum.
_W_GRID = np.concatenate([[0.0], np.logspace(-2, 3.5, 20000)])
_INF = math.inf
#: What a numerical failure inside an evaluation raises: the point is then infeasible.
_NUMERIC = (TauctlError, np.linalg.LinAlgError, ValueError, FloatingPointError, ZeroDivisionError)


# ------------------------------------------------------------------------------ parameters
@dataclass(frozen=True)
class FreeParameter:
    """One free parameter: controller field ``name`` (entry ``index`` of a vector), its start
    value and bounds in the scenario's units."""

    name: str
    index: int | None
    start: float
    lo: float
    hi: float

    @property
    def label(self) -> str:
        return self.name if self.index is None else f"{self.name}[{self.index}]"

    @property
    def is_delay(self) -> bool:
        return self.name in _DELAYS


def parse_free(sc: Scenario, free: str | Sequence[str] | None) -> list[tuple[str, int | None]]:
    """``"kp,kd"`` / ``["f", "g[1]"]`` -> [(field, index)] for the scenario's law (vectors
    expand to every entry). Raises ScenarioError naming a parameter the law does not have."""
    if sc.kind != "closed_loop" or sc.controller is None:
        raise ScenarioError("scenario", "a closed-loop scenario with a controller to design")
    kind = sc.controller.kind
    if kind not in LAW_PARAMETERS:
        raise ScenarioError("controller.kind", "a law with parameters to design", kind)
    names = DEFAULT_FREE[kind] if free is None else free
    if isinstance(names, str):
        names = [t.strip() for t in names.split(",") if t.strip()]
    if not names:
        raise ScenarioError("--free", "at least one parameter", "")
    out: list[tuple[str, int | None]] = []
    for tok in names:
        m = re.fullmatch(r"([A-Za-z_][A-Za-z0-9_]*)(?:\[(\d+)\])?", str(tok))
        allowed = ", ".join(LAW_PARAMETERS[kind])
        if not m or m.group(1) not in LAW_PARAMETERS[kind]:
            raise ScenarioError("--free", f"parameters of the {kind} law ({allowed})", tok)
        base, idx = m.group(1), m.group(2)
        if base in _VECTORS:
            n = len(sc.controller[base])
            if idx is None:
                out.extend((base, i) for i in range(n))
            elif int(idx) >= n:
                raise ScenarioError("--free", f"an index below {n} for {base}", tok)
            else:
                out.append((base, int(idx)))
        elif idx is not None:
            raise ScenarioError("--free", f"{base} without an index (it is a scalar)", tok)
        else:
            out.append((base, None))
    if len(set(out)) != len(out):
        raise ScenarioError("--free", "each parameter once", ",".join(map(str, names)))
    return out


def _value(sc: Scenario, name: str, index: int | None) -> float:
    v = sc.controller[name]
    return float(v[index] if index is not None else v)


def _line_max(sc: Scenario) -> float:
    """Longest delay [s] a firmware delay line holds at the scenario's rate."""
    comp = int(sc.loop.delay_compensation)
    return (DELAY_MAX_CAPACITY - 1 + comp) / sc.loop.rate


def _free_parameters(
    sc: Scenario,
    free: list[tuple[str, int | None]],
    bounds: Mapping[str, tuple[float, float]] | None,
    within: float | None,
) -> list[FreeParameter]:
    bounds = dict(bounds or {})
    labels = {(n if i is None else f"{n}[{i}]") for n, i in free} | {n for n, _ in free}
    for key in bounds:
        if key not in labels:
            raise ScenarioError(f"--bound {key}", "a free parameter", key)
    if within is not None and not (math.isfinite(within) and within > 1.0):
        raise ScenarioError("--within", "a factor > 1", within)
    out = []
    for name, idx in free:
        x0 = _value(sc, name, idx)
        lo, hi = -_INF, _INF
        if name in _DELAYS:
            lo, hi = 0.0, _line_max(sc)
        if within is not None:
            if x0 == 0.0:
                raise ScenarioError(
                    f"--within ({name})", "a nonzero start value to scale around", x0
                )
            a, b = sorted((x0 / within, x0 * within))
            lo, hi = max(lo, a), min(hi, b)
        label = name if idx is None else f"{name}[{idx}]"
        for key in (label, name):
            if key in bounds:
                a, b = bounds[key]
                if not (math.isfinite(a) or math.isfinite(b)) and a == b:
                    raise ScenarioError(f"--bound {key}", "lo < hi", f"{a}:{b}")
                lo, hi = max(lo, a), min(hi, b)
                break
        if not lo < hi:
            raise ScenarioError(f"bounds of {label}", "an interval lo < hi", f"[{lo:g}, {hi:g}]")
        out.append(FreeParameter(name, idx, x0, lo, hi))
    return out


def _with(sc: Scenario, free: Sequence[FreeParameter], p: np.ndarray) -> Scenario:
    """The scenario with the free parameters set to p (vectors rebuilt entry by entry)."""
    upd: dict[str, object] = {}
    for fp, v in zip(free, p, strict=True):
        if fp.index is None:
            upd[fp.name] = float(v)
        else:
            vec = list(upd.get(fp.name, sc.controller[fp.name]))
            vec[fp.index] = float(v)
            upd[fp.name] = tuple(vec)
    return with_controller_params(sc, upd)


# ------------------------------------------------------------------------------ continuous
def _balance(dde) -> tuple[np.ndarray, np.ndarray]:
    total = np.abs(dde.A0).copy()
    for _, a in dde.delays:
        total = total + np.abs(a)
    if dde.n == 1 or not np.any(total):
        return np.ones(dde.n), np.ones(dde.n)
    _, (scale, _) = scipy.linalg.matrix_balance(total, permute=False, separate=True)
    scale = np.where(scale > 0, scale, 1.0)
    return scale, 1.0 / scale


def _cluster_members(dde, root) -> np.ndarray:
    """The individual roots of a cluster the engine reports as one multiple root."""
    m = int(root.multiplicity)
    c = complex(root.value)
    r = max(4.0 * root.spread, 1e-7 * max(1.0, abs(c)), root.radius * 0.5 if root.radius else 0)
    for _ in range(4):
        try:
            p = disk_moments(dde, c, r, kmax=2 * m - 1)
        except ModelError:
            r *= 1.7
            continue
        if round(p[0].real) != m:
            r *= 0.6
            continue
        h0 = np.array([[p[i + j] for j in range(m)] for i in range(m)])
        h1 = np.array([[p[i + j + 1] for j in range(m)] for i in range(m)])
        try:
            w = scipy.linalg.eigvals(h1, h0)
        except (np.linalg.LinAlgError, ValueError):
            break
        if np.all(np.isfinite(w)):
            return c + r * w
        break
    # fall back on the bound the engine states: every member lies within `spread` of the mean
    return np.array([c + root.spread] + [c] * (m - 1))


@dataclass(frozen=True)
class RootInfo:
    """A characteristic root as the design reports it: value [1/s] and multiplicity."""

    value: complex
    multiplicity: int = 1

    def as_dict(self) -> dict:
        return {"re": self.value.real, "im": self.value.imag, "multiplicity": self.multiplicity}


def continuous_abscissa(sc: Scenario, count: int = 6) -> tuple[float, complex, list[RootInfo]]:
    """(alpha, rightmost individual root, rightmost roots) of the scenario's continuous loop.

    alpha is the real part of the true rightmost root (a reported multiple root's members
    resolved); the roots list keeps the engine's clusters with their multiplicities.
    """
    dde = closed_loop(sc)
    spec = rightmost_roots(dde, count=count, multiple_tol=0.0)
    if not spec.roots:
        raise ModelError("spectrum: no roots found right of the search line")
    best, best_re = complex(spec.roots[0].value), -_INF
    for r in spec.roots:
        if r.re + max(r.spread, 0.0) < best_re:
            continue
        members = _cluster_members(dde, r) if r.multiplicity > 1 else np.array([r.value])
        k = int(np.argmax(members.real))
        if members[k].real > best_re:
            best, best_re = complex(members[k]), float(members[k].real)
    roots = [RootInfo(complex(r.value), int(r.multiplicity)) for r in spec.roots]
    return best_re, best, roots


def _hankel_members(dde, c: complex, r: float, m: int) -> np.ndarray | None:
    """The m roots inside |s - c| < r from the contour moments (Kravanja-Sakurai-Van Barel)."""
    try:
        p = disk_moments(dde, c, r, kmax=2 * m - 1)
    except ModelError:
        return None
    if round(p[0].real) != m or abs(p[0] - m) > 1e-3:
        return None
    if m == 1:
        return np.array([c + r * p[1] / p[0]])
    h0 = np.array([[p[i + j] for j in range(m)] for i in range(m)])
    h1 = np.array([[p[i + j + 1] for j in range(m)] for i in range(m)])
    try:
        w = scipy.linalg.eigvals(h1, h0)
    except (np.linalg.LinAlgError, ValueError):
        return None
    return c + r * w if np.all(np.isfinite(w)) else None


def fast_rightmost(dde, N: int, keep: int = 8) -> np.ndarray:
    """Rightmost roots of a DDE for the optimiser's inner loop (no completeness certificate):
    eigenvalues of the Chebyshev collocation of index N (:func:`tauctl.spectrum.ig_eigenvalues`)
    on the balanced system, each isolated one refined by Newton, each cluster resolved into its
    members by contour moments. Sorted by descending real part."""
    t, _ = _balance(dde)
    bal = dde.similar(np.diag(t))
    lam = ig_eigenvalues(bal, N)
    lam = lam[np.isfinite(lam)]
    lam = lam[np.argsort(-lam.real, kind="stable")][:keep]
    tol = 1e-3 * np.maximum(1.0, np.abs(lam))
    groups = union_groups(
        lam.size,
        (
            (i, j)
            for i in range(lam.size)
            for j in range(i + 1, lam.size)
            if abs(lam[i] - lam[j]) <= max(tol[i], tol[j])
        ),
    )
    out: list[complex] = []
    for grp in groups:
        pts = lam[grp]
        if len(grp) == 1:
            s = refine_root(bal, complex(pts[0]))
            ok = abs(s - pts[0]) <= 1e-2 * max(1.0, abs(pts[0])) and np.isfinite(s)
            out.append(s if ok else complex(pts[0]))
            continue
        c = complex(np.mean(pts))
        r = max(3.0 * float(np.max(np.abs(pts - c))), 1e-6 * max(1.0, abs(c)))
        members = _hankel_members(bal, c, r, len(grp))
        out.extend((members if members is not None else pts).tolist())
    arr = np.array(out, dtype=complex)
    return arr[np.argsort(-arr.real, kind="stable")]


def _ddelta_dp(sc, free, p, i: int, s: complex, scale_vec) -> np.ndarray:
    fp = free[i]
    h = 1e-6 * max(abs(p[i]), 1e-3 * max(abs(fp.start), 1e-12))
    if fp.is_delay:
        h = min(h, 0.5 * p[i]) if p[i] > 0 else h
    pp, pm = p.copy(), p.copy()
    pp[i] += h
    pm[i] -= h
    if fp.is_delay and pm[i] < 0:
        pm[i] = p[i]
        den = h
    else:
        den = 2 * h
    dp = closed_loop(_with(sc, free, pp)).char_matrix(s)
    dm = closed_loop(_with(sc, free, pm)).char_matrix(s)
    d = (dp - dm) / den
    t, ti = scale_vec
    return (ti[:, None] * d) * t[None, :]


def _root_gradient(sc, free, p, s: complex) -> np.ndarray:
    """Re ds/dp for the simple root s of the continuous loop at p (free parameters)."""
    dde = closed_loop(_with(sc, free, p))
    t, ti = _balance(dde)
    d = (ti[:, None] * dde.char_matrix(s)) * t[None, :]
    dd = (ti[:, None] * dde.char_matrix_derivative(s)) * t[None, :]
    u, _, vh = np.linalg.svd(d)
    v = vh.conj()[-1]
    w = u[:, -1]
    den = w.conj() @ dd @ v
    g = np.zeros(len(free))
    if abs(den) == 0.0:
        return g
    for i in range(len(free)):
        g[i] = float((-(w.conj() @ _ddelta_dp(sc, free, p, i, s, (t, ti)) @ v) / den).real)
    return g


# ------------------------------------------------------------------------------ Nyquist
def _open_loop_scenario(sc: Scenario) -> Scenario:
    """The scenario with every gain of its law zero: the loop broken at the plant input."""
    kind = sc.controller.kind
    upd: dict[str, object] = {}
    for name in _GAINS_OF[kind]:
        v = sc.controller[name]
        upd[name] = tuple(0.0 for _ in v) if isinstance(v, (tuple, list)) else 0.0
    return with_controller_params(sc, upd)


def _batched_char(dde, s: np.ndarray, t, ti) -> np.ndarray:
    n = dde.n
    a0 = (ti[:, None] * dde.A0) * t[None, :]
    d = s[:, None, None] * np.eye(n) - a0
    for tau, a in dde.delays:
        ab = (ti[:, None] * a) * t[None, :]
        d = d - np.exp(-s * tau)[:, None, None] * ab
    return d


def _return_difference(sc: Scenario, w: np.ndarray, ol_dde=None, ol_det=None) -> np.ndarray:
    """1 + L(jw) = det Delta_closed(jw) / det Delta_open(jw) (``ol_det``: the open loop's
    determinants on ``w``, which no gain or delay of the law changes)."""
    cl = closed_loop(sc)
    t, ti = _balance(cl)
    s = 1j * np.asarray(w, dtype=float)
    with np.errstate(all="ignore"):
        num = np.linalg.det(_batched_char(cl, s, t, ti))
        if ol_det is None:
            ol = ol_dde if ol_dde is not None else closed_loop(_open_loop_scenario(sc))
            t2, ti2 = _balance(ol)
            ol_det = np.linalg.det(_batched_char(ol, s, t2, ti2))
        return num / ol_det


_OL_CACHE: dict = {}


def _open_det(sc: Scenario, w: np.ndarray):
    """(open-loop DDE, its determinants on w), cached per scenario plant/law/grid."""
    key = (id(sc.plant), sc.controller.kind, w.size, float(w[-1]))
    hit = _OL_CACHE.get(key)
    if hit is None or hit[0] is not sc.plant:
        ol = closed_loop(_open_loop_scenario(sc))
        t, ti = _balance(ol)
        with np.errstate(all="ignore"):
            det = np.linalg.det(_batched_char(ol, 1j * w, t, ti))
        _OL_CACHE.clear()
        _OL_CACHE[key] = hit = (sc.plant, ol, det)
    return hit[1], hit[2]


def _min_rd_gradient(sc, free, p, w: float) -> np.ndarray:
    """d|1 + L(jw)|/dp at fixed w (the peak frequency: Danskin's theorem for the minimum over
    w): |1 + L| Re tr(Delta^-1 dDelta/dp), Delta the closed loop's characteristic matrix."""
    sc2 = _with(sc, free, p)
    cl = closed_loop(sc2)
    t, ti = _balance(cl)
    s = 1j * float(w)
    d = (ti[:, None] * cl.char_matrix(s)) * t[None, :]
    rd = abs(_return_difference(sc2, np.array([w]))[0])
    g = np.zeros(len(free))
    for i in range(len(free)):
        dd = _ddelta_dp(sc, free, p, i, s, (t, ti))
        g[i] = rd * float(np.trace(np.linalg.solve(d, dd)).real)
    return g


def sensitivity_peak(sc: Scenario, grid: np.ndarray | None = None) -> tuple[float, float]:
    """(Ms, w*): the sensitivity peak 1 / min |1 + L(jw)| of the loop broken at the plant input
    and its frequency [rad/s]; the grid minimum (the receptance verification's grid by default)
    refined by a bounded scalar search between its neighbours."""
    w = _W_GRID if grid is None else np.asarray(grid, dtype=float)
    ol, det = _open_det(sc, w)
    rd = np.abs(_return_difference(sc, w, ol, det))
    rd = np.where(np.isfinite(rd), rd, _INF)
    k = int(np.argmin(rd))
    lo, hi = w[max(k - 1, 0)], w[min(k + 1, w.size - 1)]
    best_w, best = float(w[k]), float(rd[k])
    if hi > lo:
        res = scipy.optimize.minimize_scalar(
            lambda x: float(np.abs(_return_difference(sc, np.array([x]), ol))[0]),
            bounds=(lo, hi),
            method="bounded",
            options={"xatol": 1e-9 * max(1.0, hi)},
        )
        if np.isfinite(res.fun) and res.fun < best:
            best_w, best = float(res.x), float(res.fun)
    return (1.0 / best if best > 0 else _INF), best_w


def delay_margin(sc: Scenario, grid: np.ndarray | None = None) -> float:
    """Smallest extra input delay [s] that destabilises the (stable) loop: min over the gain
    crossings |L(jw_c)| = 1 of the phase margin / w_c (inf without a crossing)."""
    w = _W_GRID[1:] if grid is None else np.asarray(grid, dtype=float)
    ol = closed_loop(_open_loop_scenario(sc))

    def lg(x):
        return _return_difference(sc, np.atleast_1d(x), ol) - 1.0

    el = lg(w)
    mag = np.log(np.abs(el))
    ok = np.isfinite(mag)
    idx = np.flatnonzero(ok[:-1] & ok[1:] & (np.sign(mag[:-1]) != np.sign(mag[1:])))
    best = _INF
    for i in idx:
        try:
            wc = scipy.optimize.brentq(
                lambda x: float(np.log(np.abs(lg(x))[0])), w[i], w[i + 1], xtol=1e-12
            )
        except ValueError:
            continue
        ph = float(np.angle(lg(wc)[0]))
        margin = (ph + math.pi) % (2 * math.pi)
        if wc > 0:
            best = min(best, margin / wc)
    return best


# ------------------------------------------------------------------------------ sampled
def _rightmost_eig(phi: np.ndarray, ts: float) -> tuple[float, complex, np.ndarray]:
    z = scipy.linalg.eigvals(phi, check_finite=False)
    with np.errstate(divide="ignore"):
        s = np.log(np.abs(z)) / ts
    k = int(np.argmax(s))
    return float(s[k]), complex(z[k]), z


def sampled_abscissa(sc: Scenario) -> tuple[float, complex]:
    """(alpha_s, z): the rightmost individual eigenvalue of the firmware's one-period map, as
    s = ln|z| / Ts, through the one-way pipeline ``cfg = quantize(sc)`` then
    :func:`tauctl.sampled.firmware_loop` (the loop ``sampled_spectrum(sc, cfg)`` analyses).
    Raises :class:`~tauctl.errors.QuantizationError` where the firmware cannot run ``sc``."""
    with single_thread_blas():
        cfg = quantize(sc)
        loop = firmware_loop(sc, cfg)
        a, z, _ = _rightmost_eig(loop.Phi, loop.Ts)
    return a, z


def _eigvecs(phi: np.ndarray, z: complex) -> tuple[np.ndarray, np.ndarray]:
    """Right and left eigenvectors for the eigenvalue z (inverse iteration)."""
    m = phi.shape[0]
    shift = z * (1 + 1e-13) + 1e-14
    lu = scipy.linalg.lu_factor(phi - shift * np.eye(m), check_finite=False)
    rng = np.random.default_rng(7)
    x = rng.standard_normal(m) + 0j
    y = rng.standard_normal(m) + 0j
    for _ in range(3):
        x = scipy.linalg.lu_solve(lu, x, check_finite=False)
        x /= np.linalg.norm(x)
        y = scipy.linalg.lu_solve(lu, y, trans=2, check_finite=False)
        y /= np.linalg.norm(y)
    return x, y


# ------------------------------------------------------------------------------ optimiser
@dataclass
class _Trace:
    history: list = field(default_factory=list)
    nfev: int = 0


def _line_search(fun, x, f, g, d, trace: _Trace, c1=1e-4, c2=0.5, nmax=40):
    """Weak Wolfe line search with bracketing and bisection (Lewis and Overton 2013)."""
    gd = float(g @ d)
    if not gd < 0:
        return None
    lo, hi, t = 0.0, _INF, 1.0
    best = None
    for _ in range(nmax):
        xt = x + t * d
        ft, gt = fun(xt)
        trace.nfev += 1
        if np.isfinite(ft) and (best is None or ft < best[1]):
            best = (xt, ft, gt)
        if not np.isfinite(ft) or ft > f + c1 * t * gd:
            hi = t
        elif gt is not None and float(gt @ d) < c2 * gd:
            lo = t
        else:
            return xt, ft, gt
        t = 0.5 * (lo + hi) if np.isfinite(hi) else 2.0 * lo
        if np.isfinite(hi) and hi - lo < 1e-15 * max(1.0, hi):
            break
    if best is not None and best[1] < f:
        return best
    return None


def _min_norm(gs: np.ndarray) -> np.ndarray:
    """Smallest-norm element of the convex hull of the rows of gs (a small QP)."""
    k = gs.shape[0]
    if k == 1:
        return gs[0]
    q = gs @ gs.T
    res = scipy.optimize.minimize(
        lambda lam: float(lam @ q @ lam),
        np.full(k, 1.0 / k),
        jac=lambda lam: 2.0 * q @ lam,
        bounds=[(0.0, 1.0)] * k,
        constraints=[
            {"type": "eq", "fun": lambda lam: lam.sum() - 1.0, "jac": lambda lam: np.ones(k)}
        ],
        method="SLSQP",
        options={"ftol": 1e-14, "maxiter": 200},
    )
    lam = np.clip(res.x, 0.0, None)
    lam = lam / lam.sum() if lam.sum() > 0 else np.full(k, 1.0 / k)
    return lam @ gs


def _minimise(
    fun: Callable[[np.ndarray], tuple[float, np.ndarray | None]],
    x0: np.ndarray,
    rng: np.random.Generator,
    *,
    label: str,
    maxit: int = 200,
    gs_radii: Sequence[float] = (1e-4, 1e-6),
    gs_iters: int = 2,
    ftol: float = 1e-6,
    nmax: int = 25,
    stop: float | None = None,
    trace: _Trace,
) -> tuple[np.ndarray, float, np.ndarray | None]:
    """BFGS (weak Wolfe) then gradient sampling, on x (scaled, about unit size)."""
    x = np.array(x0, dtype=float)
    f, g = fun(x)
    trace.nfev += 1
    if not np.isfinite(f) or g is None:
        return x, f, g
    n = x.size
    trace.history.append({"phase": label + ":bfgs", "f": f, "x": x.tolist(), "nfev": trace.nfev})
    gn = float(np.linalg.norm(g))
    h = np.eye(n) * (0.05 / gn if gn > 0 else 1.0)
    recent: list[float] = []
    for _ in range(maxit):
        if stop is not None and f <= stop:
            return x, f, g
        d = -h @ g
        if not float(g @ d) < 0:
            h = np.eye(n) * (0.05 / max(float(np.linalg.norm(g)), 1e-300))
            d = -h @ g
        out = _line_search(fun, x, f, g, d, trace, nmax=nmax)
        if out is None:
            break
        xn, fn, gn_ = out
        if gn_ is None:
            break
        s, y = xn - x, gn_ - g
        sy = float(s @ y)
        df = f - fn
        x, f, g = xn, fn, gn_
        trace.history.append(
            {"phase": label + ":bfgs", "f": f, "x": x.tolist(), "nfev": trace.nfev}
        )
        if sy > 1e-300:
            rho = 1.0 / sy
            v = np.eye(n) - rho * np.outer(s, y)
            h = v @ h @ v.T + rho * np.outer(s, s)
        recent.append(df)
        if np.linalg.norm(s) < 1e-13 * max(1.0, np.linalg.norm(x)):
            break
        if len(recent) >= 5 and sum(recent[-5:]) < ftol * max(1.0, abs(f)):
            break
    # gradient sampling with shrinking radii (Burke, Lewis and Overton 2005)
    for eps in gs_radii:
        for _ in range(gs_iters):
            if stop is not None and f <= stop:
                return x, f, g
            grads = [g]
            for _k in range(2 * n):
                u = rng.standard_normal(n)
                u *= eps * rng.random() ** (1.0 / n) / np.linalg.norm(u)
                fs, gs = fun(x + u * np.maximum(np.abs(x), 1e-3))
                trace.nfev += 1
                if np.isfinite(fs) and gs is not None:
                    grads.append(gs)
            gmin = _min_norm(np.array(grads))
            nrm = float(np.linalg.norm(gmin))
            if nrm <= 1e-10 * max(1.0, abs(f)):
                break
            d = -gmin
            t = eps * max(1.0, float(np.linalg.norm(x))) / nrm
            moved = False
            for _b in range(30):
                xt = x + t * d
                ft, gt = fun(xt)
                trace.nfev += 1
                if np.isfinite(ft) and gt is not None and ft < f - 1e-8 * t * nrm**2:
                    x, f, g = xt, ft, gt
                    moved = True
                    trace.history.append(
                        {
                            "phase": label + f":gs({eps:g})",
                            "f": f,
                            "x": x.tolist(),
                            "nfev": trace.nfev,
                        }
                    )
                    break
                t *= 0.5
            if not moved:
                break
    return x, f, g


# ------------------------------------------------------------------------------ problem
@dataclass
class _Problem:
    sc: Scenario
    free: list[FreeParameter]
    objective: str
    ms_max: float | None
    dm_min: float | None
    scale: np.ndarray
    decay_min: float | None = None
    N: int = 30
    count: int = 6

    def params(self, x: np.ndarray) -> np.ndarray:
        return np.asarray(x) * self.scale

    def feasible(self, p: np.ndarray) -> Scenario | None:
        for fp, v in zip(self.free, p, strict=True):
            if not (fp.lo <= v <= fp.hi) or not math.isfinite(v):
                return None
        sc2 = _with(self.sc, self.free, p)
        try:
            quantize(sc2)
        except (QuantizationError, ScenarioError, ModelError):
            return None
        return sc2

    # ---- continuous objective pieces
    def alpha(self, x: np.ndarray) -> tuple[float, np.ndarray | None]:
        """True rightmost root of the continuous loop (fast path) and its gradient in x."""
        p = self.params(x)
        sc2 = self.feasible(p)
        if sc2 is None:
            return _INF, None
        try:
            roots = fast_rightmost(closed_loop(sc2), self.N)
            if roots.size == 0:
                return _INF, None
            s = complex(roots[0])
            g = _root_gradient(self.sc, self.free, p, s) * self.scale
        except _NUMERIC:
            return _INF, None
        if not np.all(np.isfinite(g)):
            return _INF, None
        return float(s.real), g

    def certified_alpha(self, x: np.ndarray) -> float:
        sc2 = self.feasible(self.params(x))
        if sc2 is None:
            return _INF
        try:
            return continuous_abscissa(sc2, self.count)[0]
        except _NUMERIC:
            return _INF

    def violation(self, x: np.ndarray) -> tuple[float, np.ndarray]:
        """Sum of the relative constraint violations (>= 0) and its gradient in x: analytic for
        Ms (the derivative of |1 + L| at the peak frequency), central differences for the delay
        margin."""
        p = self.params(x)
        sc2 = _with(self.sc, self.free, p)
        v, g = 0.0, np.zeros(x.size)
        if self.ms_max is not None:
            target = self.ms_max * (1.0 - 1e-4)
            ms, w = sensitivity_peak(sc2)
            if not np.isfinite(ms):
                v += 1.0
            elif ms > target:
                v += 1.0 - target / ms
                g += -target * _min_rd_gradient(self.sc, self.free, p, w) * self.scale
        if self.dm_min is not None:
            goal = self.dm_min * (1.0 + 1e-4)

            def dv(xx):
                dm = delay_margin(_with(self.sc, self.free, self.params(xx)))
                return max(0.0, 1.0 - dm / goal)

            v0 = dv(x)
            if v0 > 0:
                v += v0
                for i in range(x.size):
                    h = 1e-6 * max(1.0, abs(x[i]))
                    e = np.zeros(x.size)
                    e[i] = h
                    g[i] += (dv(x + e) - dv(x - e)) / (2 * h)
        return v, g

    def ms_objective(self, x: np.ndarray) -> tuple[float, np.ndarray | None]:
        p = self.params(x)
        sc2 = self.feasible(p)
        if sc2 is None:
            return _INF, None
        ms, w = sensitivity_peak(sc2)
        if not np.isfinite(ms):
            return _INF, None
        g = -(ms**2) * _min_rd_gradient(self.sc, self.free, p, w) * self.scale
        if not np.all(np.isfinite(g)):
            return _INF, None
        return ms, g

    def penalised(self, rho: float, margin: float):
        """Stage 2: stable points only (alpha < -margin); objective + rho * violation."""

        def fun(x):
            try:
                return body(x)
            except _NUMERIC:
                return _INF, None

        def body(x):
            a, ga = self.alpha(x)
            if not np.isfinite(a) or a >= -margin:
                return _INF, None
            if self.objective == "robust":
                f, g = self.ms_objective(x)
                if not np.isfinite(f):
                    return _INF, None
                if self.decay_min is not None and a > -self.decay_min * (1 + 1e-4):
                    sc_ = max(1.0, self.decay_min)
                    f = f + rho * (a + self.decay_min * (1 + 1e-4)) / sc_
                    g = g + rho * ga / sc_
            else:
                f, g = a, ga
            if self.ms_max is None and self.dm_min is None:
                return f, g
            v, gv = self.violation(x)
            return f + rho * v, g + rho * gv

        return fun


_WORK: _Problem | None = None


@dataclass(frozen=True)
class StartResult:
    """One start of the continuous optimisation: where it began, where it ended."""

    index: int
    start: tuple[float, ...]
    params: tuple[float, ...]
    abscissa: float
    objective: float
    violation: float
    nfev: int
    history: tuple[dict, ...]

    def as_dict(self, labels: Sequence[str]) -> dict:
        return {
            "index": self.index,
            "start": dict(zip(labels, self.start, strict=True)),
            "params": dict(zip(labels, self.params, strict=True)),
            "abscissa": self.abscissa,
            "objective": self.objective,
            "violation": self.violation,
            "nfev": self.nfev,
            "history": list(self.history),
        }


def _run_start(args: tuple[int, list[float], int]) -> StartResult:
    index, x0, seed = args
    pb = _WORK
    assert pb is not None
    rng = np.random.default_rng([seed, index])
    with single_thread_blas():
        for _attempt in range(3):
            x = np.array(x0)
            trace = _Trace()
            # stage 1: the abscissa alone (stabilise first)
            x, a, _ = _minimise(pb.alpha, x, rng, label="abscissa", trace=trace)
            f = a
            viol = 0.0
            constrained = pb.ms_max is not None or pb.dm_min is not None
            if np.isfinite(a) and a < 0 and (constrained or pb.objective == "robust"):
                margin = 1e-6 * max(1.0, abs(a))
                rho = 100.0 * max(1.0, abs(a))
                for _round in range(4):
                    fun = pb.penalised(rho, margin)
                    x, f, _ = _minimise(fun, x, rng, label=f"constrained(rho={rho:g})", trace=trace)
                    viol = pb.violation(x)[0] if constrained else 0.0
                    if pb.decay_min is not None:
                        viol += max(0.0, pb.alpha(x)[0] + pb.decay_min) / pb.decay_min
                    if viol <= 1e-9:
                        break
                    rho *= 10.0
                a = pb.alpha(x)[0]
            if not np.isfinite(a):
                break
            # the certified engine at the start's end point: the fast path must agree
            a_cert = pb.certified_alpha(x)
            if abs(a_cert - a) <= 1e-3 * max(1.0, abs(a)):
                a = a_cert
                break
            pb.N = int(math.ceil(pb.N * 1.6))
        else:
            a = a_cert
    p = pb.params(x)
    return StartResult(
        index,
        tuple(float(v) for v in pb.params(np.array(x0))),
        tuple(float(v) for v in p),
        float(a),
        float(f),
        float(viol),
        trace.nfev,
        tuple(
            dict(h, params=[float(v) for v in pb.params(np.array(h["x"]))]) for h in trace.history
        ),
    )


def _sampled_refine(args: tuple[tuple[int, ...], list[float], int]) -> dict:
    """Gains refined on the firmware's sampled loop at fixed integer delays."""
    delays, p0, seed = args
    pb = _WORK
    assert pb is not None
    rate = pb.sc.loop.rate
    didx = [i for i, fp in enumerate(pb.free) if fp.is_delay]
    gidx = [i for i, fp in enumerate(pb.free) if not fp.is_delay]
    base = np.array(p0, dtype=float)
    for i, nsamp in zip(didx, delays, strict=True):
        base[i] = nsamp / rate
    trace = _Trace()
    constrained = pb.ms_max is not None or pb.dm_min is not None

    with single_thread_blas():
        sc_d = _with(pb.sc, pb.free, base)
        try:
            cfg0 = quantize(sc_d)
        except (QuantizationError, ScenarioError, ModelError):
            return {"delays": list(delays), "abscissa": _INF, "params": base.tolist(), "nfev": 0}
        nd = cfg0.delay_samples()
        # Phi is affine in each free gain at fixed delays: its partial derivatives, once
        gains0 = cfg0.physical_gains()

        def phi_of(gains):
            return sampled_loop(sc_d, gains, nd).Phi

        dphi = []
        for i in gidx:
            fp = pb.free[i]
            gp, gm = dict(gains0), dict(gains0)
            v = gains0[fp.name]
            h = max(abs(v[fp.index] if fp.index is not None else v), 1e-12) * 1e-3
            if fp.index is None:
                gp[fp.name], gm[fp.name] = v + h, v - h
            else:
                a, b = list(v), list(v)
                a[fp.index] += h
                b[fp.index] -= h
                gp[fp.name], gm[fp.name] = a, b
            dphi.append((phi_of(gp) - phi_of(gm)) / (2 * h))
        gscale = pb.scale[gidx]

        lo = np.array([pb.free[i].lo for i in gidx])
        hi = np.array([pb.free[i].hi for i in gidx])

        def fun(y):
            # Evaluated at the projection onto the bounds, with the gradient of the projected
            # function (zero across an active bound): the optimum may lie on a bound, and the
            # sampled stage must still move along it.
            pc = np.clip(y * gscale, lo, hi)
            p = base.copy()
            p[gidx] = pc
            sc2 = pb.feasible(p)
            if sc2 is None:
                return _INF, None
            try:
                cfg = quantize(sc2)
                loop = firmware_loop(sc2, cfg)
            except _NUMERIC:
                return _INF, None
            if cfg.delay_samples() != nd:
                return _INF, None
            try:
                a, z, _ = _rightmost_eig(loop.Phi, loop.Ts)
                xr, yl = _eigvecs(loop.Phi, z)
            except _NUMERIC:
                return _INF, None
            den = yl.conj() @ xr
            g = np.array([float(((yl.conj() @ dp @ xr) / den / z).real) for dp in dphi])
            g = g / loop.Ts * gscale
            g[pc != y * gscale] = 0.0
            if constrained:
                if a >= 0:
                    return _INF, None
                v, _ = pb.violation(p / pb.scale)
                if v > 0:
                    return _INF, None
            return a, g

        y0 = base[gidx] / gscale
        rng = np.random.default_rng([seed, 1000 + sum(delays)])
        if gidx and pb.objective == "decay":
            y, a, _ = _minimise(
                fun,
                y0,
                rng,
                label="sampled",
                trace=trace,
                maxit=20,
                gs_radii=(1e-5,),
                gs_iters=1,
                nmax=10,
                ftol=1e-6,
            )
        else:
            y, (a, _) = y0, fun(y0)
        p = base.copy()
        p[gidx] = np.clip(y * gscale, lo, hi)
    return {"delays": list(delays), "abscissa": float(a), "params": p.tolist(), "nfev": trace.nfev}


# ------------------------------------------------------------------------------ result
@dataclass(frozen=True, eq=False)
class Design:
    """Result of :func:`design` (see ``as_dict`` for the JSON form).

    Attributes
    ----------
    scenario : Scenario
        The designed scenario (free parameters at the sampled-stage optimum; delays are whole
        samples).
    free : tuple of FreeParameter
    continuous_params, sampled_params : tuple of float
        The continuous optimum and the sampled-stage optimum [scenario units].
    continuous_abscissa : float
        alpha at the continuous optimum [1/s] (true rightmost root).
    sampled_abscissa : float
        The firmware's sampled loop at the design, quantized gains and integer delays [1/s].
    design_continuous_abscissa : float
        The continuous loop at the design [1/s].
    active : tuple of RootInfo
        The continuous optimum's roots within active_rtol of the abscissa.
    ms, delay_margin : float or None
        At the design (continuous Nyquist).
    checks : tuple of (text, ok, detail)
    starts : tuple of StartResult
    sampled_candidates : tuple of dict
    """

    scenario: Scenario
    free: tuple[FreeParameter, ...]
    objective: str
    continuous_params: tuple[float, ...]
    continuous_abscissa: float
    sampled_params: tuple[float, ...]
    sampled_abscissa: float
    sampled_cluster_abscissa: float
    design_continuous_abscissa: float
    active: tuple[RootInfo, ...]
    active_multiplicity: int
    ms: float | None
    delay_margin: float | None
    u_peak: float | None
    checks: tuple[tuple[str, bool, str], ...]
    starts: tuple[StartResult, ...]
    sampled_candidates: tuple[dict, ...]
    continuous_roots: tuple[RootInfo, ...]
    sampled_roots: tuple[RootInfo, ...]

    @property
    def labels(self) -> list[str]:
        return [fp.label for fp in self.free]

    @property
    def passed(self) -> bool:
        return all(ok for _, ok, _ in self.checks)

    def as_dict(self, history: bool = True) -> dict:
        lab = self.labels
        d = {
            "scenario": self.scenario.name,
            "law": self.scenario.controller.kind,
            "objective": self.objective,
            "free": [
                {"name": fp.label, "start": fp.start, "lo": fp.lo, "hi": fp.hi} for fp in self.free
            ],
            "continuous": {
                "params": dict(zip(lab, self.continuous_params, strict=True)),
                "abscissa": self.continuous_abscissa,
                "active_roots": [r.as_dict() for r in self.active],
                "active_multiplicity": self.active_multiplicity,
                "roots": [r.as_dict() for r in self.continuous_roots],
            },
            "sampled": {
                "params": dict(zip(lab, self.sampled_params, strict=True)),
                "abscissa": self.sampled_abscissa,
                "cluster_abscissa": self.sampled_cluster_abscissa,
                "roots": [r.as_dict() for r in self.sampled_roots],
                "candidates": list(self.sampled_candidates),
            },
            "design": {
                "continuous_abscissa": self.design_continuous_abscissa,
                "sampled_abscissa": self.sampled_abscissa,
                "ms": self.ms,
                "delay_margin": self.delay_margin,
                "u_peak": self.u_peak,
            },
            "checks": [{"check": t, "ok": ok, "detail": det} for t, ok, det in self.checks],
            "passed": self.passed,
            "starts": [
                s.as_dict(lab)
                if history
                else {k: v for k, v in s.as_dict(lab).items() if k != "history"}
                for s in self.starts
            ],
        }
        return d


def _start_points(pb: _Problem, starts: int, seed: int, spread: float) -> list[np.ndarray]:
    """Start 0: the scenario's values; the others: seeded random points (gains log-uniform
    within a factor ``spread`` of the scenario's, delays uniform in [0, spread x tau]), inside
    the bounds and accepted by the quantizer."""
    rng = np.random.default_rng([seed, 99])
    pts = []
    x0 = np.array([fp.start for fp in pb.free]) / pb.scale
    if pb.feasible(pb.params(x0)) is not None:
        pts.append(x0)
    tries = 0
    while len(pts) < starts and tries < 50 * starts:
        tries += 1
        p = []
        for fp in pb.free:
            if fp.is_delay:
                hi = min(fp.hi, spread * fp.start if fp.start > 0 else fp.hi)
                v = rng.uniform(max(fp.lo, 0.0), hi)
            elif fp.start != 0.0:
                v = fp.start * math.exp(rng.uniform(-math.log(spread), math.log(spread)))
            else:
                v = rng.uniform(-1.0, 1.0)
            p.append(min(max(v, fp.lo), fp.hi))
        p = np.array(p)
        if pb.feasible(p) is not None:
            pts.append(p / pb.scale)
    if not pts:
        raise ModelError(
            "design: no start point the firmware can run (the quantizer refuses the scenario's "
            "values and every random start)"
        )
    return pts


def _pool(workers: int):
    ctx = multiprocessing.get_context("fork")
    return ProcessPoolExecutor(max_workers=workers, mp_context=ctx)


def _map(fn, tasks: list, workers: int, bar) -> list:
    if workers <= 1 or len(tasks) <= 1:
        out = []
        for t in tasks:
            out.append(fn(t))
            if bar is not None:
                bar.update(1)
        return out
    with _pool(min(workers, len(tasks))) as ex:
        futs = [ex.submit(fn, t) for t in tasks]
        out = []
        for f in futs:
            out.append(f.result())
            if bar is not None:
                bar.update(1)
        return out


def design(
    sc: Scenario,
    free: str | Sequence[str] | None = None,
    *,
    objective: str = "decay",
    ms_max: float | None = None,
    delay_margin_min: float | None = None,
    decay_min: float | None = None,
    bounds: Mapping[str, tuple[float, float]] | None = None,
    within: float | None = None,
    starts: int = 6,
    seed: int = 1,
    spread: float = 3.0,
    workers: int | None = None,
    window: int = 1,
    active_rtol: float = 0.01,
    progress: bool = False,
) -> Design:
    """Design the free parameters of the scenario's law (see the module docstring).

    Parameters
    ----------
    sc : Scenario
        A closed-loop scenario; its controller values are the first start and fix every
        parameter that is not free.
    free : str or sequence of str, optional
        Parameters to design (``"kp,kd"``, ``["f", "g[1]"]``); default :data:`DEFAULT_FREE`.
    objective : "decay" or "robust"
        Minimise the spectral abscissa, or the sensitivity peak Ms among stabilising points.
    ms_max : float, optional
        Constraint Ms <= ms_max (> 1) on the loop's Nyquist.
    delay_margin_min : float, optional
        Constraint: the loop stays stable for any extra input delay below this [s].
    bounds : mapping, optional
        ``{"kp": (lo, hi), ...}`` in the scenario's units.
    within : float, optional
        Every free parameter within this factor of the scenario's value.
    starts, seed, spread : int, int, float
        Number of starts (the scenario's point and seeded random ones), the seed, and the factor
        of the random starts around the scenario's values.
    workers : int, optional
        Processes (default: the machine's cores).
    window : int
        Integer delays tried on the sampled loop: +-window samples around the continuous
        optimum (widened while the best lies on the edge).
    active_rtol : float
        Roots with Re s >= alpha - active_rtol |alpha| are the optimum's active roots.
    progress : bool
        tqdm bar on stderr.
    """
    global _WORK
    if objective not in ("decay", "robust"):
        raise ScenarioError("--objective", "decay or robust", objective)
    if ms_max is not None and not (math.isfinite(ms_max) and ms_max > 1.0):
        raise ScenarioError("--ms-max", "a sensitivity peak > 1", ms_max)
    if delay_margin_min is not None and not (
        math.isfinite(delay_margin_min) and delay_margin_min > 0
    ):
        raise ScenarioError("--delay-margin", "a delay > 0 [s]", delay_margin_min)
    if not (isinstance(starts, int) and 1 <= starts <= 256):
        raise ScenarioError("--starts", "an integer in 1..256", starts)
    if not (math.isfinite(spread) and spread > 1.0):
        raise ScenarioError("--spread", "a factor > 1", spread)
    names = parse_free(sc, free)
    fps = _free_parameters(sc, names, bounds, within)
    scale = np.array(
        [abs(fp.start) if fp.start != 0 else (0.01 if fp.is_delay else 1.0) for fp in fps]
    )
    if decay_min is not None and not (math.isfinite(decay_min) and decay_min > 0):
        raise ScenarioError("--decay-min", "a decay rate > 0 [1/s]", decay_min)
    if decay_min is not None and objective != "robust":
        raise ScenarioError(
            "--decay-min", "--objective robust (decay maximises it anyway)", decay_min
        )
    pb = _Problem(sc, fps, objective, ms_max, delay_margin_min, scale, decay_min=decay_min)
    try:
        pb.N = max(30, int(rightmost_roots(closed_loop(sc), count=pb.count).N))
    except TauctlError:
        pb.N = 40
    workers = int(workers or os.cpu_count() or 1)
    pts = _start_points(pb, starts, seed, spread)
    from .progress import progress_bar

    bar = progress_bar(len(pts) + (2 * window + 1), progress, "design", unit="run")
    _WORK = pb
    try:
        results: list[StartResult] = _map(
            _run_start, [(i, x.tolist(), seed) for i, x in enumerate(pts)], workers, bar
        )
        ok = [r for r in results if np.isfinite(r.abscissa) and r.abscissa < 0]
        if ms_max is not None or delay_margin_min is not None or decay_min is not None:
            ok = [r for r in ok if r.violation <= 1e-9]
        if not ok:
            best_a = min((r.abscissa for r in results), default=_INF)
            what = "stabilising point" if best_a >= 0 or not ms_max else "point meeting the bounds"
            raise ModelError(
                f"design: no {what} found from {len(results)} starts (best abscissa "
                f"{best_a:.6g} 1/s); widen the bounds, add starts, or relax --ms-max/--delay-margin"
            )
        key = (lambda r: r.objective) if objective == "robust" else (lambda r: r.abscissa)
        best = min(ok, key=lambda r: (key(r), r.index))
        pc = np.array(best.params)
        # ---- sampled stage
        rate = sc.loop.rate
        didx = [i for i, fp in enumerate(fps) if fp.is_delay]
        centre = tuple(int(round(pc[i] * rate)) for i in didx)
        done: dict[tuple[int, ...], dict] = {}

        def window_of(c):
            if not didx:
                return [()]
            axes = [range(max(0, ci - window), ci + window + 1) for ci in c]
            return [tuple(v) for v in np.array(np.meshgrid(*axes)).reshape(len(c), -1).T]

        todo = window_of(centre)
        for _round in range(8):
            todo = [d for d in todo if d not in done]
            if not todo:
                break
            outs = _map(_sampled_refine, [(d, pc.tolist(), seed) for d in todo], workers, bar)
            for d, o in zip(todo, outs, strict=True):
                done[d] = o
            bestd = min(done, key=lambda d: (done[d]["abscissa"], d))
            edge = [
                k
                for k, (v, c0) in enumerate(zip(bestd, centre, strict=True))
                if abs(v - c0) >= window
            ]
            if not edge:
                break
            centre = bestd
            todo = window_of(centre)
        if bar is not None:
            bar.close()
    finally:
        _WORK = None
    cands = sorted(done.values(), key=lambda o: (o["abscissa"], o["delays"]))
    if not cands or not np.isfinite(cands[0]["abscissa"]):
        raise ModelError(
            "design: the firmware's sampled loop has no feasible point near the continuous "
            "optimum (every integer delay tried is refused by the quantizer or the bounds)"
        )
    ps = np.array(cands[0]["params"])
    return _finish(pb, best, results, pc, ps, cands, active_rtol)


def _finish(pb, best, results, pc, ps, cands, active_rtol) -> Design:
    sc = pb.sc
    fps = pb.free
    sc_c = _with(sc, fps, pc)
    a_c, _, roots_c = continuous_abscissa(sc_c, count=8)
    tol = active_rtol * max(abs(a_c), 1e-9)
    active = tuple(r for r in roots_c if r.value.real >= a_c - tol)
    mult = int(sum(r.multiplicity for r in active))
    sc_d = _with(sc, fps, ps)
    with single_thread_blas():
        cfg = quantize(sc_d)
        ss = sampled_spectrum(sc_d, cfg, count=8)
        a_s, _ = sampled_abscissa(sc_d)
    a_dc, _, _ = continuous_abscissa(sc_d, count=8)
    checks: list[tuple[str, bool, str]] = []
    checks.append(
        ("quantizable", True, f"the quantizer accepts the design ({len(cfg.gains)} gains)")
    )
    checks.append(
        (
            "sampled loop stable",
            a_s < 0,
            f"sampled abscissa {a_s:.6g} 1/s (quantized, integer delays)",
        )
    )
    ms = dm = None
    if pb.ms_max is not None or pb.objective == "robust":
        ms, w_ms = sensitivity_peak(sc_d)
        if pb.ms_max is not None:
            checks.append(
                (
                    f"Ms <= {pb.ms_max:g}",
                    ms <= pb.ms_max,
                    f"Ms = {ms:.5g} at w = {w_ms:.5g} rad/s (Nyquist grid + refinement)",
                )
            )
    if pb.dm_min is not None:
        dm = delay_margin(sc_d)
        checks.append(
            (f"delay margin >= {pb.dm_min:g} s", dm >= pb.dm_min, f"delay margin {dm:.5g} s")
        )
    if pb.decay_min is not None:
        checks.append(
            (
                f"decay rate >= {pb.decay_min:g} 1/s",
                a_dc <= -pb.decay_min and a_s <= -pb.decay_min,
                f"abscissa continuous {a_dc:.6g}, sampled {a_s:.6g} 1/s",
            )
        )
    u_peak = None
    limit = sc.actuator.limit
    if limit > 0:
        from .sampled import predict

        pr = predict(sc_d, cfg)
        u_peak = float(np.max(np.abs(pr.u)))
        checks.append(
            (
                f"actuator: |u| <= {limit:g} in the linear prediction",
                u_peak <= limit,
                f"peak |u| = {u_peak:.5g}",
            )
        )
    return Design(
        scenario=sc_d,
        free=tuple(fps),
        objective=pb.objective,
        continuous_params=tuple(float(v) for v in pc),
        continuous_abscissa=float(a_c),
        sampled_params=tuple(float(v) for v in ps),
        sampled_abscissa=float(a_s),
        sampled_cluster_abscissa=float(ss.abscissa),
        design_continuous_abscissa=float(a_dc),
        active=active,
        active_multiplicity=mult,
        ms=ms,
        delay_margin=dm,
        u_peak=u_peak,
        checks=tuple(checks),
        starts=tuple(results),
        sampled_candidates=tuple(
            {"delays": c["delays"], "abscissa": c["abscissa"], "nfev": c["nfev"]} for c in cands
        ),
        continuous_roots=tuple(roots_c),
        sampled_roots=tuple(RootInfo(r.value, r.multiplicity) for r in ss.roots),
    )


# ------------------------------------------------------------------------------ output
def _toml_value(v) -> str:
    if isinstance(v, (tuple, list)):
        return "[" + ", ".join(repr(float(x)) for x in v) + "]"
    return repr(float(v))


def design_text(d: Design, source_text: str) -> str:
    """The scenario file with the designed controller values (comments and layout kept)."""
    p = d.scenario.controller.params
    keys = list(dict.fromkeys(fp.name for fp in d.free))
    lines = source_text.splitlines()
    out, section, seen = [], None, set()
    for ln in lines:
        m = re.match(r"^\s*\[([^\]]+)\]\s*$", ln)
        if m:
            if section == "controller":
                out.extend(f"{k} = {_toml_value(p[k])}" for k in keys if k not in seen)
                seen.update(keys)
            section = m.group(1).strip()
        elif section == "controller":
            km = re.match(r"^(\s*)([A-Za-z_][A-Za-z0-9_]*)(\s*=\s*)([^#]*?)(\s*#.*)?$", ln)
            if km and km.group(2) in keys:
                ln = f"{km.group(1)}{km.group(2)}{km.group(3)}{_toml_value(p[km.group(2)])}"
                ln += km.group(5) or ""
                seen.add(km.group(2))
        out.append(ln)
    if section == "controller":
        out.extend(f"{k} = {_toml_value(p[k])}" for k in keys if k not in seen)
    summary = ", ".join(
        f"{fp.label} = {v:.9g}" for fp, v in zip(d.free, d.sampled_params, strict=True)
    )
    head = (
        f"# designed by tauctl design ({d.objective}): {summary}; continuous abscissa "
        f"{d.design_continuous_abscissa:.6g} 1/s, sampled (quantized) {d.sampled_abscissa:.6g} 1/s"
    )
    text = head + "\n" + "\n".join(out) + "\n"
    check = loads(text)
    for k in keys:
        a, b = np.atleast_1d(check.controller[k]), np.atleast_1d(p[k])
        if not np.allclose(a, b, rtol=1e-15, atol=0):
            raise ModelError(f"design: the written value of {k} does not read back ({a} vs {b})")
    return text


def write_design(d: Design, source_text: str, path: str | Path) -> Path:
    """Write the designed scenario under the output policy of :mod:`tauctl.output` (a temporary
    beside the target, renamed when complete; a missing folder is an error naming --out)."""
    from .output import write_text

    write_text(path, design_text(d, source_text), "--out")
    return Path(path)


# ------------------------------------------------------------------------------ PD chart
def pd_design_chart(d: Design, n: int = 81, progress: bool = False):
    """The D-subdivision chart of Szaksz and Stepan 2021 (Eq. 12, dimensionless kp, kd with
    kp = Kp tau^2/m1, kd = Kd tau/m1, alpha = tau sqrt(k/m2), mu = m2/m1) around a PD design on
    the two-mass plant, with the design point marked, and the exact root counts that place it:
    right of Re l = 0 (the chart's line: 0 = inside the stable region) and right of
    Re l = -(1 -+ 1e-3) sigma tau (0 and >= 1: the decay rate is sigma = -alpha_c).

    Returns (chart, info) with info = {"kp", "kd", "alpha", "mu", "decay_tau", "count_0",
    "count_inside", "count_beyond", "region_count"}."""
    from .charts import pd_chart, pd_quasipolynomial
    from .rootcount import count_roots_right

    sc = d.scenario
    if sc.controller.kind != "pd" or sc.plant.model != "two_mass":
        raise ScenarioError("design", "a PD design on the two_mass plant for the PD chart")
    pl, ct = sc.plant.params, sc.controller.params
    tau = float(ct["tau"])
    lab = [fp.label for fp in d.free]
    vals = dict(zip(lab, d.continuous_params, strict=True))
    kp_phys, kd_phys = vals.get("kp", ct["kp"]), vals.get("kd", ct["kd"])
    kp, kd = kp_phys * tau**2 / pl["m1"], kd_phys * tau / pl["m1"]
    alpha, mu = tau * math.sqrt(pl["k"] / pl["m2"]), pl["m2"] / pl["m1"]
    qp = pd_quasipolynomial(kp, kd, alpha, mu)
    dec = -d.continuous_abscissa * tau
    ch = pd_chart(alpha, mu, kp_range=(-0.3, 1.0), kd_range=(-0.5, 2.0), n=n, progress=progress)
    ch.marks["design (max decay)"] = (kp, kd)
    i = int(np.argmin(np.abs(ch.x - kp)))
    j = int(np.argmin(np.abs(ch.y - kd)))
    info = {
        "kp": kp,
        "kd": kd,
        "alpha": alpha,
        "mu": mu,
        "decay_tau": dec,
        "count_0": count_roots_right(qp, 0.0),
        "count_inside": count_roots_right(qp, -(1 - 1e-3) * dec),
        "count_beyond": count_roots_right(qp, -(1 + 1e-3) * dec),
        "region_count": int(ch.counts[j, i]),
    }
    return ch, info
