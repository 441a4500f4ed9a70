"""Command-line entry point: ``tauctl <command> ...``.

Each subcommand is a module in :mod:`tauctl.commands` exposing ``add_subparser(subparsers)``,
which registers a parser whose ``func`` default is called with the parsed arguments and returns
an exit status. Modules are discovered, so adding a command needs no edit here.
"""

from __future__ import annotations

import argparse
import importlib
import pkgutil
import sys

from . import __version__, commands
from .errors import TauctlError

__all__ = ["main", "build_parser"]


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="tauctl",
        description="Delay-aware controllers from the paper to the motor driver: analysis, "
        "quantization, firmware-in-the-loop simulation, verification, LCM and CAN links.",
        epilog="Every command takes --json. Errors print 'error: ...' and exit with status 2.",
    )
    parser.add_argument("--version", action="version", version=f"tauctl {__version__}")
    parser.add_argument("--debug", action="store_true", help="show tracebacks on errors")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for info in sorted(pkgutil.iter_modules(commands.__path__), key=lambda m: m.name):
        if info.name.startswith("_"):
            continue
        mod = importlib.import_module(f"{commands.__name__}.{info.name}")
        mod.add_subparser(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    try:
        return int(args.func(args) or 0)
    except TauctlError as exc:
        if args.debug:
            raise
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    sys.exit(main())
