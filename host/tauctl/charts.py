"""Stability charts by D-subdivision, with a certified root count in every region.

The root counts come from :mod:`tauctl.rootcount` (argument principle along a vertical line).

Charts (D-subdivision):

- :func:`pd_chart` — collocated PD on the two-mass arm, (kp, kd) plane, dimensionless
  (Szaksz & Stepan 2021, Eqs. 12-15), with :func:`pd_kp_max` (the rightmost point of the stable
  domain, Fig. 6a);
- :func:`pid_tdf_chart` — PID + time-delayed feedback on the LuGre motion stage, (T, K0) plane,
  dimensionless (Gupta, Wang & Barry 2020, Eqs. 22-25), with :func:`pid_tdf_hopf` (the Hopf
  points at a given K0). Eq. (24) as printed lacks a factor 2 in its denominator; the corrected
  form is used (docs/papers-errata.md).

Each chart is a :class:`Chart`: the D-curves, a grid of root counts, and the connected regions of
equal count. The regions are drawn on a finer raster whose borders are the D-curves themselves
(:class:`RegionMap`): the root count is constant between D-curves, so one count per piece of the
plane cut out by the curves, checked against every grid point inside it, colours it exactly; a
piece whose grid points disagree (a D-curve missing from the list) keeps the grid's own counts.
:func:`draw_chart` draws a chart on a matplotlib axes; :func:`write_chart` writes it as PNG
(stable regions shaded) and CSV.
"""

from __future__ import annotations

import csv
import dataclasses
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from scipy.optimize import brentq

from .errors import ModelError
from .progress import progress_bar
from .report import png_of
from .rootcount import QuasiPolynomial, count_roots_batch
from .validate import positive

__all__ = [
    "DCurve",
    "Region",
    "RegionMap",
    "Chart",
    "build_chart",
    "draw_chart",
    "label_regions",
    "region_map",
    "KpMax",
    "HopfPoint",
    "pid_tdf_omega1",
    "pd_quasipolynomial",
    "pd_curve_points",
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
    """A connected set of equal root count; ids run 1, 2, … from the largest region down.

    ``cells`` is the number of chart grid points inside it, ``area`` its fraction of the
    chart's area (on the region raster), (x, y) its most interior point."""

    id: int
    count: int
    cells: int
    x: float  # representative point, as far from the region's border as the raster allows
    y: float
    area: float = 0.0

    def to_dict(self) -> dict:
        return {
            "id": self.id,
            "count": self.count,
            "cells": self.cells,
            "area": self.area,
            "x": self.x,
            "y": self.y,
        }


@dataclass(frozen=True, eq=False)
class RegionMap:
    """Root counts on a raster finer than the grid, with borders on the D-curves.

    ``counts[j, i]`` is the count at pixel centre (x[i], y[j]); ``ids`` the region id there;
    ``evaluated`` how many pieces cut out by the curves were counted at an interior point of
    their own (the others take the count of the grid points inside them), ``fallback`` how many
    pieces keep the grid's counts because their grid points disagree."""

    x: np.ndarray
    y: np.ndarray
    counts: np.ndarray
    ids: np.ndarray
    regions: list[Region] = field(default_factory=list)
    evaluated: int = 0
    fallback: int = 0


@dataclass(frozen=True, eq=False)
class Chart:
    """A D-subdivision chart: root counts on a grid, the D-curves and the counted regions.

    ``counts[j, i]`` is the count at (x[i], y[j]); -1 marks a grid point on a D-curve.
    ``raster`` (when built by :func:`build_chart`) holds the counts between the curves.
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
    raster: RegionMap | None = None

    @property
    def stable_fraction(self) -> float:
        """Fraction of the chart's area with no root right of the line (raster when present)."""
        if self.raster is not None:
            return float(np.mean(self.raster.counts == 0))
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


def _regions_of(
    counts: np.ndarray, x: np.ndarray, y: np.ndarray, interior: np.ndarray | None = None
) -> tuple[list[Region], np.ndarray]:
    """Connected components (4-neighbour) of equal count on a grid, negative counts excluded,
    numbered 1, 2, … by decreasing size; (x, y) of each is its pixel farthest from its border
    (``interior``: a distance map; by default each region's own distance transform)."""
    from scipy import ndimage

    comps: list[tuple[int, int, np.ndarray]] = []
    for value in sorted(set(np.unique(counts).tolist()) - {-1, -2}):
        lab, nlab = ndimage.label(counts == value)
        for k in range(1, nlab + 1):
            mask = lab == k
            comps.append((int(mask.sum()), int(value), mask))
    comps.sort(key=lambda c: -c[0])
    ids = np.zeros(counts.shape, dtype=int)
    regions: list[Region] = []
    total = counts.size
    for rid, (size, value, mask) in enumerate(comps, start=1):
        ids[mask] = rid
        dist = interior if interior is not None else ndimage.distance_transform_edt(mask)
        j, i = np.unravel_index(int(np.argmax(np.where(mask, dist, -1.0))), mask.shape)
        regions.append(Region(rid, value, size, float(x[i]), float(y[j]), size / total))
    return regions, ids


def label_regions(
    x: np.ndarray, y: np.ndarray, counts: np.ndarray
) -> tuple[list[Region], np.ndarray]:
    """Connected components (4-neighbour) of equal root count on the grid, boundary cells (-1)
    excluded, numbered 1, 2, … from the largest.

    Returns the regions and the grid of region ids (0 on boundary cells)."""
    return _regions_of(counts, x, y)


def _curve_pixels(curves: list[DCurve], xf: np.ndarray, yf: np.ndarray) -> np.ndarray:
    """The raster pixels the D-curves pass through, as an 8-connected trace per curve.

    Each polyline segment is clipped to the raster (Liang–Barsky) and sampled every half pixel,
    so consecutive samples round to pixels at most one apart in each direction: the trace has
    no gap a 4-connected region could leak through."""
    nx, ny = xf.size, yf.size
    dx, dy = (xf[-1] - xf[0]) / (nx - 1), (yf[-1] - yf[0]) / (ny - 1)
    hit = np.zeros((ny, nx), dtype=bool)
    lo_u, hi_u, lo_v, hi_v = -0.5, nx - 0.5, -0.5, ny - 0.5
    for cv in curves:
        u = (np.asarray(cv.x, dtype=float) - xf[0]) / dx
        v = (np.asarray(cv.y, dtype=float) - yf[0]) / dy
        if u.size < 2:
            continue
        u0, u1, v0, v1 = u[:-1], u[1:], v[:-1], v[1:]
        ok = np.isfinite(u0) & np.isfinite(u1) & np.isfinite(v0) & np.isfinite(v1)
        u0, u1, v0, v1 = u0[ok], u1[ok], v0[ok], v1[ok]
        du, dv = u1 - u0, v1 - v0
        t0, t1 = np.zeros(u0.size), np.ones(u0.size)
        keep = np.ones(u0.size, dtype=bool)
        with np.errstate(divide="ignore", invalid="ignore"):
            for pp, qq in ((-du, u0 - lo_u), (du, hi_u - u0), (-dv, v0 - lo_v), (dv, hi_v - v0)):
                par = pp == 0
                keep &= ~(par & (qq < 0))
                r = np.where(par, 0.0, qq / np.where(par, 1.0, pp))
                t0 = np.where(~par & (pp < 0), np.maximum(t0, r), t0)
                t1 = np.where(~par & (pp > 0), np.minimum(t1, r), t1)
        keep &= t0 <= t1
        if not np.any(keep):
            continue
        u0, du, v0, dv, t0, t1 = u0[keep], du[keep], v0[keep], dv[keep], t0[keep], t1[keep]
        m = np.ceil(np.maximum(np.abs(du), np.abs(dv)) * (t1 - t0) / 0.5).astype(int) + 1
        seg = np.repeat(np.arange(m.size), m)
        step = np.arange(seg.size) - np.repeat(np.cumsum(m) - m, m)
        t = t0[seg] + (t1 - t0)[seg] * step / np.maximum(m[seg] - 1, 1)
        iu = np.clip(np.rint(u0[seg] + t * du[seg]).astype(int), 0, nx - 1)
        iv = np.clip(np.rint(v0[seg] + t * dv[seg]).astype(int), 0, ny - 1)
        hit[iv, iu] = True
    return hit


def _nearest_index(points: np.ndarray, axis: np.ndarray) -> np.ndarray:
    """Index of the nearest entry of the evenly spaced ``axis`` for each of ``points``."""
    k = np.rint((points - axis[0]) / (axis[-1] - axis[0]) * (axis.size - 1)).astype(int)
    return np.clip(k, 0, axis.size - 1)


RASTER_SIZE = 1201  # pixels per axis of the region raster: finer than a 2x figure's axes


def region_map(
    xs: np.ndarray,
    ys: np.ndarray,
    counts: np.ndarray,
    curves: list[DCurve],
    count_at: Callable[[np.ndarray, np.ndarray], np.ndarray],
    size: int | None = None,
) -> RegionMap:
    """Counts between the D-curves on a raster (see the module docstring).

    The plane minus the curves falls into pieces; each piece is counted once at its most
    interior pixel (``count_at(x, y)`` on arrays of points) and checked against the grid points
    inside it (those at least two pixels from a curve); a piece whose grid points disagree with
    each other or with that count keeps the grid's counts, pixel by nearest grid point. Pixels
    on a curve take the count of the nearest pixel off it."""
    from scipy import ndimage

    nf = size or RASTER_SIZE
    xf = np.linspace(xs[0], xs[-1], nf)
    yf = np.linspace(ys[0], ys[-1], nf)
    on_curve = _curve_pixels(curves, xf, yf)
    free = ~on_curve
    pieces, npieces = ndimage.label(free)
    dist = ndimage.distance_transform_edt(free) if np.any(on_curve) else np.full(free.shape, 1e9)
    idx = np.arange(1, npieces + 1)
    centres = ndimage.maximum_position(dist, pieces, idx) if npieces else []
    if npieces:
        cj = np.array([c[0] for c in centres], dtype=int)
        ci = np.array([c[1] for c in centres], dtype=int)
        direct = np.asarray(count_at(xf[ci], yf[cj]), dtype=int)
    else:
        direct = np.zeros(0, dtype=int)
    # the grid point nearest each pixel, and the grid's own counts with on-curve points filled
    gi, gj = _nearest_index(xf, xs), _nearest_index(yf, ys)
    grid = counts.copy()
    bad = grid < 0
    if np.any(bad) and not np.all(bad):
        _, (bj, bi) = ndimage.distance_transform_edt(bad, return_indices=True)
        grid = grid[bj, bi]
    # grid points inside each piece, away from the curves
    pi, pj = _nearest_index(xs, xf), _nearest_index(ys, yf)
    PJ, PI = np.meshgrid(pj, pi, indexing="ij")
    vote_ok = (counts >= 0) & (dist[PJ, PI] >= 2.0) & free[PJ, PI]
    vp, vc = pieces[PJ, PI][vote_ok], counts[vote_ok]
    piece_count = np.zeros(npieces + 1, dtype=int)
    piece_count[1:] = direct
    fallback = np.zeros(npieces + 1, dtype=bool)
    fallback[1:] = direct < 0
    if vp.size:
        lo = np.full(npieces + 1, np.iinfo(int).max)
        hi = np.full(npieces + 1, np.iinfo(int).min)
        np.minimum.at(lo, vp, vc)
        np.maximum.at(hi, vp, vc)
        voted = lo <= hi
        fallback |= voted & ((lo != hi) | (lo != piece_count))
    fallback[0] = False
    fine = piece_count[pieces]
    fb = fallback[pieces] & free
    if np.any(fb):
        fine = np.where(fb, grid[gj[:, None], gi[None, :]], fine)
    if np.any(on_curve) and np.any(free):
        _, (nj, ni) = ndimage.distance_transform_edt(on_curve, return_indices=True)
        fine = fine[nj, ni]
    elif not np.any(free):
        fine = grid[gj[:, None], gi[None, :]]
    # regions: equal count, connected, the representative point away from every border
    border = np.zeros(fine.shape, dtype=bool)
    border[:-1, :] |= fine[:-1, :] != fine[1:, :]
    border[1:, :] |= fine[:-1, :] != fine[1:, :]
    border[:, :-1] |= fine[:, :-1] != fine[:, 1:]
    border[:, 1:] |= fine[:, :-1] != fine[:, 1:]
    border[[0, -1], :] = True
    border[:, [0, -1]] = True
    inner = ndimage.distance_transform_edt(~border)
    regions, ids = _regions_of(fine, xf, yf, inner)
    return RegionMap(
        xf,
        yf,
        fine,
        ids,
        regions,
        evaluated=int(npieces - np.count_nonzero(fallback[1:])),
        fallback=int(np.count_nonzero(fallback[1:])),
    )


def build_chart(
    name: str,
    x_label: str,
    y_label: str,
    xs: np.ndarray,
    ys: np.ndarray,
    build: Callable[[np.ndarray, np.ndarray], tuple[list[np.ndarray], list[np.ndarray | float]]],
    curves: list[DCurve],
    c: float,
    progress: bool = False,
    marks: dict[str, tuple[float, float]] | None = None,
    count_meaning: str = "roots with Re s > 0",
) -> Chart:
    """Count roots right of Re s = c on the grid xs × ys (``build(x, y)`` gives the
    quasi-polynomials' coefficients and delays at arrays of points), then the region raster
    between ``curves`` and the regions on it."""
    XX, YY = np.meshgrid(xs, ys, indexing="xy")
    coeffs, taus = build(XX.reshape(-1), YY.reshape(-1))
    bar = progress_bar(XX.size, progress, name)
    try:
        counts = count_roots_batch(coeffs, taus, c, progress=bar.update if bar else None)
    finally:
        if bar:
            bar.close()
    counts = counts.reshape(XX.shape)

    def count_at(px: np.ndarray, py: np.ndarray) -> np.ndarray:
        cf, tf = build(px, py)
        return count_roots_batch(cf, tf, c)

    raster = region_map(xs, ys, counts, curves, count_at)
    # region ids at the grid points (0 on a D-curve); cells = grid points in each region
    pi = _nearest_index(xs, raster.x)
    pj = _nearest_index(ys, raster.y)
    ids = np.where(counts < 0, 0, raster.ids[np.ix_(pj, pi)])
    cells = np.bincount(ids.reshape(-1), minlength=len(raster.regions) + 1)
    regions = [dataclasses.replace(r, cells=int(cells[r.id])) for r in raster.regions]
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
        raster,
    )


STABLE_COLOR = "#9fd89f"


def _count_colors(cmax: int) -> list:
    """Stable green, then greys darkening with the root count."""
    from matplotlib import colormaps

    greys = colormaps["Greys"](np.linspace(0.12, 0.62, max(cmax, 1)))
    return [STABLE_COLOR] + [tuple(g) for g in greys[:cmax]]


def draw_chart(ax, chart: Chart, *, legend: bool = True, min_area: float = 0.004) -> None:
    """Draw a chart on ``ax``: regions coloured by root count (stable green), the count written
    in every region of at least ``min_area`` of the plot, the D-curves and the marks.

    The regions come from the chart's raster (borders on the D-curves); a chart without one is
    drawn from its grid, on-curve points taking the nearest grid point's count."""
    from matplotlib.colors import ListedColormap
    from scipy import ndimage

    if chart.raster is not None:
        gx, gy, counts = chart.raster.x, chart.raster.y, chart.raster.counts
        regions = chart.raster.regions
    else:
        gx, gy, counts = chart.x, chart.y, chart.counts.copy()
        bad = counts < 0
        if np.any(bad) and not np.all(bad):
            _, (bj, bi) = ndimage.distance_transform_edt(bad, return_indices=True)
            counts = counts[bj, bi]
        regions = chart.regions
    cmax = int(max(1, np.max(counts)))
    dx = (gx[-1] - gx[0]) / max(gx.size - 1, 1)
    dy = (gy[-1] - gy[0]) / max(gy.size - 1, 1)
    ax.imshow(
        np.ma.masked_less(counts, 0),
        origin="lower",
        extent=(gx[0] - dx / 2, gx[-1] + dx / 2, gy[0] - dy / 2, gy[-1] + dy / 2),
        aspect="auto",
        interpolation="nearest",
        cmap=ListedColormap(_count_colors(cmax)),
        vmin=-0.5,
        vmax=cmax + 0.5,
    )
    xlo, xhi, ylo, yhi = chart.x[0], chart.x[-1], chart.y[0], chart.y[-1]
    colors = ["C0", "C1", "C4", "C5", "C6", "C8", "C9", "C2"]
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
    for r in regions:
        if r.area >= min_area or (chart.raster is None and r.cells >= min_area * counts.size):
            ax.text(
                r.x,
                r.y,
                str(r.count),
                ha="center",
                va="center",
                fontsize=9,
                weight="bold" if r.count == 0 else None,
            )
    for k, (name, (mx, my)) in enumerate(chart.marks.items()):
        ax.plot([mx], [my], "o", color="red", ms=5)
        # alternate above / below so neighbouring marks' names do not run into each other
        ax.annotate(
            name,
            (mx, my),
            textcoords="offset points",
            xytext=(5, 5 if k % 2 == 0 else -12),
            fontsize=8,
            color="red",
        )
    ax.set_xlim(xlo, xhi)
    ax.set_ylim(ylo, yhi)
    ax.set_xlabel(chart.x_label)
    ax.set_ylabel(chart.y_label)
    if legend:
        ax.legend(fontsize=7, loc="best", framealpha=0.85)


def write_chart(chart: Chart, out_dir: str | Path, option: str = "--out") -> dict[str, str]:
    """Write ``<name>.png`` (stable regions shaded, counts annotated), ``<name>_grid.csv``
    (x, y, count, region) and ``<name>_curves.csv`` (curve, omega, x, y) into out_dir (created
    if missing, its parent must exist); the three files appear together or not at all."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from .output import Transaction

    fig, ax = plt.subplots(figsize=(7, 5.2))
    draw_chart(ax, chart)
    ax.set_title(f"{chart.name}: numbers = {chart.count_meaning}; stable shaded", fontsize=9)
    fig.tight_layout()
    png, _size = png_of(fig)
    plt.close(fig)
    ids = chart.region_ids
    with Transaction() as tx:
        out = tx.directory(out_dir, option=option)
        paths = {
            "png": str(out / f"{chart.name}.png"),
            "grid_csv": str(out / f"{chart.name}_grid.csv"),
            "curves_csv": str(out / f"{chart.name}_curves.csv"),
        }
        with tx.open(paths["grid_csv"], option=option, newline="") as fh:
            w = csv.writer(fh)
            w.writerow([chart.x_label, chart.y_label, "count", "region"])
            for j, yv in enumerate(chart.y):
                for i, xv in enumerate(chart.x):
                    w.writerow(
                        [f"{xv:.10g}", f"{yv:.10g}", int(chart.counts[j, i]), int(ids[j, i])]
                    )
        with tx.open(paths["curves_csv"], option=option, newline="") as fh:
            w = csv.writer(fh)
            w.writerow(["curve", "omega", chart.x_label, chart.y_label])
            for cv in chart.curves:
                for om, xv, yv in zip(cv.omega, cv.x, cv.y, strict=True):
                    if np.isfinite(xv) and np.isfinite(yv):
                        w.writerow([cv.label, f"{om:.10g}", f"{xv:.10g}", f"{yv:.10g}"])
        with tx.open(paths["png"], option=option, binary=True) as fh:
            fh.write(png)
    return paths


# ------------------------------------------ PD on the two-mass arm (Szaksz & Stepan 2021)


def pd_alpha_cr1(mu: float) -> float:
    """First critical dimensionless delay, Eq. (18): pi / (2 sqrt(1 + mu))."""
    return math.pi / (2.0 * math.sqrt(1.0 + positive(mu, "mu")))


def pd_quasipolynomial(kp: float, kd: float, alpha: float, mu: float) -> QuasiPolynomial:
    """Eq. (12): l^4 + a^2 (1+mu) l^2 + (kd l^3 + kp l^2 + a^2 kd l + a^2 kp) e^{-l} (delay 1)."""
    a2 = positive(alpha, "alpha") ** 2
    mu = positive(mu, "mu")
    return QuasiPolynomial(
        [([1.0, 0.0, a2 * (1 + mu), 0.0, 0.0], 0.0), ([kd, kp, a2 * kd, a2 * kp], 1.0)]
    )


def pd_curve_points(w: np.ndarray, alpha: float, mu: float) -> tuple[np.ndarray, np.ndarray]:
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
    alpha = positive(alpha, "alpha")
    mu = positive(mu, "mu")
    kd = np.linspace(kd_range[0], kd_range[1], 3)
    curves = [DCurve("static (l = 0): kp = 0", np.zeros_like(kd), kd, np.zeros_like(kd))]
    gap = 1e-6 * max(alpha, 1e-3)
    w1 = np.linspace(gap, alpha - gap, n)
    w2 = np.linspace(alpha + gap, max(omega_max, 2 * alpha), 4 * n)
    for label, w in (("dynamic, w < alpha", w1), ("dynamic, w > alpha", w2)):
        kp, kdv = pd_curve_points(w, alpha, mu)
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
    alpha = positive(alpha, "alpha")
    mu = positive(mu, "mu")
    xs = np.linspace(kp_range[0], kp_range[1], n)
    ys = np.linspace(kd_range[0], kd_range[1], n)
    wmax = (
        math.sqrt(max(abs(kp_range[0]), abs(kp_range[1]))) * 3 + abs(kd_range[1]) * 3 + 4 * math.pi
    )
    curves = pd_d_curves(alpha, mu, omega_max=wmax, kd_range=kd_range)
    km = pd_kp_max(alpha, mu) if kp_max is True else (kp_max or None)
    marks = {"kp_max": (km.kp, km.kd)} if km is not None else {}
    return build_chart(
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

    alpha = positive(alpha, "alpha")
    mu = positive(mu, "mu")
    wmax = omega_max if omega_max is not None else 4 * math.pi + 2 * alpha
    gap = 1e-4 * alpha
    branches = [np.linspace(gap, alpha - gap, max(n // 3, 50)), np.linspace(alpha + gap, wmax, n)]

    def sides(wv: np.ndarray, rel: float) -> np.ndarray:
        """True where a point offset from the curve by `rel` (relative) has no unstable root."""
        kpv, kdv = pd_curve_points(wv, alpha, mu)
        h = 1e-7 * np.maximum(1.0, wv)
        kp1, kd1 = pd_curve_points(wv + h, alpha, mu)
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
        kp, kd = pd_curve_points(w, alpha, mu)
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
            lambda x: -pd_curve_points(np.array([x]), alpha, mu)[0][0],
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
            kv = float(pd_curve_points(np.array([lo]), alpha, mu)[0][0])
            if kv > kbest:
                kbest, wbest = kv, lo
        wb = wbest
    kpb, kdb = pd_curve_points(np.array([wb]), alpha, mu)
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
    T = positive(T, "T", allow_zero=True)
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
    T_max = positive(T_max, "T_max")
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
    return build_chart(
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
