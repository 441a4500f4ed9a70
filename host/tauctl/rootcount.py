"""Certified root counts of retarded quasi-polynomials right of a vertical line.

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
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np

from .errors import ModelError, TauctlError

__all__ = [
    "check_grid",
    "QuasiPolynomial",
    "OnBoundary",
    "count_roots_right",
    "count_roots_batch",
    "real_coefficients",
]

_PHASE_STEP = math.pi / 4  # largest accepted phase change per sample interval
_MAX_SAMPLES = 2_000_000  # per count; beyond this the line is declared (numerically) on a root


class OnBoundary(TauctlError):
    """Q has a root on (or numerically indistinguishable from) the counting line."""


def real_coefficients(value: object, name: str) -> np.ndarray:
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
            c = real_coefficients(coeffs, f"term {k} coefficients")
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
        p0 = real_coefficients(items[0][1], "delay-free term")
        if not np.any(p0):
            raise ModelError("quasi-polynomial: the delay-free term is zero")
        n = p0.size - 1
        if n == 0:
            raise ModelError("quasi-polynomial: the delay-free term must have degree >= 1")
        out = [(p0, 0.0)]
        for t, c in items[1:]:
            c = real_coefficients(c, f"term with delay {t}")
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
    nw = int(math.ceil(w_max / step0)) + 1
    check_grid(nw, 1, tau_max, w_max)
    w = np.linspace(0.0, w_max, nw)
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
            nw = int(math.ceil(w_max / step)) + 1
            check_grid(nw, idx.size, tau_max, w_max)
            w = np.linspace(0.0, w_max, nw)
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


#: Bytes per (point, frequency) of a root count's working arrays: the quasi-polynomial, its
#: derivative and the phase steps (complex), the scale and the rate (real), with headroom for
#: the refinement of count_roots_right.
_GRID_BYTES = 96


def check_grid(nw: int, npts: int, tau_max: float, w_max: float) -> None:
    """Refuse a frequency grid that would not fit the memory budget (a long delay or a large
    root modulus makes the argument-principle grid long): a BudgetError naming the delay."""
    from . import budget

    need = float(nw) * float(npts) * _GRID_BYTES
    if need > budget.current():
        budget.check("delay", need, got=f"tau = {tau_max:.6g} s (a grid of {nw:.3g} frequencies "
                     f"up to {w_max:.3g} rad/s for {npts} point{'s' if npts != 1 else ''})",
                     what="root counts on a frequency grid")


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


