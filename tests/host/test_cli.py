"""CLI plumbing: discovery of subcommands, error reporting and exit codes."""

import subprocess
import sys

import pytest
from tauctl import cli
from tauctl.errors import ScenarioError, TauctlError


def test_version_prints_package_version(capsys):
    assert cli.main(["--version"]) == 0
    assert capsys.readouterr().out.startswith("tauctl 0.")


def test_no_command_prints_help_and_exits_2(capsys):
    assert cli.main([]) == 2
    assert "usage: tauctl" in capsys.readouterr().out


def test_tauctl_error_becomes_error_line_and_exit_2(monkeypatch, capsys):
    parser = cli.build_parser()

    def boom(args):
        raise ScenarioError("controller.tau", "a finite number >= 0", -1.0)

    sub = next(a for a in parser._actions if a.dest == "command")
    p = sub.add_parser("boom")
    p.set_defaults(func=boom)
    monkeypatch.setattr(cli, "build_parser", lambda: parser)
    assert cli.main(["boom"]) == 2
    err = capsys.readouterr().err
    assert err.strip() == "error: controller.tau: expected a finite number >= 0, got -1.0"
    with pytest.raises(TauctlError):
        cli.main(["--debug", "boom"])


def test_console_script_runs_as_module():
    out = subprocess.run(
        [sys.executable, "-m", "tauctl", "--help"], capture_output=True, text=True, check=True
    )
    assert "usage: tauctl" in out.stdout
