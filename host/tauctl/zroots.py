"""Eigenvalues of a long shift-register map outside a circle, certified without forming it densely.

The one-period map P (m x m, sparse) of a sampled loop with delay lines is mostly shift
registers: a state whose next value is exactly another state's present value (a row of P with a
single 1). Following such copies back to a state that is computed ("the root", at depth d), a
copy's value is its root's value d periods ago, so for z != 0

    det(z I - P) = z^K det T(z),   T(z) = z I - sum_d C_d z^-d,

with K the number of copies and C_d (n_r x n_r, small: plant, estimator, controller registers
and the delay lines' heads) collecting what the computed states read at depth d (:func:`reduce`).
The strongly connected components of the pattern of T split det T into blocks.

In s = ln(z) / Ts, T(e^{s Ts}) is evaluated at any point in O(n_r^3) (or through the
determinant lemma in O(n_r q^2): the delayed terms have rank q, one per line), whatever the
lines' lengths. :func:`roots_outside` finds every eigenvalue of P with |z| > r = e^{min_re Ts}:

1. **Seeds.** A block whose companion (n_b (1 + D) rows) is small is solved densely, exactly.
   Otherwise, with D its longest delay and A(z) = T(z) + z^-D C_D, every root not close to a
   root of det A satisfies z^D = mu(z) for an eigenvalue mu of G(z) = E^T A(z)^-1 U
   (C_D = U E^T), i.e. s = (Log mu(s) + 2 pi i k) / (D Ts) on branch k. That fixed point
   contracts like 1 / (D Ts |s - s_pole|): a few sweeps over all D branches at once give the
   roots along the delay's chain. The roots of det A (seeds of the same kind, recursively, down
   to a dense companion) seed the rest.
2. **Newton** on det T(e^{s Ts}) from every seed right of the line, polished with the direct
   n_b x n_b evaluation; conjugate pairs from the upper half only (the map is real).
3. **Certificate.** Per block, the winding number W of det T on |z| = r, by adaptive phase
   continuation on the upper half circle (det T(conj z) = conj det T(z): half the circle, the
   phase change divided by pi), gives the number of eigenvalues outside the circle, n_b - W
   (det T ~ z^n_b at infinity and its pole at 0 cancels against the copies). The roots found
   outside the circle must add up to it.

Multiple roots (rare in a sampled loop: a perturbation of O(Ts) splits a designed multiple root)
are recognised by a condition estimate and counted on a small circle (argument principle).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .errors import ModelError
from .numerics import ContourError, disk_moments, newton, phase_change, union_groups

__all__ = [
    "Reduction",
    "reduce",
    "ZRoot",
    "ZRoots",
    "roots_outside",
    "eigenvalues_with_bounds",
    "group_close",
    "DENSE_COMPANION",
]

_EPS = float(np.finfo(float).eps)
#: Largest companion (n_b (1 + D) rows) solved densely as the exact finite eigenproblem.
DENSE_COMPANION = 400
_CHUNK_BYTES = 16 * 1024**2


# ----------------------------------------------------------------------------- reduction
@dataclass(frozen=True, eq=False)
class Reduction:
    """P with its copy chains eliminated.

    Attributes
    ----------
    m : int
        Size of P.
    keep : ndarray (n_r,)
        The computed states (indices into P), in the order of the reduced system.
    copies : int
        K: states that only copy another one (det(zI - P) = z^K det T(z)).
    root, depth : ndarray (m,)
        For every state of P: the computed state it copies (itself if kept) and how many
        periods ago (0 if kept).
    terms : tuple of (d, C_d)
        The reduced system y_{k+1} = sum_d C_d y_{k-d}, sorted by d (C_0 may be zero).
    blocks : tuple of ndarray
        Strongly connected components of the pattern of T (indices into ``keep``).
    """

    m: int
    keep: np.ndarray
    copies: int
    root: np.ndarray
    depth: np.ndarray
    terms: tuple[tuple[int, np.ndarray], ...]
    blocks: tuple[np.ndarray, ...] = field(default=())

    @property
    def n(self) -> int:
        return int(self.keep.size)

    @property
    def max_delay(self) -> int:
        return max((d for d, _ in self.terms), default=0)


def reduce(p, computed: np.ndarray | None = None) -> Reduction:
    """Eliminate the copy chains of a sparse one-period map (see the module docstring).

    ``computed`` (bool, m) marks rows to keep as computed states even if they are single 1s (a
    state that also receives an input, for a time response)."""
    import scipy.sparse
    import scipy.sparse.csgraph

    p = scipy.sparse.csr_array(p)
    p.sum_duplicates()
    p.eliminate_zeros()
    m = p.shape[0]
    nnz = np.diff(p.indptr)
    cand = np.flatnonzero(nnz == 1)
    col = p.indices[p.indptr[cand]]
    val = p.data[p.indptr[cand]]
    ok = (val == 1.0) & (col != cand)
    if computed is not None:
        ok &= ~np.asarray(computed, dtype=bool)[cand]
    parent = np.full(m, -1)
    parent[cand[ok]] = col[ok]
    root = np.arange(m)
    depth = np.zeros(m, dtype=np.int64)
    state = np.zeros(m, dtype=np.int8)  # 0 unseen, 1 on the current path, 2 resolved
    state[parent < 0] = 2
    for start in np.flatnonzero(parent >= 0):
        if state[start] == 2:
            continue
        path = []
        v = start
        while state[v] == 0:
            state[v] = 1
            path.append(v)
            v = parent[v]
        if state[v] == 1:  # a ring of pure copies (no computed state): keep it as computed
            cyc = path[path.index(v) :]
            for u in cyc:
                parent[u] = -1
                state[u] = 2
            path = path[: path.index(v)]
            v = path[-1] if path else v
            if not path:
                continue
            v = parent[path[-1]]
        for u in reversed(path):
            pu = parent[u]
            root[u] = root[pu]
            depth[u] = depth[pu] + 1
            state[u] = 2
    keep = np.flatnonzero(parent < 0)
    pos = np.full(m, -1)
    pos[keep] = np.arange(keep.size)
    coo = p[keep].tocoo()
    rows, cols, vals = coo.row, coo.col, coo.data
    rd = depth[cols]
    rc = pos[root[cols]]
    n = keep.size
    terms = []
    for d in np.unique(rd):
        sel = rd == d
        c = np.zeros((n, n))
        np.add.at(c, (rows[sel], rc[sel]), vals[sel])
        if np.any(c):
            terms.append((int(d), c))
    pattern = np.zeros((n, n), dtype=bool)
    for _, c in terms:
        pattern |= c != 0.0
    ncomp, labels = scipy.sparse.csgraph.connected_components(
        scipy.sparse.csr_array(pattern), directed=True, connection="strong"
    )
    blocks = tuple(np.flatnonzero(labels == k) for k in range(ncomp))
    return Reduction(m, keep, int(m - n), root, depth, tuple(terms), blocks)


# ----------------------------------------------------------------------------- one block
class _Block:
    """det T_b(e^{s Ts}) and its log-derivative for one strongly connected block."""

    def __init__(self, mats: dict[int, np.ndarray], ts: float) -> None:
        self.ts = ts
        self.ds = np.array(sorted(mats), dtype=float)
        self.n = next(iter(mats.values())).shape[0]
        n = self.n
        # an exact diagonal similarity (powers of two) balances sum_d |C_d|: det T unchanged
        self.scaling = _balancing(mats)
        t, ti = self.scaling, 1.0 / self.scaling
        self.mats = np.array([ti[:, None] * mats[int(d)] * t[None, :] for d in self.ds])
        self.c2 = self.mats.reshape(self.ds.size, n * n).astype(complex)
        self.ct2 = np.ascontiguousarray(self.mats.transpose(0, 2, 1)).reshape(self.ds.size, n * n)
        self.norms = np.array([np.linalg.norm(c, 2) for c in self.mats])
        self.D = int(self.ds.max()) if self.ds.size else 0
        # det T(z) z^(sum of the delays each column is read at) is a polynomial of about this
        # degree: the number of roots around the circle
        self.degree = n + int(
            sum(
                d * np.count_nonzero(np.any(c != 0, axis=0))
                for d, c in zip(self.ds, self.mats, strict=True)
            )
        )
        self.chunk = max(1, _CHUNK_BYTES // (4 * 16 * n * n))
        self.count = 0
        self.fast = _FastT.build(self)

    def _e(self, s: np.ndarray) -> np.ndarray:
        return np.exp(-np.outer(s * self.ts, self.ds))

    def t(self, s: np.ndarray) -> np.ndarray:
        """T(e^{s Ts}) at an array of points, shape (p, n, n)."""
        s = np.atleast_1d(np.asarray(s, dtype=complex))
        n = self.n
        d = -(self._e(s) @ self.c2)
        d[:, :: n + 1] += np.exp(s * self.ts)[:, None]
        return d.reshape(s.size, n, n)

    def dt(self, s: np.ndarray) -> np.ndarray:
        """d T(e^{s Ts}) / ds."""
        s = np.atleast_1d(np.asarray(s, dtype=complex))
        n = self.n
        d = (self._e(s) * (self.ds * self.ts)) @ self.c2
        d[:, :: n + 1] += (self.ts * np.exp(s * self.ts))[:, None]
        return d.reshape(s.size, n, n)

    def scale(self, s: np.ndarray) -> np.ndarray:
        s = np.atleast_1d(np.asarray(s, dtype=complex))
        return np.abs(np.exp(s * self.ts)) + np.abs(self._e(s)) @ self.norms

    def _batches(self, size: int):
        for i in range(0, size, self.chunk):
            yield slice(i, min(i + self.chunk, size))

    def logderiv_direct(self, s: np.ndarray) -> np.ndarray:
        s = np.atleast_1d(np.asarray(s, dtype=complex))
        out = np.empty(s.size, dtype=complex)
        for sl in self._batches(s.size):
            ss = s[sl]
            t = self.t(ss)
            try:
                inv = np.linalg.inv(t)
            except np.linalg.LinAlgError:
                inv = np.empty_like(t)
                for i in range(ss.size):
                    try:
                        inv[i] = np.linalg.inv(t[i])
                    except np.linalg.LinAlgError:
                        inv[i] = np.inf
            e = self._e(ss) * (self.ds * self.ts)
            tr = np.trace(inv, axis1=1, axis2=2) * (self.ts * np.exp(ss * self.ts))
            out[sl] = tr + np.sum((inv.reshape(ss.size, -1) @ self.ct2.T) * e, axis=1)
        return out

    def logderiv(self, s: np.ndarray) -> np.ndarray:
        s = np.atleast_1d(np.asarray(s, dtype=complex))
        self.count += s.size
        if self.fast is not None:
            out = np.empty(s.size, dtype=complex)
            for sl in self._batches(s.size):
                out[sl] = self.fast.logderiv(s[sl])
            return out
        return self.logderiv_direct(s)

    def phase_direct(self, s: np.ndarray) -> np.ndarray:
        s = np.atleast_1d(np.asarray(s, dtype=complex))
        out = np.empty(s.size)
        for sl in self._batches(s.size):
            sign, _ = np.linalg.slogdet(self.t(s[sl]))
            out[sl] = np.angle(sign)
        return out

    def phase(self, s: np.ndarray) -> np.ndarray:
        s = np.atleast_1d(np.asarray(s, dtype=complex))
        self.count += s.size
        if self.fast is None:
            return self.phase_direct(s)
        out = np.empty(s.size)
        for sl in self._batches(s.size):
            out[sl] = self.fast.phase(s[sl])
        return out


def _balancing(mats: dict[int, np.ndarray]) -> np.ndarray:
    """Diagonal scaling t (powers of two) with diag(t)^-1 (sum_d |C_d|) diag(t) balanced."""
    import scipy.linalg

    total = sum(np.abs(c) for c in mats.values())
    n = total.shape[0]
    if n == 1 or not np.any(total):
        return np.ones(n)
    _, (scale, _) = scipy.linalg.matrix_balance(total, permute=False, separate=True)
    return np.where(scale > 0, scale, 1.0)


class _FastT:
    """det T and d log det T / ds through the determinant lemma.

    C_0 = X M X^-1 (diagonalisable, cond(X) <= 1e6) and the delayed terms C_d = U_d E_d^T (the
    columns they read): det T = prod (z - mu_i) det(I_q - Z(s) P diag(1/(z - mu)) Q), P = E^T X,
    Q = X^-1 U, Z = diag(z^-d_j). Used only when it agrees with the direct evaluation to 1e-9 at
    test points.
    """

    @classmethod
    def build(cls, blk: _Block) -> _FastT | None:
        n = blk.n
        if n < 4:
            return None
        c0 = np.zeros((n, n))
        cols, dcol, ucols = [], [], []
        for d, c in zip(blk.ds, blk.mats, strict=True):
            if d == 0:
                c0 = c
                continue
            for j in np.flatnonzero(np.any(c != 0.0, axis=0)):
                cols.append(j)
                dcol.append(d)
                ucols.append(c[:, j])
        q = len(cols)
        if q == 0 or q > n:
            return None
        try:
            mu, x = np.linalg.eig(c0)
            cond = np.linalg.cond(x)
            if not np.isfinite(cond) or cond > 1e6:
                return None
            xi = np.linalg.inv(x)
        except np.linalg.LinAlgError:  # pragma: no cover
            return None
        obj = cls.__new__(cls)
        obj.ts = blk.ts
        obj.mu = mu
        obj.p = x[np.array(cols), :]  # (q, n)
        obj.q = xi @ np.array(ucols).T  # (n, q)
        obj.d = np.array(dcol, dtype=float)
        obj.nq = q
        test = np.log(np.array([1.0, 0.999, 1.001, 0.99])) / blk.ts
        test = test + 1j * np.array([0.37, 1.91, 2.83, 0.05]) / blk.ts
        a, b = obj.logderiv(test), blk.logderiv_direct(test)
        if not np.all(np.abs(a - b) <= 1e-9 * np.maximum(np.abs(b), 1.0)):
            return None
        return obj

    def _parts(self, s: np.ndarray):
        z = np.exp(s * self.ts)
        w = 1.0 / (z[:, None] - self.mu[None, :])  # (p, n)
        g = (self.p[None, :, :] * w[:, None, :]) @ self.q  # (p, q, q)
        e = np.exp(-np.outer(s * self.ts, self.d))  # (p, q)
        f = e[:, :, None] * g
        return z, w, g, e, f

    def phase(self, s: np.ndarray) -> np.ndarray:
        z, w, g, e, f = self._parts(s)
        sign, _ = np.linalg.slogdet(np.eye(self.nq) - f)
        return np.angle(sign) - np.sum(np.angle(w), axis=1)

    def logderiv(self, s: np.ndarray) -> np.ndarray:
        z, w, g, e, f = self._parts(s)
        # d/ds: dz/ds = Ts z; dw/ds = -Ts z w^2; de/ds = -Ts d e
        gp = (self.p[None, :, :] * (-self.ts * z[:, None] * w * w)[:, None, :]) @ self.q
        fp = (-self.ts * self.d * e)[:, :, None] * g + e[:, :, None] * gp
        m = np.eye(self.nq) - f
        try:
            x = np.linalg.solve(m, fp)
        except np.linalg.LinAlgError:
            x = np.full_like(fp, np.inf)
        return self.ts * np.sum(z[:, None] * w, axis=1) - np.trace(x, axis1=1, axis2=2)


# ----------------------------------------------------------------------------- finite blocks
def eigenvalues_with_bounds(a: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Eigenvalues of a (balanced) block, first-order error bounds kappa_i eps ||A||, and the
    backward error ||(A - z I) v|| / (||A|| ||v||) of each computed eigenpair."""
    import scipy.linalg

    if a.shape[0] == 1:
        z = a.reshape(1).astype(complex)
        return z, np.array([_EPS * abs(a[0, 0])]), np.zeros(1)
    ab, (scale, perm) = scipy.linalg.matrix_balance(a, permute=True, separate=True)
    w, vl, vr = scipy.linalg.eig(ab, left=True, right=True)
    nrm = max(np.linalg.norm(ab, 2), 1e-300)
    ny = np.linalg.norm(vl, axis=0)
    nx = np.linalg.norm(vr, axis=0)
    den = np.abs(np.einsum("ij,ij->j", vl.conj(), vr)) / (ny * nx)
    with np.errstate(divide="ignore"):
        bounds = np.where(den > 0, _EPS * nrm / den, np.inf)
    res = np.linalg.norm(ab @ vr - vr * w, axis=0) / (nrm * nx)
    return w, bounds, res


def group_close(z: np.ndarray, bnd: np.ndarray) -> list[list[int]]:
    """Eigenvalues closer than 10x their error bounds (plus 1e-12 relative) form one root.

    A defective m-fold eigenvalue is computed as m eigenvalues eps^(1/m) apart whose condition
    numbers are ~eps^(1/m - 1), so the bounds cover the spread and the group is reported once
    (the mean of a cluster is well conditioned). Distinct well-conditioned eigenvalues have
    bounds ~eps ||A|| and are never merged."""
    n = z.size
    if not n:
        return []
    dist = np.abs(z[:, None] - z[None, :])
    mag = np.maximum(np.abs(z)[:, None], np.abs(z)[None, :])
    tol = 10.0 * (bnd[:, None] + bnd[None, :]) + 1e-12 * np.maximum(mag, 1e-300)
    # Eigenvalues whose error bound is not small against their modulus (the ill-conditioned
    # ones deep inside the unit disc, |s| huge) are never merged: the bound says nothing.
    ok = bnd < 1e-2 * np.abs(z)
    close = (dist <= tol) & ok[:, None] & ok[None, :]
    ii, jj = np.nonzero(np.triu(close, 1))
    return union_groups(n, zip(ii.tolist(), jj.tolist(), strict=True))


# ----------------------------------------------------------------------------- seeds
def _companion_roots(mats: dict[int, np.ndarray], ts: float, grouped: bool = False):
    """All nonzero roots s (Im s >= 0) of det(z I - sum_d C_d z^-d), as eigenvalues of the block
    companion of y_{k+1} = sum_d C_d y_{k-d} (exact finite problem). With ``grouped``, returns
    (s, multiplicities): eigenvalues within their error bounds are one root (the mean), as the
    dense method reports them (:func:`group_close`)."""
    n = next(iter(mats.values())).shape[0]
    dmax = max(mats)
    size = n * (dmax + 1)
    big = np.zeros((size, size))
    for d, c in mats.items():
        big[:n, d * n : (d + 1) * n] += c
    if dmax:
        big[n:, :-n] = np.eye(n * dmax)
    z, bnd, _ = eigenvalues_with_bounds(big)
    fin = np.isfinite(z)
    z, bnd = z[fin], bnd[fin]
    if grouped:
        groups = group_close(z, bnd)
        zm = np.array([np.mean(z[g]) for g in groups], dtype=complex)
        mult = np.array([len(g) for g in groups])
    else:
        zm, mult = z.astype(complex), np.ones(z.size, dtype=int)
    keep = np.abs(zm) > 1e-10  # |z| <= 1e-10: the dense method's deadbeat
    zm, mult = zm[keep], mult[keep]
    real = np.abs(zm.imag) <= 1e-14 * np.abs(zm) * mult
    zm = np.where(real, zm.real + 0j, zm)
    s = np.log(zm) / ts
    up = s.imag >= 0.0
    return (s[up], mult[up]) if grouped else s[up]


def _branch_roots(
    a_mats: dict[int, np.ndarray], c_d: np.ndarray, dlong: int, ts: float, sweeps: int = 6
) -> np.ndarray:
    """Points of the chain of the longest delay: for each branch k = 0..D/2 and each eigenvalue
    of G(z) = E^T A(z)^-1 U (C_D = U E^T), the fixed point s = (Log mu(s) + 2 pi i k)/(D Ts),
    iterated ``sweeps`` times from s = 2 pi i k / (D Ts) (Im s >= 0 only)."""
    n = c_d.shape[0]
    cols = np.flatnonzero(np.any(c_d != 0.0, axis=0))
    u = c_d[:, cols]
    q = cols.size
    ds = np.array(sorted(a_mats), dtype=float)
    a2 = np.array([a_mats[int(d)] for d in ds]).reshape(ds.size, n * n).astype(complex)
    k = np.arange(0.0, dlong // 2 + 2, 0.5)  # half steps, as in _balance_roots
    base = 2j * np.pi * k / (dlong * ts)
    s = np.repeat(base, q)
    jj = np.tile(np.arange(q), k.size)
    chunk = max(1, _CHUNK_BYTES // (4 * 16 * n * n))
    for sweep in range(sweeps):
        for i0 in range(0, s.size, chunk):
            sl = slice(i0, min(i0 + chunk, s.size))
            ss = s[sl]
            am = -(np.exp(-np.outer(ss * ts, ds)) @ a2) if ds.size else np.zeros((ss.size, n * n))
            am = am.astype(complex)
            am[:, :: n + 1] += np.exp(ss * ts)[:, None]
            am = am.reshape(ss.size, n, n)
            try:
                x = np.linalg.solve(am, np.broadcast_to(u, (ss.size, n, q)))
            except np.linalg.LinAlgError:
                continue
            g = x[:, cols, :]
            mu = g[:, 0, 0][:, None] if q == 1 else np.linalg.eigvals(g)
            with np.errstate(all="ignore"):
                lmu = np.log(mu.astype(complex))
            # D Ts s = Log mu (mod 2 pi i): step to the nearest branch of the start's
            diff = lmu - (dlong * ts * ss)[:, None]
            diff = diff.real + 1j * np.angle(np.exp(1j * diff.imag))
            if sweep == 0:
                col = np.argsort(-np.abs(mu), axis=1)[np.arange(ss.size), jj[sl]]
            else:
                col = np.argmin(np.abs(diff), axis=1)
            with np.errstate(all="ignore"):
                new = ss + diff[np.arange(ss.size), col] / (dlong * ts)
            s[sl] = np.where(np.isfinite(new), new, ss)
    return s[np.isfinite(s)]


def _surrogate_roots(
    mats: dict[int, np.ndarray], ts: float, smin: float, poles: np.ndarray
) -> np.ndarray:
    """Low-frequency seeds: the retarded DDE x' = (C_0 - I)/Ts x + sum_d C_d/Ts x(t - d Ts)
    (z = e^{s Ts} ~ 1 + s Ts on the left, every delay kept: a difference quotient over one
    sample is the velocity estimate), whose roots with |s| Ts << 1 are those of det T to
    O(|s|^2 Ts), from its collocated generator (:func:`tauctl.spectrum.ig_eigenvalues`)
    resolved up to a few 1/tau beyond the roots of det A (``poles``) that matter."""
    from .dde import DDE
    from .spectrum import ig_eigenvalues

    n = next(iter(mats.values())).shape[0]
    dlong = max(mats)
    tau = dlong * ts
    near = poles[np.abs(poles) * ts <= 0.3]
    if np.isfinite(smin):
        near = near[near.real >= smin - 0.5 * abs(smin) - 10.0 / tau]
    reach = (float(np.max(np.abs(near))) if near.size else 0.0) + 12.0 / tau
    reach = min(reach, 0.3 / ts)
    c0 = mats.get(0, np.zeros((n, n)))
    delayed = [(d * ts, c / ts) for d, c in mats.items() if d >= 1]
    if not delayed:
        return np.zeros(0, dtype=complex)
    dde = DDE((c0 - np.eye(n)) / ts, delayed)
    rank = np.linalg.matrix_rank(np.vstack([a for _, a in delayed]))
    big_n = int(np.ceil(0.65 * reach * tau)) + 8
    big_n = max(4, min(big_n, (800 - n) // max(rank, 1)))
    lam = ig_eigenvalues(dde, big_n)
    lam = lam[np.isfinite(lam) & (np.abs(lam) * tau < 0.8 * big_n)]
    return lam[lam.imag >= 0]


def _gap_seeds(pts: np.ndarray, dlong: int, ts: float, smin: float) -> np.ndarray:
    """Seeds in the holes of a delay's chain: along the chain consecutive roots are about
    2 pi / (D Ts) apart in frequency; where two found ones are more than 1.5 times that apart
    (a branch of the fixed point slipped), try points across the hole."""
    up = pts[(pts.imag >= 0) & (pts.real >= smin)]
    if up.size < 2:
        return np.zeros(0, dtype=complex)
    up = up[np.argsort(up.imag)]
    step = 2.0 * np.pi / (dlong * ts)
    gap = np.diff(up.imag)
    out = []
    for i in np.flatnonzero(gap > 1.5 * step):
        a, b = up[i], up[i + 1]
        k = int(min(np.ceil(gap[i] / step) + 1, 64))
        frac = np.arange(1, k) / k
        out.append(a + (b - a) * frac)
    return np.concatenate(out) if out else np.zeros(0, dtype=complex)


def _sweep_seeds(degree: int, ts: float, levels: np.ndarray) -> np.ndarray:
    """Seeds every pi / (degree Ts) in frequency (half the mean spacing of ``degree`` roots
    around the circle) on each line Re s = level: the last resort when the counts say roots
    are missing)."""
    freq = np.arange(0.0, np.pi / ts, np.pi / (degree * ts))
    return (levels[:, None] + 1j * freq[None, :]).ravel()


def _balance_roots(
    a_mats: dict[int, np.ndarray],
    cols: list[tuple[int, int, np.ndarray]],
    ts: float,
    sweeps: int = 6,
) -> np.ndarray:
    """Chains of the long delays by dominant balance.

    With A0(z) the short part of T and the long delays as columns (d_l, j_l, u_l),
    det T / det A0 = det(I - Z G) = sum over subsets S of (-1)^|S| det G_S z^-d_S
    (G = E^T A0^-1 U, d_S the sum of the delays in S). Along a chain two terms S, S' balance:
    z^(d_S' - d_S) = -c_S'(z) / c_S(z), a fixed point s = (Log(.) + 2 pi i k) / (Delta Ts) on
    each branch k that contracts like 1 / (Delta Ts |s - s_pole|). Every pair of subsets gives
    one family (a single line: z^D = G(z)); two lines of 91 and 114 samples also give the chain
    of their difference, 23 samples.
    """
    n = cols[0][2].size
    q = len(cols)
    jj = np.array([c[1] for c in cols])
    dd = np.array([c[0] for c in cols], dtype=float)
    u = np.array([c[2] for c in cols]).T  # (n, q)
    subsets = [tuple(i for i in range(q) if (mask >> i) & 1) for mask in range(1 << q)]
    dsub = np.array([dd[list(sub)].sum() if sub else 0.0 for sub in subsets])
    pairs = [
        (a, b) for a in range(len(subsets)) for b in range(len(subsets)) if dsub[b] - dsub[a] >= 0.5
    ]
    ds = np.array(sorted(a_mats), dtype=float)
    a2 = np.array([a_mats[int(d)] for d in ds]).reshape(ds.size, n * n).astype(complex)
    fam_s, fam_p = [], []
    for pi_, (a, b) in enumerate(pairs):
        delta = dsub[b] - dsub[a]
        k = np.arange(
            0.0, int(delta) // 2 + 2, 0.5
        )  # half steps: a start near a branch cut of Log slips to its neighbour
        fam_s.append(2j * np.pi * k / (delta * ts))
        fam_p.append(np.full(k.size, pi_))
    s = np.concatenate(fam_s)
    pp = np.concatenate(fam_p)
    pa = np.array([pairs[i][0] for i in pp])
    pb = np.array([pairs[i][1] for i in pp])
    delta = dsub[pb] - dsub[pa]
    sign = np.array([(-1.0) ** len(sub) for sub in subsets])
    chunk = max(1, _CHUNK_BYTES // (4 * 16 * n * n))

    def coef(g: np.ndarray, which: np.ndarray) -> np.ndarray:
        out = np.ones(g.shape[0], dtype=complex)
        for si in np.unique(which):
            sub = list(subsets[si])
            sel = which == si
            if sub:
                out[sel] = sign[si] * np.linalg.det(g[np.ix_(sel, sub, sub)])
        return out

    active = np.ones(s.size, dtype=bool)
    for _ in range(sweeps):
        idx_all = np.flatnonzero(active)
        if idx_all.size == 0:
            break
        for j0 in range(0, idx_all.size, chunk):
            sl = idx_all[j0 : j0 + chunk]
            ss = s[sl]
            am = -(np.exp(-np.outer(ss * ts, ds)) @ a2)
            am[:, :: n + 1] += np.exp(ss * ts)[:, None]
            am = am.reshape(ss.size, n, n)
            try:
                x = np.linalg.solve(am, np.broadcast_to(u, (ss.size, n, q)))
            except np.linalg.LinAlgError:
                continue
            g = x[:, jj, :]
            with np.errstate(all="ignore"):
                ratio = -coef(g, pb[sl]) / coef(g, pa[sl])
                lr = np.log(ratio.astype(complex))
                # Delta Ts s = Log(ratio) (mod 2 pi i): the nearest branch to the start's
                diff = lr - delta[sl] * ts * ss
                diff = diff.real + 1j * np.angle(np.exp(1j * diff.imag))
                new = ss + diff / (delta[sl] * ts)
            ok = np.isfinite(new)
            s[sl] = np.where(ok, new, ss)
            # converged (or hopeless) starts need no more sweeps
            active[sl] = ok & (np.abs(new - ss) > 1e-12 * np.maximum(1.0, np.abs(new)))
    return s[np.isfinite(s)]


def _seeds(mats: dict[int, np.ndarray], ts: float, smin: float) -> np.ndarray:
    """Seeds for the roots of det(z I - sum_d C_d z^-d) with Re s >= smin (Im s >= 0): the
    exact roots of the short part (a dense companion), the chains of the long delays
    (:func:`_balance_roots`, or for more than four long columns the branches of the longest
    delay alone) and the low-frequency roots of the retarded surrogate."""
    n = next(iter(mats.values())).shape[0]
    delays = sorted(d for d in mats if d >= 1)
    long = [d for d in delays if n * (1 + d) > DENSE_COMPANION]
    if not long:
        return _companion_roots(mats, ts)
    short = {d: c for d, c in mats.items() if d not in long}
    if 0 not in short:
        short[0] = np.zeros((n, n))
    poles = _companion_roots(short, ts)
    cols = [
        (d, int(j), mats[d][:, j])
        for d in long
        for j in np.flatnonzero(np.any(mats[d] != 0, axis=0))
    ]
    if len(cols) <= 4:
        chain = _balance_roots(short, cols, ts)
    else:
        dlong = long[-1]
        rest = {d: c for d, c in mats.items() if d != dlong}
        chain = _branch_roots(rest, mats[dlong], dlong, ts)
    low = _surrogate_roots(mats, ts, smin, poles)
    return np.concatenate([poles, chain, low])


# ----------------------------------------------------------------------------- results
@dataclass(frozen=True)
class ZRoot:
    """One eigenvalue z = e^{s Ts} of P (s [1/s], principal branch)."""

    s: complex
    multiplicity: int = 1
    residual: float = 0.0
    confirmed: bool = False
    radius: float = 0.0


@dataclass(frozen=True)
class ZRoots:
    """Eigenvalues of P outside the circle |z| = e^{min_re Ts}, rightmost (largest |z|) first.

    Attributes
    ----------
    roots : tuple of ZRoot
        Only the upper half-plane is searched; conjugate pairs are both listed.
    min_re : float
        The line Re s = min_re [1/s] (|z| = e^{min_re Ts}) the count is for.
    count : int
        Eigenvalues of P outside the circle (argument principle, summed over the blocks).
    found : int
        Sum of the multiplicities of the roots found outside it.
    ok : bool
        count == found.
    evaluations : int
        Evaluations of det T on the circles.
    blocks : int
        Strongly connected blocks of T (those with delays are certified by the count).
    note : str
    """

    roots: tuple[ZRoot, ...]
    min_re: float
    count: int
    found: int
    ok: bool
    evaluations: int
    blocks: int
    reduced: int
    copies: int
    note: str = ""


# ----------------------------------------------------------------------------- driver
def _block_mats(red: Reduction, idx: np.ndarray) -> dict[int, np.ndarray]:
    out: dict[int, np.ndarray] = {}
    for d, c in red.terms:
        sub = c[np.ix_(idx, idx)]
        if np.any(sub):
            out[d] = sub
    if not out:
        out[0] = np.zeros((idx.size, idx.size))
    return out


def _unique(s: np.ndarray, tol: np.ndarray | float) -> np.ndarray:
    """One point per root (sorted by descending real part)."""
    s = s[np.argsort(-s.real, kind="stable")]
    keep: list[complex] = []
    tol = np.broadcast_to(np.asarray(tol, dtype=float), s.shape)
    arr = np.zeros(0, dtype=complex)
    for z, t in zip(s, tol, strict=True):
        if arr.size == 0 or np.min(np.abs(arr - z)) > t:
            keep.append(complex(z))
            arr = np.array(keep)
    return arr


def _refine(blk: _Block, seeds: np.ndarray, smin: float, margin: float) -> np.ndarray:
    """Newton from the seeds right of smin - margin; polished, deduplicated, Im s >= 0."""
    seeds = seeds[seeds.real >= smin - margin]
    if seeds.size == 0:
        return seeds
    pts, _, last = newton(blk.logderiv, seeds, maxit=40)
    fin = np.isfinite(pts) & np.isfinite(last)
    pts = pts[fin & (last <= 1e-6 * np.maximum(1.0, np.abs(pts)))]
    if pts.size == 0:
        return pts
    # the strip Im s in (-pi/Ts, pi/Ts]: fold back, then the upper half only (real map)
    wrap = 2.0 * np.pi / blk.ts
    pts = pts.real + 1j * (np.mod(pts.imag + 0.5 * wrap, wrap) - 0.5 * wrap)
    pts = np.where(pts.imag < 0, np.conj(pts), pts)
    for _ in range(3):
        with np.errstate(all="ignore"):
            g = blk.logderiv_direct(pts)
            step = np.where(np.isfinite(g) & (g != 0), 1.0 / g, 0.0)
        pts = pts - step
    pts = pts[pts.real >= smin - margin]
    tol = 1e-9 * np.maximum(1.0, np.abs(pts)) + 1e-3 * np.pi / (max(blk.D, 1) * blk.ts)
    return _unique(pts, tol)


def _conditioning(blk: _Block, pts: np.ndarray) -> dict[str, np.ndarray]:
    out = {k: np.empty(pts.size) for k in ("resid", "floor", "second")}
    for sl in blk._batches(pts.size):
        s = pts[sl]
        u, sv, vh = np.linalg.svd(blk.t(s))
        uu, vv = u[:, :, -1], vh[:, -1, :].conj()
        g = np.abs(np.einsum("pi,pij,pj->p", uu.conj(), blk.dt(s), vv))
        sc = blk.scale(s)
        out["resid"][sl] = sv[:, -1] / sc
        with np.errstate(divide="ignore", invalid="ignore"):
            out["floor"][sl] = np.where(g > 0, 16.0 * _EPS * sc / g, np.inf)
        out["second"][sl] = sv[:, -2] / sc if blk.n > 1 else np.inf
    return out


def _classify(blk: _Block, pts: np.ndarray, check: int = 0) -> list[ZRoot]:
    """Roots from distinct Newton points: simple, except that the ``check`` most ill-conditioned
    ones (first-order accuracy floor 16 eps scale / |u^H T' v| largest) are counted on their own
    small circle and reported with the multiplicity found there (used only when the region's
    count exceeds the distinct roots: a multiple root is the one way to hide one)."""
    if pts.size == 0:
        return []
    info = _conditioning(blk, pts)
    mag = np.maximum(1.0, np.abs(pts))
    order = np.argsort(-info["floor"] / mag)
    tocheck = set(order[: int(check)].tolist())
    out: list[ZRoot] = []
    used = np.zeros(pts.size, dtype=bool)
    for i in range(pts.size):
        if used[i]:
            continue
        others = np.delete(pts, i)
        dist = float(np.min(np.abs(others - pts[i]))) if others.size else np.inf
        rad = 0.4 * dist if np.isfinite(dist) else 0.1 * mag[i]
        if i not in tocheck:
            out.append(ZRoot(complex(pts[i]), 1, float(info["resid"][i]), False, rad))
            continue
        rad = min(rad, 0.1 * mag[i])
        p, conv, _ = disk_moments(blk.logderiv, complex(pts[i]), rad, 1, mmax=2048)
        m = int(round(p[0].real)) if conv and np.isfinite(p[0]) else 1
        if m <= 1:
            out.append(ZRoot(complex(pts[i]), 1, float(info["resid"][i]), bool(conv), rad))
            continue
        mean = complex(pts[i] + rad * p[1] / p[0])
        used |= np.abs(pts - pts[i]) < rad
        out.append(ZRoot(mean, m, float(info["resid"][i]), True, rad))
    return out


def _circle_count(blk: _Block, smin: float, budget: int) -> tuple[int, int]:
    """(eigenvalues of the block outside |z| = e^{smin Ts}, evaluations): n_b - W, with W the
    winding number of det T on the circle from the phase change on its upper half."""
    top = np.pi / blk.ts
    h0 = top / (4.0 * (blk.D + blk.n + 8))
    used0 = blk.count
    half = phase_change(
        blk.phase, [complex(smin, 0.0), complex(smin, top)], h0, budget=budget, lim=np.pi / 4
    )
    w = half / np.pi
    if abs(w - round(w)) > 0.25:
        raise ContourError(f"the half-circle phase change {half:.6g} is not a multiple of pi")
    return blk.n - int(round(w)), blk.count - used0


def _mirror(roots: list[ZRoot], ts: float) -> list[ZRoot]:
    out: list[ZRoot] = []
    tiny = 1e-9 / ts
    for r in roots:
        if abs(r.s.imag) <= tiny * 1e-3 * max(1.0, abs(r.s) * ts):
            out.append(
                ZRoot(complex(r.s.real, 0.0), r.multiplicity, r.residual, r.confirmed, r.radius)
            )
        elif abs(r.s.imag - np.pi / ts) <= 1e-12 * np.pi / ts:
            out.append(r)  # z negative real: one root, s = ln|z|/Ts + i pi/Ts
        else:
            out.append(r)
            out.append(ZRoot(r.s.conjugate(), r.multiplicity, r.residual, r.confirmed, r.radius))
    return out


def _line_for_count(cands: np.ndarray, count: int) -> float:
    """A line in a gap just below the count-th rightmost candidate (the widest of the next few
    gaps, so that the circle keeps clear of the roots)."""
    re = np.sort(cands.real)[::-1]
    if re.size == 0:
        return -1.0
    if re.size <= count:
        lo = re[-1]
        return float(lo - max(1.0, abs(lo)) * 0.1)
    best, line = -1.0, float(re[count - 1] - 0.1 * max(1.0, abs(re[count - 1])))
    for i in range(count - 1, min(re.size - 1, count + 9)):
        gap = re[i] - re[i + 1]
        if gap > best * 1.5:
            best, line = gap, 0.5 * (re[i] + re[i + 1])
    return float(line)


def roots_outside(
    p,
    ts: float,
    *,
    min_re: float | None = None,
    count: int | None = None,
    reduction: Reduction | None = None,
    budget: int | None = None,
) -> ZRoots:
    """Eigenvalues of the one-period map ``p`` (sparse) with Re s >= min_re, s = ln(z)/Ts.

    Parameters
    ----------
    p : sparse matrix (m, m)
    ts : float
        Period [s].
    min_re : float, optional
        The line [1/s]; without it, the line is placed in a gap below the ``count``-th rightmost
        root (count defaults to 10).
    count : int, optional
        At least this many rightmost roots (counted with multiplicity) when min_re is omitted.
    reduction : Reduction, optional
        :func:`reduce` of ``p`` when already computed.
    budget : int, optional
        Evaluations allowed per circle (default 64 (D + n) + 2e5).

    Raises
    ------
    ModelError
        The line is so far left that z^-D overflows (|min_re| D Ts > 700).
    """
    red = reduction if reduction is not None else reduce(p)
    cnt = 10 if count is None else int(count)
    lo = -np.inf if min_re is None else float(min_re)
    parts = []  # (block evaluator or None, mats, seeds, candidate roots (Im s >= 0))
    for idx in red.blocks:
        mats = _block_mats(red, idx)
        delays = [d for d in mats if d >= 1]
        if not delays or idx.size * (1 + max(delays)) <= DENSE_COMPANION:
            parts.append((None, mats, None, _companion_roots(mats, ts, grouped=True)))
            continue
        blk = _Block(mats, ts)
        seeds = _seeds(mats, ts, lo)
        first = lo
        if min_re is None:  # the rightmost few times count seeds decide where the line goes
            keep = np.argsort(-seeds.real)[: max(8 * cnt, 64)]
            first = float(seeds.real[keep].min()) if keep.size else -np.inf
        margin = 0.1 * max(1.0, abs(first)) if np.isfinite(first) else 0.0
        parts.append((blk, mats, seeds, _refine(blk, seeds, first, margin)))
    if min_re is None:
        cands = [c[0] if isinstance(c, tuple) else c for *_, c in parts]
        allc = np.concatenate(cands) if cands else np.zeros(0, dtype=complex)
        min_re = _line_for_count(np.concatenate([allc, np.conj(allc[allc.imag > 0])]), cnt)
    min_re = float(min_re)
    if -min_re * red.max_delay * ts > 700.0:
        raise ModelError(
            f"min_re: {min_re:g} is too far left for a delay line of {red.max_delay} samples "
            f"(|z|^-D = e^{-min_re * red.max_delay * ts:.3g} overflows); move it right"
        )
    roots: list[ZRoot] = []
    total = found = evals = 0
    notes = []
    for blk, _mats, seeds, cands in parts:
        if blk is None:  # the block's exact finite eigenproblem
            vals, mult = cands
            rs = [ZRoot(complex(x), int(k), 0.0, True) for x, k in zip(vals, mult, strict=True)]
            mirrored = [r for r in _mirror(rs, ts) if r.s.real >= min_re]
            roots.extend(mirrored)
            total += sum(r.multiplicity for r in mirrored)
            found += sum(r.multiplicity for r in mirrored)
            continue
        margin = 0.05 * max(1.0, abs(min_re))
        pts = cands[cands.real >= min_re - margin]
        line = _clear_line(min_re, pts, ts)
        try:
            n_out, used = _circle_count(
                blk, line, budget if budget is not None else 64 * (blk.D + blk.n) + 200_000
            )
        except ContourError as exc:
            notes.append(f"block of {blk.n}: {exc}")
            n_out, used = -1, 0
        evals += used
        mirrored = _mirror(_classify(blk, pts[pts.real >= line]), ts)
        n_found = sum(r.multiplicity for r in mirrored)
        # roots missing: Newton from more seeds, the cheapest first, then multiplicities
        for stage in ("all seeds", "holes of the chain", "a sweep", "multiplicity"):
            if n_out < 0 or n_found >= n_out:
                break
            if stage == "multiplicity":
                rs = _classify(blk, pts[pts.real >= line], check=min(64, pts.size))
            else:
                if stage == "all seeds":
                    more = seeds
                elif stage == "holes of the chain":
                    more = _gap_seeds(pts, blk.D, ts, line)
                else:
                    top = float(np.max(pts.real)) if pts.size else line + 1.0
                    levels = np.linspace(line, top + 0.1 * max(1.0, abs(top)), 6)[1:]
                    more = _sweep_seeds(blk.degree, ts, levels)
                extra = _refine(blk, more, line, margin)
                if extra.size == 0:
                    continue
                allp = np.concatenate([pts, extra])
                pts = _unique(allp, 1e-9 * np.maximum(1.0, np.abs(allp)))
                rs = _classify(blk, pts[pts.real >= line])
            mirrored = _mirror(rs, ts)
            n_found = sum(r.multiplicity for r in mirrored)
        if n_out >= 0 and n_found != n_out:
            notes.append(
                f"block of {blk.n} with a {blk.D}-sample delay: argument principle counts "
                f"{n_out} roots outside the circle, {n_found} found"
            )
        total += max(n_out, 0)
        found += n_found
        roots.extend(r for r in mirrored if r.s.real >= min_re)
    ok = not notes and total == found
    if ok:  # the circle holds exactly the roots found: each is confirmed
        roots = [ZRoot(r.s, r.multiplicity, r.residual, True, r.radius) for r in roots]
    roots.sort(key=lambda r: (-r.s.real, -r.s.imag))
    return ZRoots(
        tuple(roots),
        min_re,
        int(total),
        int(found),
        bool(ok),
        int(evals),
        len(parts),
        red.n,
        red.copies,
        "; ".join(notes),
    )


def _clear_line(min_re: float, pts: np.ndarray, ts: float) -> float:
    """min_re, moved left off any root found within 1e-7 relative of it (the circle must keep
    clear of the roots for its phase to be resolved)."""
    line = min_re
    for _ in range(8):
        near = np.abs(pts.real - line) <= 1e-7 * max(1.0, abs(line)) + 1e-9 / ts
        if not np.any(near):
            break
        line = float(np.min(pts.real[near])) - 1e-6 * max(1.0, abs(line)) - 1e-8 / ts
    return line
