"""Proportional-retarded (PR) tuning for maximal decay rate (Ochoa-Ortega et al. 2019).

The closed loop of an LTI plant with the PR law (Eq. 4) has the characteristic quasi-polynomial

    Q(s) = p(s) + kr q(s) exp(-s tau)                                          (Eq. 6)

for real polynomials p, q with deg q < deg p. For the flexible-joint arm after feedback
linearisation (a chain of four integrators, Eq. 41) under u = -kp e1 + kr e1(t - tau) - a1 e3
- a2 e4, p(s) = s^4 + a2 s^3 + a1 s^2 + kp and q(s) = -1 (Eq. 46);
:func:`pr_chain_polynomials` builds the same for any chain length.

Proposition 2 (general p, q). Q has a root of multiplicity >= 3 at s = -sigma when
Q = Q' = Q'' = 0 there. Writing P_k = p^(k)(-sigma), Q_k = q^(k)(-sigma), N = P_1 Q_0 - P_0 Q_1:

    F(sigma) = P_0 P_2 Q_0^2 - P_0^2 Q_0 Q_2 - 2 P_0 Q_1 N - N^2 = 0   (Eq. 18 x (-P_0 Q_0^2))
    tau      = -N / (P_0 Q_0)                                            (Eq. 19/23)
    kr       = -P_0 / Q_0 * exp(-sigma tau)                              (Eq. 15 at the root)

F is a polynomial in sigma; sigma* is its smallest positive real root giving tau > 0. For the
flexible joint F equals -f of Eq. (57) and (tau, kr) reduce to Eqs. (58)-(59).

The result is checked, not assumed: the multiplicity is the order of the first derivative of Q at
-sigma* that does not vanish, and dominance is certified by two exact root counts
(:func:`tauctl.rootcount.count_roots_right`): no root right of -sigma* + eps, exactly the triple
root right of -sigma* - eps.

Proposition 1 (sigma-stability boundaries in (tau, kr)): a root crosses Re s = -sigma when
kr = -p(-sigma)/q(-sigma) exp(-sigma tau) (real crossing, Eq. 15) or, for w > 0, on the curves
kr exp(sigma tau) exp(-i w tau) = -p(-sigma + i w)/q(-sigma + i w) (Eqs. 16-17; see errata for the
sign of Eq. 16). :func:`sigma_boundaries` samples them; :func:`tau_intervals` gives, at fixed kr,
the delays where a root crosses and the root count right of -sigma between them.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy.optimize import brentq

from .charts import Chart, DCurve, build_chart
from .errors import ModelError
from .rootcount import (
    QuasiPolynomial,
    check_grid,
    count_roots_right,
    real_coefficients,
)

__all__ = [
    "pr_chain_polynomials",
    "PRTuning",
    "tune_pr",
    "f_sigma_polynomial",
    "pr_quasipolynomial",
    "TauInterval",
    "tau_intervals",
    "sigma_boundaries",
    "pr_chart",
]


def _finite(value: object, name: str) -> float:
    try:
        v = float(value)  # type: ignore[arg-type]
    except (TypeError, ValueError) as exc:
        raise ModelError(f"{name}: expected a finite number, got {value!r}") from exc
    if not math.isfinite(v):
        raise ModelError(f"{name}: expected a finite number, got {value!r}")
    return v


def pr_chain_polynomials(kp: float, alphas: Sequence[float]) -> tuple[np.ndarray, np.ndarray]:
    """p, q of Eq. (6) for a chain of n = len(alphas) + 2 integrators under the PR law (Eq. 4).

    e1^(n) = -kp e1 + kr e1(t - tau) - sum_j alphas[j-1] e1^(j+1), so
    p(s) = s^n + alphas[-1] s^(n-1) + ... + alphas[0] s^2 + kp and q(s) = -1.
    For n = 4 this is Eq. (46): p = s^4 + a2 s^3 + a1 s^2 + kp.
    """
    kp = _finite(kp, "kp")
    al = [_finite(a, f"alpha{j + 1}") for j, a in enumerate(alphas)]
    n = len(al) + 2
    p = np.zeros(n + 1)
    p[0] = 1.0
    for j, a in enumerate(al, start=1):  # alpha_j multiplies s^(j+1)
        p[n - (j + 1)] = a
    p[n] = kp
    return p, np.array([-1.0])


def _shifted_derivatives(c: np.ndarray, order: int) -> list[np.ndarray]:
    """Coefficients (in sigma, highest first) of c^(k)(-sigma) for k = 0..order."""
    out = []
    d = c
    for _ in range(order + 1):
        m = d.size - 1
        out.append(np.array([d[i] * (-1.0) ** (m - i) for i in range(m + 1)]))
        d = np.polyder(d) if d.size > 1 else np.zeros(1)
    return out


def f_sigma_polynomial(p: Sequence[float], q: Sequence[float]) -> np.ndarray:
    """F(sigma) of Proposition 2 as polynomial coefficients in sigma (highest first)."""
    p = real_coefficients(p, "p")
    q = real_coefficients(q, "q")
    P0, P1, P2 = _shifted_derivatives(p, 2)
    Q0, Q1, Q2 = _shifted_derivatives(q, 2)
    mul, add = np.polymul, np.polyadd
    N = add(mul(P1, Q0), -mul(P0, Q1))
    F = add(mul(mul(P0, P2), mul(Q0, Q0)), -mul(mul(P0, P0), mul(Q0, Q2)))
    F = add(F, add(-2.0 * mul(mul(P0, Q1), N), -mul(N, N)))
    return np.trim_zeros(F, "f") if np.any(F) else np.zeros(1)


def pr_quasipolynomial(
    p: Sequence[float], q: Sequence[float], kr: float, tau: float
) -> QuasiPolynomial:
    """Q(s) = p(s) + kr q(s) exp(-s tau)."""
    q = real_coefficients(q, "q")
    return QuasiPolynomial([(p, 0.0), (_finite(kr, "kr") * q, tau)])


@dataclass(frozen=True)
class PRTuning:
    """Result of :func:`tune_pr`: the maximal decay rate design (Proposition 2).

    sigma [1/s], tau [s], kr [plant input unit / output unit]; ``multiplicity`` of the root at
    -sigma; ``dominant`` when no other root has Re s >= -sigma (certified by root counts with
    margin ``eps``); ``candidates`` all positive real roots of F with their (tau, kr).
    """

    sigma: float
    tau: float
    kr: float
    multiplicity: int
    dominant: bool
    eps: float
    count_right_of_minus_sigma_plus_eps: int
    count_right_of_minus_sigma_minus_eps: int
    derivatives: tuple[float, ...]
    f_coefficients: tuple[float, ...]
    candidates: tuple[tuple[float, float, float], ...]
    rightmost: tuple[dict, ...] = ()

    def to_dict(self) -> dict:
        return {
            "sigma": self.sigma,
            "tau": self.tau,
            "kr": self.kr,
            "multiplicity": self.multiplicity,
            "dominant": self.dominant,
            "eps": self.eps,
            "roots_right_of_minus_sigma_plus_eps": self.count_right_of_minus_sigma_plus_eps,
            "roots_right_of_minus_sigma_minus_eps": self.count_right_of_minus_sigma_minus_eps,
            "Q_derivatives_at_minus_sigma": list(self.derivatives),
            "f_sigma_coefficients": list(self.f_coefficients),
            "candidates": [{"sigma": s, "tau": t, "kr": k} for s, t, k in self.candidates],
            "rightmost_roots": list(self.rightmost),
        }


def _tau_kr(p: np.ndarray, q: np.ndarray, sigma: float) -> tuple[float, float]:
    s = -sigma
    P0, P1 = np.polyval(p, s), np.polyval(np.polyder(p), s)
    Q0 = np.polyval(q, s)
    Q1 = np.polyval(np.polyder(q), s) if q.size > 1 else 0.0
    if P0 == 0.0 or Q0 == 0.0:
        return math.nan, math.nan
    tau = -(P1 * Q0 - P0 * Q1) / (P0 * Q0)
    kr = -P0 / Q0 * math.exp(-sigma * tau)
    return float(tau), float(kr)


def _multiplicity(qp: QuasiPolynomial, s: float, max_order: int = 8) -> tuple[int, list[float]]:
    """Order of the first non-vanishing derivative of qp at s (relative test at 1e-9)."""
    ders = []
    for k in range(max_order + 1):
        d = complex(qp.derivative(np.array([s + 0j]), k)[0])
        # size of the individual contributions to the k-th derivative
        scale = 0.0
        for c, t in qp.terms:
            e = math.exp(-s * t) if t else 1.0
            dc = c
            for j in range(k + 1):
                if j > 0:
                    dc = np.polyder(dc) if dc.size > 1 else np.zeros(1)
                scale += math.comb(k, j) * abs(np.polyval(dc, s)) * t ** (k - j) * e
        ders.append(d.real)
        if abs(d) > 1e-9 * max(scale, 1e-300):
            return k, ders
    return max_order + 1, ders


def tune_pr(
    p: Sequence[float], q: Sequence[float], eps: float | None = None, spectrum_count: int = 5
) -> PRTuning:
    """sigma*, tau*, kr* of Proposition 2 for Q(s) = p(s) + kr q(s) exp(-s tau).

    Parameters
    ----------
    p, q : real polynomial coefficients, highest power first, deg q < deg p.
    eps : float, optional
        Margin of the dominance counts [1/s]; default 1e-3 * max(1, sigma*).
    spectrum_count : int
        Rightmost roots to list from the spectrum engine (:mod:`tauctl.spectrum`, an independent
        method: Chebyshev discretisation + Newton + argument-principle certificate); 0 skips it.

    Raises
    ------
    ModelError
        if F(sigma) has no positive real root giving a positive delay.
    """
    p = real_coefficients(p, "p")
    q = real_coefficients(q, "q")
    if q.size >= p.size:
        raise ModelError(
            f"q: degree {q.size - 1} must be below deg p = {p.size - 1} (retarded type)"
        )
    if p.size < 2:
        raise ModelError("p: degree must be >= 1")
    F = f_sigma_polynomial(p, q)
    if F.size < 2:
        raise ModelError("Proposition 2: F(sigma) is constant; no triple root exists")
    roots = np.roots(F)
    scale = max(1.0, float(np.max(np.abs(roots))))
    cands = []
    for r in roots:
        if abs(r.imag) > 1e-7 * scale or r.real <= 0:
            continue
        x = r.real
        # polish on the real axis
        lo, hi = x * (1 - 1e-6), x * (1 + 1e-6)
        if np.polyval(F, lo) * np.polyval(F, hi) < 0:
            x = brentq(lambda v: np.polyval(F, v), lo, hi, xtol=1e-15, rtol=1e-15)
        tau, kr = _tau_kr(p, q, x)
        if math.isfinite(tau) and tau > 0:
            cands.append((float(x), tau, kr))
    cands.sort()
    if not cands:
        raise ModelError(
            "Proposition 2: F(sigma) has no positive real root with tau > 0 "
            f"(roots: {', '.join(f'{r:.6g}' for r in roots)})"
        )
    sigma, tau, kr = cands[0]
    qp = pr_quasipolynomial(p, q, kr, tau)
    mult, ders = _multiplicity(qp, -sigma)
    e = 1e-3 * max(1.0, sigma) if eps is None else float(eps)
    n_plus = count_roots_right(qp, -sigma + e)
    n_minus = count_roots_right(qp, -sigma - e)
    rightmost: tuple[dict, ...] = ()
    if spectrum_count > 0:
        from .spectrum import rightmost_roots

        sp = rightmost_roots(qp.to_dde(), count=spectrum_count)
        rightmost = tuple(r.as_dict() for r in sp.roots)
    return PRTuning(
        sigma=sigma,
        tau=tau,
        kr=kr,
        multiplicity=mult,
        dominant=(n_plus == 0 and n_minus == mult),
        eps=e,
        count_right_of_minus_sigma_plus_eps=n_plus,
        count_right_of_minus_sigma_minus_eps=n_minus,
        derivatives=tuple(ders),
        f_coefficients=tuple(float(x) for x in F),
        candidates=tuple(cands),
        rightmost=rightmost,
    )


@dataclass(frozen=True)
class TauInterval:
    """Delays [tau_lo, tau_hi) [s] at fixed kr with ``count`` roots right of -sigma."""

    tau_lo: float
    tau_hi: float
    count: int


def _crossing_taus(
    p: np.ndarray, q: np.ndarray, sigma: float, kr: float, tau_max: float
) -> list[tuple[float, float]]:
    """(tau, w) in (0, tau_max] where Q has a root -sigma + i w, w >= 0, at fixed kr."""
    out: list[tuple[float, float]] = []
    # real crossing (w = 0): p(-sigma) + kr q(-sigma) e^{sigma tau} = 0
    ratio = -np.polyval(p, -sigma) / (kr * np.polyval(q, -sigma))
    if sigma != 0 and ratio > 0:
        t = math.log(ratio) / sigma
        if 0 < t <= tau_max:
            out.append((t, 0.0))
    # complex crossings: K e^{-i w tau} = -R(w), K = kr e^{sigma tau}, R = p/q at -sigma + i w
    deg_gap = p.size - q.size
    # frequency range: |R(w)| grows like w^deg_gap; beyond w_hi the modulus condition needs
    # tau > tau_max (sigma > 0) or has no solution (sigma = 0).
    w_hi = 1.0
    for _ in range(200):
        s = -sigma + 1j * w_hi
        mod = abs(np.polyval(p, s) / np.polyval(q, s)) / abs(kr)
        need = math.log(mod) / sigma if sigma > 0 else (0.0 if mod > 2 else -1.0)
        if (sigma > 0 and need > 2 * tau_max) or (sigma == 0 and need == 0.0):
            break
        w_hi *= 1.5
    w_hi *= 2 ** (1 / max(deg_gap, 1))
    n = max(20001, int(min(w_hi * tau_max * 400, 2.0**62)))
    check_grid(n, 1, tau_max, w_hi)  # a long tau_max needs a long frequency grid
    w = np.linspace(1e-9 * w_hi, w_hi, n)
    s = -sigma + 1j * w
    R = np.polyval(p, s) / np.polyval(q, s)
    if sigma > 0:
        tmod = np.log(np.abs(R) / abs(kr)) / sigma
        phase = np.unwrap(np.angle(-R / kr)) + w * tmod  # = 0 mod 2 pi on a crossing
        valid = (tmod > 0) & (tmod <= tau_max)
        kmin, kmax = (
            math.floor(np.min(phase) / (2 * np.pi)) - 1,
            math.ceil(np.max(phase) / (2 * np.pi)) + 1,
        )

        def tmod_f(x: float) -> float:
            return (
                math.log(
                    abs(np.polyval(p, -sigma + 1j * x) / np.polyval(q, -sigma + 1j * x)) / abs(kr)
                )
                / sigma
            )

        def phase_f(x: float, branch_ref: float) -> float:
            r = np.polyval(p, -sigma + 1j * x) / np.polyval(q, -sigma + 1j * x)
            a = np.angle(-r / kr)
            a += 2 * np.pi * round((branch_ref - a) / (2 * np.pi))
            return a + x * tmod_f(x)

        for m in range(kmin, kmax + 1):
            g = phase - 2 * np.pi * m
            idx = np.flatnonzero(np.sign(g[:-1]) * np.sign(g[1:]) < 0)
            for i in idx:
                if not (valid[i] or valid[i + 1]):
                    continue
                ref = float(np.unwrap(np.angle(-R / kr))[i])
                try:
                    x = brentq(
                        lambda v, ref=ref, m=m: phase_f(v, ref) - 2 * np.pi * m,
                        w[i],
                        w[i + 1],
                        xtol=1e-14,
                    )
                except ValueError:
                    continue
                t = tmod_f(x)
                if 0 < t <= tau_max:
                    out.append((t, float(x)))
    else:
        # sigma = 0: |R(w)| = |kr| fixes w; the phase gives a family of delays
        g = np.abs(R) - abs(kr)
        idx = np.flatnonzero(np.sign(g[:-1]) * np.sign(g[1:]) < 0)
        for i in idx:
            x = brentq(
                lambda v: abs(np.polyval(p, 1j * v) / np.polyval(q, 1j * v)) - abs(kr),
                w[i],
                w[i + 1],
                xtol=1e-14,
            )
            a = float(np.angle(-(np.polyval(p, 1j * x) / np.polyval(q, 1j * x)) / kr))
            j = 0
            while True:
                t = (-a + 2 * np.pi * j) / x
                j += 1
                if t <= 0:
                    continue
                if t > tau_max:
                    break
                out.append((t, x))
    out.sort()
    return out


def tau_intervals(
    p: Sequence[float], q: Sequence[float], sigma: float, kr: float, tau_max: float
) -> tuple[list[tuple[float, float]], list[TauInterval]]:
    """Delays in (0, tau_max] at which a root crosses Re s = -sigma for fixed kr, and the root
    count right of -sigma on each interval between them.

    Returns
    -------
    crossings : list of (tau [s], w [rad/s]) with w the crossing frequency (0 = real root)
    intervals : list of :class:`TauInterval` covering (0, tau_max]
    """
    p = real_coefficients(p, "p")
    q = real_coefficients(q, "q")
    sigma = _finite(sigma, "sigma")
    kr = _finite(kr, "kr")
    tau_max = _finite(tau_max, "tau_max")
    if sigma < 0:
        raise ModelError(f"sigma: expected a decay rate >= 0, got {sigma}")
    if tau_max <= 0:
        raise ModelError(f"tau_max: expected a positive delay, got {tau_max}")
    if kr == 0:
        raise ModelError("kr: expected a nonzero gain")
    crossings = _crossing_taus(p, q, sigma, kr, tau_max)
    edges = [0.0] + [t for t, _ in crossings] + [tau_max]
    intervals = []
    for lo, hi in zip(edges[:-1], edges[1:], strict=True):
        if hi - lo <= 1e-12 * tau_max:
            continue
        mid = 0.5 * (lo + hi)
        cnt = count_roots_right(pr_quasipolynomial(p, q, kr, mid), -sigma)
        if intervals and intervals[-1].count == cnt:
            intervals[-1] = TauInterval(intervals[-1].tau_lo, hi, cnt)
        else:
            intervals.append(TauInterval(lo, hi, cnt))
    return crossings, intervals


def sigma_boundaries(
    p: Sequence[float],
    q: Sequence[float],
    sigma: float,
    tau_max: float,
    branches: int = 3,
    n: int = 4000,
) -> list[DCurve]:
    """The sigma-stability boundary curves of Proposition 1 in the (tau, kr) plane.

    One curve for the real crossing (Eq. 15) and, for each branch j, the curve
    w -> (tau_j(w), kr_j(w)) of Eqs. (16)-(17), clipped to 0 < tau <= tau_max.
    """
    p = real_coefficients(p, "p")
    q = real_coefficients(q, "q")
    sigma = _finite(sigma, "sigma")
    tau = np.linspace(0.0, tau_max, n)
    kr0 = -np.polyval(p, -sigma) / np.polyval(q, -sigma) * np.exp(-sigma * tau)
    curves = [DCurve(f"s=-{sigma:g} (real)", tau, kr0, np.zeros_like(tau))]
    w_hi = 10.0 * (branches + 1) * math.pi / tau_max
    w = np.linspace(1e-6, w_hi, 40 * n)
    s = -sigma + 1j * w
    R = np.polyval(p, s) / np.polyval(q, s)
    base = np.unwrap(np.angle(-R))
    for sign in (1.0, -1.0):
        ph = base if sign > 0 else base + np.pi
        for j in range(-branches, branches + 1):
            t = -(ph + 2 * np.pi * j) / w
            kr = sign * np.abs(R) * np.exp(-sigma * np.clip(t, 0, None))
            m = (t > 0) & (t <= tau_max)
            if np.count_nonzero(m) < 2:
                continue
            curves.append(
                DCurve(f"w>0 branch {j:+d}{'' if sign > 0 else ' (kr<0)'}", t[m], kr[m], w[m])
            )
    return curves


def pr_chart(
    p: Sequence[float],
    q: Sequence[float],
    sigma: float,
    tau_range: tuple[float, float],
    kr_range: tuple[float, float],
    n: int = 120,
    progress: bool = False,
    marks: dict[str, tuple[float, float]] | None = None,
) -> Chart:
    """Root count right of -sigma over a (tau, kr) grid, with the Proposition 1 boundaries."""
    p = real_coefficients(p, "p")
    q = real_coefficients(q, "q")
    taus = np.linspace(tau_range[0], tau_range[1], n)
    krs = np.linspace(kr_range[0], kr_range[1], n)

    def build(tau: np.ndarray, kr: np.ndarray):
        return [np.broadcast_to(p, (tau.size, p.size)), kr[:, None] * q[None, :]], [0.0, tau]

    curves = [c for c in sigma_boundaries(p, q, sigma, tau_range[1]) if c.y.size]
    return build_chart(
        f"pr_sigma{sigma:g}",
        "tau [s]",
        "kr",
        taus,
        krs,
        build,
        curves,
        -sigma,
        progress,
        marks,
        f"roots with Re s > -{sigma:g}",
    )
