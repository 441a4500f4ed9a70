"""The README's `make verify` block is real output (scripts/readme_verify.py writes it from a run):
this test fails when its format drifts from what `tauctl verify` prints now, when its scenario
list or expectations drift from scenarios/, or when the rows of two fast scenarios differ from a
fresh run. Wall times vary from run to run, so the `wall [s]` column and the total are compared
by form only."""

import re
from pathlib import Path

import pytest
from tauctl import scenario, verify
from tauctl.commands.verify import TABLE_HEAD, format_table, summary_line, table_row

ROOT = Path(__file__).resolve().parents[1]
BEGIN = "<!-- begin: make verify output (scripts/readme_verify.py writes this block) -->"
END = "<!-- end: make verify output -->"
FAST = ("araujo2021-tc1-k", "ochoa2019-fs")  # a few seconds each


def _block() -> list[str]:
    text = (ROOT / "README.md").read_text()
    assert BEGIN in text and END in text, "README.md lost the generated block's markers"
    body = text.split(BEGIN, 1)[1].split(END, 1)[0].strip().splitlines()
    assert body[0] == "```" and body[-1] == "```"
    return body[1:-1]


def _rows(lines: list[str]) -> list[tuple[str, ...]]:
    """Cut the table's rows at the columns its dashes line marks."""
    spans, pos = [], 0
    for m in re.finditer(r"-+", lines[1]):
        spans.append((m.start(), m.end()))
        pos = m.end()
    assert pos == len(lines[1])
    out = []
    for line in lines[2:]:
        cells = [line[a : (spans[k + 1][0] if k + 1 < len(spans) else None)].strip()
                 for k, (a, _b) in enumerate(spans)]
        out.append(tuple(cells))
    return out


@pytest.fixture(scope="module")
def block():
    lines = _block()
    n = next(i for i, ln in enumerate(lines) if ln.startswith("verify: "))
    return lines[:n], lines[n:]


def test_readme_block_has_the_format_verify_prints(block):
    table, tail = block
    rows = _rows(table)
    assert tuple(_rows([table[0], table[1], table[0]])[0]) == TABLE_HEAD
    # re-rendered by today's code, the README's rows give the README's lines exactly
    assert format_table(rows) == table
    assert all(re.fullmatch(r"\d+\.\d", r[-1]) for r in rows), "wall [s] column"
    m = re.fullmatch(r"verify: (\d+) passed, (\d+) failed  \((\d+\.\d) s\)", tail[0])
    assert m and tail[0] == summary_line(len(rows), 0, float(m.group(3)))
    assert int(m.group(1)) == len(rows) and m.group(2) == "0"
    assert tail[1:] == ["report: build/verify/report.md  build/verify/report.html"]


def test_readme_block_lists_every_shipped_scenario_with_its_expectation(block):
    rows = _rows(block[0])
    shipped = [scenario.load(p) for p in sorted((ROOT / "scenarios").glob("*.toml"))]
    assert [r[0] for r in rows] == [sc.name for sc in shipped]
    want = [
        verify.expected_text(sc.verify.expect if sc.kind == "closed_loop" else "analysis")
        for sc in shipped
    ]
    assert [r[2] for r in rows] == want
    assert all(r[1] == "pass" for r in rows)


def test_readme_rows_match_a_fresh_run(block):
    rows = {r[0]: r for r in _rows(block[0])}
    for name in FAST:
        v = verify.verify_scenario(scenario.load(ROOT / "scenarios" / f"{name}.toml"))
        assert table_row(v)[:-1] == rows[name][:-1], name  # all but the wall time
