"""Every edge of the CLI is a clear error: a corpus of bad arguments over every subcommand, each
run as its own process with a time limit, must end with exit status 2 and an ``error:`` line --
never a traceback, a signal, a hang or a file left behind. Plus the output policy as the
commands apply it (devices stay devices, nothing partial on failure or SIGTERM) and the exit
statuses of docs/errors.md."""

from __future__ import annotations

import argparse
import json
import os
import signal
import socket
import stat
import subprocess
import sys
from pathlib import Path

import pytest
from tauctl import cli
from tauctl.commands import _args as A

ROOT = Path(__file__).resolve().parents[2]
WALK = Path(__file__).with_name("cli_walk.py")
BAD_NUMBERS = ["abc", "nan", "inf", "-inf", "1e999", ""]
PD = ROOT / "scenarios" / "szaksz2021-pd-stable.toml"
DDE = ROOT / "scenarios" / "dde-lambert.toml"
ARAUJO = ROOT / "scenarios" / "araujo2021-tc1-k.toml"


def _subparsers(parser: argparse.ArgumentParser, prefix=()):
    """(command words, parser) for every leaf command."""
    subs = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
    if not subs:
        yield prefix, parser
        return
    for name, p in subs[0].choices.items():
        yield from _subparsers(p, prefix + (name,))


def _typed_options(parser: argparse.ArgumentParser):
    for a in parser._actions:
        if a.option_strings and a.nargs is None and a.type is not None and a.type is not str \
                and a.type not in (A.output, A.nonempty, A.regex, str.lower):
            yield a


def _required_prefix(words: tuple[str, ...], tmp: Path) -> list[str]:
    """Arguments that make a command line complete except for the option under test."""
    return {
        ("sim",): [str(PD), "--duration", "0.01"],
        ("quantize",): [str(PD), "--no-spectrum"],
        ("spectrum",): [str(DDE)],
        ("verify",): [str(PD)],
        ("run",): [str(PD)],
        ("replay",): [str(tmp / "empty.lcm")],
        ("record",): ["--out", str(tmp / "rec.lcm")],
        ("receptance",): [str(ARAUJO), "--poles", "-5+38j"],
        ("chart", "pd"): ["--alpha", "0.5", "--out", str(tmp / "charts")],
        ("chart", "pid-tdf"): ["--out", str(tmp / "charts")],
        ("tune", "pr"): ["--kp", "1", "--alpha1", "1", "--alpha2", "1"],
        ("hopf",): ["--alpha", "1", "--mu", "1", "--kd", "1", "--q", "1"],
        ("can",): ["--interface", "virtual", "--channel", "tauctl-edges"],
        ("bridge",): ["--interface", "virtual", "--channel", "tauctl-edges"],
        ("monitor",): ["--headless", "--duration", "0"],
        ("design",): [str(PD)],
        ("export",): [str(tmp / "empty.lcm"), "--mcap", str(tmp / "x.mcap")],
    }.get(words, [])


def _corpus(tmp: Path) -> list[dict]:
    """The bad inputs: every numeric option with values that are not finite numbers, and the
    edges found by hand (outputs, paths, ranges, sizes, names)."""
    parser = cli.build_parser()
    cases: list[list[str]] = [["--nosuch"], ["nosuch"], ["sim"], ["chart"], ["tune"]]
    i = 0
    for words, p in _subparsers(parser):
        base = list(words) + _required_prefix(words, tmp)
        cases.append(list(words) + ["--nosuch-option"])
        for a in _typed_options(p):  # two bad values per option, every value across options
            opt = a.option_strings[-1]
            for bad in (BAD_NUMBERS[i % 6], BAD_NUMBERS[(i + 3) % 6]):
                cases.append(base + [opt, bad])
            i += 1
    d = str(tmp)
    sock = str(tmp / "s.sock")
    existing = str(tmp / "existing.lcm")
    lambert = str(DDE)
    pd = str(PD)
    sim = ["sim", pd, "--duration", "0.01"]
    tune = ["tune", "pr", "--kp", "1", "--alpha1", "1", "--alpha2", "1"]
    hopf = ["hopf", "--alpha", "1", "--mu", "1", "--kd", "1", "--q", "1"]
    cases += [
        # outputs: a directory, a socket, a missing parent, /proc, /sys, /dev/full
        sim + ["--out", d], sim + ["--out", sock], sim + ["--out", f"{d}/no/such/run.csv"],
        sim + ["--out", "/proc/self/no-such/run.csv"], sim + ["--out", "/proc/self/status"],
        sim + ["--out", "/sys/kernel/tauctl.csv"], sim + ["--out", "/dev/full"],
        sim + ["--out", ""],
        ["quantize", pd, "--no-spectrum", "--out", d],
        ["quantize", pd, "--no-spectrum", "--header", f"{d}/no/such.h"],
        ["quantize", pd, "--no-spectrum", "--out", f"{d}/cfg.json", "--header", "/dev/full"],
        ["chart", "pd", "--alpha", "0.5", "--out", f"{d}/existing.lcm"],
        ["chart", "pd", "--alpha", "0.5", "--out", f"{d}/no/such"],
        tune + ["--out", f"{d}/existing.lcm"], tune + ["--out", f"{d}/tune", "--grid", "0"],
        tune + ["--out", f"{d}/tune", "--grid", "100000"],
        ["verify", pd, "--report", f"{d}/existing.lcm"],
        ["verify", pd, "--report", f"{d}/no/such"],
        ["record", "--out", d, "--duration", "0"], ["record", "--out", existing, "--duration", "0"],
        ["record", "--out", f"{d}/r.lcm", "--channels", "([a-", "--duration", "0"],
        ["monitor", "--headless", "--duration", "0", "--save", d],
        # sizes and ranges
        sim + ["--duration", "1e9"], ["sim", pd, "--duration", "-1"], ["sim", pd, "--rate", "0"],
        ["sim", pd, "--rate", "-5"], ["sim", pd, "--substeps", "0"], ["sim", pd, "--duration=0"],
        hopf + ["--sweep", "1:1.1:100000000"], hopf + ["--sweep", "1:1.1:0"],
        hopf + ["--sweep", "1.1:1:5"], hopf + ["--sweep", "a:b:c"], hopf + ["--kp-ratio=-1"],
        hopf + ["--kp", "0"], ["hopf"], ["hopf", "--m1", "1"],
        tune + ["--grid", "0"], tune + ["--count", "-1"], tune + ["--sigma", "-2"],
        tune + ["--tau-max", "1e4"], tune + ["--tau-max", "1e300"],
        ["receptance", str(ARAUJO), "--poles", "-5+38j", "--maxiter", "100000", "--popsize",
         "1000"],
        tune + ["--sigma", ""], ["tune", "pr"], ["tune", "pr", "--p", "1,2"],
        ["tune", "pr", "--p", "1,x", "--q", "1"],
        ["chart", "pd", "--alpha", "0.5", "--out", f"{d}/c", "--grid", "3"],
        ["chart", "pd", "--alpha", "0.5", "--out", f"{d}/c", "--kp-range", "2:1"],
        ["chart", "pd", "--alpha", "0.5", "--out", f"{d}/c", "--kp-range", "1"],
        ["chart", "pd", "--alpha", "0.5", "--out", f"{d}/c", "--alpha-sweep", "1:2:0"],
        ["chart", "pd", "--alpha", "-1", "--out", f"{d}/c"],
        ["chart", "pid-tdf", "--out", f"{d}/c", "--T-range", "-1:5"],
        ["spectrum", lambert, "--count", "0"], ["spectrum", lambert, "--count", "-1"],
        ["spectrum", lambert, "--model", "nosuch"],
        ["receptance", str(ARAUJO), "--poles", "x"],
        ["receptance", str(ARAUJO), "--poles", "-5+38j", "--ms", "1"],
        ["receptance", "--M", "[[", "--C", "[[0]]", "--K", "[[1]]", "--B", "[1]", "--poles",
         "-1", "--tau-f", "0", "--tau-g", "0"],
        ["receptance", "--M", "[[1]]", "--C", "[[0]]", "--K", "[[1]]", "--B", "[1,2]",
         "--poles", "-1", "--tau-f", "0", "--tau-g", "0"],
        ["receptance", "--M", "[" * 100000, "--C", "[[0]]", "--K", "[[1]]", "--B", "[1]",
         "--poles", "-1", "--tau-f", "0", "--tau-g", "0"],
        ["receptance", "--frf", f"{d}/no-such.csv", "--order", "4", "--poles", "-1",
         "--tau-f", "0", "--tau-g", "0"],
        ["receptance", "--poles", "-1"],
        # input files: missing, a directory, empty, not TOML, not an LCM log
        ["sim", f"{d}/no-such.toml"], ["sim", d], ["sim", "/dev/null"], ["sim", existing],
        ["spectrum", str(tmp / "binary.toml")], ["quantize", lambert],
        ["replay", d], ["replay", f"{d}/no-such.lcm"],
        ["replay", f"{d}/empty.lcm", "--stride", "0"], ["replay", f"{d}/empty.lcm", "--band=-1"],
        ["replay", f"{d}/empty.lcm", "--skip", "nan"], ["replay", f"{d}/empty.lcm"],
        # names and fields
        ["monitor", "--headless", "--duration", "0", "--fields", "measured[x]"],
        ["monitor", "--headless", "--duration", "0", "--fields", ","],
        ["monitor", "--headless", "--duration", "0", "--fields", "plant"],
        ["monitor", "--headless", "--duration", "0", "--fields", "a b"],
        ["monitor", "--headless", "--duration", "0", "--interval", "0"],
        ["monitor", "--headless", "--duration", "0", "--set", "kp"],
        ["monitor", "--headless", "--duration", "0", "--url", ""],
        ["can", "--interface", "virtual", "--node", "64"],
        ["can", "--interface", "virtual", "--watchdog-ms", "0"],
        ["can", "--interface", "virtual", "--setpoint", "1,2,3"],
        ["can", "--interface", "virtual", "--param", "kp=nan"],
        ["can", "--interface", "virtual", "--controller", "nosuch", "--enable"],
        ["bridge", "--interface", "virtual", "--node", "-1"],
        ["bridge", "--interface", "virtual", "--pos-fs", "0"],
        ["bridge", "--interface", "virtual", "--pos-fs", "1,2,3"],
        ["export", d, "--mcap", f"{d}/x.mcap"], ["export", f"{d}/empty.lcm", "--mcap", d],
        ["export", f"{d}/empty.lcm", "--mcap", f"{d}/x.mcap"],
        ["export", f"{d}/empty.lcm", "--mcap", f"{d}/no/such.mcap"],
        ["design", pd, "--out", f"{d}/no/such.toml"], ["design", pd, "--out", d],
        ["design", pd, "--spread", "1"], ["design", pd, "--starts", "0"],
        ["design", pd, "--bound", "kp=3:1"],
        ["record", "--out", f"{d}/r.lcm", "--mcap", d, "--duration", "0"],
        ["run", pd, "--speed", "-1"], ["run", pd, "--decimation", "0"],
        ["run", pd, "--delay-headroom", "-1"],
    ]
    return [{"argv": c, "cwd": d} for c in cases]


def _fixture_files(tmp: Path) -> None:
    (tmp / "existing.lcm").write_bytes(b"")
    (tmp / "empty.lcm").write_bytes(b"")
    (tmp / "binary.toml").write_bytes(bytes(range(256)) * 4)


def _walk(cases: list[dict], timeout: float = 180.0) -> list[dict]:
    env = dict(os.environ, OPENBLAS_NUM_THREADS="1", OMP_NUM_THREADS="1", MPLBACKEND="Agg")
    env.pop("TAUCTL_DEBUG", None)
    p = subprocess.run([sys.executable, str(WALK)], input=json.dumps(
        {"cases": cases, "timeout": timeout}), capture_output=True, text=True, env=env,
        timeout=timeout * 4 + 60 * len(cases) / 10)
    assert p.returncode == 0, p.stderr[-3000:]
    return json.loads(p.stdout)


def test_every_command_turns_every_bad_argument_into_an_error_line(tmp_path):
    _fixture_files(tmp_path)
    sock = socket.socket(socket.AF_UNIX)
    sock.bind(str(tmp_path / "s.sock"))
    try:
        cases = _corpus(tmp_path)
        assert len(cases) > 250  # the generated part covers every numeric option
        results = _walk(cases)
    finally:
        sock.close()
    bad = []
    for r in results:
        err = r["stderr"]
        problems = []
        if r["exit"] != 2:
            problems.append(f"exit {r['exit']}")
        if "Traceback" in err or "Traceback" in r["stdout"]:
            problems.append("traceback")
        if not any(line.startswith("error: ") for line in err.splitlines()):
            problems.append("no 'error:' line")
        if "error: internal" in err:
            problems.append("internal error")
        if problems:
            bad.append(f"{' '.join(r['argv'])!r}: {', '.join(problems)}\n    {err[-600:]}")
    assert not bad, f"{len(bad)} of {len(results)} cases:\n" + "\n".join(bad[:40])
    # nothing left behind: no temporaries, no partial outputs, devices stay devices
    left = sorted(p.name for p in tmp_path.iterdir())
    assert left == ["binary.toml", "empty.lcm", "existing.lcm", "s.sock"], left
    assert stat.S_ISCHR(os.stat("/dev/full").st_mode)


def test_error_lines_name_the_option_and_what_was_expected(tmp_path):
    _fixture_files(tmp_path)
    pd = str(PD)
    cases = [
        ["sim", pd, "--duration", "inf"],
        ["spectrum", str(DDE), "--count", "0"],
        ["sim", pd, "--duration", "1e9"],
        ["sim", pd, "--duration", "0.01", "--out", str(tmp_path / "no" / "x.csv")],
        ["hopf", "--alpha", "1", "--mu", "1", "--kd", "1", "--q", "1", "--sweep", "1:2:0"],
        ["record", "--out", str(tmp_path), "--duration", "0"],
        ["replay", str(tmp_path)],
        ["monitor", "--headless", "--duration", "0", "--fields", "measured[x]"],
        ["tune", "pr", "--kp", "1", "--alpha1", "1", "--alpha2", "1", "--tau-max", "1e4"],
    ]
    want = [
        "error: --duration: expected a finite number > 0 [s], got 'inf'",
        "error: --count: expected an integer in [1, 100000], got '0'",
        "error: --duration: expected a run of at most 4294967296 periods (duration x rate), "
        "got 1e+09 s (1e+13 periods at 10000 Hz)",
        f"error: --out: {tmp_path}/no/x.csv: the directory {tmp_path}/no does not exist",
        "error: --sweep: expected LO:HI:N with finite LO <= HI, LO > 0 and N an integer in "
        "[1, 100000], got '1:2:0'",
        f"error: --out: {tmp_path}: is a directory",
        f"error: log {tmp_path}: expected an LCM log file, got a directory",
        "error: --fields: expected measured[i], delayed[i] or plant[i] with an index i >= 0",
        "error: --tau-max: expected root counts on a frequency grid within the memory budget",
    ]
    results = _walk([{"argv": c, "cwd": str(tmp_path)} for c in cases])
    for r, w in zip(results, want, strict=True):
        assert r["exit"] == 2 and r["stderr"].startswith(w), (r["argv"], r["stderr"])


def test_negative_numbers_are_values_not_options(capsys):
    ns = cli.build_parser().parse_args(["spectrum", str(DDE), "--min-re", "-1e6"])
    assert ns.min_re == -1e6
    assert cli.main(["spectrum", str(DDE), "--min-re", "-3", "--json"]) == 0
    roots = json.loads(capsys.readouterr().out)["roots"]
    assert roots and all(r["re"] >= -3 for r in roots)
    ns = cli.build_parser().parse_args(["chart", "pd", "--alpha", "1", "--out", "d",
                                        "--kp-range", "-1:3", "--kd-range", "-.5:1e-1"])
    assert ns.kp_range == (-1.0, 3.0) and ns.kd_range == (-0.5, 0.1)


def test_no_numeric_option_is_parsed_by_a_bare_float_or_int():
    # Every numeric option goes through commands/_args.py (finite, sign, range checked).
    bare = []
    for words, p in _subparsers(cli.build_parser()):
        for a in p._actions:
            if a.type in (float, int):
                bare.append(f"{' '.join(words)} {a.option_strings or a.dest}")
    assert not bare, bare


def test_internal_errors_exit_70_with_a_hint_and_debug_shows_the_traceback(monkeypatch,
                                                                          capsys):
    parser = cli.build_parser()
    sub = next(a for a in parser._actions if a.dest == "command")
    sub.add_parser("boom").set_defaults(func=lambda args: {}["missing"])
    monkeypatch.setattr(cli, "build_parser", lambda: parser)
    assert cli.main(["boom"]) == 70
    err = capsys.readouterr().err
    assert err.startswith("error: internal: KeyError: 'missing'") and "report it" in err
    assert "Traceback" not in err
    with pytest.raises(KeyError):
        cli.main(["--debug", "boom"])


@pytest.mark.parametrize("exc, code, text", [
    (OSError(28, "No space left on device", "/x/y"), 2, "error: /x/y: No space left on device"),
    (FloatingPointError("overflow"), 2, "error: the computation overflowed"),
    (MemoryError(), 2, "error: out of memory"),
    (ModuleNotFoundError("No module named 'nosuch'", name="nosuch"), 2,
     "error: tauctl boom: needs the Python package 'nosuch'"),
    (ModuleNotFoundError("No module named 'tauctl.x'", name="tauctl.x"), 70,
     "error: internal: ModuleNotFoundError"),
    (KeyboardInterrupt(), 130, ""),
    (cli.Terminated(), 143, ""),
])
def test_exit_statuses_of_the_error_classes(monkeypatch, capsys, exc, code, text):
    parser = cli.build_parser()
    sub = next(a for a in parser._actions if a.dest == "command")

    def boom(args):
        raise exc

    sub.add_parser("boom").set_defaults(func=boom)
    monkeypatch.setattr(cli, "build_parser", lambda: parser)
    assert cli.main(["boom"]) == code
    err = capsys.readouterr().err
    assert err.startswith(text) and "Traceback" not in err


def test_linalg_error_is_an_error_line(monkeypatch, capsys):
    import numpy as np

    parser = cli.build_parser()
    sub = next(a for a in parser._actions if a.dest == "command")
    sub.add_parser("boom").set_defaults(func=lambda a: np.linalg.inv(np.zeros((2, 2))))
    monkeypatch.setattr(cli, "build_parser", lambda: parser)
    assert cli.main(["boom"]) == 2
    assert capsys.readouterr().err.startswith("error: the linear algebra failed")


def test_sim_sigterm_leaves_no_temporary_and_exits_143(tmp_path):
    # Synchronised on the temporary file appearing (the run is under way), never on a sleep.
    out = tmp_path / "run.csv"
    p = subprocess.Popen([sys.executable, "-m", "tauctl", "sim", str(PD), "--duration", "1000",
                          "--out", str(out)], stderr=subprocess.PIPE, text=True)
    try:
        while not any(f.name.startswith(".run.csv.") for f in tmp_path.iterdir()):
            assert p.poll() is None, p.stderr.read()
            os.sched_yield()
        p.send_signal(signal.SIGTERM)
        assert p.wait(timeout=120) == 143
    finally:
        if p.poll() is None:
            p.kill()
    assert list(tmp_path.iterdir()) == []


def test_sim_to_dev_null_and_stdout(tmp_path):
    pd = str(PD)
    r = subprocess.run([sys.executable, "-m", "tauctl", "sim", pd, "--duration", "0.01",
                        "--out", "/dev/null"], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0 and stat.S_ISCHR(os.stat("/dev/null").st_mode)
    r = subprocess.run([sys.executable, "-m", "tauctl", "sim", pd, "--duration", "0.01",
                        "--out", "-"], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0
    lines = r.stdout.splitlines()
    assert lines[0].startswith("t [s],x1 [m]") and len(lines) == 101
    assert "sim: szaksz2021-pd-stable" in r.stderr  # the summary goes to stderr


def test_sim_to_dev_stdout_redirected_to_a_file_keeps_every_row(tmp_path):
    # `--out /dev/stdout > file`: the rows go through the shell's descriptor (not a new file
    # under that name, which would clobber the redirection) and the summary goes to stderr
    path = tmp_path / "rows.csv"
    with open(path, "w") as f:
        r = subprocess.run([sys.executable, "-m", "tauctl", "sim", str(PD), "--duration", "0.01",
                            "--out", "/dev/stdout"], stdout=f, stderr=subprocess.PIPE,
                           text=True, timeout=300)
    assert r.returncode == 0 and "sim: szaksz2021-pd-stable" in r.stderr
    lines = path.read_text().splitlines()
    assert lines[0].startswith("t [s],") and len(lines) == 101 and lines[-1].startswith("0.0099,")


def test_sim_closed_pipe_ends_quietly_with_141():
    p = subprocess.Popen([sys.executable, "-m", "tauctl", "sim", str(PD), "--duration", "100",
                          "--out", "-"], stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    p.stdout.readline()
    p.stdout.close()
    assert p.wait(timeout=300) == 141
    assert p.stderr.read() == b""


def test_monitor_constants_match_the_lcm_side():
    from tauctl import lcm_types, monitor
    from tauctl.commands import monitor as cmd
    from tauctl.commands import replay
    from tauctl.lcm_link import resolve_field

    assert cmd.CHANNEL_TELEMETRY == replay.CHANNEL_TELEMETRY == lcm_types.CHANNEL_TELEMETRY
    assert cmd.DEFAULT_FIELDS == monitor.DEFAULT_FIELDS
    for name in cmd.SCALARS:
        assert resolve_field(name) == (name, None)
