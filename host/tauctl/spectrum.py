"""Rightmost characteristic roots of a linear retarded DDE, with a completeness certificate.

Method (the infinitesimal-generator approach of Breda, Maset and Vermiglio, SIAM J. Sci. Comput.
27 (2005) 482-495, as used by DDE-BIFTOOL's ``dde_stst_eig_cheb`` and TRACE-DDE):

1. **Seeds.** The solution operator's generator acts on functions on [-tau_max, 0]. It is
   discretised by collocation at the N+1 Chebyshev extremal points theta_j; the derivative rows are
   the Chebyshev differentiation matrix and the boundary row is A0 phi(0) + sum_k Ak p(-tau_k), with
   p the interpolant (barycentric formula). Only the r outputs the delays read (the row space of
   the stacked Ak) need a history, so the matrix has n + r N rows, with exactly the full
   collocation's eigenvalues bar the differentiation block's own (:func:`ig_eigenvalues`). N starts
   from the root-modulus bound below; a finer one (x1.6) only adds seeds.
2. **Newton.** Each seed is refined by Newton's method on f(s) = det Delta(s),
   Delta(s) = s I - A0 - sum_k Ak exp(-s tau_k), using f'/f = trace(Delta^-1 Delta') from one LU
   per point and BLAS products (through the determinant lemma when the delays have low rank).
3. **Clusters, only where ill-separated.** A first-order condition estimate (one SVD per point)
   says which points a relative change within 10 ``multiple_tol`` could merge, or which may be
   multiple; only those are analysed together on a small circle: the trapezoidal rule (spectrally
   accurate on a circle) gives the moments
   p_k = (1/2 pi i) oint ((s-c)/r)^k trace(Delta^-1 Delta') ds; p_0 is the number of roots inside
   (argument principle), p_1/p_0 their mean, and the Hankel pencil of p_0..p_{2m-1} the individual
   roots (Kravanja-Sakurai-Van Barel). A cluster within ``multiple_tol`` of an exact m-fold root is
   one reported root: the cluster mean, with multiplicity m. The mean of a cluster is well
   conditioned even when the individual roots (of an m-fold root perturbed by rounding) are not,
   so a triple root comes out as one accurate root of multiplicity 3, never as three poor ones.
   The other points are simple roots, confirmed by the count of step 4.
4. **Certificate.** Every root with Re s >= min_re satisfies |s| <= rho(|A0| + sum_k |Ak|
   exp(-min_re tau_k)) = Y (s is an eigenvalue of A0 + sum_k Ak exp(-s tau_k), and the spectral
   radius is monotone on nonnegative matrices). The number of roots in the rectangle
   [x_left, Y'] x [-Y', Y'] (Y' slightly above Y; x_left <= min_re, moved off any root) is the
   winding number of det Delta along its boundary, tracked by adaptive phase continuation (each
   step below pi/6, every step checked by bisection; the upper half of the boundary suffices, the
   coefficients being real). The result is certified when that number equals the sum of the
   multiplicities found; if not, more seeds, then the contour analysis of every candidate group,
   without recomputing what was found.

Roots are returned sorted by descending real part (rightmost first); a conjugate pair lists the
positive imaginary part first. The certificate is numerical (floating point, adaptive sampling),
not interval arithmetic.
"""

from __future__ import annotations

import dataclasses
import functools
from dataclasses import asdict, dataclass, field
from math import comb

import numpy as np

from .dde import DDE
from .errors import ModelError
from .numerics import (
    ContourError,
    newton,
    phase_change,
    single_thread_blas,
    union_groups,
)
from .numerics import disk_moments as circle_moments

__all__ = [
    "Root",
    "Certificate",
    "Spectrum",
    "rightmost_roots",
    "ig_eigenvalues",
    "refine_root",
    "count_roots_in_disk",
    "count_roots_in_rectangle",
    "disk_moments",
    "root_bound",
    "backward_error",
]

_EPS = np.finfo(float).eps


# ---------------------------------------------------------------------------- results
@dataclass(frozen=True)
class Root:
    """One characteristic root (or cluster of roots reported as a multiple root).

    Attributes
    ----------
    value : complex
        The root [1/s]; for a multiple root, the mean of the cluster.
    multiplicity : int
        Number of roots in the cluster (algebraic multiplicity for an exact multiple root).
    residual : float
        Smallest singular value of Delta(value) (of the balanced system) [1/s].
    backward_error : float
        residual / (|s| + ||A0|| + sum_k ||Ak|| |exp(-s tau_k)|): the normwise backward error.
    confirmed : bool
        The argument-principle count on a circle of ``radius`` around ``value`` equals
        ``multiplicity``.
    radius : float
        Radius of that circle [1/s].
    spread : float
        Largest distance of the cluster's individual roots from ``value`` [1/s] (0 if simple).
    distance : float
        For a multiple root: the smallest relative change of the system's nonzero entries and
        delays that makes the cluster one exact m-fold root (0 for a simple root). A designed
        triple root whose parameters were rounded to 7 digits has distance ~1e-6.
    """

    value: complex
    multiplicity: int = 1
    residual: float = 0.0
    backward_error: float = 0.0
    confirmed: bool = False
    radius: float = 0.0
    spread: float = 0.0
    distance: float = 0.0

    @property
    def re(self) -> float:
        return float(self.value.real)

    @property
    def im(self) -> float:
        return float(self.value.imag)

    def as_dict(self) -> dict:
        return {
            "re": self.re,
            "im": self.im,
            "multiplicity": int(self.multiplicity),
            "residual": float(self.residual),
            "backward_error": float(self.backward_error),
            "confirmed": bool(self.confirmed),
            "radius": float(self.radius),
            "spread": float(self.spread),
            "distance": float(self.distance),
        }


@dataclass(frozen=True)
class Certificate:
    """Argument-principle count over the search region against the roots found.

    Attributes
    ----------
    region : (x_left, x_right, y_low, y_high)
        The rectangle [1/s]; every root with Re s >= x_left lies inside it (|s| <= bound).
    min_re : float
        The requested line; x_left <= min_re (moved left, off any root, when one is close).
    bound : float
        The modulus bound Y on roots with Re s >= x_left [1/s].
    count : int
        Winding number of det Delta along the boundary = number of roots inside.
    found : int
        Sum of the multiplicities of the roots returned.
    ok : bool
        ``count == found``.
    evaluations : int
        Evaluations of det Delta on the boundary.
    """

    region: tuple[float, float, float, float]
    min_re: float
    bound: float
    count: int
    found: int
    ok: bool
    evaluations: int = 0
    note: str = ""

    def as_dict(self) -> dict:
        d = asdict(self)
        d["region"] = [float(x) for x in self.region]
        return d


@dataclass(frozen=True)
class Spectrum:
    """Roots right of a line, rightmost first, with the certificate.

    Attributes
    ----------
    roots : tuple of Root
        Sorted by descending real part (then descending imaginary part).
    certificate : Certificate
    N : int
        Chebyshev discretisation index used for the seeds (0 for an ODE).
    """

    roots: tuple[Root, ...]
    certificate: Certificate
    N: int = 0
    info: dict = field(default_factory=dict)

    @property
    def values(self) -> np.ndarray:
        """Root values, repeated by multiplicity is *not* applied (one entry per reported root)."""
        return np.array([r.value for r in self.roots], dtype=complex)

    @property
    def abscissa(self) -> float:
        """Real part of the rightmost root (the spectral abscissa) [1/s]."""
        return self.roots[0].re if self.roots else float("-inf")

    @property
    def stable(self) -> bool:
        """True when every root found lies strictly in the open left half-plane."""
        return self.abscissa < 0.0

    def as_dict(self) -> dict:
        return {
            "roots": [r.as_dict() for r in self.roots],
            "certificate": self.certificate.as_dict(),
            "N": int(self.N),
        }


# ---------------------------------------------------------------------------- evaluation
_CHUNK_BYTES = 24 * 1024**2  # working set of one batch of n x n complex matrices


class _Evaluator:
    """Batched Delta(s), Delta'(s) and derived quantities for one (balanced) DDE.

    Delta at p points is one (p, k) x (k, n^2) product (BLAS) instead of a loop over delays;
    f'/f = trace(Delta^-1 Delta') is trace(Delta^-1) + sum_k tau_k e^{-s tau_k}
    <vec Delta^-1, vec Ak^T>: one LU (inverse) per point and one more product, never the n
    right-hand sides of Delta^-1 Delta'. Batches are cut so that no more than about 24 MB of
    matrices is live at once.
    """

    def __init__(self, dde: DDE) -> None:
        n = dde.n
        self._init(
            np.asarray(dde.A0, dtype=float),
            np.array([t for t, _ in dde.delays], dtype=float),
            np.array([a for _, a in dde.delays], dtype=float).reshape(-1, n, n),
        )

    @classmethod
    def from_arrays(cls, a0: np.ndarray, taus: np.ndarray, mats: np.ndarray) -> _Evaluator:
        obj = cls.__new__(cls)
        obj._init(a0, taus, mats)
        return obj

    def _init(self, a0: np.ndarray, taus: np.ndarray, mats: np.ndarray) -> None:
        n = a0.shape[0]
        self.n = n
        self.a0 = a0
        self.taus = taus
        self.mats = mats
        k = taus.size
        self.mats2 = mats.reshape(k, n * n).astype(complex)
        self.matsT2 = np.ascontiguousarray(mats.transpose(0, 2, 1)).reshape(k, n * n)
        self.eye = np.eye(n)
        self.a0flat = a0.reshape(1, n * n)
        self.norm0 = float(np.linalg.norm(self.a0, 2))
        self.normk = np.array([np.linalg.norm(a, 2) for a in self.mats])
        self.count = 0
        self.chunk = max(1, _CHUNK_BYTES // (3 * 16 * n * n))
        self.fast = _LowRank.build(self)

    def _batches(self, s: np.ndarray):
        for i in range(0, s.size, self.chunk):
            yield slice(i, min(i + self.chunk, s.size))

    def delta(self, s: np.ndarray) -> np.ndarray:
        s = np.atleast_1d(np.asarray(s, dtype=complex))
        self.count += s.size
        n = self.n
        if self.taus.size:
            d = np.exp(-np.outer(s, self.taus)) @ self.mats2
            d += self.a0flat
            np.negative(d, out=d)
        else:
            d = np.broadcast_to(-self.a0flat, (s.size, n * n)).astype(complex)
        d[:, :: n + 1] += s[:, None]
        return d.reshape(s.size, n, n)

    def ddelta(self, s: np.ndarray) -> np.ndarray:
        s = np.atleast_1d(np.asarray(s, dtype=complex))
        d = np.broadcast_to(self.eye.astype(complex), (s.size, self.n, self.n)).copy()
        if self.taus.size:
            e = np.exp(-np.outer(s, self.taus)) * self.taus
            d += (e @ self.mats2).reshape(s.size, self.n, self.n)
        return d

    def logderiv(self, s: np.ndarray) -> np.ndarray:
        """trace(Delta^-1 Delta') = (det Delta)'/det Delta, batched."""
        s = np.atleast_1d(np.asarray(s, dtype=complex))
        out = np.empty(s.size, dtype=complex)
        for sl in self._batches(s):
            out[sl] = self._logderiv(s[sl])
        return out

    def _logderiv(self, s: np.ndarray) -> np.ndarray:
        if self.fast is not None:
            self.count += s.size
            return self.fast.logderiv(s)
        return self._logderiv_direct(s)

    def _logderiv_direct(self, s: np.ndarray) -> np.ndarray:
        d = self.delta(s)
        try:
            inv = np.linalg.inv(d)
        except np.linalg.LinAlgError:
            # An exactly singular Delta (s is a root to the last bit): f'/f is infinite there.
            inv = np.empty_like(d)
            for i in range(s.size):
                try:
                    inv[i] = np.linalg.inv(d[i])
                except np.linalg.LinAlgError:
                    inv[i] = np.inf
        tr = np.trace(inv, axis1=1, axis2=2)
        if self.taus.size:
            e = np.exp(-np.outer(s, self.taus)) * self.taus
            tr = tr + np.sum((inv.reshape(s.size, -1) @ self.matsT2.T) * e, axis=1)
        return tr

    def logderiv_direct(self, s: np.ndarray) -> np.ndarray:
        """f'/f through the n x n LU at every point (the accuracy of the final polish)."""
        s = np.atleast_1d(np.asarray(s, dtype=complex))
        out = np.empty(s.size, dtype=complex)
        for sl in self._batches(s):
            out[sl] = self._logderiv_direct(s[sl])
        return out

    def phase(self, s: np.ndarray) -> np.ndarray:
        s = np.atleast_1d(np.asarray(s, dtype=complex))
        out = np.empty(s.size)
        for sl in self._batches(s):
            if self.fast is not None:
                self.count += s[sl].size
                out[sl] = self.fast.phase(s[sl])
            else:
                out[sl] = self._phase_direct(s[sl])
        return out

    def _phase_direct(self, s: np.ndarray) -> np.ndarray:
        sign, _ = np.linalg.slogdet(self.delta(s))
        return np.angle(sign)

    def scale(self, s: np.ndarray) -> np.ndarray:
        """|s| + ||A0|| + sum_k ||Ak|| |exp(-s tau_k)|: the size of the terms of Delta(s)."""
        s = np.atleast_1d(np.asarray(s, dtype=complex))
        sc = np.abs(s) + self.norm0
        if self.taus.size:
            sc = sc + np.abs(np.exp(-np.outer(s, self.taus))) @ self.normk
        return sc

    def sigma_min(self, s: complex) -> float:
        return float(np.linalg.svd(self.delta(np.array([s]))[0], compute_uv=False)[-1])

    def backward_error(self, s: complex) -> float:
        scale = float(self.scale(np.array([s]))[0])
        res = self.sigma_min(s)
        return res / scale if scale > 0 else res

    def backward_errors(self, s: np.ndarray) -> np.ndarray:
        """sigma_min(Delta(s)) / scale(s) for each point (batched SVD)."""
        s = np.atleast_1d(np.asarray(s, dtype=complex))
        out = np.empty(s.size)
        for sl in self._batches(s):
            sv = np.linalg.svd(self.delta(s[sl]), compute_uv=False)
            out[sl] = sv[:, -1]
        sc = self.scale(s)
        return np.where(sc > 0, out / np.where(sc > 0, sc, 1.0), out)


class _LowRank:
    """det Delta and its log-derivative through the delays' low rank (for n >= 8).

    With A0 = X Lambda X^-1 (diagonalisable, well-conditioned eigenvectors) and Ak = Uk V^T
    (V: the r-dimensional row space of the stacked Ak), the determinant lemma gives
    det Delta(s) = prod_i (s - lambda_i) det(I_r - G(s)),
    G(s) = sum_k e^{-s tau_k} P diag(1 / (s - lambda)) Qk, P = V^T X, Qk = X^-1 Uk,
    so the phase and f'/f = sum_i 1/(s - lambda_i) - trace((I - G)^-1 G') cost O(n r^2 k) per
    point instead of an n x n LU. Used only when r <= n / 3, cond(X) <= 1e4 and it agrees with
    the direct evaluation to 1e-9 at test points; roots found with it are polished with the
    direct evaluation, and every contour count is the same function evaluated either way.
    """

    @classmethod
    def build(cls, ev: _Evaluator) -> _LowRank | None:
        n = ev.n
        if n < 8 or ev.taus.size == 0:
            return None
        stacked = ev.mats.reshape(-1, n)
        _, sv, vh = np.linalg.svd(stacked, full_matrices=False)
        if sv.size == 0 or sv[0] == 0.0:
            return None
        r = int(np.sum(sv > 1e-13 * sv[0]))
        if 3 * r > n:
            return None
        try:
            lam, x = np.linalg.eig(ev.a0)
            cond = np.linalg.cond(x)
            if not np.isfinite(cond) or cond > 1e4:
                return None
            xi = np.linalg.inv(x)
        except np.linalg.LinAlgError:  # pragma: no cover
            return None
        v = vh[:r].T
        obj = cls.__new__(cls)
        obj.lam = lam
        obj.p = v.T @ x  # (r, n)
        obj.q = np.concatenate([xi @ (a @ v) for a in ev.mats], axis=1)  # (n, k r)
        obj.r = r
        obj.taus = ev.taus
        obj.k = ev.taus.size
        # self-test against the direct evaluation on a circle around the spectrum of A0
        rad = 1.0 + np.max(np.abs(lam))
        test = rad * np.exp(1j * (0.3 + 2.0 * np.pi * np.arange(5) / 5.0))
        a, b = obj.logderiv(test), ev._logderiv_direct(test)
        if not np.all(np.abs(a - b) <= 1e-9 * np.maximum(np.abs(b), 1.0 / rad)):
            return None
        return obj

    def _g(self, s: np.ndarray, deriv: bool):
        w = 1.0 / (s[:, None] - self.lam[None, :])  # (p, n)
        h = (self.p[None, :, :] * w[:, None, :]) @ self.q  # (p, r, k r)
        h = h.reshape(s.size, self.r, self.k, self.r)
        e = np.exp(-np.outer(s, self.taus))  # (p, k)
        g = np.einsum("pk,pakb->pab", e, h)
        if not deriv:
            return w, g, None
        h2 = (self.p[None, :, :] * (w * w)[:, None, :]) @ self.q
        h2 = h2.reshape(s.size, self.r, self.k, self.r)
        gp = -np.einsum("pk,pakb->pab", e * self.taus, h) - np.einsum("pk,pakb->pab", e, h2)
        return w, g, gp

    def phase(self, s: np.ndarray) -> np.ndarray:
        w, g, _ = self._g(s, False)
        sign, _ = np.linalg.slogdet(np.eye(self.r) - g)
        return np.angle(sign * np.prod(np.exp(-1j * np.angle(w)), axis=1))

    def logderiv(self, s: np.ndarray) -> np.ndarray:
        w, g, gp = self._g(s, True)
        m = np.eye(self.r) - g
        try:
            x = np.linalg.solve(m, gp)
        except np.linalg.LinAlgError:
            x = np.full_like(gp, np.inf)
        return np.sum(w, axis=1) - np.trace(x, axis1=1, axis2=2)


def _balanced(dde: DDE) -> DDE:
    """Diagonal similarity (powers of two, exact) that balances |A0| + sum |Ak|."""
    total = np.abs(dde.A0)
    for _, a in dde.delays:
        total = total + np.abs(a)
    if dde.n == 1 or not np.any(total):
        return dde
    import scipy.linalg  # lazy: importing tauctl.spectrum stays cheap

    _, (scale, _) = scipy.linalg.matrix_balance(total, permute=False, separate=True)
    scale = np.where(scale > 0, scale, 1.0)
    t = np.diag(scale)
    ti = np.diag(1.0 / scale)
    return DDE(ti @ dde.A0 @ t, tuple((tau, ti @ a @ t) for tau, a in dde.delays), dde.labels)


def root_bound(dde: DDE, min_re: float) -> float:
    """Y such that every root with Re s >= min_re has |s| <= Y [1/s].

    s is an eigenvalue of M(s) = A0 + sum Ak exp(-s tau_k), also after any similarity
    T^-1 M(s) T, and |T^-1 M(s) T| <= |T^-1 A0 T| + sum |T^-1 Ak T| exp(-min_re tau_k)
    entrywise, so |s| <= rho(M(s)) <= rho of that nonnegative matrix. The bound is the smallest
    over T = I and the (well-conditioned) eigenvector bases of A0 and of A0 + sum Ak.
    """
    return _Bounder(dde)(min_re)


class _Bounder:
    """:func:`root_bound` for one system at many lines: the transformed |T^-1 Ak T| once."""

    def __init__(self, dde: DDE) -> None:
        a0 = np.asarray(dde.A0, dtype=float)
        self.taus = np.array([tau for tau, _ in dde.delays], dtype=float)
        cands: list[np.ndarray | None] = [None]
        for m in (a0, dde.undelayed()):
            try:
                _, v = np.linalg.eig(m)
            except np.linalg.LinAlgError:  # pragma: no cover
                continue
            cond = np.linalg.cond(v)
            if np.isfinite(cond) and cond < 1e8:
                cands.append(v)
        self.terms = []
        for v in cands:
            if v is None:
                p = np.abs(a0)
                mats = [np.abs(a) for _, a in dde.delays]
                pad = 1.0
            else:
                vi = np.linalg.inv(v)
                p = np.abs(vi @ a0 @ v)
                mats = [np.abs(vi @ a @ v) for _, a in dde.delays]
                # the transform is computed in floating point: pad by its rounding (cond * eps)
                pad = 1.0 + 1e3 * _EPS * np.linalg.cond(v)
            self.terms.append((p, mats, pad))
        self.memo: dict[float, float] = {}

    def __call__(self, min_re: float) -> float:
        min_re = float(min_re)
        if min_re in self.memo:
            return self.memo[min_re]
        expo = -min_re * self.taus
        if np.any(expo > 700):
            return float("inf")
        best = float("inf")
        for p0, mats, pad in self.terms:
            p = p0.copy()
            for e, a in zip(expo, mats, strict=True):
                p += a * np.exp(e)
            rho = float(np.max(np.abs(np.linalg.eigvals(p)))) if p.size else 0.0
            best = min(best, rho * pad)
        self.memo[min_re] = best
        return best


def backward_error(dde: DDE, s: complex) -> float:
    """Normwise backward error of s as a root of det Delta (for ``dde`` as given)."""
    return _Evaluator(dde).backward_error(complex(s))


# ---------------------------------------------------------------------------- discretisation
def _cheb(n: int) -> tuple[np.ndarray, np.ndarray]:
    """Chebyshev extremal points x_j = cos(j pi / n) and the differentiation matrix (Trefethen)."""
    j = np.arange(n + 1)
    x = np.cos(np.pi * j / n)
    c = np.where((j == 0) | (j == n), 2.0, 1.0) * (-1.0) ** j
    dx = x[:, None] - x[None, :]
    d = np.outer(c, 1.0 / c) / (dx + np.eye(n + 1))
    d = d - np.diag(np.sum(d, axis=1))
    return x, d


def _bary_row(x: np.ndarray, xi: float) -> np.ndarray:
    """Lagrange basis values at xi for the Chebyshev extremal points x (barycentric)."""
    n = x.size - 1
    w = (-1.0) ** np.arange(n + 1)
    w[0] *= 0.5
    w[-1] *= 0.5
    diff = xi - x
    hit = np.flatnonzero(np.abs(diff) < 1e-15)
    if hit.size:
        row = np.zeros(n + 1)
        row[hit[0]] = 1.0
        return row
    t = w / diff
    return t / np.sum(t)


def _delay_row_space(dde: DDE) -> np.ndarray:
    """Orthonormal basis V (n x r) of the row space of the stacked delay matrices [A1; ...; Ak]:
    every Ak = Ak V V^T, so the delayed terms only ever see the r outputs V^T x."""
    if not dde.delays:
        return np.zeros((dde.n, 0))
    stacked = np.vstack([a for _, a in dde.delays])
    _, sv, vh = np.linalg.svd(stacked, full_matrices=False)
    if sv.size == 0 or sv[0] == 0.0:
        return np.zeros((dde.n, 0))
    r = int(np.sum(sv > 1e-13 * sv[0]))
    return vh[:r].T.copy()


def ig_eigenvalues(dde: DDE, N: int) -> np.ndarray:
    """Eigenvalues of the Chebyshev collocation of the infinitesimal generator (index N).

    The interval [-tau_max, 0] is mapped to [-1, 1] (x = 1 + 2 theta / tau_max). Only the r
    outputs y = V^T x that the delayed terms read need a history (V: the row space of the
    stacked Ak, r <= n; one input per actuator for the papers' loops), so the collocated
    state is (x(t), y(theta_1), ..., y(theta_N)): a matrix of n + r N rows instead of
    n (N + 1). Its eigenvalues are exactly those of the full collocation except (n - r) N
    copies of the differentiation block's own eigenvalues, which belong to histories that
    never feed back (the full matrix is block triangular in the split x = V y + W z).
    Returns them [1/s], unsorted. For an ODE (tau_max = 0) returns the eigenvalues of
    A0 + sum Ak.
    """
    tau_max = dde.tau_max
    n = dde.n
    if tau_max == 0.0:
        return np.linalg.eigvals(dde.undelayed()).astype(complex)
    if N < 2:
        raise ModelError(f"N: expected a discretisation index >= 2, got {N}")
    scale = 2.0 / tau_max  # time unit in which tau_max = 2 and theta in [-2, 0] <-> x in [-1, 1]
    x, d = _cheb(N)
    v = _delay_row_space(dde)
    r = v.shape[1]
    big = np.zeros((n + r * N, n + r * N))
    big[:n, :n] = dde.A0 / scale
    for tau, a in dde.delays:
        ell = _bary_row(x, 1.0 - tau * scale)
        big[:n, :n] += ell[0] * a / scale
        big[:n, n:] += np.kron(ell[None, 1:], (a @ v) / scale)
    big[n:, :n] = np.kron(d[1:, :1], v.T)
    big[n:, n:] = np.kron(d[1:, 1:], np.eye(r))
    # LAPACK dgeev (balanced), as scipy.linalg.eigvals; numpy's spares a small command scipy's
    # import (a quarter of a second)
    return np.linalg.eigvals(big) * scale


# ---------------------------------------------------------------------------- Newton
def _newton(
    ev: _Evaluator, seeds: np.ndarray, maxit: int = 60, return_steps: bool = False
) -> tuple[np.ndarray, ...]:
    """Batched Newton on det Delta (:func:`tauctl.numerics.newton`); returns the points and a
    'settled' flag per seed (and, with ``return_steps``, the last step's size)."""
    s, settled, last = newton(ev.logderiv, seeds, maxit)
    if return_steps:
        return s, settled, last
    return s, settled


def refine_root(dde: DDE, s0: complex, multiplicity: int = 1, maxit: int = 60) -> complex:
    """Newton on det Delta from s0 (with the multiplicity-corrected step m f/f' when m > 1)."""
    ev = _Evaluator(dde)
    s = complex(s0)
    for _ in range(maxit):
        with np.errstate(all="ignore"):
            g = ev.logderiv_direct(np.array([s]))[0]
        if not np.isfinite(g) or g == 0:
            break
        step = multiplicity / g
        s -= step
        if abs(step) <= 4.0 * _EPS * max(1.0, abs(s)):
            break
    return s


# ---------------------------------------------------------------------------- contour counts
def _disk_moments(
    ev: _Evaluator,
    c: complex,
    r: float,
    kmax: int,
    m0: int = 32,
    mmax: int = 8192,
    with_points: bool = False,
):
    """p_k = (1/2 pi i) oint ((s-c)/r)^k trace(Delta^-1 Delta') ds for k = 0..kmax (trapezoid,
    :func:`tauctl.numerics.disk_moments`)."""
    p, ok, m = circle_moments(ev.logderiv, c, r, kmax, m0, mmax)
    return (p, ok, m) if with_points else (p, ok)


def _trapezoid_moments(
    ev: _Evaluator, c: complex, r: float, kmax: int, m: int, offset: float
) -> np.ndarray:
    theta = 2.0 * np.pi * (np.arange(m) + offset) / m
    w = np.exp(1j * theta)
    with np.errstate(all="ignore"):
        g = ev.logderiv(c + r * w)
    base = r * w * g
    return np.array([np.mean(base * w**k) for k in range(kmax + 1)])


def disk_moments(dde: DDE, center: complex, radius: float, kmax: int = 1) -> np.ndarray:
    """Moments p_0..p_kmax of the roots inside the circle |s - center| = radius.

    p_0 is the root count, p_k = sum_i ((s_i - center)/radius)^k. Raises ModelError if the
    trapezoidal rule does not converge (a root on or very near the circle).
    """
    p, ok = _disk_moments(_Evaluator(dde), complex(center), float(radius), kmax)
    if not ok:
        raise ModelError(
            f"contour: no convergence on |s - ({center:.6g})| = {radius:.3g}; a root lies on or "
            "very near the circle"
        )
    return p


def count_roots_in_disk(dde: DDE, center: complex, radius: float) -> int:
    """Argument-principle count of the roots inside |s - center| < radius."""
    return int(round(disk_moments(dde, center, radius, 0)[0].real))


class _OnContour(Exception):
    pass


def _winding(ev: _Evaluator, corners: list[complex], h0: float, budget: int = 400_000) -> int:
    """Winding number of det Delta around the closed polygon through ``corners``."""
    return int(round(_phase_change(ev, corners + corners[:1], h0, budget) / (2.0 * np.pi)))


def _rectangle_count(ev: _Evaluator, x0: float, x1: float, y0: float, y1: float, h0: float) -> int:
    """Roots of det Delta in the open rectangle, by the argument principle.

    The coefficients are real, so det Delta(conj s) = conj det Delta(s): on a rectangle
    symmetric about the real axis the lower half of the boundary changes the phase exactly as
    much as the upper half, and det Delta is real where the boundary crosses the axis. The
    count is then the phase change along the upper half (from (x1, 0) up, across, down to
    (x0, 0)) divided by pi, at half the evaluations.
    """
    if y0 == -y1 and y1 > 0:
        path = [complex(x1, 0.0), complex(x1, y1), complex(x0, y1), complex(x0, 0.0)]
        half = _phase_change(ev, path, h0) / np.pi
        if abs(half - round(half)) < 0.25:
            return int(round(half))
    corners = [complex(x0, y0), complex(x1, y0), complex(x1, y1), complex(x0, y1)]
    return _winding(ev, corners, h0)


def _phase_change(ev: _Evaluator, path: list[complex], h0: float, budget: int = 400_000) -> float:
    """Continuous change of arg det Delta along the polyline through ``path`` [rad]
    (:func:`tauctl.numerics.phase_change`)."""
    try:
        return phase_change(ev.phase, path, h0, budget=budget)
    except ContourError as exc:
        raise _OnContour() from exc


def count_roots_in_rectangle(dde: DDE, x0: float, x1: float, y0: float, y1: float) -> int:
    """Argument-principle count of the roots in the open rectangle (x0, x1) x (y0, y1).

    Raises ModelError when a root lies on the boundary.
    """
    ev = _Evaluator(_balanced(dde))
    h0 = _phase_step(dde, max(abs(x1 - x0), abs(y1 - y0)))
    try:
        return _rectangle_count(ev, x0, x1, y0, y1, h0)
    except _OnContour as exc:
        raise ModelError("contour: a root lies on the boundary of the rectangle") from exc


def _phase_step(dde: DDE, extent: float) -> float:
    tau = dde.tau_max
    h = extent / 64.0
    if tau > 0:
        h = min(h, 0.25 / tau)
    return max(h, 1e-9)


# ---------------------------------------------------------------------------- main driver
def _linkage(points: np.ndarray, tol: np.ndarray) -> list[list[int]]:
    """Single-linkage groups: i ~ j when |p_i - p_j| <= max(tol_i, tol_j)."""
    n = points.size
    return union_groups(
        n,
        (
            (i, j)
            for i in range(n)
            for j in range(i + 1, n)
            if abs(points[i] - points[j]) <= max(tol[i], tol[j])
        ),
    )


def _hankel_roots(p: np.ndarray, m: int) -> np.ndarray:
    """Roots (in the scaled variable) from moments p_0..p_{2m-1}."""
    if m == 1:
        return np.array([p[1] / p[0]])
    h0 = np.array([[p[i + j] for j in range(m)] for i in range(m)])
    h1 = np.array([[p[i + j + 1] for j in range(m)] for i in range(m)])
    import scipy.linalg

    return scipy.linalg.eigvals(h1, h0)


def _moments_to_centered(p: np.ndarray, m: int) -> tuple[complex, np.ndarray]:
    """Mean mu = p_1/m and centred power sums Q_k = sum (w_i - mu)^k, k = 0..m."""
    mu = p[1] / m
    q = np.zeros(m + 1, dtype=complex)
    for k in range(m + 1):
        q[k] = sum(comb(k, j) * p[j] * (-mu) ** (k - j) for j in range(k + 1))
    return mu, q


class _Params:
    """The structured parameters of a DDE: nonzero matrix entries and the delays (relative)."""

    def __init__(self, ev: _Evaluator) -> None:
        self.a0 = ev.a0.copy()
        self.mats = ev.mats.copy()
        self.taus = ev.taus.copy()
        self.i0 = np.argwhere(self.a0 != 0.0)
        self.ik = np.argwhere(self.mats != 0.0)
        self.it = np.flatnonzero(self.taus != 0.0)

    @property
    def size(self) -> int:
        return len(self.i0) + len(self.ik) + len(self.it)

    def perturbed(self, rel: np.ndarray) -> _Evaluator:
        a0, mats, taus = self.a0.copy(), self.mats.copy(), self.taus.copy()
        k = 0
        for i, j in self.i0:
            a0[i, j] *= 1.0 + rel[k]
            k += 1
        for d, i, j in self.ik:
            mats[d, i, j] *= 1.0 + rel[k]
            k += 1
        for d in self.it:
            taus[d] *= 1.0 + rel[k]
            k += 1
        return _Evaluator.from_arrays(a0, taus, mats)

    def jacobian_h(self, ev: _Evaluator, s: np.ndarray, dinv: np.ndarray) -> np.ndarray:
        """h_theta(s) = trace(Delta^-1 dDelta/d theta) for each relative parameter theta."""
        cols = []
        e = np.exp(-np.outer(s, ev.taus)) if ev.taus.size else np.zeros((s.size, 0))
        for i, j in self.i0:
            cols.append(-ev.a0[i, j] * dinv[:, j, i])
        for d, i, j in self.ik:
            cols.append(-ev.mats[d, i, j] * e[:, d] * dinv[:, j, i])
        for d in self.it:
            tr = np.einsum("pij,ji->p", dinv, ev.mats[d])
            cols.append(ev.taus[d] * s * e[:, d] * tr)
        return np.array(cols).T  # (points, params)


def _structured_distance(ev: _Evaluator, c: complex, r: float, m: int, npts: int) -> float:
    """Smallest relative perturbation of the nonzero entries and delays making the m roots inside
    |s - c| = r one exact m-fold root (Gauss-Newton on the centred power sums Q_2..Q_m).

    dP_k/d theta = -k mean(w^k h_theta) follows from P_k = (1/2 pi i) oint w^k (log det)' ds by
    parts. Returns inf when Gauss-Newton does not converge.
    """
    par = _Params(ev)
    if par.size == 0:
        return float("inf")
    total = np.zeros(par.size)
    cur = ev
    theta = 2.0 * np.pi * (np.arange(npts) + 0.5) / npts
    w = np.exp(1j * theta)
    s = c + r * w
    last = np.inf
    for _ in range(8):
        d = cur.delta(s)
        dp = cur.ddelta(s)
        try:
            dinv = np.linalg.inv(d)
        except np.linalg.LinAlgError:
            return float("inf")
        g = np.einsum("pij,pji->p", dinv, dp)
        p = np.array([np.mean(r * w * g * w**k) for k in range(m + 1)])
        if abs(p[0] - m) > 1e-3:
            return float("inf")
        h = par.jacobian_h(cur, s, dinv)
        dpk = np.array([-k * np.mean((w**k)[:, None] * h, axis=0) for k in range(m + 1)])
        mu, q = _moments_to_centered(p, m)
        dmu = dpk[1] / m
        dq = np.zeros((m + 1, par.size), dtype=complex)
        for k in range(m + 1):
            for j in range(k + 1):
                dq[k] += comb(k, j) * dpk[j] * (-mu) ** (k - j)
                if k - j > 0:
                    dq[k] += comb(k, j) * p[j] * (k - j) * (-mu) ** (k - j - 1) * (-dmu)
        res = q[2:]
        jac = dq[2:]
        a = np.vstack([jac.real, jac.imag])
        b = -np.concatenate([res.real, res.imag])
        step, *_ = np.linalg.lstsq(a, b, rcond=None)
        total = (1.0 + total) * (1.0 + step) - 1.0
        size = float(np.max(np.abs(step)))
        if not np.isfinite(size) or np.max(np.abs(total)) > 1e-1:
            return float("inf")
        cur = par.perturbed(total)
        if size <= 1e-3 * max(np.max(np.abs(total)), 1e-300) or size < 1e-15:
            break
        if size > 0.5 * last:
            # not contracting: the cluster is not near an m-fold root of the structure
            if size > 1e-10:
                return float("inf")
            break
        last = size
    return float(np.max(np.abs(total)))


_MAX_CLUSTER = 6  # larger groups are never tested as one multiple root


def _unique(points: np.ndarray) -> np.ndarray:
    """One point per root, rightmost first (several seeds often converge to one simple root)."""
    uniq: list[complex] = []
    for p in points[np.argsort(-points.real, kind="stable")]:
        if all(abs(p - q) > 1e-9 * max(1.0, abs(p)) for q in uniq):
            uniq.append(complex(p))
    return np.array(uniq, dtype=complex)


def _conditioning(ev: _Evaluator, pts: np.ndarray) -> dict[str, np.ndarray]:
    """First-order conditioning of each point as a simple root (one batched SVD of Delta).

    With u, v the singular vectors of the smallest singular value sigma_n of Delta(s), a
    perturbation dDelta moves a simple root by -u^H dDelta v / (u^H Delta' v) to first order, so
    ``gs`` = |u^H Delta'(s) v| / scale(s) is the root's sensitivity to relative normwise changes of
    the coefficients, ``newton`` = sigma_n / |u^H Delta' v| its distance from the exact root, and
    ``floor`` = 16 eps / gs the accuracy attainable at all. ``second`` = sigma_(n-1) / scale is
    small when the root may be semisimple multiple (two independent null vectors).
    """
    out = {k: np.empty(pts.size) for k in ("gs", "newton", "floor", "second", "resid")}
    for sl in ev._batches(pts):
        s = pts[sl]
        u, sv, vh = np.linalg.svd(ev.delta(s))
        uu = u[:, :, -1]
        vv = vh[:, -1, :].conj()
        g = np.abs(np.einsum("pi,pij,pj->p", uu.conj(), ev.ddelta(s), vv))
        sc = ev.scale(s)
        with np.errstate(divide="ignore", invalid="ignore"):
            out["gs"][sl] = g / sc
            out["newton"][sl] = np.where(g > 0, sv[:, -1] / g, np.inf)
            out["floor"][sl] = np.where(g > 0, 16.0 * _EPS * sc / g, np.inf)
        out["second"][sl] = sv[:, -2] / sc if ev.n > 1 else np.inf
        out["resid"][sl] = sv[:, -1]
    return out


def _triage(
    pts: np.ndarray, info: dict[str, np.ndarray], cand_rtol: float, multiple_tol: float
) -> tuple[list[int], list[list[int]]]:
    """Split distinct points into well-separated simple roots and groups needing the cluster
    analysis. A point is a simple root that needs no contour when

    - it is well conditioned (attainable accuracy ``floor`` <= 1e-8 relative) and not possibly
      semisimple multiple (``second`` > sqrt(eps));
    - for every other point within ``cand_rtol`` relative, the relative normwise change of the
      coefficients that would move the two roots together to first order,
      eta = |p_i - p_j| / 2 * min(gs_i, gs_j), exceeds 10 * multiple_tol. The structured
      distance (:attr:`Root.distance`) is at least the normwise one, and first order
      overestimates the distance to an m-fold root by at most m <= 6, so such a pair can never
      be reported as one multiple root: the contour analysis would only confirm the split.

    Returns (simple point indices, groups of indices for the cluster analysis).
    """
    mag = np.maximum(1.0, np.abs(pts))
    bad = (info["floor"] > 1e-8 * mag) | (info["second"] <= np.sqrt(_EPS))
    near = np.abs(pts[:, None] - pts[None, :]) <= cand_rtol * np.maximum(mag[:, None], mag[None, :])
    eta = (
        0.5
        * np.abs(pts[:, None] - pts[None, :])
        * np.minimum(info["gs"][:, None], info["gs"][None, :])
    )
    close = near & (eta <= 10.0 * multiple_tol)
    np.fill_diagonal(close, False)
    ii, jj = np.nonzero(np.triu(close, 1))
    simple: list[int] = []
    groups: list[list[int]] = []
    for g in union_groups(pts.size, zip(ii.tolist(), jj.tolist(), strict=True)):
        if len(g) == 1 and not bad[g[0]]:
            simple.append(g[0])
        else:
            groups.append(g)
    return simple, groups


def _analyse(
    ev: _Evaluator,
    points: np.ndarray,
    xmin: float,
    cand_rtol: float,
    multiple_tol: float,
    *,
    triage: bool = True,
    memo: dict | None = None,
) -> list[Root]:
    """Turn refined Newton points into roots.

    With ``triage`` (the default) only the ill-separated points (:func:`_triage`) are analysed
    on circles (argument-principle count, moments, Hankel pencil); the others are simple roots
    whose confirmation is the region's count (:func:`_rightmost_roots` marks them). Without it,
    every group of points within ``cand_rtol`` is analysed on its circle. ``memo`` keeps the
    analyses already done (keyed by the group's points) across calls.
    """
    if points.size == 0:
        return []
    pts = _unique(points)
    scale = np.maximum(1.0, np.abs(pts))
    memo = {} if memo is None else memo
    roots: list[Root] = []
    if triage:
        pts = _unique(_polish_many(ev, pts))
        scale = np.maximum(1.0, np.abs(pts))
        info = _conditioning(ev, pts)
        simple, groups = _triage(pts, info, cand_rtol, multiple_tol)
        for i in simple:
            p = complex(pts[i])
            if p.real < xmin:
                continue
            others = np.delete(pts, i)
            d_other = float(np.min(np.abs(others - p))) if others.size else np.inf
            r = 0.4 * d_other if np.isfinite(d_other) else 0.5 * max(1.0, abs(p))
            roots.append(_simple_root(ev, p, info["resid"][i], r))
    else:
        groups = []
        for g in _linkage(pts, cand_rtol * scale):
            # a long chain of close roots (dense root chains of multi-delay systems) is not a
            # cluster: analyse its members one by one
            groups.extend([[i] for i in g] if len(g) > _MAX_CLUSTER else [g])
    for g in groups:
        gp = pts[g]
        c = complex(np.mean(gp))
        if c.real < xmin:
            continue
        spread_n = float(np.max(np.abs(gp - c)))
        others = np.delete(pts, g)
        d_other = float(np.min(np.abs(others - c))) if others.size else np.inf
        if np.isfinite(d_other):
            r = 0.4 * d_other
        else:
            r = 0.5 * max(1.0, abs(c), 4.0 * spread_n)
        if r <= 1.5 * spread_n:
            r = 0.5 * (spread_n + d_other)
        key = tuple(sorted((round(z.real, 9), round(z.imag, 9)) for z in gp))
        if key not in memo:
            memo[key] = _resolve(ev, c, r, gp, multiple_tol, depth=0)
        roots.extend(memo[key])
    return roots


def _polish_many(ev: _Evaluator, pts: np.ndarray, steps: int = 3) -> np.ndarray:
    """A few batched Newton steps on points that are already simple roots to a few digits."""
    s = pts.astype(complex).copy()
    for _ in range(steps):
        with np.errstate(all="ignore"):
            g = ev.logderiv_direct(s)
            step = np.where(np.isfinite(g) & (g != 0), 1.0 / g, 0.0)
        small = np.abs(step) <= 4.0 * _EPS * np.maximum(1.0, np.abs(s))
        s = s - step
        if np.all(small):
            break
    return s


def _simple_root(ev: _Evaluator, s: complex, resid: float, r: float) -> Root:
    if abs(s.imag) <= 1e-13 * max(1.0, abs(s)):
        s = complex(s.real, 0.0)
    sc = float(ev.scale(np.array([s]))[0])
    return Root(
        value=s,
        multiplicity=1,
        residual=float(resid),
        backward_error=float(resid) / sc if sc > 0 else float(resid),
        confirmed=False,
        radius=float(r),
    )


def _dedupe(roots: list[Root]) -> list[Root]:
    """One entry per root: circles resolved from different seeds may land on the same root."""
    kept: list[Root] = []
    for r in sorted(roots, key=lambda x: -x.multiplicity):
        tol = 1e-8 * max(1.0, abs(r.value)) + 10.0 * r.spread
        if all(abs(r.value - k.value) > tol + 10.0 * k.spread for k in kept):
            kept.append(r)
    return kept


def _by_hints(
    ev: _Evaluator, c: complex, r: float, hints: np.ndarray, multiple_tol: float, depth: int
) -> list[Root]:
    """Resolve a disk point by point, each on its own circle (when moments cannot)."""
    uniq: list[complex] = []
    for h in hints:
        if all(abs(h - q) > 1e-9 * max(1.0, abs(h)) for q in uniq):
            uniq.append(complex(h))
    hints = np.array(uniq)
    if hints.size <= 1 or depth > 8:
        return []  # unresolved: the certificate will not close and N grows
    out: list[Root] = []
    for i, h in enumerate(hints):
        rest = np.delete(hints, i)
        rr = min(0.4 * float(np.min(np.abs(rest - h))), max(r - abs(h - c), 1e-300))
        out.extend(_resolve(ev, complex(h), rr, np.array([h]), multiple_tol, depth + 1))
    return out


def _resolve(
    ev: _Evaluator, c: complex, r: float, hints: np.ndarray, multiple_tol: float, depth: int
) -> list[Root]:
    p, ok = _disk_moments(ev, c, r, 1)
    if not ok:
        r *= 0.8
        p, ok = _disk_moments(ev, c, r, 1)
    if not np.all(np.isfinite(p)):
        return []
    m = int(round(p[0].real))
    if m <= 0:
        return []
    if m == 1:
        s = _polish(ev, c + r * p[1])
        return [_make_root(ev, s, 1, ok, r, 0.0, 0.0)]
    if m > _MAX_CLUSTER or depth > 6:
        return _by_hints(ev, c, r, hints, multiple_tol, depth)
    p, ok2, npts = _disk_moments(ev, c, r, 2 * m - 1, with_points=True)
    ok = ok and ok2
    # Refine on twice the converged grid, and again on the grid rotated by half a step: the
    # difference is the rounding noise of the moments.
    npts = 2 * npts
    pa = _trapezoid_moments(ev, c, r, 2 * m - 1, npts, 0.0)
    pb = _trapezoid_moments(ev, c, r, 2 * m - 1, npts, 0.5)
    if np.all(np.isfinite(pa)) and np.all(np.isfinite(pb)):
        p = 0.5 * (pa + pb)
    mean = c + r * p[1] / p[0]
    # Size of the deviations from the mean, from the centred power sums (well defined even for
    # an exact m-fold root, where the Hankel pencil is singular).
    _, q = _moments_to_centered(p, m)
    _, qa = _moments_to_centered(pa, m)
    _, qb = _moments_to_centered(pb, m)
    noise = np.abs(qa - qb) + 64 * _EPS * np.max(np.abs(p))
    spread = float(r * max(abs(q[k] / m) ** (1.0 / k) for k in range(2, m + 1)))
    if np.all(np.abs(q[2:]) <= 100.0 * noise[2:]):
        # Indistinguishable from an exact m-fold root at working precision.
        return [_make_root(ev, mean, m, ok, r, spread, 0.0)]
    eta = _structured_distance(ev, c, r, m, max(npts, 128))
    if eta <= multiple_tol:
        return [_make_root(ev, mean, m, ok, r, spread, eta)]
    with np.errstate(all="ignore"):
        pts = c + r * _hankel_roots(p, m)
    if not np.all(np.isfinite(pts)) or np.any(np.abs(pts - c) >= r):
        return _by_hints(ev, c, r, hints, multiple_tol, depth)
    # Not one multiple root: cut the longest edge of the minimum spanning tree and recurse.
    left, right = _split(pts)
    out: list[Root] = []
    for part, rest in ((left, right), (right, left)):
        sub = pts[part]
        cc = complex(np.mean(sub))
        sp = float(np.max(np.abs(sub - cc)))
        dd = float(np.min(np.abs(pts[rest][:, None] - sub[None, :])))
        rr = (
            min(0.5 * dd + sp, r - abs(cc - c))
            if len(part) > 1
            else 0.4 * float(np.min(np.abs(pts[rest] - cc)))
        )
        rr = max(rr, 1.5 * sp)
        out.extend(_resolve(ev, cc, rr, sub, multiple_tol, depth + 1))
    return out


def _split(pts: np.ndarray) -> tuple[list[int], list[int]]:
    """Two groups: cut the longest edge of the minimum spanning tree of the points."""
    n = pts.size
    dist = np.abs(pts[:, None] - pts[None, :])
    in_tree = [0]
    edges = []
    best = dist[0].copy()
    parent = np.zeros(n, dtype=int)
    best[0] = np.inf
    for _ in range(n - 1):
        cand = [i for i in range(n) if i not in in_tree]
        j = min(cand, key=lambda i: best[i])
        edges.append((best[j], parent[j], j))
        in_tree.append(j)
        for i in range(n):
            if i not in in_tree and dist[j, i] < best[i]:
                best[i] = dist[j, i]
                parent[i] = j
    edges.sort()
    edges = edges[:-1]  # drop the longest
    adj: dict[int, list[int]] = {i: [] for i in range(n)}
    for _, a, b in edges:
        adj[a].append(b)
        adj[b].append(a)
    seen = {0}
    stack = [0]
    while stack:
        v = stack.pop()
        for u in adj[v]:
            if u not in seen:
                seen.add(u)
                stack.append(u)
    left = sorted(seen)
    right = [i for i in range(n) if i not in seen]
    return left, right


def _polish(ev: _Evaluator, s: complex) -> complex:
    best = complex(s)
    for _ in range(8):
        with np.errstate(all="ignore"):
            g = ev.logderiv_direct(np.array([best]))[0]
        if not np.isfinite(g) or g == 0:
            break
        step = 1.0 / g
        best -= step
        if abs(step) <= 4.0 * _EPS * max(1.0, abs(best)):
            break
    return best


def _make_root(
    ev: _Evaluator, s: complex, m: int, ok: bool, r: float, spread: float, eta: float
) -> Root:
    s = complex(s)
    if abs(s.imag) <= 1e-13 * max(1.0, abs(s)) * max(1, m):
        s = complex(s.real, 0.0)
    return Root(
        value=s,
        multiplicity=int(m),
        residual=ev.sigma_min(s),
        backward_error=ev.backward_error(s),
        confirmed=bool(ok),
        radius=float(r),
        spread=float(spread),
        distance=float(eta),
    )


def _symmetrise(roots: list[Root]) -> list[Root]:
    """Real systems: pair each root with its conjugate (average the pair), keep real roots real."""
    out: list[Root] = []
    used = [False] * len(roots)
    for i, r in enumerate(roots):
        if used[i]:
            continue
        used[i] = True
        if r.value.imag == 0.0:
            out.append(r)
            continue
        best, dist = -1, np.inf
        for j in range(i + 1, len(roots)):
            if used[j] or roots[j].multiplicity != r.multiplicity:
                continue
            d = abs(roots[j].value - r.value.conjugate())
            if d < dist:
                best, dist = j, d
        tol = 1e-8 * max(1.0, abs(r.value)) + 10 * r.spread
        if best >= 0 and dist <= tol:
            used[best] = True
            other = roots[best]
            v = 0.5 * (r.value + other.value.conjugate())
            v = complex(v.real, abs(v.imag))
            kw = dict(
                multiplicity=r.multiplicity,
                residual=max(r.residual, other.residual),
                backward_error=max(r.backward_error, other.backward_error),
                confirmed=r.confirmed and other.confirmed,
                radius=min(r.radius, other.radius),
                spread=max(r.spread, other.spread),
                distance=max(r.distance, other.distance),
            )
            out.append(Root(v, **kw))
            out.append(Root(v.conjugate(), **kw))
        else:
            out.append(r)
    return out


def _sort_key(r: Root) -> tuple[float, float]:
    return (-r.re, -r.im)


def _rightmost_roots(
    dde: DDE,
    min_re: float | None = None,
    count: int | None = None,
    *,
    cand_rtol: float = 0.05,
    multiple_tol: float = 1e-5,
    max_size: int = 1600,
    max_bound_tau: float = 4000.0,
    memory_budget: object = None,
) -> Spectrum:
    """Characteristic roots with Re s >= min_re, certified complete.

    Parameters
    ----------
    dde : DDE
        The system (any real scaling; it is balanced internally by an exact diagonal similarity).
    min_re : float, optional
        Search line [1/s]. When omitted, the line is placed in the gap below the ``count``-th
        rightmost root (count defaults to 10).
    count : int, optional
        Return the rightmost roots until their multiplicities add up to ``count`` (a conjugate
        pair is never cut). The certificate still covers the whole region.
    cand_rtol : float
        Newton points within cand_rtol * max(1, |s|) of each other are candidates for one
        cluster; they are analysed together on one circle (argument-principle count, moments,
        Hankel pencil) when they are ill-separated (see ``multiple_tol``).
    multiple_tol : float
        A cluster of m roots is reported as one root of multiplicity m (value = cluster mean) when
        a relative change of at most multiple_tol in the nonzero entries and delays makes it an
        exact m-fold root (:attr:`Root.distance`); otherwise its roots are reported separately.
        The default 1e-5 accepts a designed multiple root whose parameters are rounded to 6-7
        significant digits and separates any physically distinct pair. Points that a first-order
        estimate puts more than 10 multiple_tol apart are simple roots without a contour.
    max_size : int
        Largest collocation size n + r N (:func:`ig_eigenvalues`) for the discretisation.
    max_bound_tau : float
        Refuse regions whose modulus bound Y satisfies Y * tau_max > max_bound_tau (far too many
        roots right of min_re; move min_re right).
    memory_budget : int or str, optional
        Memory budget for the eigenproblems (:mod:`tauctl.budget`; default: the budget in effect).

    Returns
    -------
    Spectrum
        Roots sorted by descending real part, with the certificate.

    Raises
    ------
    ModelError
        min_re not finite, or the region too large.
    BudgetError
        The first discretisation the region needs does not fit the memory budget.
    """
    if not isinstance(dde, DDE):
        raise ModelError(f"dde: expected a tauctl.dde.DDE, got {type(dde).__name__}")
    bal = _balanced(dde.merged())
    ev = _Evaluator(bal)
    n = bal.n
    tau_max = bal.tau_max
    if count is not None and (int(count) != count or count < 1):
        raise ModelError(f"count: expected an integer >= 1, got {count!r}")
    cache = _IGCache(bal, ev, max_size, memory_budget)
    bound = cache.bound
    if min_re is None:
        min_re = _default_line(bal, ev, 10 if count is None else int(count), cache)
    min_re = float(min_re)
    if not np.isfinite(min_re):
        raise ModelError(f"min_re: expected a finite number, got {min_re!r}")

    ybound = bound(min_re)
    if not np.isfinite(ybound) or ybound * tau_max > max_bound_tau:
        raise ModelError(
            f"min_re: {min_re:g} is too far left for this system (root modulus bound "
            f"{ybound:.3g}, tau_max {tau_max:g}); move it right"
        )
    nlist = _discretisations(n, ybound, tau_max, max_size, cache)
    cache.check(nlist[0], min_re)
    # seeds slightly left of the line too (an IG eigenvalue may sit just across it)
    margin = 0.05 * (1.0 + abs(min_re)) + 1e-3 * max(1.0, ybound)
    memo: dict = {}
    windings: dict = {}
    pts = np.zeros(0, dtype=complex)
    nseeds = 0
    full = False
    spec: Spectrum | None = None

    def certify(roots: list[Root], N: int) -> Spectrum:
        x_left = _left_edge(min_re, roots, ybound)
        note = ""
        evals = 0
        for attempt in range(3):
            yb = bound(x_left)
            if not np.isfinite(yb) or yb * tau_max > max_bound_tau:
                cnt, note = -1, f"search line {x_left:.6g}: region too large to certify"
                region = (x_left, float("inf"), float("-inf"), float("inf"))
                break
            yb_edge = 1.02 * yb + 1e-6 * max(1.0, yb)
            region = (x_left, max(yb_edge, x_left + 1.0), -yb_edge, yb_edge)
            if x_left not in windings:
                nev0 = ev.count
                try:
                    got = _rectangle_count(ev, *region, _phase_step(bal, 2 * yb_edge))
                except _OnContour:
                    got = None
                windings[x_left] = (got, ev.count - nev0)
            cnt, used = windings[x_left]
            evals += used
            if cnt is not None:
                note = "" if attempt == 0 else f"search line moved to {x_left:.9g}"
                break
            # an unresolved root (or numerical noise) sits on the boundary: move the line
            cnt, note = -1, "a root lies on the search boundary"
            x_left = _left_edge(x_left - 0.01 * (1.0 + abs(x_left)), roots, ybound)
        sel = [r for r in roots if r.re >= region[0] and abs(r.im) <= region[3]]
        found = int(sum(r.multiplicity for r in sel))
        cert = Certificate(
            region=tuple(float(v) for v in region),
            min_re=min_re,
            bound=float(yb),
            count=int(cnt),
            found=found,
            ok=(cnt == found),
            evaluations=evals,
            note=note,
        )
        if cert.ok:
            # The region holds exactly the roots found: each simple one is confirmed simple,
            # alone within its radius.
            sel = [
                dataclasses.replace(r, confirmed=True) if r.multiplicity == 1 else r for r in sel
            ]
        sel.sort(key=_sort_key)
        if count is not None:
            sel = _first(sel, int(count))
        return Spectrum(tuple(sel), cert, N, {"seeds": nseeds, "analysed_all": full})

    for i, N in enumerate(nlist):
        lam = cache.eigenvalues(N)
        keep = (lam.real >= min_re - margin) & (np.abs(lam) <= 1.5 * ybound + 1.0)
        seeds = lam[keep]
        if pts.size:
            # a finer discretisation only adds seeds away from the roots already refined
            mag = np.maximum(1.0, np.abs(seeds))
            known = np.min(np.abs(seeds[:, None] - pts[None, :]), axis=1) <= 1e-6 * mag
            seeds = seeds[~known]
        nseeds += int(seeds.size)
        new = cache.refine(seeds)
        pts = _unique(np.concatenate([pts, new])) if new.size else pts
        while True:
            roots = _analyse(
                ev, pts, min_re - margin, cand_rtol, multiple_tol, triage=not full, memo=memo
            )
            spec = certify(_symmetrise(_dedupe(roots)), N)
            c = spec.certificate
            if c.ok or full:
                break
            if c.count > c.found and i + 1 < len(nlist) and N < _sufficient(ybound, tau_max):
                break  # roots missing: first more seeds from a finer discretisation
            full = True  # then the contour analysis of every group of candidates
        if spec.certificate.ok:
            break
        if i + 1 < len(nlist) and not cache.fits(nlist[i + 1]):
            break
    assert spec is not None
    if not spec.certificate.ok and not spec.certificate.note:
        object.__setattr__(
            spec.certificate,
            "note",
            f"argument principle counts {spec.certificate.count} roots, "
            f"{spec.certificate.found} found (largest N tried: {spec.N})",
        )
    return spec


def _sufficient(ybound: float, tau_max: float) -> int:
    """A Chebyshev index sufficient by the modulus bound: the collocation resolves exp(s theta)
    on [-tau, 0] once N > ~|s| tau / 2 + a few."""
    return int(np.ceil(0.65 * ybound * tau_max)) + 16


def _discretisations(
    n: int, ybound: float, tau_max: float, max_size: int, cache: _IGCache
) -> list[int]:
    """The Chebyshev indices to try, smallest first (0 for an ODE).

    The first is the sufficient one when that is small, else the smallest that resolves the
    region's modulus bound with a few points to spare (at least 120 / n, so that small systems
    start as accurately as they are cheap); a discretisation already computed for the default
    line is reused when it is at least as fine. Each next one is 1.6 times finer, up to a
    collocation of max_size rows (n + r N, :func:`ig_eigenvalues`).
    """
    if tau_max == 0.0:
        return [0]
    need = int(np.ceil(0.65 * ybound * tau_max))
    n_suff = need + 16
    nn = min(n_suff, max(int(np.ceil(120 / n)), min(24, need + 4), 4))
    done = [k for k in cache.computed() if k >= nn]
    if done:
        nn = min(done)
    r = max(cache.rank, 1)
    top = max(2 * n_suff, 400)  # the old n (N + 1) <= 1600 cap of a 4-state system
    nlist = []
    while n + r * nn <= max_size and nn <= top:
        nlist.append(nn)
        nn = int(np.ceil(nn * 1.6))
    return nlist or [max(4, (max_size - n) // r)]


class _IGCache:
    """Eigenvalues of the collocated generator by index N, and the Newton points refined from
    them, shared by the default line and the certified pass (each N is solved once)."""

    def __init__(self, bal: DDE, ev: _Evaluator, max_size: int, memory_budget: object) -> None:
        self.bal = bal
        self.ev = ev
        self.max_size = max_size
        self.memory_budget = memory_budget
        self._eig: dict[int, np.ndarray] = {}
        self.bound = _Bounder(bal)
        self.rank = _delay_row_space(bal).shape[1]

    def computed(self) -> list[int]:
        return sorted(self._eig)

    def _need(self, N: int) -> int:
        from .budget import dense_eig_bytes

        return dense_eig_bytes(self.size(N), vectors=False) if N else 0

    def size(self, N: int) -> int:
        return self.bal.n + self.rank * N if N else self.bal.n

    def fits(self, N: int) -> bool:
        from .budget import resolve

        return self._need(N) <= resolve(self.memory_budget)

    def check(self, N: int, min_re: float) -> None:
        """Refuse up front a first discretisation that would not fit the memory budget."""
        from .budget import check

        if N:
            size = self.size(N)
            check(
                "min_re",
                self._need(N),
                got=f"{min_re:g} (n = {self.bal.n} states, tau_max = {self.bal.tau_max:g} s: "
                f"a collocation of size {size})",
                what="a search region whose discretisation",
                budget=self.memory_budget,
            )

    def eigenvalues(self, N: int) -> np.ndarray:
        if N not in self._eig:
            if N:
                lam = ig_eigenvalues(self.bal, N)
            else:
                lam = np.linalg.eigvals(self.bal.undelayed()).astype(complex)
            self._eig[N] = lam[np.isfinite(lam)]
        return self._eig[N]

    def refine(self, seeds: np.ndarray) -> np.ndarray:
        """Newton from the seeds; only the points that are roots (backward error < 1e-6)."""
        if seeds.size == 0:
            return np.zeros(0, dtype=complex)
        pts, _, last = _newton(self.ev, seeds, return_steps=True)
        # Drop points that are not roots (Newton that wandered): a point whose last step was at
        # rounding level is one; the others (near a multiple root Newton stalls at eps^(1/m),
        # where f'/f was not finite) are judged by their backward error.
        fin = np.isfinite(pts)
        keep = fin & (last <= 1e-10 * np.maximum(1.0, np.abs(pts)))
        odd = np.flatnonzero(fin & ~keep)
        if odd.size:
            keep[odd] = self.ev.backward_errors(pts[odd]) < 1e-6
        return pts[keep]


@functools.wraps(_rightmost_roots)
def rightmost_roots(*args, **kwargs) -> Spectrum:
    with single_thread_blas():
        return _rightmost_roots(*args, **kwargs)


def _first(roots: list[Root], count: int) -> list[Root]:
    """Leading roots whose multiplicities add up to at least ``count`` (pairs kept whole)."""
    out: list[Root] = []
    total = 0
    for r in roots:
        if total >= count:
            last = out[-1]
            pair = abs(r.value - last.value.conjugate()) <= 1e-9 * max(1.0, abs(r.value))
            if not (last.im != 0.0 and pair):
                break
        out.append(r)
        total += r.multiplicity
    return out


def _exclusion(r: Root, ybound: float) -> float:
    """Half-width of the band around Re r that the search line must avoid.

    det Delta is evaluated with an absolute error ~eps * (size of its terms), so near an m-fold
    root its phase is noise within ~(noise)^(1/m): keep well clear of a cluster's numerical
    spread, and of any root by 1e-6 Y.
    """
    w = 1e-6 * max(1.0, ybound)
    if r.multiplicity > 1:
        scale = max(1.0, abs(r.value))
        w = max(w, min(20.0 * r.spread, 0.01 * scale), 1e-3 * scale)
    return w


def _left_edge(min_re: float, roots: list[Root], ybound: float) -> float:
    """min_re, moved left into a root-free gap when a root's exclusion band covers the line."""
    bands = sorted((r.re - _exclusion(r, ybound), r.re + _exclusion(r, ybound)) for r in roots)
    x = min_re
    for _ in range(len(bands) + 1):
        hit = [lo for lo, hi in bands if lo < x < hi]
        if not hit:
            return x
        x = min(hit) - 1e-6 * max(1.0, ybound)
    return x


def _default_line(bal: DDE, ev: _Evaluator, count: int, cache: _IGCache) -> float:
    """A line just below the count-th rightmost root (from a moderate discretisation)."""
    tau = bal.tau_max
    if tau == 0.0:
        lam = np.linalg.eigvals(bal.undelayed())
    else:
        n = bal.n
        # As fine as small systems afford, as coarse as large ones need: grown (x1.6) only
        # while fewer than `count` resolved roots are found.
        top = max(24, min(200, (1600 // n) - 1))
        top = min(top, max(24, 8 * count // max(1, n) + 24))
        nn = min(top, max(6, int(np.ceil(200 / n)), 8 * count // n + 4))
        while True:
            lam = cache.eigenvalues(nn)
            # keep reasonably resolved eigenvalues (|s| tau well inside the resolved band)
            lam = lam[np.abs(lam) * tau < 0.5 * nn]
            pts = _unique(cache.refine(lam)) if lam.size else lam
            if pts.size >= count or nn >= top or not cache.fits(int(np.ceil(nn * 1.6))):
                break
            nn = min(top, int(np.ceil(nn * 1.6)))
        lam = pts if pts.size else lam
    if lam.size == 0:
        return -1.0
    # Real parts closer than 1e-3 relative are one level (a numerically split multiple root, a
    # conjugate pair): the line is only ever put in a gap between levels.
    vals = np.sort(np.real(lam))[::-1]
    levels: list[list[float]] = []
    for v in vals:
        if levels and levels[-1][-1] - v <= 1e-3 * max(1.0, abs(v)):
            levels[-1].append(float(v))
        else:
            levels.append([float(v)])
    re = np.array([lv[-1] for lv in levels])  # lowest member of each level
    tops = np.array([lv[0] for lv in levels])
    cum = np.cumsum([len(lv) for lv in levels])
    k = int(np.searchsorted(cum, count))  # first level reaching `count` roots
    if k >= len(levels) - 1:
        lo = re[-1]
        line = float(lo - max(1.0, abs(lo)) * 0.1)
    else:
        line = float(0.5 * (re[k] + tops[k + 1]))
    # Keep the certified region affordable: the modulus bound grows like exp(-line tau), so
    # move the line right (into a gap between roots) until bound * tau_max <= 400.
    if tau > 0 and cache.bound(line) * tau > 400.0:
        gaps = [0.5 * (a + b) for a, b in zip(re[:-1], tops[1:], strict=True)]
        ok = [g for g in gaps if g >= line and cache.bound(g) * tau <= 400.0]
        line = min(ok) if ok else float(re[0] - max(1.0, abs(re[0])) * 0.1)
    return line
