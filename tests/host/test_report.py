"""Report builder renders the same content to Markdown and HTML."""

import io

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
from tauctl.report import MINUS, Link, Num, Report, prose  # noqa: E402


def _png() -> bytes:
    fig, ax = plt.subplots(figsize=(2, 1))
    ax.plot([0, 1], [0, 1])
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=100)
    plt.close(fig)
    return buf.getvalue()


def test_report_renders_tables_figures_and_marks_failures():
    r = Report("verify", meta={"commit": "abc"})
    aid = r.heading("roots")
    r.paragraph("a < b & c, -1.5 +- 2")
    r.table(
        ["root [1/s]", "status", "where"],
        [[complex(-1.5, 2.0), "pass", Link("roots", aid)], [0.123456789, "FAIL", "x"]],
        row_classes=["", "fail"],
    )
    r.figure(_png(), "a line", "line.png", (200, 100))
    md = r.markdown()
    assert "| root [1/s] | status | where |" in md
    assert "|---:|---|---|" in md  # the numeric column right-aligned
    assert "| -1.5+2j | pass | [roots](#roots) |" in md  # ASCII minus in tables: pastes parse
    assert "| 0.123457 | FAIL | x |" in md
    assert "(in the HTML report)" in md and "![a line](line.png)" in r.markdown(figure_files=True)
    h = r.html()
    assert f"a &lt; b &amp; c, {MINUS}1.5 ± 2" in h  # prose: one minus sign
    assert "<td class='fail'>FAIL</td>" in h and "<tr class='fail'>" in h
    assert f"data-value='-1.5+2j'>{MINUS}1.5+2j</td>" in h
    assert "<h2 id='roots'>" in h and "href='#roots'" in h
    assert "data:image/png;base64," in h and "width='100' height='50'" in h  # shown at 1/2


def test_numbers_and_prose():
    assert Num(-2.5e-7, 3).text() == f"{MINUS}2.5e{MINUS}07"
    assert Num(-2.5e-7, 3).text(ascii_minus=True) == "-2.5e-07"
    assert Num(float("inf")).text() == "+∞" and Num(float("nan")).text() == "not finite"
    assert Num(0.0123, 3, scale=100).text() == "1.23"
    assert prose("x1(t-tau) -> -3, 1e-5") == f"x1(t-tau) → {MINUS}3, 1e{MINUS}5"
