"""Numerical helpers shared by the spectrum engines: BLAS thread control, root grouping, and
the adaptive phase continuation behind every argument-principle count."""

from __future__ import annotations

import sys
from collections.abc import Callable, Sequence

import numpy as np

__all__ = [
    "single_thread_blas",
    "union_groups",
    "phase_change",
    "ContourError",
    "newton",
    "disk_moments",
]

_EPS = float(np.finfo(float).eps)

_BLAS_FUNCS = (
    ("scipy_openblas_set_num_threads64_", "scipy_openblas_get_num_threads64_"),
    ("scipy_openblas_set_num_threads", "scipy_openblas_get_num_threads"),
    ("openblas_set_num_threads", "openblas_get_num_threads"),
)
_blas_handles: list | None = None
_blas_modules = 0


def _blas_libs() -> list:
    """(set, get) function pairs of every OpenBLAS loaded in this process (Linux; else none)."""
    global _blas_handles, _blas_modules
    # numpy and scipy each bring their own OpenBLAS, loaded on first import: scan again when
    # modules were imported since the last scan
    if _blas_handles is not None and _blas_modules == len(sys.modules):
        return _blas_handles
    _blas_modules = len(sys.modules)
    import ctypes

    found = []
    try:
        with open("/proc/self/maps", encoding="utf-8") as fh:
            paths = sorted({ln.split()[-1] for ln in fh if "openblas" in ln.lower()})
    except OSError:
        paths = []
    for path in paths:
        try:
            lib = ctypes.CDLL(path)
        except OSError:
            continue
        for set_name, get_name in _BLAS_FUNCS:
            if hasattr(lib, set_name) and hasattr(lib, get_name):
                found.append((getattr(lib, set_name), getattr(lib, get_name)))
                break
    _blas_handles = found
    return found


class single_thread_blas:
    """Run the block with one OpenBLAS thread, then restore the previous count.

    The matrices here are small (<= 2000): on a loaded machine OpenBLAS' thread pool makes a
    124 x 124 eig 40x slower than one thread (measured here: 1.8 s against 0.045 s).
    """

    def __enter__(self) -> None:
        self.saved = []
        for set_f, get_f in _blas_libs():
            try:
                self.saved.append((set_f, int(get_f())))
                set_f(1)
            except Exception:  # noqa: BLE001 - best effort, never fatal
                pass

    def __exit__(self, *exc: object) -> None:
        for set_f, n in self.saved:
            try:
                set_f(n)
            except Exception:  # noqa: BLE001
                pass


def union_groups(n: int, pairs) -> list[list[int]]:
    """Connected components of 0..n-1 under the index pairs (union-find), in first-index order."""
    parent = list(range(n))

    def find(i: int) -> int:
        while parent[i] != i:
            parent[i] = parent[parent[i]]
            i = parent[i]
        return i

    for i, j in pairs:
        ri, rj = find(i), find(j)
        if ri != rj:
            parent[rj] = ri
    groups: dict[int, list[int]] = {}
    for i in range(n):
        groups.setdefault(find(i), []).append(i)
    return list(groups.values())


class ContourError(ArithmeticError):
    """The phase along a contour cannot be resolved: a zero lies on (or within rounding of) it,
    or resolving it would take more than the evaluation budget."""


def _wrap(x: np.ndarray) -> np.ndarray:
    """x mod 2 pi in [-pi, pi)."""
    return np.mod(x + np.pi, 2.0 * np.pi) - np.pi


def phase_change(
    phase: Callable[[np.ndarray], np.ndarray],
    path: Sequence[complex],
    h0: float,
    *,
    budget: int = 400_000,
    lim: float = np.pi / 6,
) -> float:
    """Continuous change of arg f along the polyline through ``path`` [rad].

    ``phase(z)`` returns arg f at an array of points. Adaptive phase continuation: the segments
    are first sampled with steps of about ``h0``; every step must change the phase by less than
    ``lim``, and every step is checked once by bisection (the two halves must add up to the whole
    and stay below ``lim``); only the steps that fail are refined further. Raises
    :class:`ContourError` when a step shrinks to rounding level (a zero on the path) or more
    than ``budget`` evaluations would be needed.
    """
    total = 0.0
    used = 0
    for a, b in zip(path[:-1], path[1:], strict=True):
        length = abs(b - a)
        if length == 0:
            continue
        k = max(16, int(np.ceil(length / h0)))
        if k > budget:
            raise ContourError(f"{k} steps needed on a segment, budget {budget}")
        t = np.linspace(0.0, 1.0, k + 1)
        ph = phase(a + (b - a) * t)
        used += t.size
        verified = np.zeros(k, dtype=bool)
        tiny = 1e-13 * max(1.0, abs(a), abs(b)) / length
        for _ in range(400):
            if used > budget:
                raise ContourError(f"more than {budget} evaluations")
            dph = _wrap(np.diff(ph))
            bad = np.abs(dph) > lim
            todo = bad | ~verified
            if not np.any(todo):
                break
            idx = np.flatnonzero(todo)
            if np.min(np.diff(t)[idx]) < tiny:
                raise ContourError("a zero lies on the path")
            mid = 0.5 * (t[idx] + t[idx + 1])
            pm = phase(a + (b - a) * mid)
            used += mid.size
            d1 = _wrap(pm - ph[idx])
            d2 = _wrap(ph[idx + 1] - pm)
            good = (
                ~bad[idx]
                & (np.abs(d1 + d2 - dph[idx]) < 1e-6)
                & (np.abs(d1) <= lim)
                & (np.abs(d2) <= lim)
            )
            # insert the midpoints; both halves of a consistent step are accepted
            refined = np.zeros(t.size - 1, dtype=bool)
            refined[idx] = True
            vals = verified.copy()
            vals[idx] = good
            verified = np.repeat(vals, 1 + refined.astype(int))
            t_new = np.concatenate([t, mid])
            order = np.argsort(t_new, kind="stable")
            t = t_new[order]
            ph = np.concatenate([ph, pm])[order]
        else:
            raise ContourError("no convergence in 400 refinements")
        total += float(np.sum(_wrap(np.diff(ph))))
    return total


def newton(
    logderiv: Callable[[np.ndarray], np.ndarray], seeds: np.ndarray, maxit: int = 60
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Batched Newton on f from ``seeds``, given ``logderiv(s)`` = f'(s)/f(s).

    Returns the points, a 'settled' flag per seed and the last step's size (NaN where f'/f was
    not finite). A seed stops when its step is at rounding level (4 eps max(1, |s|)) or stops
    shrinking below 1e-6 max(1, |s|) (a multiple root, where Newton stalls at eps^(1/m)); steps
    more than 10x the previous one are damped, which keeps Newton near its seed.
    """
    s = np.array(seeds, dtype=complex)
    active = np.ones(s.size, dtype=bool)
    last = np.full(s.size, np.inf)
    for _ in range(maxit):
        idx = np.flatnonzero(active)
        if idx.size == 0:
            break
        with np.errstate(all="ignore"):
            g = logderiv(s[idx])
            step = 1.0 / g
        bad = ~np.isfinite(step)
        step[bad] = 0.0
        mag = np.abs(step)
        wild = np.isfinite(last[idx]) & (mag > 10.0 * last[idx]) & (mag > 1e-8)
        step[wild] *= 10.0 * last[idx][wild] / mag[wild]
        s[idx] = s[idx] - step
        tiny = mag <= 4.0 * _EPS * np.maximum(1.0, np.abs(s[idx]))
        stall = (
            np.isfinite(last[idx])
            & (mag >= last[idx])
            & (mag < 1e-6 * np.maximum(1.0, np.abs(s[idx])))
        )
        done = bad | tiny | stall
        last[idx] = np.where(bad, np.nan, mag)
        active[idx[done]] = False
    return s, ~active, last


def disk_moments(
    logderiv: Callable[[np.ndarray], np.ndarray],
    c: complex,
    r: float,
    kmax: int,
    m0: int = 32,
    mmax: int = 8192,
) -> tuple[np.ndarray, bool, int]:
    """p_k = (1/2 pi i) oint ((s - c)/r)^k f'/f ds, k = 0..kmax, by the trapezoidal rule on the
    circle |s - c| = r (spectrally accurate), the grid doubled from m0 points until two grids
    agree to 1e-9 and p_0 (the number of zeros inside) is an integer to 1e-3.

    Returns (moments, converged, points used); moments are NaN where f'/f was not finite.
    """
    prev = None
    m = m0
    while True:
        theta = 2.0 * np.pi * (np.arange(m) + 0.5) / m
        w = np.exp(1j * theta)
        with np.errstate(all="ignore"):
            g = logderiv(c + r * w)
        if not np.all(np.isfinite(g)):
            return np.full(kmax + 1, np.nan, dtype=complex), False, m
        base = r * w * g
        p = np.array([np.mean(base * w**k) for k in range(kmax + 1)])
        if prev is not None:
            err = np.max(np.abs(p - prev))
            near = abs(p[0].real - round(p[0].real)) < 1e-3 and abs(p[0].imag) < 1e-3
            if err < 1e-9 * max(1.0, np.max(np.abs(p))) and near:
                return p, True, m
        if m >= mmax:
            return p, False, m
        prev = p
        m *= 2
