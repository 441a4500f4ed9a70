"""The verification report: one Markdown and one HTML page per run, with plots."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from .charts import draw_chart  # noqa: E402
from .report import Report  # noqa: E402
from .verify import BOUND_FACTOR, ROOT_RTOL, SETTLING_RTOL, ScenarioVerdict  # noqa: E402

__all__ = ["write_report"]


def write_report(
    verdicts: list[ScenarioVerdict], directory: Path, wall: float
) -> tuple[Path, Path]:
    directory.mkdir(parents=True, exist_ok=True)
    r = Report("tauctl verify")
    n_fail = sum(not v.passed for v in verdicts)
    r.paragraph(
        f"{len(verdicts)} scenarios, {len(verdicts) - n_fail} passed, {n_fail} failed, "
        f"{wall:.1f} s wall time. Tolerances: identified vs sampled roots ±{ROOT_RTOL:.0%} in real "
        f"and imaginary part (linear regime); sampled vs continuous within "
        f"{BOUND_FACTOR}|s_eq − s_c| + 0.5 %|s_c| (s_eq: the continuous loop with the "
        f"sampling-equivalent delay); settling time "
        f"within {SETTLING_RTOL:.0%} of the linear prediction. Method: docs/verification.md."
    )
    r.table(
        [
            "scenario",
            "result",
            "provenance",
            "rightmost continuous",
            "rightmost sampled",
            "rightmost identified",
            "settling sim / pred [s]",
        ],
        [
            [
                v.name,
                "pass" if v.passed else "FAIL",
                v.provenance,
                v.continuous[0] if v.continuous else "—",
                v.sampled[0] if v.sampled else "—",
                v.identified_dominant if v.identified else "—",
                f"{v.settling_sim:.4g} / {v.settling_pred:.4g}"
                if v.settling_sim is not None
                else "—",
            ]
            for v in verdicts
        ],
    )
    for v in verdicts:
        _scenario_section(r, v, directory)
    return r.write(directory, "report")


def _scenario_section(r: Report, v: ScenarioVerdict, d: Path) -> None:
    r.heading(v.name)
    if v.provenance:
        r.paragraph(f"Provenance: {v.provenance}.")
    rows = []
    n = max(len(v.continuous), len(v.sampled), len(v.identified), len(v.equivalent))
    for i in range(min(n, 8)):
        rows.append(
            [
                (
                    f"{v.continuous[i].real:.6g} {'+' if v.continuous[i].imag >= 0 else '−'} "
                    f"{abs(v.continuous[i].imag):.6g}j (×{v.continuous_mult[i]})"
                )
                if i < len(v.continuous)
                else "",
                v.equivalent[i] if i < len(v.equivalent) else "",
                v.sampled[i] if i < len(v.sampled) else "",
                v.identified[i] if i < len(v.identified) else "",
            ]
        )
    r.table(
        ["continuous (multiplicity)", "sampling-equivalent", "sampled (firmware)", "identified"],
        rows,
    )
    r.table(
        ["check", "result", "numbers"],
        [[c.name, "pass" if c.passed else "FAIL", c.detail] for c in v.checks],
    )
    q = v.quantization.get("gains", {})
    if q:
        r.table(
            ["gain", "physical", "firmware value", "relative error"],
            [[k, g.get("value"), g.get("quantized"), g.get("rel_err")] for k, g in q.items()],
        )
    dl = v.quantization.get("delays", {})
    if dl:
        r.table(
            ["delay", "seconds", "samples", "error [s]"],
            [[k, x.get("seconds"), x.get("samples"), x.get("error_s")] for k, x in dl.items()],
        )
    if "paper" in v.traces:
        r.paragraph(f"Paper values (scenario provenance): {v.traces['paper']}")
    for note in v.notes:
        r.paragraph(note)
    if "hopf_sweep" in v.traces:
        r.table(
            ["Kp / Kp_cr (sampled)", "A1 simulated [m]", "A1 Hopf, Eq. (48) [m]", "gap"],
            [[f, a, b, f"{e:+.2%}"] for f, a, b, e in v.traces["hopf_sweep"]],
        )
    # root map
    if v.continuous or v.sampled:
        fig, ax = plt.subplots(figsize=(6, 4))
        for vals, mk, lab in (
            (v.continuous, "o", "continuous"),
            (v.equivalent, "s", "sampling-equivalent"),
            (v.sampled, "x", "sampled"),
            (v.identified, "+", "identified"),
        ):
            if vals:
                z = np.array(vals)
                ax.scatter(
                    z.real,
                    z.imag,
                    marker=mk,
                    label=lab,
                    facecolors="none" if mk in "os" else None,
                    edgecolors=None if mk not in "os" else "C0" if mk == "o" else "C2",
                )
        ax.axvline(0, color="k", lw=0.5)
        ax.set_xlabel("Re s [1/s]")
        ax.set_ylabel("Im s [rad/s]")
        ax.legend(fontsize=8)
        ax.set_title(v.name, fontsize=9)
        path = d / f"{v.name}-roots.png"
        _emit(r, fig, path, f"{v.name}: root map")
    tr = v.traces
    if "chart" in tr:
        ch, op = tr["chart"]
        fig, ax = plt.subplots(figsize=(6, 4))
        draw_chart(ax, ch, legend=False)
        ax.plot(*op, "r*", ms=12, label="operating point")
        ax.set_xlabel(ch.x_label + " (dimensionless)")
        ax.set_ylabel(ch.y_label + " (dimensionless)")
        ax.legend(fontsize=8, loc="upper right")
        ax.set_title(f"{v.name}: D-subdivision, stable region shaded", fontsize=9)
        path = d / f"{v.name}-chart.png"
        _emit(r, fig, path, f"{v.name}: stability chart with the operating point")
    if "nyquist" in tr:
        L, ms = tr["nyquist"]
        fig, ax = plt.subplots(figsize=(5, 5))
        ax.plot(L.real, L.imag, lw=1, label="L(jω)")
        ax.plot(L.real, -L.imag, lw=0.6, ls="--", color="C0")
        ax.plot([-1], [0], "r+", ms=10)
        if ms > 0:
            th = np.linspace(0, 2 * np.pi, 200)
            ax.plot(-1 + np.cos(th) / ms, np.sin(th) / ms, "r:", label=f"Ms = {ms:g} disk")
        ax.set_xlim(-3, 2)
        ax.set_ylim(-2.5, 2.5)
        ax.set_aspect("equal")
        ax.set_xlabel("Re L")
        ax.set_ylabel("Im L")
        ax.legend(fontsize=8)
        path = d / f"{v.name}-nyquist.png"
        _emit(r, fig, path, f"{v.name}: Nyquist plot of the loop gain (Araujo Eq. 11)")
    if "y" in tr:
        fig, ax = plt.subplots(figsize=(7, 3.2))
        t, y = tr["y"]
        ax.plot(t, y, lw=1, label="firmware simulation")
        if "pred" in tr:
            tp, yp = tr["pred"]
            ax.plot(tp, yp, "--", lw=1, label="linear prediction (sampled model)")
        if "hopf" in tr:
            a_sim, a_pred = tr["hopf"]
            for s in (1, -1):
                ax.axhline(
                    s * a_pred,
                    color="C3",
                    lw=0.8,
                    ls=":",
                    label="Hopf amplitude" if s > 0 else None,
                )
        ax.set_xlabel("t [s]")
        ax.set_ylabel("response")
        ax.legend(fontsize=8)
        path = d / f"{v.name}-response.png"
        _emit(r, fig, path, f"{v.name}: time response")


def _emit(r: Report, fig, path: Path, caption: str) -> None:
    """Save a figure beside the report and add it to the report."""
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
    r.figure(path, caption)
