"""System identification from sampled responses: dominant roots (matrix pencil), settling and rise.

The matrix-pencil method (Hua & Sarkar, IEEE Trans. ASSP 38(5), 1990) fits
``y[k] = sum_i c_i z_i^k`` to uniformly sampled data; for a linear system's free or step response
the ``z_i`` are the discrete-time poles excited by the experiment, and ``s_i = ln(z_i)/dt`` are
the continuous-time roots. Several output channels share the poles, so their Hankel matrices are
stacked vertically: the shift invariance lives in the common right singular subspace.

Settling time uses the 2 % band around the final value by default, measured from the start of
the response; rise time is the 10–90 % time of a step.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.linalg import hankel

from .errors import ModelError

__all__ = [
    "IdentifiedRoot",
    "matrix_pencil",
    "dominant_roots",
    "settling_time",
    "rise_time",
    "match_roots",
]


@dataclass(frozen=True)
class IdentifiedRoot:
    """One identified root ``s`` [1/s] with its amplitude in the response (largest channel)."""

    s: complex
    amplitude: float


def _as_2d(y: np.ndarray) -> np.ndarray:
    y = np.asarray(y, dtype=float)
    if y.ndim == 1:
        y = y[:, None]
    if y.ndim != 2:
        raise ModelError(
            f"identify: y must be 1-D or 2-D (samples × channels), got shape {y.shape}"
        )
    if not np.all(np.isfinite(y)):
        raise ModelError("identify: y contains NaN or inf")
    return y


def matrix_pencil(
    y: np.ndarray, dt: float, order: int, pencil: int | None = None
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Fit ``order`` exponentials to uniformly sampled ``y`` (samples × channels).

    Parameters
    ----------
    y : array, shape (N,) or (N, p)
        Samples spaced ``dt`` seconds apart.
    dt : float
        Sample spacing [s].
    order : int
        Number of exponentials (a real mode counts 1, an oscillatory pair 2, a constant 1).
    pencil : int, optional
        Pencil parameter L (default N // 3, the noise-optimal choice of Hua & Sarkar).

    Returns
    -------
    s : complex array, shape (order,)
        Continuous-time roots ln(z)/dt [1/s].
    amplitudes : complex array, shape (order, p)
        Least-squares amplitudes c_i per channel.
    singular_values : array
        Singular values of the stacked Hankel matrix (their drop after ``order`` shows the fit).
    """
    y = _as_2d(y)
    n, _ = y.shape
    if not (np.isfinite(dt) and dt > 0):
        raise ModelError(f"identify: dt must be a positive finite number, got {dt!r}")
    L = pencil if pencil is not None else n // 3
    if order < 1 or L < order or n - L < order:
        raise ModelError(
            f"identify: order {order} needs pencil L >= order and N - L >= order (N={n}, L={L})"
        )
    blocks = [hankel(y[: n - L, j], y[n - L - 1 :, j]) for j in range(y.shape[1])]
    Y = np.vstack(blocks)
    _, sv, vh = np.linalg.svd(Y, full_matrices=False)
    V = vh[:order].conj().T  # (L + 1, order)
    z = np.linalg.eigvals(np.linalg.pinv(V[:-1]) @ V[1:])
    s = np.log(z.astype(complex)) / dt
    # Amplitudes by least squares on the Vandermonde matrix.
    k = np.arange(n)[:, None]
    vander = z[None, :] ** k
    amps, *_ = np.linalg.lstsq(vander, y.astype(complex), rcond=None)
    return s, amps, sv


def dominant_roots(
    t: np.ndarray,
    y: np.ndarray,
    order: int,
    *,
    stride: int = 1,
    t_start: float | None = None,
    min_amplitude: float = 0.0,
) -> list[IdentifiedRoot]:
    """Roots excited in a response, sorted by real part (rightmost first).

    ``t`` must be uniformly spaced. ``stride`` decimates the data first (oversampled slow modes
    give z near 1 and an ill-conditioned pencil); ``t_start`` drops the samples before it (e.g.
    the step instant). Roots whose amplitude is below ``min_amplitude`` (relative to the largest)
    are dropped, which removes the spurious roots of an over-specified order.
    """
    t = np.asarray(t, dtype=float)
    y = _as_2d(y)
    if t.ndim != 1 or t.size != y.shape[0]:
        raise ModelError("identify: t and y must have the same number of samples")
    if t.size < 3:
        raise ModelError("identify: need at least 3 samples")
    dts = np.diff(t)
    if not np.allclose(dts, dts[0], rtol=1e-6, atol=0.0):
        raise ModelError("identify: t must be uniformly spaced")
    if t_start is not None:
        keep = t >= t_start - 1e-12
        t, y = t[keep], y[keep]
    t, y = t[::stride], y[::stride]
    dt = float(t[1] - t[0])
    s, amps, _ = matrix_pencil(y, dt, order)
    mag = np.max(np.abs(amps), axis=1)
    top = float(mag.max()) if mag.size else 0.0
    roots = [
        IdentifiedRoot(complex(si), float(mi))
        for si, mi in zip(s, mag, strict=True)
        if top == 0.0 or mi >= min_amplitude * top
    ]
    roots.sort(key=lambda r: (-r.s.real, -r.s.imag))
    return roots


def settling_time(
    t: np.ndarray,
    y: np.ndarray,
    *,
    band: float = 0.02,
    final: float | None = None,
    initial: float | None = None,
    t0: float | None = None,
) -> float:
    """Time from ``t0`` (default t[0]) after which ``y`` stays within ``band`` of its final value.

    The band is ``band * |final - initial|`` (default: the last and first samples). Returns
    ``inf`` when the response is still outside the band at the last sample, and 0 when it never
    leaves it.
    """
    t = np.asarray(t, dtype=float)
    y = np.asarray(y, dtype=float)
    if t.shape != y.shape or t.ndim != 1 or t.size < 2:
        raise ModelError("settling_time: t and y must be 1-D arrays of the same length >= 2")
    if not (0.0 < band < 1.0):
        raise ModelError(f"settling_time: band must be in (0, 1), got {band!r}")
    t0 = float(t[0]) if t0 is None else float(t0)
    sel = t >= t0 - 1e-12
    t, y = t[sel], y[sel]
    yf = float(y[-1]) if final is None else float(final)
    yi = float(y[0]) if initial is None else float(initial)
    tol = band * abs(yf - yi)
    if tol == 0.0:
        raise ModelError("settling_time: final equals initial value, the band is empty")
    outside = np.nonzero(np.abs(y - yf) > tol)[0]
    if outside.size == 0:
        return 0.0
    last = outside[-1]
    if last == y.size - 1:
        return float("inf")
    # Interpolate the crossing into the band between samples last and last + 1.
    e0, e1 = abs(y[last] - yf) - tol, abs(y[last + 1] - yf) - tol
    frac = e0 / (e0 - e1) if e0 != e1 else 1.0
    return float(t[last] + frac * (t[last + 1] - t[last]) - t0)


def rise_time(
    t: np.ndarray,
    y: np.ndarray,
    *,
    lo: float = 0.1,
    hi: float = 0.9,
    final: float | None = None,
    initial: float | None = None,
) -> float:
    """10–90 % rise time of a step response (first crossings, linearly interpolated)."""
    t = np.asarray(t, dtype=float)
    y = np.asarray(y, dtype=float)
    yf = float(y[-1]) if final is None else float(final)
    yi = float(y[0]) if initial is None else float(initial)
    span = yf - yi
    if span == 0.0:
        raise ModelError("rise_time: final equals initial value")
    frac = (y - yi) / span

    def crossing(level: float) -> float:
        idx = np.nonzero(frac >= level)[0]
        if idx.size == 0:
            return float("inf")
        k = int(idx[0])
        if k == 0:
            return float(t[0])
        f0, f1 = frac[k - 1], frac[k]
        return float(t[k - 1] + (level - f0) / (f1 - f0) * (t[k] - t[k - 1]))

    return crossing(hi) - crossing(lo)


def match_roots(
    predicted: list[complex], identified: list[complex]
) -> list[tuple[complex, complex | None]]:
    """Pair each predicted root with the nearest identified root (greedy, each used once)."""
    pool = list(identified)
    pairs: list[tuple[complex, complex | None]] = []
    for p in predicted:
        if not pool:
            pairs.append((p, None))
            continue
        k = int(np.argmin([abs(p - q) for q in pool]))
        pairs.append((p, pool.pop(k)))
    return pairs
