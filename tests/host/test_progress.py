"""Progress of long work: verify prints each scenario's line as it completes, on stderr, with a
bar on a terminal; stdout keeps only the result (table or JSON)."""

import io
import json
import sys
from pathlib import Path

from tauctl import cli, progress, verify

ROOT = Path(__file__).resolve().parents[2]
LAMBERT = str(ROOT / "scenarios" / "dde-lambert.toml")  # a bare DDE: analysis only, fast


def _spy_verify(monkeypatch, err: io.StringIO) -> list[str]:
    """Wrap verify_scenario to record what stderr held when each scenario started."""
    seen: list[str] = []
    real = verify.verify_scenario

    def spy(sc, **kw):
        seen.append(err.getvalue())
        return real(sc, **kw)

    monkeypatch.setattr(verify, "verify_scenario", spy)
    return seen


def test_verify_prints_each_scenario_line_before_the_next_starts(monkeypatch, capsys):
    err = io.StringIO()
    monkeypatch.setattr(sys, "stderr", err)
    seen = _spy_verify(monkeypatch, err)
    rc = cli.main(["verify", LAMBERT, LAMBERT, "--json"])
    assert rc == 0
    # no terminal: an intro line, then scenario 1's line is out before scenario 2 starts
    assert "verify: 2 scenarios" in seen[0] and "[1/2]" not in seen[0]
    assert "[1/2] dde-lambert  pass  analysis" in seen[1] and "[2/2]" not in seen[1]
    assert "[2/2] dde-lambert  pass  analysis" in err.getvalue()
    # stdout is the JSON alone
    out = json.loads(capsys.readouterr().out)
    assert [s["expect"] for s in out["scenarios"]] == ["analysis", "analysis"]


def test_verify_shows_a_bar_naming_the_scenario_on_a_terminal(monkeypatch, capsys):
    err = io.StringIO()
    monkeypatch.setattr(sys, "stderr", err)
    monkeypatch.setattr(progress, "on_terminal", lambda: True)
    rc = cli.main(["verify", LAMBERT])
    assert rc == 0
    text = err.getvalue()
    assert "verify dde-lambert" in text and "continuous spectrum" in text  # bar and step
    assert "[1/1] dde-lambert  pass" in text
    table = capsys.readouterr().out.splitlines()
    assert table[0].split()[:3] == ["scenario", "result", "expected"]
    assert table[-1].startswith("verify: 1 passed, 0 failed")


def test_progress_bar_off_a_terminal_says_once_what_the_work_is(monkeypatch):
    err = io.StringIO()
    monkeypatch.setattr(sys, "stderr", err)
    monkeypatch.setattr(progress, "on_terminal", lambda: False)
    assert progress.progress_bar(100, True, "chart", unit="pt") is None
    assert progress.progress_bar(100, False, "quiet") is None
    assert err.getvalue() == "chart: 100 pt …\n"
