"""The verification report: one self-contained HTML page and its Markdown twin, per run.

Layout (docs/verification.md, "The report"): a header with the generation time, the git commit
and the tauctl version; a summary with one row per scenario, failures first and highlighted,
linking to each scenario's section; per scenario its checks, its roots matched row by row, the
quantization, notes and figures. Figures are drawn at twice screen resolution and embedded in
the HTML page; ``figure_files=True`` also writes them beside the pages (the Markdown page then
shows them).

What the figures show:

- root map: every root, and beside it a panel zoomed on the dominant ones (those within
  3 |Re s1| of the rightmost, where identification looks); the fit's constant/drift mode is
  marked as such, not as a root;
- response: the run that was judged (the scenario run, or the linear-regime run when the
  scenario run leaves the linear regime) against the linear prediction of the same run, with the
  2 % band and both settling times, over a window of a few settling times; the scenario run in a
  second panel when it is not the judged one;
- the D-subdivision chart with the operating point; the Nyquist plot of the receptance designs.
"""

from __future__ import annotations

import datetime as _dt
import math
import subprocess
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from . import __version__  # noqa: E402
from .charts import draw_chart  # noqa: E402
from .report import MINUS, Link, Num, Report, png_of  # noqa: E402
from .verify import (  # noqa: E402
    BOUND_FACTOR,
    LINEAR_SCALE,
    ROOT_RTOL,
    SETTLING_RTOL,
    ScenarioVerdict,
    expected_text,
)

__all__ = ["write_report", "build_report", "match_roots", "RootRow", "run_metadata"]

# Matching of roots to the sampled (firmware) roots, relative to the sampled root's modulus:
# the continuous and sampling-equivalent loops differ from the sampled one by the rate (up to
# ~15 % for the PR design's split triple root), identification by its tolerance (1 %) or, where
# not judged, by a few percent.
CONTINUOUS_GATE = 0.25
IDENTIFIED_GATE = 0.10
# An identified root this close to s = 0 (relative to the slowest sampled root) is the fit's
# constant (or, for a ramp, drift) mode: the pencil order includes it on purpose.
CONSTANT_MODE = 0.02
ROWS_SHOWN = 8  # sampled roots (upper half-plane) listed per scenario


# ----------------------------------------------------------------------------- root matching
class RootRow:
    """One sampled root and what was matched to it (None where nothing was within the gate)."""

    __slots__ = ("sampled", "continuous", "multiplicity", "equivalent", "identified")

    def __init__(self, sampled: complex | None) -> None:
        self.sampled = sampled
        self.continuous: complex | None = None
        self.multiplicity = 1
        self.equivalent: complex | None = None
        self.identified: complex | None = None


def _upper(zs: list[complex]) -> list[complex]:
    """One root per conjugate pair (the one with Im >= 0), and every real root."""
    return [z for z in zs if z.imag >= -1e-9 * max(1.0, abs(z))]


def _assign(anchors: list[complex], pool: list[complex], gate: float) -> dict[int, int]:
    """anchor index -> pool index, one-to-one, minimising the total relative distance; pairs
    farther apart than ``gate`` x |anchor| are not matched."""
    from scipy.optimize import linear_sum_assignment

    if not anchors or not pool:
        return {}
    a = np.asarray(anchors)[:, None]
    p = np.asarray(pool)[None, :]
    cost = np.abs(a - p) / np.maximum(np.abs(a), 1e-12)
    big = 1e6
    rows, cols = linear_sum_assignment(np.where(cost <= gate, cost, big))
    return {int(i): int(j) for i, j in zip(rows, cols, strict=True) if cost[i, j] <= gate}


def match_roots(v: ScenarioVerdict) -> tuple[list[RootRow], list[tuple[str, complex, str]]]:
    """Rows keyed by the sampled roots (upper half-plane), with the continuous (by
    multiplicity), sampling-equivalent and identified roots matched to them; and the roots
    matched to none, as (kind, root, reading)."""
    samp = _upper(v.sampled)
    apart: list[tuple[str, complex, str]] = []
    if not samp:  # a bare DDE: the continuous roots are the spectrum
        rows = []
        for z, m in zip(v.continuous, v.continuous_mult, strict=True):
            if z.imag >= -1e-9 * max(1.0, abs(z)):
                r = RootRow(None)
                r.continuous, r.multiplicity = z, m
                rows.append(r)
        return rows, apart
    rows = [RootRow(z) for z in samp]
    cont: list[tuple[complex, int]] = [
        (z, m)
        for z, m in zip(v.continuous, v.continuous_mult, strict=True)
        if z.imag >= -1e-9 * max(1.0, abs(z))
    ]
    expanded = [k for k, (_z, m) in enumerate(cont) for _ in range(m)]
    got = _assign(samp, [cont[k][0] for k in expanded], CONTINUOUS_GATE)
    used_c = set()
    for i, j in got.items():
        rows[i].continuous, rows[i].multiplicity = cont[expanded[j]]
        used_c.add(expanded[j])
    eq = _upper(v.equivalent)
    for i, j in _assign(samp, eq, CONTINUOUS_GATE).items():
        rows[i].equivalent = eq[j]
    ident = _upper(v.identified)
    slowest = min(abs(z) for z in samp)
    const = [z for z in ident if abs(z) <= CONSTANT_MODE * slowest]
    fit = [z for z in ident if abs(z) > CONSTANT_MODE * slowest]
    got_i = _assign(samp, fit, IDENTIFIED_GATE)
    for i, j in got_i.items():
        rows[i].identified = fit[j]
    for z in const:
        apart.append(
            (
                "identified",
                z,
                "constant/drift mode of the fit (s ≈ 0): the response's final "
                "value or slope, not a root of the loop",
            )
        )
    for j, z in enumerate(fit):
        if j not in got_i.values():
            apart.append(
                ("identified", z, f"fit mode within {IDENTIFIED_GATE:.0%} of no sampled root")
            )
    shown = set(range(min(ROWS_SHOWN, len(rows))))
    shown |= {i for i, r in enumerate(rows) if r.identified is not None}
    for k, (z, m) in enumerate(cont):
        if k not in used_c and abs(z.real) <= 10 * abs(samp[0].real) + abs(samp[0]):
            apart.append(
                (
                    "continuous",
                    z,
                    f"{'×' + str(m) + ', ' if m > 1 else ''}within "
                    f"{CONTINUOUS_GATE:.0%} of no sampled root",
                )
            )
    return [r for i, r in enumerate(rows) if i in shown], apart


# ----------------------------------------------------------------------------- metadata
def run_metadata(now: _dt.datetime | None = None) -> dict[str, str]:
    """Generation time (UTC, to the second), the git commit of the source tree (``+changes``
    when it has uncommitted edits; ``not a git checkout`` otherwise) and the tauctl version."""
    now = now or _dt.datetime.now(_dt.UTC)
    root = Path(__file__).resolve().parents[2]
    commit = "not a git checkout"
    try:
        out = subprocess.run(
            ["git", "-C", str(root), "rev-parse", "--short=12", "HEAD"],
            capture_output=True,
            text=True,
            timeout=10,
        )
        if out.returncode == 0 and out.stdout.strip():
            commit = out.stdout.strip()
            dirty = subprocess.run(
                ["git", "-C", str(root), "status", "--porcelain", "--untracked-files=no"],
                capture_output=True,
                text=True,
                timeout=10,
            )
            if dirty.returncode == 0 and dirty.stdout.strip():
                commit += " +changes"
    except (OSError, subprocess.SubprocessError):
        pass
    return {
        "generated": now.strftime("%Y-%m-%d %H:%M:%S UTC"),
        "commit": commit,
        "tauctl": __version__,
    }


# ----------------------------------------------------------------------------- the report
def build_report(
    verdicts: list[ScenarioVerdict], wall: float, meta: dict[str, str] | None = None
) -> Report:
    """The whole report as a :class:`Report` (figures rendered to PNG bytes)."""
    r = Report("tauctl verify", meta=dict(meta if meta is not None else run_metadata()))
    n_fail = sum(not v.passed for v in verdicts)
    order = [v for v in verdicts if not v.passed] + [v for v in verdicts if v.passed]
    anchors = {id(v): _anchor(v.name) for v in verdicts}
    r.paragraph(
        f"{len(verdicts)} scenarios: {len(verdicts) - n_fail} passed, {n_fail} failed; "
        f"{wall:.1f} s wall time.",
        cls="fail" if n_fail else "",
    )
    if n_fail:
        r.bullets(
            [
                Link(f"FAIL {v.name}: " + "; ".join(c.name for c in v.failures()), anchors[id(v)])
                for v in order
                if not v.passed
            ]
        )
    r.heading("Summary", anchor="summary")
    r.paragraph(
        "Expected: what the paper predicts for the design — the loop settles, reaches a limit "
        "cycle, is unstable, slips into stick-slip, or is stable but not robust. A pass means "
        "the firmware loop does what is expected: a pass on an unstable design means it is "
        "unstable, as predicted. Roots s1 are the rightmost [1/s]; the identified one is the "
        "identified root matched to the rightmost sampled root. Failures are listed first."
    )
    r.table(
        [
            "scenario",
            "result",
            "expected",
            "checks",
            "continuous s1 [1/s]",
            "sampled s1 [1/s]",
            "identified s1 [1/s]",
            "Ts simulated [s]",
            "Ts predicted [s]",
            "wall [s]",
        ],
        [_summary_row(v, anchors[id(v)]) for v in order],
        row_classes=["fail" if not v.passed else "" for v in order],
        stack=True,
        table_id="summary-table",
    )
    r.paragraph(
        f"Tolerances: identified vs sampled roots ±{ROOT_RTOL:.0%} in real and imaginary part "
        f"(linear regime); sampled vs continuous within {BOUND_FACTOR}|s_eq {MINUS} s_c| + "
        f"0.5 %|s_c| (s_eq: the continuous loop with the sampling-equivalent delay); settling "
        f"time within {SETTLING_RTOL:.0%} of the linear prediction. Method: docs/verification.md."
    )
    for v in order:
        _scenario_section(r, v, anchors[id(v)])
    return r


def write_report(
    verdicts: list[ScenarioVerdict],
    directory: Path,
    wall: float,
    *,
    figure_files: bool = False,
    meta: dict[str, str] | None = None,
    option: str = "--report",
) -> tuple[Path, Path]:
    """Write ``report.html`` (self-contained) and ``report.md`` into ``directory`` (created if
    missing; its parent must exist), and the figures' PNGs when ``figure_files``; all of them
    appear together or none does (:class:`tauctl.output.Transaction`)."""
    from .output import Transaction

    r = build_report(verdicts, wall, meta)
    with Transaction() as tx:
        d = tx.directory(directory, option=option)
        md, page = d / "report.md", d / "report.html"
        with tx.open(md, option=option) as fh:
            fh.write(r.markdown(figure_files=figure_files))
        with tx.open(page, option=option) as fh:
            fh.write(r.html())
        if figure_files:
            for name, png in r.figures():
                with tx.open(d / name, option=option, binary=True) as fh:
                    fh.write(png)
    return md, page


def _anchor(name: str) -> str:
    return "s-" + "".join(c if c.isalnum() or c in "-_" else "-" for c in name)


def _summary_row(v: ScenarioVerdict, anchor: str) -> list[object]:
    rows, _ = match_roots(v)
    ident = rows[0].identified if rows and rows[0].sampled is not None else None
    return [
        Link(v.name, anchor),
        "pass" if v.passed else "FAIL",
        expected_text(v.expect),
        f"{sum(c.passed for c in v.checks)}/{len(v.checks)}",
        Num(v.continuous[0], 4) if v.continuous else "—",
        Num(v.sampled[0], 4) if v.sampled else "—",
        Num(ident, 4) if ident is not None else "—",
        Num(v.settling_sim, 4) if v.settling_sim is not None else "—",
        Num(v.settling_pred, 4) if v.settling_pred is not None else "—",
        Num(v.wall_s, 3),
    ]


def _scenario_section(r: Report, v: ScenarioVerdict, anchor: str) -> None:
    r.heading(v.name, anchor=anchor, cls="fail" if not v.passed else "")
    head = (
        f"Result: {'pass' if v.passed else 'FAIL'}; expected: {expected_text(v.expect)}; "
        f"{sum(c.passed for c in v.checks)}/{len(v.checks)} checks; {v.wall_s:.1f} s."
    )
    if v.provenance:
        head += f" Provenance: {v.provenance}."
    r.paragraph(head)
    if not v.passed:
        r.paragraph(
            "Failed: " + "; ".join(f"{c.name}: {c.detail}" for c in v.failures()), cls="fail"
        )
    r.table(
        ["check", "result", "numbers"],
        [[c.name, "pass" if c.passed else "FAIL", c.detail] for c in v.checks],
        row_classes=["fail" if not c.passed else "" for c in v.checks],
    )
    rows, apart = match_roots(v)
    if rows:
        if rows[0].sampled is None:
            r.table(
                ["continuous [1/s]", "multiplicity"],
                [[Num(x.continuous, 6), x.multiplicity] for x in rows],
                caption="Rightmost roots (upper half-plane; conjugates omitted).",
            )
        else:
            r.table(
                [
                    "sampled (firmware) [1/s]",
                    "continuous [1/s]",
                    "multiplicity",
                    "sampling-equivalent [1/s]",
                    "identified [1/s]",
                    "|identified − sampled| / |sampled| [%]",
                ],
                [_root_row(x) for x in rows],
                caption=(
                    "One row per sampled root (upper half-plane; conjugates omitted), with the "
                    f"continuous and sampling-equivalent roots within {CONTINUOUS_GATE:.0%} and "
                    f"the identified root within {IDENTIFIED_GATE:.0%} of it matched to it."
                ),
            )
    if apart:
        r.table(
            ["root", "value [1/s]", "reading"],
            [[k, Num(z, 6), why] for k, z, why in apart],
            caption="Roots matched to no sampled root, listed apart.",
        )
    q = v.quantization.get("gains", {})
    if q:
        r.table(
            [
                "gain",
                "unit",
                "scenario value [unit]",
                "firmware's value [unit]",
                "relative error [%]",
            ],
            [
                [
                    k,
                    g.get("unit") or "—",
                    _num(g.get("physical")),
                    _num(g.get("quantized")),
                    _num(g.get("rel_err"), 3, 100),
                ]
                for k, g in q.items()
            ],
            caption="Gains as the scenario states them and as the firmware's scaled integers "
            "represent them, in the same physical unit.",
        )
    dl = v.quantization.get("delays", {})
    if dl:
        r.table(
            ["delay", "analysed [s]", "samples", "error [s]"],
            [
                [k, _num(x.get("seconds")), _num(x.get("samples")), _num(x.get("error_s"), 3)]
                for k, x in dl.items()
            ],
        )
    if "paper" in v.traces:
        r.paragraph(f"Paper values (scenario provenance): {v.traces['paper']}")
    for note in v.notes:
        r.paragraph(note)
    if "hopf_sweep" in v.traces:
        r.table(
            ["Kp / Kp_cr (sampled)", "A1 simulated [m]", "A1 Hopf, Eq. (48) [m]", "gap [%]"],
            [
                [Num(f, 4), Num(a, 5), Num(b, 5), Num(e, 3, scale=100)]
                if math.isfinite(a)
                else [Num(f, 4), "left the small cycle (diverged)", Num(b, 5), "—"]
                for f, a, b, e in v.traces["hopf_sweep"]
            ],
        )
    if v.continuous or v.sampled:
        _figure(r, _root_map(v), f"{v.name}-roots.png", f"{v.name}: root map")
    tr = v.traces
    if "chart" in tr:
        _figure(
            r,
            _chart_fig(v),
            f"{v.name}-chart.png",
            f"{v.name}: stability chart (D-subdivision) with the operating point",
        )
    if "nyquist" in tr:
        _figure(
            r,
            _nyquist_fig(v),
            f"{v.name}-nyquist.png",
            f"{v.name}: Nyquist plot of the loop gain (Araujo et al. 2021, Eq. 11)",
        )
    if "y" in tr or "judged" in tr:
        fig, caption = _response_fig(v)
        _figure(r, fig, f"{v.name}-response.png", caption)


def _num(x, digits: int = 6, scale: float = 1.0):
    if x is None:
        return "—"
    if isinstance(x, (int, float, complex)) and not isinstance(x, bool):
        return Num(x, digits, scale=scale)
    return str(x)


def _root_row(x: RootRow) -> list[object]:
    rel = "—"
    if x.identified is not None and x.sampled is not None:
        rel = Num(abs(x.identified - x.sampled) / abs(x.sampled), 2, scale=100)
    return [
        Num(x.sampled, 6),
        Num(x.continuous, 6) if x.continuous is not None else "—",
        x.multiplicity if x.continuous is not None else "—",
        Num(x.equivalent, 6) if x.equivalent is not None else "—",
        Num(x.identified, 6) if x.identified is not None else "—",
        rel,
    ]


# ----------------------------------------------------------------------------- figures
def _figure(r: Report, fig, name: str, caption: str) -> None:
    png, size = png_of(fig)
    plt.close(fig)
    r.figure(png, caption, name, size)


_MARKS = (
    ("continuous", "o", "C0", True),
    ("sampling-equivalent", "s", "C2", True),
    ("sampled (firmware)", "x", "C1", False),
    ("identified", "+", "C3", False),
)


def _dominant_box(v: ScenarioVerdict) -> tuple[float, float, float, float] | None:
    """Re/Im limits around the dominant roots: within 3 |Re s1| of the rightmost (the band
    identification observes), or the 4 rightmost; None when that is already the whole map."""
    base = v.sampled or v.continuous
    if not base:
        return None
    s1 = base[0].real
    thr = s1 - 3.0 * max(abs(s1), 1e-9)
    dom = [z for z in base if z.real >= thr] or base[:4]
    allz = v.continuous + v.sampled + v.identified + v.equivalent
    re_lo, re_hi = min(z.real for z in dom), max(z.real for z in dom)
    im_hi = max(abs(z.imag) for z in dom)
    re_pad = 0.15 * max(re_hi - re_lo, abs(re_hi), 1e-6)
    im_pad = 0.15 * max(im_hi, abs(re_lo), 1e-6)
    box = (re_lo - re_pad, re_hi + re_pad, -(im_hi + im_pad), im_hi + im_pad)
    outside = [z for z in allz if not (box[0] <= z.real <= box[1] and box[2] <= z.imag <= box[3])]
    return box if outside else None


def _scatter_roots(
    ax, v: ScenarioVerdict, const: list[complex], unmatched: list[complex]
) -> None:
    """Every root; the identified ones matched to no sampled root, and the fit's constant/drift
    mode, drawn apart and labelled so."""

    def drop(vals: list[complex], out: list[complex]) -> list[complex]:
        return [z for z in vals if not any(z == c or z == c.conjugate() for c in out)]

    for (lab, mk, col, hollow), vals in zip(
        _MARKS, (v.continuous, v.equivalent, v.sampled, v.identified), strict=True
    ):
        if lab == "identified":
            vals = drop(vals, const + unmatched)
        if not vals:
            continue
        z = np.array(vals)
        kw = {"facecolors": "none", "edgecolors": col} if hollow else {"color": col}
        ax.scatter(z.real, z.imag, marker=mk, s=36 if hollow else 40, label=lab, **kw)
    if unmatched:
        z = np.array(unmatched + [c.conjugate() for c in unmatched if c.imag != 0])
        ax.scatter(z.real, z.imag, marker="+", s=40, color="0.55",
                   label="identified, matched to no sampled root")
    if const:
        z = np.array(const)
        ax.scatter(z.real, z.imag, marker="d", s=30, color="0.45",
                   label="fit's constant/drift mode (not a root)")
    ax.axvline(0, color="k", lw=0.6)
    ax.axhline(0, color="0.7", lw=0.4)
    ax.set_xlabel("Re s [1/s]")
    ax.set_ylabel("Im s [rad/s]")
    ax.grid(True, alpha=0.25)


def _legend_below(fig, ax, rows: int) -> None:
    """The root markers' legend in a band under the axes, where it covers no root."""
    handles, labels = ax.get_legend_handles_labels()
    ncol = -(-len(labels) // rows)
    fig.legend(handles, labels, loc="lower center", ncol=ncol, fontsize=7, frameon=False)
    fig.tight_layout(rect=(0, 0.06 * rows + 0.02, 1, 1))


def _root_map(v: ScenarioVerdict):
    _rows, apart = match_roots(v)
    const = [z for k, z, why in apart if k == "identified" and why.startswith("constant")]
    unmatched = [z for k, z, why in apart if k == "identified" and not why.startswith("constant")]
    box = _dominant_box(v)
    if box is None:
        fig, ax = plt.subplots(figsize=(6.4, 4.8))
        _scatter_roots(ax, v, const, unmatched)
        ax.set_title(f"{v.name}: roots", fontsize=9)
        _legend_below(fig, ax, rows=2)
        return fig
    fig, (ax0, ax1) = plt.subplots(1, 2, figsize=(10, 4.6), gridspec_kw={"width_ratios": [1, 1.15]})
    _scatter_roots(ax0, v, const, unmatched)
    ax0.add_patch(
        matplotlib.patches.Rectangle(
            (box[0], box[2]),
            box[1] - box[0],
            box[3] - box[2],
            fill=False,
            ls="--",
            lw=0.8,
            color="0.3",
        )
    )
    ax0.set_title("all roots (dashed: the zoomed box)", fontsize=9)
    _scatter_roots(ax1, v, const, unmatched)
    ax1.set_xlim(box[0], box[1])
    ax1.set_ylim(box[2], box[3])
    ax1.set_title("dominant roots", fontsize=9)
    fig.suptitle(f"{v.name}: roots", fontsize=10)
    _legend_below(fig, ax0, rows=1)
    return fig


def _chart_fig(v: ScenarioVerdict):
    ch, op = v.traces["chart"]
    fig, ax = plt.subplots(figsize=(6.4, 4.4))
    draw_chart(ax, ch, legend=False)
    ax.plot(*op, "r*", ms=12, label="operating point")
    ax.set_xlabel(ch.x_label + " (dimensionless)")
    ax.set_ylabel(ch.y_label + " (dimensionless)")
    ax.legend(fontsize=8, loc="upper right")
    ax.set_title(
        f"{v.name}: D-subdivision (numbers: {ch.count_meaning})", fontsize=9
    )
    fig.tight_layout()
    return fig


def _nyquist_fig(v: ScenarioVerdict):
    L, ms = v.traces["nyquist"]
    fig, ax = plt.subplots(figsize=(5, 5))
    ax.plot(L.real, L.imag, lw=1, label="L(jω), ω ≥ 0")
    ax.plot(L.real, -L.imag, lw=0.6, ls="--", color="C0", label="ω ≤ 0")
    ax.plot([-1], [0], "r+", ms=10, label="critical point −1")
    if ms > 0:
        th = np.linspace(0, 2 * np.pi, 200)
        ax.plot(-1 + np.cos(th) / ms, np.sin(th) / ms, "r:", label=f"Ms = {ms:g} disk")
    ax.set_xlim(-3, 2)
    ax.set_ylim(-2.5, 2.5)
    ax.set_aspect("equal")
    ax.set_xlabel("Re L(jω) (dimensionless)")
    ax.set_ylabel("Im L(jω) (dimensionless)")
    ax.grid(True, alpha=0.25)
    ax.legend(fontsize=7, loc="upper left")
    ax.set_title(f"{v.name}: loop gain", fontsize=9)
    fig.tight_layout()
    return fig


def _window(sp: dict, t_all: np.ndarray) -> tuple[float, float]:
    """From just before the judged experiment starts (t0) to t0 + 2.5 times the longer settling
    time (settling times are durations from t0)."""
    t0 = float(sp.get("t0", t_all[0]))
    ts = [x for x in (sp.get("ts_s"), sp.get("ts_p")) if x is not None and math.isfinite(x)]
    end = float(t_all[-1])
    if ts and max(ts) > 0:
        end = min(end, t0 + 2.5 * max(ts))
    start = max(float(t_all[0]), t0 - 0.08 * (end - t0))
    return start, end


def _response_panel(ax, sp: dict, qty: str, unit: str, title: str, judged: bool) -> None:
    t, y, tp, yp = sp["t"], sp["y"], sp["tp"], sp["yp"]
    lo, hi = _window(sp, t)
    sel, selp = (t >= lo) & (t <= hi), (tp >= lo) & (tp <= hi)
    ax.plot(t[sel], y[sel], lw=1.1, label="firmware simulation")
    ax.plot(tp[selp], yp[selp], "--", lw=1.1, label="linear prediction (sampled model)")
    if "final" in sp and "initial" in sp:
        fin, span = sp["final"], abs(sp["final"] - sp["initial"])
        band = sp["band"] * span
        ax.axhspan(
            fin - band,
            fin + band,
            color="C2",
            alpha=0.15,
            label=f"{sp['band']:.2%} band".replace("-", MINUS),
        )
    t0 = float(sp.get("t0", t[0]))
    since = f" after t = {t0:.3g} s" if t0 > t[0] else ""
    for key, col, lab in (("ts_s", "C0", "Ts simulated"), ("ts_p", "C1", "Ts predicted")):
        x = sp.get(key)
        if x is not None and math.isfinite(x) and lo <= t0 + x <= hi:
            ax.axvline(t0 + x, color=col, lw=0.8, ls=":", label=f"{lab} {x:.4g} s{since}")
    ax.set_xlim(lo, hi)
    ax.set_xlabel("t [s]")
    ax.set_ylabel(f"{qty} [{unit}]")
    ax.set_title(title + ("" if judged else ", not judged"), fontsize=9)
    ax.grid(True, alpha=0.25)
    ax.legend(fontsize=7, loc="best", framealpha=0.85)


def _response_fig(v: ScenarioVerdict):
    tr = v.traces
    qty, unit = tr.get("output", ("output", "SI"))
    judged = tr.get("judged")
    scen = tr.get("scenario")
    if judged is not None and judged["which"] != "scenario run" and scen is not None:
        fig, (a0, a1) = plt.subplots(2, 1, figsize=(7.2, 6.4))
        _response_panel(
            a0,
            judged,
            qty,
            unit,
            f"linear-regime run (amplitude ×{LINEAR_SCALE:g}, ideal sensor): judged",
            True,
        )
        _response_panel(a1, scen, qty, unit, "scenario run: outside the linear regime", False)
        fig.suptitle(f"{v.name}: {qty} [{unit}], judged run and scenario run", fontsize=10)
        fig.tight_layout()
        return fig, (
            f"{v.name}: {qty} [{unit}] of the judged linear-regime run against its linear "
            "prediction (top), and the scenario run (bottom)"
        )
    if judged is not None:
        fig, ax = plt.subplots(figsize=(7.2, 3.4))
        _response_panel(ax, judged, qty, unit, "scenario run: judged", True)
        fig.suptitle(f"{v.name}: {qty} [{unit}]", fontsize=10)
        fig.tight_layout()
        return fig, f"{v.name}: {qty} [{unit}] of the scenario run against its linear prediction"
    # limit cycle, unstable, stick-slip: the whole scenario run, judged by its nonlinear check,
    # and its last few periods (at the rightmost sampled root's frequency), where the amplitude
    # is measured
    t, y = tr["y"]
    w1 = abs(v.sampled[0].imag) if v.sampled else 0.0
    # (only when the whole run is too dense to show the waveform: over 60 periods)
    late = w1 > 0 and (t[-1] - t[0]) * w1 / (2 * math.pi) > 60
    fig, axes = plt.subplots(2 if late else 1, 1, figsize=(7.2, 6.0 if late else 3.4),
                             squeeze=False)
    axes = axes[:, 0]
    spans = [(t[0], t[-1])] + ([(t[-1] - 6 * 2 * math.pi / w1, t[-1])] if late else [])
    titles = [f"scenario run (expected: {expected_text(v.expect)})",
              f"its last 6 periods (2π/|Im s1| = {2 * math.pi / w1 * 1e3:.3g} ms each)"
              if late else ""]
    for ax, (lo, hi), title in zip(axes, spans, titles, strict=False):
        sel = (t >= lo) & (t <= hi)
        ax.plot(t[sel], y[sel], lw=0.8 if hi - lo > 1 else 1.1, label="firmware simulation")
        if "hopf" in tr:
            _a_sim, a_pred = tr["hopf"]
            y_mid = float(np.mean(y[t >= t[-1] - 0.25 * (t[-1] - t[0])]))
            for sgn in (1, -1):
                ax.axhline(y_mid + sgn * a_pred, color="C3", lw=0.9, ls=":",
                           label="Hopf amplitude, Eq. (48)" if sgn > 0 else None)
        ax.set_xlim(lo, hi)
        ax.set_xlabel("t [s]")
        ax.set_ylabel(f"{qty} [{unit}]")
        ax.grid(True, alpha=0.25)
        ax.legend(fontsize=7, loc="lower left" if hi - lo > 1 else "best", framealpha=0.85)
        ax.set_title(title, fontsize=9)
    fig.suptitle(f"{v.name}: {qty} [{unit}]", fontsize=10)
    fig.tight_layout()
    return fig, f"{v.name}: {qty} [{unit}] of the scenario run ({expected_text(v.expect)})"
