"""Command-line entry point: ``tauctl <command> ...``.

Each subcommand is a module in :mod:`tauctl.commands` exposing ``add_subparser(subparsers)``,
which registers a parser whose ``func`` default is called with the parsed arguments and returns
an exit status. Modules are discovered, so adding a command needs no edit here. A command
module imports only the standard library and :mod:`tauctl.commands._args` at load (numpy,
scipy, matplotlib, lcm and the native library inside its run function), so building the
parser stays cheap and ``tauctl --help`` starts at once.

Exit status (docs/errors.md): 0 ok; 1 a check failed or a run diverged; 2 bad input (an
``error: …`` line naming the option, field or file: every TauctlError, an OS error on a named
file, a numerical failure on the given inputs); 70 an internal error (``error: internal: …``,
please report it; ``--debug`` or ``TAUCTL_DEBUG=1`` shows the traceback); 130 interrupted
(Ctrl-C), 143 terminated (SIGTERM; 129 for SIGHUP); 141 standard output closed (``| head``).
Whatever fails, no partial output is left (:mod:`tauctl.output`).
"""

from __future__ import annotations

import argparse
import importlib
import os
import pkgutil
import signal
import sys

from . import __version__, commands
from .commands._args import Parser
from .errors import TauctlError

__all__ = ["main", "build_parser", "Terminated", "EXIT_OK", "EXIT_FAILED", "EXIT_USAGE",
           "EXIT_INTERNAL", "EXIT_INTERRUPTED", "EXIT_TERMINATED", "EXIT_PIPE"]

EXIT_OK, EXIT_FAILED, EXIT_USAGE, EXIT_INTERNAL = 0, 1, 2, 70
EXIT_INTERRUPTED, EXIT_PIPE, EXIT_TERMINATED = 130, 141, 143


class Terminated(KeyboardInterrupt):
    """SIGTERM (or SIGHUP), raised like Ctrl-C so that every clean-up path (temporaries
    removed, logs closed) runs; the CLI exits with 128 + the signal number (143, 129)."""

    def __init__(self, signum: int = signal.SIGTERM) -> None:
        super().__init__(signum)
        self.signum = int(signum)


def build_parser() -> argparse.ArgumentParser:
    parser = Parser(
        prog="tauctl",
        description="Delay-aware controllers from the paper to the motor driver: analysis, "
        "quantization, firmware-in-the-loop simulation, verification, LCM and CAN links.",
        epilog="Every command takes --json. Errors print 'error: ...' and exit with status 2 "
        "(docs/errors.md lists every exit status).",
    )
    parser.add_argument("--version", action="version", version=f"tauctl {__version__}")
    parser.add_argument("--debug", action="store_true",
                        help="show tracebacks on errors (also TAUCTL_DEBUG=1)")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=Parser)
    for info in sorted(pkgutil.iter_modules(commands.__path__), key=lambda m: m.name):
        if info.name.startswith("_"):
            continue
        mod = importlib.import_module(f"{commands.__name__}.{info.name}")
        mod.add_subparser(sub)
    return parser


def _on_signal(sig, _frame) -> None:
    raise Terminated(sig)


def _numeric_error(exc: BaseException) -> str | None:
    """A message for a numerical failure on the user's inputs, else None."""
    np = sys.modules.get("numpy")
    if np is not None and isinstance(exc, np.linalg.LinAlgError):
        return f"the linear algebra failed on these inputs ({exc})"
    if isinstance(exc, FloatingPointError | OverflowError | ZeroDivisionError):
        return f"the computation overflowed or divided by zero on these inputs ({exc})"
    if isinstance(exc, MemoryError) or type(exc).__name__ == "_ArrayMemoryError":
        return (f"out of memory ({exc or 'allocation failed'}); reduce the size options "
                "(--duration, --grid, --sweep, --count) or the scenario's sizes")
    return None


def _os_error(exc: OSError) -> str:
    name = exc.filename if exc.filename is not None else None
    text = exc.strerror or str(exc) or type(exc).__name__
    return f"{name}: {text}" if name is not None else text


def _quiet_stdout() -> None:
    """After a closed pipe, point stdout at /dev/null so the interpreter's final flush is quiet."""
    try:
        fd = os.open(os.devnull, os.O_WRONLY)
        os.dup2(fd, sys.stdout.fileno())
        os.close(fd)
    except (OSError, ValueError, AttributeError):
        pass


def main(argv: list[str] | None = None) -> int:
    debug = os.environ.get("TAUCTL_DEBUG", "") not in ("", "0")
    old = {}
    for sig in (signal.SIGTERM, signal.SIGHUP):
        try:
            old[sig] = signal.signal(sig, _on_signal)
        except ValueError:  # not the main thread (an embedding application): leave it alone
            pass
    try:
        return _main(argv, debug)
    finally:
        for sig, handler in old.items():
            signal.signal(sig, handler)


def _main(argv: list[str] | None, debug: bool) -> int:
    command = "tauctl"
    try:
        parser = build_parser()
        args = parser.parse_args(argv)
        debug = debug or args.debug
        if not getattr(args, "func", None):
            parser.print_help()
            return EXIT_USAGE
        command = f"tauctl {args.command}"
        return int(args.func(args) or 0)
    except SystemExit as exc:  # argparse: --help, --version (0) and usage errors (2)
        if exc.code is None or isinstance(exc.code, int):
            return int(exc.code or 0)
        _error(str(exc.code))
        return EXIT_USAGE
    except TauctlError as exc:
        if debug:
            raise
        _error(str(exc))
        return EXIT_USAGE
    except Terminated as exc:
        return 128 + exc.signum
    except KeyboardInterrupt:
        return EXIT_INTERRUPTED
    except BrokenPipeError:
        _quiet_stdout()
        return EXIT_PIPE
    except Exception as exc:
        if debug:
            raise
        if isinstance(exc, OSError):
            _error(_os_error(exc))
            return EXIT_USAGE
        if isinstance(exc, ModuleNotFoundError) and exc.name and \
                not exc.name.startswith("tauctl"):
            _error(f"{command}: needs the Python package {exc.name!r}, which is not installed "
                   "(`make setup` installs the dependencies into .venv)")
            return EXIT_USAGE
        msg = _numeric_error(exc)
        if msg is not None:
            _error(msg)
            return EXIT_USAGE
        _error(f"internal: {type(exc).__name__}: {exc}")
        _error_hint(f"this is a bug in tauctl {__version__}; please report it with the command "
                    f"line ({command} ...); run with --debug for the traceback")
        return EXIT_INTERNAL


def _error(msg: str) -> None:
    try:
        print(f"error: {msg}", file=sys.stderr, flush=True)
    except (OSError, ValueError):
        pass


def _error_hint(msg: str) -> None:
    try:
        print(f"  ({msg})", file=sys.stderr, flush=True)
    except (OSError, ValueError):
        pass


if __name__ == "__main__":
    sys.exit(main())
