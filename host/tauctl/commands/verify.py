"""``tauctl verify SCENARIO… [--json] [--report DIR]``: firmware-in-the-loop verification."""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

from ..errors import TauctlError
from ..progress import progress_bar, progress_line
from . import _args as A

__all__ = ["add_subparser", "TABLE_HEAD", "table_row", "format_table", "summary_line"]


def add_subparser(sub) -> None:
    p = sub.add_parser(
        "verify",
        help="simulate the firmware and compare with the predicted roots and settling times",
        description=(
            "For each scenario: continuous and sampled-data spectra, the native firmware closed "
            "loop in the linear regime and at the scenario's amplitude, identified roots and "
            "settling times, with pass/fail. Exit status 1 on any failure."
        ),
    )
    p.add_argument("scenarios", nargs="+", metavar="SCENARIO", help="scenario TOML files")
    p.add_argument("--json", action="store_true", help="print the results as JSON")
    p.add_argument("--report", metavar="DIR", type=A.output,
                   help="write report.html (self-contained, figures embedded) and report.md "
                   "here (created if missing; its parent must exist); they appear together or "
                   "not at all")
    p.add_argument("--figures", action="store_true",
                   help="with --report: also write each figure as a PNG beside the report")
    p.set_defaults(func=run)


def run(args) -> int:
    from .. import scenario as scn
    from .. import verify as vf

    if args.report:
        from ..output import output_dir

        output_dir(args.report, "--report")  # refuse a bad folder before the work, not after
    t0 = time.perf_counter()
    loaded = [scn.load(path) for path in args.scenarios]  # all-or-nothing validation first
    verdicts = []
    n = len(loaded)
    width = max(len(sc.name) for sc in loaded)
    # one line per scenario as it completes (stderr: stdout is the table or the JSON), under a
    # bar on a terminal that names the scenario and step under way
    bar = progress_bar(
        n,
        True,
        "verify",
        unit="scenario",
        intro=f"verify: {n} scenario{'s' if n != 1 else ''}, a line as each completes",
        eta=False,
    )
    try:
        for k, sc in enumerate(loaded, start=1):
            if bar is not None:
                bar.set_description(f"verify {sc.name}")
            on_step = (lambda text: bar.set_postfix_str(text)) if bar is not None else None
            try:
                v = vf.verify_scenario(sc, on_step=on_step)
            except TauctlError as exc:
                v = vf.ScenarioVerdict(sc.name, "")
                v.expect = sc.verify.expect if sc.kind == "closed_loop" else "analysis"
                v.checks.append(vf.Check("verify", False, f"error: {exc}"))
            verdicts.append(v)
            progress_line(_progress_text(k, n, width, v), bar)
            if bar is not None:
                bar.update(1)
        if args.report and bar is None:
            progress_line(f"verify: writing the report into {args.report}")
    finally:
        if bar is not None:
            bar.close()
    wall = time.perf_counter() - t0
    report_paths = None
    if args.report:
        from ..verify_report import write_report

        report_paths = write_report(
            verdicts, Path(args.report), wall, figure_files=args.figures
        )
    failed = [v for v in verdicts if not v.passed]
    if args.json:
        out = {
            "passed": not failed,
            "wall_s": wall,
            "scenarios": [v.as_dict() for v in verdicts],
        }
        if report_paths:
            out["report"] = {"markdown": str(report_paths[0]), "html": str(report_paths[1])}
        print(json.dumps(out, indent=2))
    else:
        _print_table(verdicts, wall)
        if report_paths:
            print(f"report: {report_paths[0]}  {report_paths[1]}")
    for v in failed:
        for c in v.failures():
            print(f"FAIL {v.name}: {c.name}: {c.detail}", file=sys.stderr)
    return 1 if failed else 0


def _progress_text(k: int, n: int, width: int, v) -> str:
    """``[ 3/14] name  pass  settle  4/4 checks  2.1 s``: one scenario's line as it completes."""
    from .. import verify as vf

    checks = f"{sum(c.passed for c in v.checks)}/{len(v.checks)} checks"
    return (
        f"[{k:>{len(str(n))}}/{n}] {v.name:<{width}}  {'pass' if v.passed else 'FAIL'}  "
        f"{vf.expected_text(v.expect):<12}  {checks:<11}  {v.wall_s:6.1f} s"
    )


TABLE_HEAD = (
    "scenario",
    "result",
    "expected",
    "continuous s1 [1/s]",
    "sampled s1 [1/s]",
    "identified s1 [1/s]",
    "jitter m. [ms]",
    "delay m. [ms]",
    "Ts sim/pred [s]",
    "checks",
    "wall [s]",
)


def table_row(v) -> tuple[str, ...]:
    """One scenario's row of the table (columns of :data:`TABLE_HEAD`)."""
    from .. import verify as vf

    ts = "—"
    if v.settling_sim is not None:
        ts = f"{v.settling_sim:.4g} / {v.settling_pred:.4g}"
    return (
        v.name,
        "pass" if v.passed else "FAIL",
        vf.expected_text(v.expect),
        _c(v.continuous[0]) if v.continuous else "—",
        _c(v.sampled[0] if v.sampled else None),
        _c(v.identified_dominant),
        _ms(v.jitter_margin),
        _ms(v.delay_margin),
        ts,
        f"{sum(c.passed for c in v.checks)}/{len(v.checks)}",
        f"{v.wall_s:.1f}",
    )


def format_table(rows: list[tuple[str, ...]]) -> list[str]:
    """The table's lines: heading, dashes, rows; columns two spaces apart, left-aligned."""
    widths = [max(len(str(r[i])) for r in [*rows, TABLE_HEAD]) for i in range(len(TABLE_HEAD))]
    return [
        "  ".join(str(c).ljust(w) for c, w in zip(r, widths, strict=True)).rstrip()
        for r in [TABLE_HEAD, tuple("-" * w for w in widths), *rows]
    ]


def summary_line(n_pass: int, n_fail: int, wall: float) -> str:
    return f"verify: {n_pass} passed, {n_fail} failed  ({wall:.1f} s)"


def _print_table(verdicts, wall: float) -> None:
    for line in format_table([table_row(v) for v in verdicts]):
        print(line)
    n_fail = sum(not v.passed for v in verdicts)
    print(summary_line(len(verdicts) - n_fail, n_fail, wall))


def _ms(x: float | None) -> str:
    if x is None:
        return "—"
    return "inf" if x == float("inf") else f"{x * 1e3:.4g}"


def _c(z) -> str:
    if z is None:
        return "—"
    sign = "+" if z.imag >= 0 else "-"
    return f"{z.real:.4g}{sign}{abs(z.imag):.4g}j"
