"""Report builder renders the same content to Markdown and HTML."""

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
from tauctl.report import Report  # noqa: E402


def test_report_renders_tables_figures_and_marks_failures(tmp_path):
    fig, ax = plt.subplots()
    ax.plot([0, 1], [0, 1])
    png = tmp_path / "line.png"
    fig.savefig(png)
    plt.close(fig)
    r = Report("verify")
    r.heading("roots")
    r.paragraph("a < b & c")
    r.table(["root", "status"], [[complex(-1.5, 2.0), "pass"], [0.123456789, "FAIL"]])
    r.figure(png, "a line")
    md, page = r.write(tmp_path)
    text = md.read_text()
    assert "| root | status |" in text
    assert "| -1.5 + 2j | pass |" in text
    assert "| 0.123457 | FAIL |" in text
    assert "![a line](line.png)" in text
    h = page.read_text()
    assert "a &lt; b &amp; c" in h
    assert "<td class='fail'>FAIL</td>" in h
    assert "data:image/png;base64," in h
