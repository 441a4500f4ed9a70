#!/usr/bin/env python3
"""Write the README's `make verify` block from a real run.

    scripts/readme_verify.py               # run tauctl verify over scenarios/*.toml (as make
                                           # verify does) and put its standard output in README
    scripts/readme_verify.py --from FILE   # use a saved standard output of such a run

The block sits between the two marker comments in README.md; nothing else is changed. A run with
a failure is not written (the README shows a passing run). tests/test_readme.py fails when the
block's format drifts from what tauctl verify prints.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
BEGIN = "<!-- begin: make verify output (scripts/readme_verify.py writes this block) -->"
END = "<!-- end: make verify output -->"


def replace_block(text: str, output: str) -> str:
    """README text with the block between the markers replaced by ``output`` in a code fence."""
    try:
        head, rest = text.split(BEGIN, 1)
        _old, tail = rest.split(END, 1)
    except ValueError:
        raise SystemExit(f"README.md: the markers {BEGIN!r} / {END!r} are missing") from None
    return f"{head}{BEGIN}\n```\n{output.rstrip()}\n```\n{END}{tail}"


def run_verify() -> str:
    scenarios = sorted(str(p.relative_to(ROOT)) for p in (ROOT / "scenarios").glob("*.toml"))
    cmd = [sys.executable, "-m", "tauctl", "verify", *scenarios, "--report", "build/verify"]
    # progress (stderr) passes through to the terminal; the table (stdout) is captured
    res = subprocess.run(cmd, cwd=ROOT, stdout=subprocess.PIPE, text=True)
    if res.returncode != 0:
        sys.stdout.write(res.stdout)
        raise SystemExit(f"tauctl verify exited {res.returncode}: README.md not updated")
    return res.stdout


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--from", dest="source", metavar="FILE", help="saved standard output")
    args = ap.parse_args(argv)
    output = Path(args.source).read_text() if args.source else run_verify()
    if "verify: " not in output or " 0 failed" not in output:
        raise SystemExit("not the output of a passing tauctl verify run: README.md not updated")
    new = replace_block(README.read_text(), output)
    tmp = README.with_name(f".{README.name}.tmp")
    tmp.write_text(new)
    tmp.replace(README)
    print(f"README.md: make verify block written ({output.count(chr(10))} lines)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
