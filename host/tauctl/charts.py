"""Stability charts by D-subdivision, with a certified root count in every region.

The characteristic functions of the four papers' loops are scalar retarded quasi-polynomials

    Q(s) = sum_k p_k(s) exp(-s tau_k),      tau_0 = 0,  deg p_k < deg p_0 for k >= 1,

and this module counts their roots right of a vertical line Re s = c exactly, by the argument
principle along the line (:func:`count_roots_right`): with n = deg p_0,

    N(c) = n/2 - (1/pi) * Delta arg Q(c + i w), w from 0 to +inf.

The phase is sampled adaptively (an interval is split until the principal phase step and the
phase rate Re(Q'/Q) times the step are both below pi/4), and the tail w > W is handled in closed
form: W is chosen from a coefficient bound so that |Q/p_0 - 1| <= 1/2 for all w >= W, hence
arg(Q/p_0) cannot wind there. A count that is not within 0.05 of an integer, or a zero of Q on the
line, raises :class:`OnBoundary` rather than guessing.

Charts (D-subdivision):

- :func:`pd_chart` — collocated PD on the two-mass arm, (kp, kd) plane, dimensionless
  (Szaksz & Stepan 2021, Eqs. 12-15), with :func:`pd_kp_max` (the rightmost point of the stable
  domain, Fig. 6a);
- :func:`pid_tdf_chart` — PID + time-delayed feedback on the LuGre motion stage, (T, K0) plane,
  dimensionless (Gupta, Wang & Barry 2020, Eqs. 22-25), with :func:`pid_tdf_hopf` (the Hopf
  points at a given K0). Eq. (24) as printed lacks a factor 2 in its denominator; the corrected
  form is used (docs/papers-errata.md).

Each chart is a :class:`Chart`: the D-curves, a grid of root counts, and the connected regions of
equal count; :func:`write_chart` writes it as PNG (stable regions shaded) and CSV.
"""

from __future__ import annotations

import csv
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from scipy.optimize import brentq

from .errors import ModelError, TauctlError

__all__ = [
    "QuasiPolynomial",
    "OnBoundary",
    "count_roots_right",
    "count_roots_batch",
    "DCurve",
    "Region",
    "Chart",
    "label_regions",
    "KpMax",
    "HopfPoint",
    "pid_tdf_omega1",
    "pd_quasipolynomial",
    "pd_d_curves",
    "pd_chart",
    "pd_kp_max",
    "pd_alpha_cr1",
    "PidTdfPlant",
    "pid_tdf_quasipolynomial",
    "pid_tdf_k0",
    "pid_tdf_hopf",
    "pid_tdf_d_curves",
    "pid_tdf_chart",
    "write_chart",
]

_PHASE_STEP = math.pi / 4  # largest accepted phase change per sample interval
_MAX_SAMPLES = 2_000_000  # per count; beyond this the line is declared (numerically) on a root


class OnBoundary(TauctlError):
    """Q has a root on (or numerically indistinguishable from) the counting line."""


def _real_vector(value: object, name: str) -> np.ndarray:
    try:
        arr = np.atleast_1d(np.array(value, dtype=float))
    except (TypeError, ValueError) as exc:
        raise ModelError(f"{name}: expected real polynomial coefficients, got {value!r}") from exc
    if arr.ndim != 1 or arr.size == 0:
        raise ModelError(f"{name}: expected a 1-D list of coefficients, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ModelError(f"{name}: expected finite coefficients, got {arr.tolist()!r}")
    nz = np.flatnonzero(arr)
    return arr[nz[0] :] if nz.size else np.zeros(1)


@dataclass(frozen=True, eq=False)
class QuasiPolynomial:
    """Q(s) = sum_k p_k(s) exp(-s tau_k) with real coefficients (highest power first).

    Parameters
    ----------
    terms : sequence of (coefficients, tau)
        ``tau`` in the time unit of ``s`` (s^-1), finite and >= 0. Terms with equal delays are
        merged. The delay-free part p_0 must have the highest degree of all (retarded type).
    """

    terms: tuple[tuple[np.ndarray, float], ...]
    _d1: tuple = field(default=(), repr=False)

    def __init__(self, terms: Sequence[tuple[object, float]]) -> None:
        merged: dict[float, np.ndarray] = {}
        for k, (coeffs, tau) in enumerate(terms):
            c = _real_vector(coeffs, f"term {k} coefficients")
            try:
                t = float(tau)
            except (TypeError, ValueError) as exc:
                raise ModelError(f"term {k} delay: expected a number >= 0, got {tau!r}") from exc
            if not math.isfinite(t) or t < 0.0:
                raise ModelError(f"term {k} delay: expected a finite number >= 0, got {tau!r}")
            if t in merged:
                merged[t] = np.polyadd(merged[t], c)
            else:
                merged[t] = c
        if 0.0 not in merged:
            raise ModelError("quasi-polynomial: needs a delay-free term (tau = 0)")
        items = sorted(merged.items())
        p0 = _real_vector(items[0][1], "delay-free term")
        if not np.any(p0):
            raise ModelError("quasi-polynomial: the delay-free term is zero")
        n = p0.size - 1
        if n == 0:
            raise ModelError("quasi-polynomial: the delay-free term must have degree >= 1")
        out = [(p0, 0.0)]
        for t, c in items[1:]:
            c = _real_vector(c, f"term with delay {t}")
            if not np.any(c):
                continue
            if c.size - 1 >= n:
                raise ModelError(
                    f"quasi-polynomial: the delayed term (tau = {t}) has degree {c.size - 1} >= "
                    f"{n}, the degree of the delay-free term (neutral type is not supported)"
                )
            out.append((c, t))
        for c, _ in out:
            c.setflags(write=False)
        object.__setattr__(self, "terms", tuple(out))
        # (p_k, p_k' - tau_k p_k, tau_k): one pass gives Q and Q' (see _eval)
        d1 = []
        for c, t in out:
            dc = np.polyder(c) if c.size > 1 else np.zeros(1)
            d1.append((c, np.polyadd(dc, -t * c), t))
        object.__setattr__(self, "_d1", tuple(d1))

    def _eval(self, s: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Q(s), Q'(s) and sum_k |p_k(s) e^{-s tau_k}| in one pass."""
        q = np.zeros(s.shape, dtype=complex)
        dq = np.zeros(s.shape, dtype=complex)
        scale = np.zeros(s.shape)
        for c, dc, t in self._d1:
            pv = np.polyval(c, s)
            if t:
                e = np.exp(-s * t)
                pv = pv * e
                dq += np.polyval(dc, s) * e
            else:
                dq += np.polyval(dc, s)
            q += pv
            scale += np.abs(pv)
        return q, dq, scale

    @property
    def degree(self) -> int:
        return self.terms[0][0].size - 1

    @property
    def max_delay(self) -> float:
        return max(t for _, t in self.terms)

    def __call__(self, s: np.ndarray | complex) -> np.ndarray:
        s = np.asarray(s, dtype=complex)
        out = np.zeros_like(s)
        for c, t in self.terms:
            out = out + np.polyval(c, s) * (np.exp(-s * t) if t else 1.0)
        return out

    def derivative(self, s: np.ndarray | complex, order: int = 1) -> np.ndarray:
        """d^order Q / ds^order at s (Leibniz rule on each term)."""
        s = np.asarray(s, dtype=complex)
        out = np.zeros_like(s)
        for c, t in self.terms:
            e = np.exp(-s * t) if t else 1.0
            acc = np.zeros_like(s)
            dc = c
            for j in range(order + 1):
                if j > 0:
                    dc = np.polyder(dc) if dc.size > 1 else np.zeros(1)
                acc = acc + math.comb(order, j) * np.polyval(dc, s) * (-t) ** (order - j)
            out = out + acc * e
        return out

    def magnitude_scale(self, s: np.ndarray) -> np.ndarray:
        """sum_k |p_k(s) exp(-s tau_k)|: the size against which |Q(s)| = 0 is judged."""
        s = np.asarray(s, dtype=complex)
        out = np.zeros(s.shape)
        for c, t in self.terms:
            out = out + np.abs(np.polyval(c, s)) * (np.exp(-s.real * t) if t else 1.0)
        return out

    def count_right(self, c: float = 0.0) -> int:
        """Number of roots (with multiplicity) with Re s > c."""
        return count_roots_right(self, c)

    def to_dde(self):
        """The companion-form DDE x' = A0 x + sum_k Ak x(t - tau_k) whose characteristic
        function det(sI - A0 - sum Ak e^{-s tau_k}) is Q(s) / a_n (a_n the leading coefficient of
        p_0), so the spectrum engine (:func:`tauctl.spectrum.rightmost_roots`) finds Q's roots."""
        from .dde import DDE

        p0 = self.terms[0][0]
        n = self.degree
        an = p0[0]

        def last_row(c: np.ndarray) -> np.ndarray:
            row = np.zeros(n)
            cc = c / an
            m = cc.size - 1
            for j, a in enumerate(cc):  # a multiplies s^(m - j) -> state y^(m - j)
                row[m - j] = -a
            return row

        a0 = np.zeros((n, n))
        a0[np.arange(n - 1), np.arange(1, n)] = 1.0
        a0[-1] = last_row(p0[1:])  # p0 = an s^n + (lower terms): y^(n) = -(lower terms)/an
        delays = []
        for c, t in self.terms[1:]:
            ak = np.zeros((n, n))
            ak[-1] = last_row(c)
            delays.append((t, ak))
        return DDE(a0, tuple(delays))


def _roots_rows(c0: np.ndarray) -> np.ndarray:
    """Roots of each row of polynomial coefficients (npts, n+1), batched companion eigenvalues."""
    npts, m = c0.shape
    n = m - 1
    if np.any(c0[:, 0] == 0):
        raise ModelError("quasi-polynomial: the delay-free term lost its leading coefficient")
    comp = np.zeros((npts, n, n))
    comp[:, 0, :] = -c0[:, 1:] / c0[:, :1]
    if n > 1:
        comp[:, np.arange(1, n), np.arange(n - 1)] = 1.0
    return np.linalg.eigvals(comp)


def _ratio_bound(
    an: np.ndarray,
    roots: np.ndarray,
    numer: list[tuple[np.ndarray, np.ndarray]],
    rho: np.ndarray,
    dist: np.ndarray,
) -> np.ndarray:
    """Upper bound of |sum_k p_k(s) e^{-s tau_k}| / |p_0(s)| given |s| <= rho and
    |s - z_j| >= dist[..., j] (z_j the roots of p_0).

    an (npts,), roots (npts, n); numer: (|coefficients| (npts, d+1), e^{-c tau} (npts,));
    rho (npts, m), dist (npts, m, n)."""
    num = np.zeros(rho.shape)
    for ak, fk in numer:
        acc = np.zeros(rho.shape)
        for j in range(ak.shape[1]):
            acc = acc * rho + ak[:, j : j + 1]
        num += fk[:, None] * acc
    den = an[:, None] * np.prod(dist, axis=-1)
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(den > 0, num / den, np.inf)


def _dense_limits(
    c0: np.ndarray, delayed: list[tuple[np.ndarray, np.ndarray]], c: float, nseg: int = 256
) -> tuple[np.ndarray, np.ndarray]:
    """Per point: roots of p_0 and a frequency W with |delayed(s)| <= |p_0(s)|/2 for all
    s = c + i w, w >= W (so arg Q/p_0 stays in (-pi/6, pi/6) there and cannot wind).

    First a crude W0 from |s| >= w and |p_0(s)| >= |a_n| prod(|s| - |z_j|) (the ratio of bounds
    decreases in |s|); then [0, W0] is cut into nseg segments, each bounded with the exact
    distance from the roots of p_0 to the segment, and W is the end of the last segment whose
    bound exceeds 1/2 (0 if none)."""
    roots = _roots_rows(c0)
    an = np.abs(c0[:, 0])
    numer = [(np.abs(ak), np.exp(-c * tk)) for ak, tk in delayed]
    rabs = np.abs(roots)
    rho = np.maximum(np.maximum(1.0, 2.0 * np.max(rabs, axis=1, initial=0.0)), abs(c) + 1.0)
    for _ in range(200):
        b = _ratio_bound(
            an, roots, numer, rho[:, None], np.clip(rho[:, None, None] - rabs[:, None, :], 0, None)
        )[:, 0]
        high = b > 0.5
        if not np.any(high):
            break
        rho = np.where(high, rho * 1.5, rho)
        if np.any(rho > 1e12):
            raise ModelError(
                "quasi-polynomial: cannot bound the delayed terms (coefficients too large)"
            )
    w0 = rho
    t = np.linspace(0.0, 1.0, nseg + 1)
    wa = w0[:, None] * t[None, :-1]
    wb = w0[:, None] * t[None, 1:]
    zi = roots.imag[:, None, :]
    dy = np.clip(zi, wa[:, :, None], wb[:, :, None]) - zi
    dist = np.hypot(c - roots.real[:, None, :], dy)
    bnd = _ratio_bound(an, roots, numer, np.hypot(c, wb), dist)
    over = bnd > 0.5
    last = np.where(np.any(over, axis=1), nseg - 1 - np.argmax(over[:, ::-1], axis=1), -1)
    w = np.where(last >= 0, w0 * (last + 1) / nseg, 0.0)
    return roots, w


def _tail_phase(roots: np.ndarray, c: float, w: float, ratio_at_w: complex) -> float:
    """Phase change of Q(c + i w') for w' from w to infinity, given |Q/p_0 - 1| <= 1/2 there.

    Each root z of p_0 adds pi/2 - theta with theta = arg(c + i w - z) taken in (-pi/2, 3pi/2)
    (the point moves straight up towards +i infinity); Q/p_0 ends at 1 without winding."""
    th = np.angle(c + 1j * w - roots)
    th = np.where(th < -np.pi / 2, th + 2 * np.pi, th)
    return float(np.sum(np.pi / 2 - th)) - float(np.angle(ratio_at_w))


def _finish_count(n: int, delta: float, c: float) -> int:
    count = n / 2.0 - delta / math.pi
    k = round(count)
    if abs(count - k) > 0.05 or k < 0:
        raise OnBoundary(f"root count {count:.3f} on Re s = {c:g} is not an integer")
    return int(k)


def count_roots_right(qp: QuasiPolynomial, c: float = 0.0) -> int:
    """Number of roots of ``qp`` with real part > c, counted with multiplicity.

    Raises
    ------
    OnBoundary
        if a root lies on the line (or so close that the phase cannot be resolved).
    """
    c = float(c)
    if not math.isfinite(c):
        raise ModelError(f"counting line: expected a finite abscissa, got {c!r}")
    p0 = qp.terms[0][0]
    delayed = [(ck[None, :], np.array([tk])) for ck, tk in qp.terms[1:]]
    roots, wl = _dense_limits(p0[None, :], delayed, c)
    roots = roots[0]
    w_max = max(float(wl[0]), 1e-9)
    tau_max = qp.max_delay
    step0 = min(w_max / 64.0, 0.25 / tau_max if tau_max > 0 else w_max / 64.0)
    w = np.linspace(0.0, w_max, int(math.ceil(w_max / step0)) + 1)
    s = c + 1j * w
    q, rate = _phase_rate(qp, s)
    for _ in range(80):
        dphi = np.angle(q[1:] / q[:-1])
        h = np.diff(w)
        bad = (np.abs(dphi) > _PHASE_STEP) | (h * np.maximum(rate[1:], rate[:-1]) > _PHASE_STEP)
        if not np.any(bad):
            p0_end = np.polyval(p0, s[-1])
            delta = float(np.sum(dphi)) + _tail_phase(roots, c, w[-1], q[-1] / p0_end)
            return _finish_count(qp.degree, delta, c)
        # evaluate only the new midpoints, then merge
        wm = 0.5 * (w[:-1][bad] + w[1:][bad])
        qm, rm = _phase_rate(qp, c + 1j * wm)
        order = np.argsort(np.concatenate([w, wm]), kind="stable")
        w = np.concatenate([w, wm])[order]
        s = c + 1j * w
        q = np.concatenate([q, qm])[order]
        rate = np.concatenate([rate, rm])[order]
        if w.size > _MAX_SAMPLES or np.min(np.diff(w)) < 1e-15 * max(1.0, w_max):
            break
    raise OnBoundary(
        f"phase along Re s = {c:g} could not be resolved (a root is on or near the line)"
    )


def _phase_rate(qp: QuasiPolynomial, s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Q(s) and |d arg Q(c + i w)/dw| = |Re(Q'/Q)|; raises OnBoundary where Q vanishes
    (relative to the size of its terms, 1e-13)."""
    q, dq, scale = qp._eval(s)
    small = np.abs(q) <= 1e-13 * scale
    if np.any(small):
        k = int(np.argmax(small))
        raise OnBoundary(f"a root lies on the counting line (near s = {s[k]:.6g})")
    return q, np.abs((dq / q).real)


def count_roots_batch(
    coeffs: Sequence[np.ndarray],
    taus: Sequence[np.ndarray | float],
    c: float = 0.0,
    progress: Callable[[int], None] | None = None,
) -> np.ndarray:
    """Root counts right of Re s = c for many quasi-polynomials of the same shape at once.

    Parameters
    ----------
    coeffs : sequence of arrays, shape (npts, deg_k + 1)
        Coefficients of term k for every point (highest power first); term 0 is delay-free.
    taus : sequence of arrays, shape (npts,), or floats
        Delay of term k for every point (term 0's is ignored and taken as 0).

    Returns
    -------
    counts : int array, shape (npts,)
        -1 where the point lies on a D-curve (a root on the line).

    Points are grouped by their dense-sampling limit (see :func:`count_roots_right`) and share a
    frequency grid per group; those whose phase is under-resolved on it are recounted one by one.
    """
    c = float(c)
    coeffs = [np.atleast_2d(np.asarray(a, dtype=float)) for a in coeffs]
    npts = coeffs[0].shape[0]
    coeffs = [np.broadcast_to(a, (npts, a.shape[1])) for a in coeffs]
    tau_arr = [np.zeros(npts)] + [
        np.broadcast_to(np.asarray(t, dtype=float), (npts,)) for t in taus[1:]
    ]
    if any(np.any(~np.isfinite(t)) or np.any(t < 0) for t in tau_arr):
        raise ModelError("delays: expected finite numbers >= 0")
    if any(np.any(~np.isfinite(a)) for a in coeffs):
        raise ModelError("coefficients: expected finite numbers")
    n = coeffs[0].shape[1] - 1
    counts = np.full(npts, -2, dtype=int)
    block = 2048
    for lo0 in range(0, npts, block):
        sl = slice(lo0, min(npts, lo0 + block))
        roots, wl = _dense_limits(
            coeffs[0][sl], [(a[sl], t[sl]) for a, t in zip(coeffs[1:], tau_arr[1:], strict=True)], c
        )
        order = np.argsort(wl)
        for g0 in range(0, order.size, 256):
            gi = order[g0 : g0 + 256]
            idx = lo0 + gi
            w_max = max(float(np.max(wl[gi])), 1e-9)
            tau_max = float(max(np.max(t[idx]) for t in tau_arr))
            step = min(w_max / 128.0, 0.1 / tau_max if tau_max > 0 else w_max / 128.0)
            w = np.linspace(0.0, w_max, int(math.ceil(w_max / step)) + 1)
            s = c + 1j * w
            q = np.zeros((idx.size, w.size), dtype=complex)
            dq = np.zeros_like(q)
            scale = np.zeros((idx.size, w.size))
            for a, t in zip(coeffs, tau_arr, strict=True):
                pa = _polyval_rows(a[idx], s)
                dpa = _polyval_rows(_polyder_rows(a[idx]), s)
                if np.any(t[idx]):
                    e = np.exp(-np.outer(t[idx], s))
                    q += pa * e
                    dq += (dpa - t[idx, None] * pa) * e
                    scale += np.abs(pa) * np.abs(e)
                else:
                    q += pa
                    dq += dpa
                    scale += np.abs(pa)
            with np.errstate(divide="ignore", invalid="ignore"):
                dphi = np.angle(q[:, 1:] / q[:, :-1])
                rate = np.abs((dq / q).real)
            h = np.diff(w)
            ok = ~np.any(np.abs(dphi) > _PHASE_STEP, axis=1)
            ok &= ~np.any(h * np.maximum(rate[:, 1:], rate[:, :-1]) > _PHASE_STEP, axis=1)
            ok &= ~np.any(np.abs(q) <= 1e-9 * scale, axis=1)
            p0_end = _polyval_rows(coeffs[0][idx], s[-1:])[:, 0]
            for j, i in enumerate(idx):
                if ok[j]:
                    delta = float(np.sum(dphi[j])) + _tail_phase(
                        roots[gi[j]], c, w[-1], q[j, -1] / p0_end[j]
                    )
                    try:
                        counts[i] = _finish_count(n, delta, c)
                        continue
                    except OnBoundary:
                        pass
                terms = [(coeffs[0][i], 0.0)] + [
                    (a[i], float(t[i])) for a, t in zip(coeffs[1:], tau_arr[1:], strict=True)
                ]
                try:
                    counts[i] = count_roots_right(QuasiPolynomial(terms), c)
                except OnBoundary:
                    counts[i] = -1
            if progress is not None:
                progress(idx.size)
    return counts


def _polyval_rows(a: np.ndarray, s: np.ndarray) -> np.ndarray:
    """Horner's rule for each row of coefficients a (npts, deg+1) on the points s (nw,)."""
    out = np.zeros((a.shape[0], s.size), dtype=complex)
    for k in range(a.shape[1]):
        out = out * s[None, :] + a[:, k : k + 1]
    return out


def _polyder_rows(a: np.ndarray) -> np.ndarray:
    deg = a.shape[1] - 1
    if deg == 0:
        return np.zeros((a.shape[0], 1))
    return a[:, :-1] * np.arange(deg, 0, -1, dtype=float)[None, :]


def _progress(total: int, enabled: bool, desc: str):
    """A tqdm bar (stderr) when enabled, else None."""
    if not enabled:
        return None
    from tqdm import tqdm

    return tqdm(total=total, desc=desc, unit="pt", leave=False)


# ---------------------------------------------------------------- chart containers


@dataclass(frozen=True, eq=False)
class DCurve:
    """One D-curve (a branch of the boundary where a root is on the counting line).

    ``omega`` is the crossing frequency along the curve (0 for a real-root curve).
    """

    label: str
    x: np.ndarray
    y: np.ndarray
    omega: np.ndarray


@dataclass(frozen=True)
class Region:
    """A connected set of grid cells with the same root count."""

    id: int
    count: int
    cells: int
    x: float  # representative point (a cell centre inside the region)
    y: float

    def to_dict(self) -> dict:
        return {"id": self.id, "count": self.count, "cells": self.cells, "x": self.x, "y": self.y}


@dataclass(frozen=True, eq=False)
class Chart:
    """A D-subdivision chart: root counts on a grid, the D-curves and the counted regions.

    ``counts[j, i]`` is the count at (x[i], y[j]); -1 marks a grid point on a D-curve.
    """

    name: str
    x_label: str
    y_label: str
    x: np.ndarray
    y: np.ndarray
    counts: np.ndarray
    curves: list[DCurve]
    regions: list[Region]
    region_ids: np.ndarray
    marks: dict[str, tuple[float, float]] = field(default_factory=dict)
    count_meaning: str = "roots with Re s > 0"

    @property
    def stable_fraction(self) -> float:
        return float(np.mean(self.counts == 0))

    def summary(self) -> dict:
        return {
            "name": self.name,
            "x": {
                "label": self.x_label,
                "min": float(self.x[0]),
                "max": float(self.x[-1]),
                "n": int(self.x.size),
            },
            "y": {
                "label": self.y_label,
                "min": float(self.y[0]),
                "max": float(self.y[-1]),
                "n": int(self.y.size),
            },
            "count_meaning": self.count_meaning,
            "stable_fraction": self.stable_fraction,
            "regions": [r.to_dict() for r in self.regions],
            "marks": {k: list(v) for k, v in self.marks.items()},
        }


def label_regions(
    x: np.ndarray, y: np.ndarray, counts: np.ndarray
) -> tuple[list[Region], np.ndarray]:
    """Connected components (4-neighbour) of equal root count, boundary cells (-1) excluded.

    Returns the regions and the grid of region ids (0 on boundary cells)."""
    from scipy import ndimage

    regions: list[Region] = []
    ids = np.zeros(counts.shape, dtype=int)
    for value in sorted(set(np.unique(counts).tolist()) - {-1, -2}):
        lab, nlab = ndimage.label(counts == value)
        for k in range(1, nlab + 1):
            mask = lab == k
            cells = np.argwhere(mask)
            cy, cx = cells.mean(axis=0)
            j, i = cells[np.argmin((cells[:, 0] - cy) ** 2 + (cells[:, 1] - cx) ** 2)]
            rid = len(regions) + 1
            ids[mask] = rid
            regions.append(Region(rid, int(value), int(cells.shape[0]), float(x[i]), float(y[j])))
    return regions, ids


def write_chart(chart: Chart, out_dir: str | Path) -> dict[str, str]:
    """Write ``<name>.png`` (stable regions shaded, counts annotated), ``<name>_grid.csv``
    (x, y, count, region) and ``<name>_curves.csv`` (curve, omega, x, y) into out_dir."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.colors import ListedColormap

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = {
        "png": str(out / f"{chart.name}.png"),
        "grid_csv": str(out / f"{chart.name}_grid.csv"),
        "curves_csv": str(out / f"{chart.name}_curves.csv"),
    }
    ids = chart.region_ids
    with open(paths["grid_csv"], "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow([chart.x_label, chart.y_label, "count", "region"])
        for j, yv in enumerate(chart.y):
            for i, xv in enumerate(chart.x):
                w.writerow([f"{xv:.10g}", f"{yv:.10g}", int(chart.counts[j, i]), int(ids[j, i])])
    with open(paths["curves_csv"], "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["curve", "omega", chart.x_label, chart.y_label])
        for cv in chart.curves:
            for om, xv, yv in zip(cv.omega, cv.x, cv.y, strict=True):
                if np.isfinite(xv) and np.isfinite(yv):
                    w.writerow([cv.label, f"{om:.10g}", f"{xv:.10g}", f"{yv:.10g}"])

    fig, ax = plt.subplots(figsize=(7, 5.2), dpi=120)
    stable = (chart.counts == 0).astype(float)
    ax.pcolormesh(
        chart.x,
        chart.y,
        stable,
        shading="nearest",
        cmap=ListedColormap(["white", "#9fd89f"]),
        vmin=0,
        vmax=1,
    )
    xlo, xhi, ylo, yhi = chart.x[0], chart.x[-1], chart.y[0], chart.y[-1]
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for k, cv in enumerate(chart.curves):
        xs, ys = cv.x.astype(float).copy(), cv.y.astype(float).copy()
        off = (
            (xs < xlo - (xhi - xlo))
            | (xs > xhi + (xhi - xlo))
            | (ys < ylo - (yhi - ylo))
            | (ys > yhi + (yhi - ylo))
        )
        xs[off] = np.nan
        ys[off] = np.nan
        inside = (xs >= xlo) & (xs <= xhi) & (ys >= ylo) & (ys <= yhi)
        if not np.any(inside):
            continue
        ax.plot(xs, ys, lw=1.0, color=colors[k % len(colors)], label=cv.label)
    total = chart.counts.size
    for r in chart.regions:
        if r.cells >= 0.004 * total:
            ax.text(
                r.x,
                r.y,
                str(r.count),
                ha="center",
                va="center",
                fontsize=9,
                weight="bold" if r.count == 0 else None,
            )
    for name, (mx, my) in chart.marks.items():
        ax.plot([mx], [my], "o", color="red", ms=5)
        ax.annotate(
            name, (mx, my), textcoords="offset points", xytext=(5, 5), fontsize=8, color="red"
        )
    ax.set_xlim(xlo, xhi)
    ax.set_ylim(ylo, yhi)
    ax.set_xlabel(chart.x_label)
    ax.set_ylabel(chart.y_label)
    ax.set_title(f"{chart.name}: numbers = {chart.count_meaning}; stable shaded", fontsize=9)
    ax.legend(fontsize=7, loc="best")
    fig.tight_layout()
    fig.savefig(paths["png"])
    plt.close(fig)
    return paths


def _grid_chart(
    name: str,
    x_label: str,
    y_label: str,
    xs: np.ndarray,
    ys: np.ndarray,
    build: Callable[[np.ndarray, np.ndarray], tuple[list[np.ndarray], list[np.ndarray | float]]],
    curves: list[DCurve],
    c: float,
    progress: bool,
    marks: dict[str, tuple[float, float]] | None = None,
    count_meaning: str = "roots with Re s > 0",
) -> Chart:
    XX, YY = np.meshgrid(xs, ys, indexing="xy")
    coeffs, taus = build(XX.reshape(-1), YY.reshape(-1))
    bar = _progress(XX.size, progress, name)
    try:
        counts = count_roots_batch(coeffs, taus, c, progress=bar.update if bar else None)
    finally:
        if bar:
            bar.close()
    counts = counts.reshape(XX.shape)
    regions, ids = label_regions(xs, ys, counts)
    return Chart(
        name,
        x_label,
        y_label,
        xs,
        ys,
        counts,
        curves,
        regions,
        ids,
        dict(marks or {}),
        count_meaning,
    )


# ------------------------------------------ PD on the two-mass arm (Szaksz & Stepan 2021)


def _check_pos(value: object, name: str, allow_zero: bool = False) -> float:
    """A finite number > 0 (>= 0 with allow_zero), else ModelError naming the field."""
    try:
        v = float(value)  # type: ignore[arg-type]
    except (TypeError, ValueError) as exc:
        raise ModelError(f"{name}: expected a finite number > 0, got {value!r}") from exc
    if not math.isfinite(v) or v < 0 or (v == 0 and not allow_zero):
        raise ModelError(
            f"{name}: expected a finite number {'>=' if allow_zero else '>'} 0, got {value!r}"
        )
    return v


def pd_alpha_cr1(mu: float) -> float:
    """First critical dimensionless delay, Eq. (18): pi / (2 sqrt(1 + mu))."""
    return math.pi / (2.0 * math.sqrt(1.0 + _check_pos(mu, "mu")))


def pd_quasipolynomial(kp: float, kd: float, alpha: float, mu: float) -> QuasiPolynomial:
    """Eq. (12): l^4 + a^2 (1+mu) l^2 + (kd l^3 + kp l^2 + a^2 kd l + a^2 kp) e^{-l} (delay 1)."""
    a2 = _check_pos(alpha, "alpha") ** 2
    mu = _check_pos(mu, "mu")
    return QuasiPolynomial(
        [([1.0, 0.0, a2 * (1 + mu), 0.0, 0.0], 0.0), ([kd, kp, a2 * kd, a2 * kp], 1.0)]
    )


def _pd_curve_points(w: np.ndarray, alpha: float, mu: float) -> tuple[np.ndarray, np.ndarray]:
    f = 1.0 - mu * alpha**2 / (w**2 - alpha**2)
    return f * w**2 * np.cos(w), f * w * np.sin(w)  # Eqs. (13), (14)


def pd_d_curves(
    alpha: float,
    mu: float,
    omega_max: float = 4 * math.pi,
    kd_range: tuple[float, float] = (-5, 5),
    n: int = 6000,
) -> list[DCurve]:
    """Static D-curve (kp = 0) and the two branches of the dynamic D-curve, Eqs. (13)-(14)."""
    alpha = _check_pos(alpha, "alpha")
    mu = _check_pos(mu, "mu")
    kd = np.linspace(kd_range[0], kd_range[1], 3)
    curves = [DCurve("static (l = 0): kp = 0", np.zeros_like(kd), kd, np.zeros_like(kd))]
    gap = 1e-6 * max(alpha, 1e-3)
    w1 = np.linspace(gap, alpha - gap, n)
    w2 = np.linspace(alpha + gap, max(omega_max, 2 * alpha), 4 * n)
    for label, w in (("dynamic, w < alpha", w1), ("dynamic, w > alpha", w2)):
        kp, kdv = _pd_curve_points(w, alpha, mu)
        curves.append(DCurve(label, kp, kdv, w))
    return curves


def _pd_build(alpha: float, mu: float):
    a2 = alpha**2

    def build(kp: np.ndarray, kd: np.ndarray):
        npts = kp.size
        c0 = np.broadcast_to(np.array([1.0, 0.0, a2 * (1 + mu), 0.0, 0.0]), (npts, 5))
        c1 = np.stack([kd, kp, a2 * kd, a2 * kp], axis=1)
        return [c0, c1], [0.0, 1.0]

    return build


def pd_chart(
    alpha: float,
    mu: float,
    kp_range: tuple[float, float] = (-0.5, 2.0),
    kd_range: tuple[float, float] = (-1.0, 3.0),
    n: int = 161,
    progress: bool = False,
    kp_max: KpMax | None | bool = True,
) -> Chart:
    """D-subdivision chart of Eq. (12) in the dimensionless (kp, kd) plane (cf. Figs. 3-4).

    ``kp_max``: True computes and marks :func:`pd_kp_max`; a :class:`KpMax` is marked as given;
    False/None marks nothing."""
    alpha = _check_pos(alpha, "alpha")
    mu = _check_pos(mu, "mu")
    xs = np.linspace(kp_range[0], kp_range[1], n)
    ys = np.linspace(kd_range[0], kd_range[1], n)
    wmax = (
        math.sqrt(max(abs(kp_range[0]), abs(kp_range[1]))) * 3 + abs(kd_range[1]) * 3 + 4 * math.pi
    )
    curves = pd_d_curves(alpha, mu, omega_max=wmax, kd_range=kd_range)
    km = pd_kp_max(alpha, mu) if kp_max is True else (kp_max or None)
    marks = {"kp_max": (km.kp, km.kd)} if km is not None else {}
    return _grid_chart(
        f"pd_alpha{alpha:g}_mu{mu:g}",
        "kp",
        "kd",
        xs,
        ys,
        _pd_build(alpha, mu),
        curves,
        0.0,
        progress,
        marks,
    )


@dataclass(frozen=True)
class KpMax:
    """Rightmost point of the stable domain of Eq. (12): kp_max, the kd there and the Hopf
    frequency w; ``corner`` when the point is an intersection of two D-curve branches."""

    kp: float
    kd: float
    omega: float
    corner: bool

    def to_dict(self) -> dict:
        return {"kp_max": self.kp, "kd": self.kd, "omega": self.omega, "corner": self.corner}


def pd_kp_max(
    alpha: float, mu: float, omega_max: float | None = None, n: int = 700, box: float = 20.0
) -> KpMax | None:
    """kp_max(alpha): the largest kp of the stable domain (Fig. 6a), or None if not stabilizable.

    Method: the boundary of the stable domain consists of D-curve points with a stable side.
    Sample the dynamic D-curve (w up to ``omega_max``, points with 0 < kp < box, |kd| < box),
    count roots at two points offset along the normal, keep the points with a zero-count side,
    take the largest kp and refine it: a smooth maximum of kp(w) by bounded scalar optimisation,
    a corner (two D-curve branches crossing) by bisection between boundary and non-boundary
    samples.
    """
    from scipy.optimize import minimize_scalar

    alpha = _check_pos(alpha, "alpha")
    mu = _check_pos(mu, "mu")
    wmax = omega_max if omega_max is not None else 4 * math.pi + 2 * alpha
    gap = 1e-4 * alpha
    branches = [np.linspace(gap, alpha - gap, max(n // 3, 50)), np.linspace(alpha + gap, wmax, n)]

    def sides(wv: np.ndarray, rel: float) -> np.ndarray:
        """True where a point offset from the curve by `rel` (relative) has no unstable root."""
        kpv, kdv = _pd_curve_points(wv, alpha, mu)
        h = 1e-7 * np.maximum(1.0, wv)
        kp1, kd1 = _pd_curve_points(wv + h, alpha, mu)
        tx, ty = (kp1 - kpv), (kd1 - kdv)
        norm = np.hypot(tx, ty)
        nx, ny = -ty / norm, tx / norm
        d = rel * (1 + np.abs(kpv) + np.abs(kdv))
        pts_kp = np.concatenate([kpv + d * nx, kpv - d * nx])
        pts_kd = np.concatenate([kdv + d * ny, kdv - d * ny])
        coeffs, taus = _pd_build(alpha, mu)(pts_kp, pts_kd)
        cnt = count_roots_batch(coeffs, taus, 0.0)
        m = wv.size
        return (cnt[:m] == 0) | (cnt[m:] == 0)

    best: tuple[float, np.ndarray, int, np.ndarray] | None = None
    for w in branches:
        kp, kd = _pd_curve_points(w, alpha, mu)
        keep = (kp > 0) & (kp < box) & (np.abs(kd) < box)
        on = np.zeros(w.size, dtype=bool)
        if np.any(keep):
            on[keep] = sides(w[keep], 1e-4)
        if np.any(on):
            i = int(np.flatnonzero(on)[np.argmax(kp[on])])
            if best is None or kp[i] > best[0]:
                best = (float(kp[i]), w, i, on)
    if best is None:
        return None
    _, w, i, on = best

    def is_boundary(x: float) -> bool:
        return bool(sides(np.array([x]), 1e-7)[0])

    left_on = i > 0 and on[i - 1]
    right_on = i + 1 < w.size and on[i + 1]
    corner = False
    wb = float(w[i])
    if left_on and right_on:
        res = minimize_scalar(
            lambda x: -_pd_curve_points(np.array([x]), alpha, mu)[0][0],
            bounds=(w[i - 1], w[i + 1]),
            method="bounded",
            options={"xatol": 1e-12},
        )
        if is_boundary(float(res.x)):
            wb = float(res.x)
        else:
            corner = True
    else:
        corner = True
    if corner:
        # the stable boundary leaves this branch between w[i] and an off-boundary neighbour
        nb = [j for j in (i - 1, i + 1) if 0 <= j < w.size and not on[j]]
        kbest, wbest = -math.inf, wb
        for j in nb:
            lo, hi = float(w[i]), float(w[j])
            for _ in range(50):
                mid = 0.5 * (lo + hi)
                if is_boundary(mid):
                    lo = mid
                else:
                    hi = mid
            kv = float(_pd_curve_points(np.array([lo]), alpha, mu)[0][0])
            if kv > kbest:
                kbest, wbest = kv, lo
        wb = wbest
    kpb, kdb = _pd_curve_points(np.array([wb]), alpha, mu)
    return KpMax(float(kpb[0]), float(kdb[0]), float(wb), corner)


# ------------------------------- PID + TDF on the LuGre stage (Gupta, Wang & Barry 2020)


@dataclass(frozen=True)
class PidTdfPlant:
    """Dimensionless motion-stage + LuGre parameters (Table 1, Eq. 10) and the PID gains.

    zeta = kd*/(2 m_t w0), ki = ki*/(m_t w0^3); v_rv the reference velocity (pure slip, v_r > 0).
    """

    zeta: float = 0.2
    ki: float = 0.1
    sigma0: float = 110.0
    sigma1: float = 1.37
    sigma2: float = 0.0823
    fs: float = 0.44
    fc: float = 0.35
    a: float = 2.5
    v_rv: float = 0.1

    def __post_init__(self) -> None:
        for name in ("zeta", "ki", "sigma0", "sigma1", "sigma2", "fs", "fc", "a", "v_rv"):
            v = getattr(self, name)
            if not isinstance(v, (int, float)) or not math.isfinite(v):
                raise ModelError(f"{name}: expected a finite number, got {v!r}")
        if self.v_rv <= 0:
            raise ModelError(f"v_rv: expected > 0 (pure slipping, Eq. 15), got {self.v_rv}")
        if self.fc <= 0 or self.fs <= 0:
            raise ModelError("fc, fs: expected > 0 (g(v) > 0, Eq. 9)")

    def coefficients(self) -> dict[str, float]:
        """g0, g1, h0, h1, h2, c = v_rv sigma0 g0, a1, a2 of Eqs. (13)-(22)."""
        v = self.v_rv
        g = self.fc + (self.fs - self.fc) * math.exp(-self.a * v)  # Eq. (9)
        dg = -(self.fs - self.fc) * self.a * math.exp(-self.a * v)
        g0 = 1.0 / g
        g1 = -dg / g**2  # Eq. (14)
        h0 = 1.0 / g0
        h1 = self.sigma2 - h0 * self.sigma1 * v * g1 + 2 * self.zeta
        h2 = self.sigma0 * (1 - self.sigma1 * v * g0)
        c = v * self.sigma0 * g0
        a1 = h1 + c
        a2 = h1 * c - v * g1 * h0 * h2 + 1.0
        return {"g0": g0, "g1": g1, "h0": h0, "h1": h1, "h2": h2, "c": c, "a1": a1, "a2": a2}

    def polynomials(self) -> tuple[np.ndarray, np.ndarray]:
        """P(l) and G(l) with Eq. (22) = P(l) + K0 (1 - e^{-l T}) G(l)."""
        k = self.coefficients()
        P = np.array([1.0, k["a1"], k["a2"], self.ki + k["c"], self.ki * k["c"]])
        G = np.array([1.0, k["c"], 0.0])
        return P, G


def pid_tdf_quasipolynomial(T: float, K0: float, plant: PidTdfPlant) -> QuasiPolynomial:
    """Eq. (22) as a quasi-polynomial in l with delay T."""
    T = _check_pos(T, "T", allow_zero=True)
    P, G = plant.polynomials()
    return QuasiPolynomial([(np.polyadd(P, K0 * G), 0.0), (-K0 * G, T)])


def pid_tdf_k0(omega: np.ndarray | float, plant: PidTdfPlant, printed: bool = False) -> np.ndarray:
    """K0 on the Hopf boundary at frequency w (Eq. 24, corrected).

    With W = -P(iw)/G(iw), Eq. (22) at l = iw reads K0 (1 - e^{-iwT}) = W, and |1 - e^{-iwT}|^2
    = 2 - 2 cos(wT) gives K0 = |W|^2 / (2 Re W). ``printed=True`` returns the paper's Eq. (24) as
    printed, which lacks the factor 2 (it equals twice the correct value).
    """
    w = np.asarray(omega, dtype=float)
    P, G = plant.polynomials()
    lam = 1j * w
    W = -np.polyval(P, lam) / np.polyval(G, lam)
    k0 = np.abs(W) ** 2 / (2.0 * W.real)
    return 2.0 * k0 if printed else k0


def _pid_tdf_T0(omega: np.ndarray, K0: np.ndarray, plant: PidTdfPlant) -> np.ndarray:
    """Smallest T >= 0 with e^{-iwT} = 1 - W/K0 (Eq. 25, n = 0)."""
    P, G = plant.polynomials()
    lam = 1j * omega
    W = -np.polyval(P, lam) / np.polyval(G, lam)
    e = 1.0 - W / K0
    return np.mod(-np.angle(e), 2 * np.pi) / omega


def pid_tdf_omega1(plant: PidTdfPlant) -> float:
    """Eq. (27) corrected: the zero of the denominator of Eq. (24),
    w1^2 = (sqrt(B^2 + 4 c^2) - B)/2 with B = c a1 - a2 (the printed form has a stray w^2)."""
    k = plant.coefficients()
    B = k["c"] * k["a1"] - k["a2"]
    return math.sqrt((math.sqrt(B * B + 4 * k["c"] ** 2) - B) / 2)


@dataclass(frozen=True)
class HopfPoint:
    """A Hopf point of Eq. (22) at fixed K0: delay T, frequency w, lobe n, and the crossing
    direction sign(Re dl/dT) (+1: a pair enters the right half-plane as T grows)."""

    T: float
    omega: float
    n: int
    direction: int

    def to_dict(self) -> dict:
        return {"T": self.T, "omega": self.omega, "n": self.n, "direction": self.direction}


def pid_tdf_hopf(
    K0: float, plant: PidTdfPlant, T_max: float = 50.0, omega_max: float = 50.0
) -> list[HopfPoint]:
    """All Hopf points (T <= T_max) of Eq. (22) at the given K0, sorted by T."""
    K0 = float(K0)
    if not math.isfinite(K0) or K0 == 0:
        raise ModelError(f"K0: expected a finite nonzero gain, got {K0!r}")
    T_max = _check_pos(T_max, "T_max")
    w1 = pid_tdf_omega1(plant)
    P, G = plant.polynomials()
    out: list[HopfPoint] = []
    for lo, hi in ((1e-6, w1 * (1 - 1e-9)), (w1 * (1 + 1e-9), omega_max)):
        w = np.geomspace(lo, hi, 200001) if lo > 0 else np.linspace(lo, hi, 200001)
        g = pid_tdf_k0(w, plant) - K0
        idx = np.flatnonzero(np.sign(g[:-1]) * np.sign(g[1:]) < 0)
        for i in idx:
            if (
                not (np.isfinite(g[i]) and np.isfinite(g[i + 1]))
                or abs(g[i]) > 1e6
                or abs(g[i + 1]) > 1e6
            ):
                continue
            wc = brentq(
                lambda x: float(pid_tdf_k0(x, plant)) - K0, w[i], w[i + 1], xtol=1e-15, rtol=1e-15
            )
            T0 = float(_pid_tdf_T0(np.array([wc]), np.array([K0]), plant)[0])
            n = 0
            while T0 + 2 * np.pi * n / wc <= T_max:
                T = T0 + 2 * np.pi * n / wc
                lam = 1j * wc
                e = np.exp(-lam * T)
                dQdl = np.polyval(np.polyder(np.polyadd(P, K0 * G)), lam) - K0 * e * (
                    np.polyval(np.polyder(G), lam) - T * np.polyval(G, lam)
                )
                dQdT = K0 * lam * e * np.polyval(G, lam)
                out.append(HopfPoint(T, wc, n, int(np.sign((-dQdT / dQdl).real))))
                n += 1
    out.sort(key=lambda h: h.T)
    return out


def pid_tdf_d_curves(
    plant: PidTdfPlant,
    T_max: float,
    K0_range: tuple[float, float],
    lobes: int | None = None,
    n: int = 8000,
) -> list[DCurve]:
    """Hopf D-curves w -> (T_n(w), K0(w)) of Eqs. (24)-(25, corrected), one per lobe n."""
    w1 = pid_tdf_omega1(plant)
    curves = []
    for lo, hi, tag in ((1e-4, w1 * (1 - 1e-7), "w<w1"), (w1 * (1 + 1e-7), 60.0, "w>w1")):
        w = np.geomspace(lo, hi, n)
        k0 = pid_tdf_k0(w, plant)
        m = (k0 >= K0_range[0] - 0.5 * abs(K0_range[1] - K0_range[0])) & (
            k0 <= K0_range[1] + 0.5 * abs(K0_range[1] - K0_range[0])
        )
        if np.count_nonzero(m) < 2:
            continue
        w, k0 = w[m], k0[m]
        T0 = _pid_tdf_T0(w, k0, plant)
        nmax = (
            lobes
            if lobes is not None
            else int(math.ceil(T_max * float(np.max(w)) / (2 * np.pi))) + 1
        )
        for j in range(nmax + 1):
            T = T0 + 2 * np.pi * j / w
            mm = T <= T_max * 1.5
            if np.count_nonzero(mm) < 2:
                continue
            # break the polyline where T jumps (phase wrap) so it is not drawn across
            Tj = np.where(mm, T, np.nan)
            jump = np.abs(np.diff(Tj, prepend=Tj[0])) > 0.25 * T_max
            Tj[jump] = np.nan
            curves.append(DCurve(f"Hopf n={j} ({tag})", Tj, k0, w))
    return curves


def pid_tdf_chart(
    plant: PidTdfPlant,
    T_range: tuple[float, float] = (0.0, 12.0),
    K0_range: tuple[float, float] = (0.0, 1.5),
    n: int = 161,
    progress: bool = False,
    marks: dict[str, tuple[float, float]] | None = None,
) -> Chart:
    """D-subdivision chart of Eq. (22) in the (T, K0) plane (cf. Figs. 3-6)."""
    xs = np.linspace(T_range[0], T_range[1], n)
    ys = np.linspace(K0_range[0], K0_range[1], n)
    P, G = plant.polynomials()

    def build(T: np.ndarray, K0: np.ndarray):
        c0 = P[None, :] + K0[:, None] * np.concatenate([[0.0, 0.0], G])[None, :]
        c1 = -K0[:, None] * G[None, :]
        return [c0, c1], [0.0, T]

    curves = pid_tdf_d_curves(plant, T_range[1], K0_range)
    return _grid_chart(
        f"pid_tdf_zeta{plant.zeta:g}_ki{plant.ki:g}",
        "T",
        "K0",
        xs,
        ys,
        build,
        curves,
        0.0,
        progress,
        marks,
    )
