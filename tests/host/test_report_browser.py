"""The HTML verification report in a real browser (headless Chromium, installed by make setup)
at desktop and phone width: no broken image, no dead anchor, no horizontal overflow of the
summary, every figure at twice its displayed resolution.

The page is rendered with --dump-dom after a small script (added to a copy of the report, not
to the product) has written its measurements into the DOM. Chromium's window is at least 500 px
wide, so the copy is shown in an iframe of the width under test (its own viewport: the page's
media queries see that width)."""

import json
import re
import shutil
import subprocess
import tempfile
from pathlib import Path

import pytest
from tauctl import scenario, verify
from tauctl.verify_report import write_report

ROOT = Path(__file__).resolve().parents[2]

_MEASURE = """<script>
window.addEventListener('load', function () {
  var out = {width: window.innerWidth, docWidth: document.documentElement.scrollWidth};
  var imgs = Array.prototype.slice.call(document.images);
  out.images = imgs.length;
  out.broken = imgs.filter(function (i) { return !(i.complete && i.naturalWidth > 0); })
                   .map(function (i) { return i.alt; });
  out.lowres = imgs.filter(function (i) {
      return i.naturalWidth < 2 * i.getBoundingClientRect().width - 1; })
                   .map(function (i) { return i.alt; });
  var links = Array.prototype.slice.call(document.querySelectorAll('a[href^="#"]'));
  out.links = links.length;
  out.dead = links.filter(function (a) {
      return !document.getElementById(decodeURIComponent(a.getAttribute('href').slice(1))); })
                  .map(function (a) { return a.getAttribute('href'); });
  var t = document.getElementById('summary-table');
  var box = t.parentElement;
  out.summaryOverflow = Math.max(box.scrollWidth - box.clientWidth,
                                 t.getBoundingClientRect().right - window.innerWidth);
  var cells = Array.prototype.slice.call(t.querySelectorAll('td'));
  out.cellsPastEdge = cells.filter(function (c) {
      return c.getBoundingClientRect().right > window.innerWidth + 0.5; }).length;
  var pre = document.createElement('pre');
  pre.id = 'measure';
  pre.textContent = JSON.stringify(out);
  parent.document.body.appendChild(pre);
});
</script>"""


def _chromium() -> str:
    exe = shutil.which("chromium")
    assert exe, "chromium is not installed: make setup installs it (scripts/setup.sh)"
    return exe


def _measure(page: Path, width: int, tmp: Path) -> dict:
    import html as _html

    doc = page.read_text().replace("</body>", _MEASURE + "</body>")
    probe = tmp / f"probe-{width}.html"
    probe.write_text(
        "<!doctype html><html><head><meta charset='utf-8'></head>"
        "<body style='margin:0'>"
        f"<iframe style='border:0;display:block' width='{width}' height='900' "
        f"srcdoc=\"{_html.escape(doc, quote=True)}\"></iframe></body></html>"
    )
    profile = tempfile.mkdtemp(dir=tmp, prefix="chromium-")
    cmd = [
        _chromium(),
        "--headless=new",
        "--no-sandbox",
        "--disable-gpu",
        "--disable-background-networking",
        "--disable-component-update",
        "--disable-sync",
        "--no-first-run",
        f"--user-data-dir={profile}",
        f"--window-size={max(width, 500)},900",
        "--virtual-time-budget=10000",
        "--dump-dom",
        probe.as_uri(),
    ]
    out = subprocess.run(cmd, capture_output=True, text=True, timeout=180)
    m = re.search(r'<pre id="measure">(.*?)</pre>', out.stdout, re.S)
    assert m, f"no measurements in the dumped DOM (rc {out.returncode}): {out.stderr[-2000:]}"
    return json.loads(m.group(1).replace("&quot;", '"').replace("&amp;", "&"))


@pytest.fixture(scope="module")
def report(tmp_path_factory) -> Path:
    tmp = tmp_path_factory.mktemp("report")
    verdicts = [
        verify.verify_scenario(scenario.load(ROOT / "scenarios" / "ochoa2019-fs.toml")),
        verify.verify_scenario(scenario.load(ROOT / "scenarios" / "dde-lambert.toml")),
    ]
    # a failing verdict, so the failure list, its link and its highlighting are rendered too
    bad = verify.ScenarioVerdict("deliberately-failing", "")
    bad.expect = "settle"
    bad.checks.append(verify.Check("settling time", False, "simulated 1.2 s, predicted -1.0 s"))
    verdicts.append(bad)
    _md, page = write_report(verdicts, tmp / "r", 12.5)
    return page


def test_report_is_one_self_contained_file_with_numbers_that_parse(report):
    assert sorted(p.name for p in report.parent.iterdir()) == ["report.html", "report.md"]
    html = report.read_text()
    assert "<meta name='viewport'" in html
    assert not re.search(r"(src|href)=['\"](?!data:|#)", html)  # nothing outside the file
    # generated-at, commit, version in the header
    assert re.search(r"generated: <span class='v'>\d{4}-\d\d-\d\d \d\d:\d\d:\d\d UTC", html)
    assert "commit: <span class='v'>" in html and "tauctl: <span class='v'>0." in html
    # every numeric cell: display with U+2212, ASCII data-value that Python parses
    cells = re.findall(r"<td class='n'[^>]*data-value='([^']*)'>([^<]*)</td>", html)
    assert len(cells) > 20
    for data, shown in cells:
        assert "\u2212" not in data and "-" not in shown.replace("—", "")
        (complex if data.endswith("j") else float)(data)
    # the failure first, highlighted, listed with a link to its section
    summary = html[html.index("id='summary-table'") :]
    first_row = summary[summary.index("<tbody>") :][:400]
    assert "<tr class='fail'>" in first_row and "deliberately-failing" in first_row
    assert "href='#s-deliberately-failing'" in html and "id='s-deliberately-failing'" in html


@pytest.mark.parametrize("width", [1280, 400])
def test_report_renders_in_chromium_without_broken_images_dead_links_or_overflow(
    report, width, tmp_path
):
    m = _measure(report, width, tmp_path)
    assert m["width"] == width
    assert m["images"] >= 3 and m["broken"] == [], m
    assert m["lowres"] == [], m  # figures at 2x their displayed size
    assert m["links"] >= 4 and m["dead"] == [], m  # summary rows and the failure list
    assert m["summaryOverflow"] <= 0.5 and m["cellsPastEdge"] == 0, m
    assert m["docWidth"] <= width, m  # nothing makes the page scroll sideways
