"""Run many ``tauctl`` command lines fast, each in its own forked process, with a time limit.

Reads ``{"cases": [{"argv": [...], "cwd": ...}, ...], "timeout": S}`` as JSON on stdin and prints
one JSON result per case: exit status (or the signal that ended it, or "timeout"), stdout and
stderr. The heavy modules (numpy, scipy, matplotlib, the native library) are imported once here,
so a case costs its own work only; a forked child that hangs or crashes is reported, never
inherited. Used by tests/host/test_cli_edges.py.
"""

from __future__ import annotations

import json
import os
import select
import signal
import sys
import tempfile
import time


def _preload() -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot  # noqa: F401
    import numpy  # noqa: F401
    import scipy.linalg  # noqa: F401
    import scipy.optimize  # noqa: F401
    import tauctl.cli  # noqa: F401
    from tauctl import native

    native.load_library()


def _run_case(argv: list[str], cwd: str, timeout: float) -> dict:
    out = tempfile.TemporaryFile()
    err = tempfile.TemporaryFile()
    r, w = os.pipe()
    sys.stdout.flush()
    sys.stderr.flush()
    pid = os.fork()
    if pid == 0:  # child
        code = 70
        try:
            os.close(r)
            os.dup2(out.fileno(), 1)
            os.dup2(err.fileno(), 2)
            os.chdir(cwd)
            signal.signal(signal.SIGINT, signal.default_int_handler)
            from tauctl import cli

            code = cli.main(argv)
            sys.stdout.flush()
            sys.stderr.flush()
        except SystemExit as exc:
            code = exc.code if isinstance(exc.code, int) else 2
        except BaseException:  # a traceback on stderr is what the walk looks for
            import traceback

            traceback.print_exc()
            sys.stderr.flush()
            code = 99
        finally:
            os._exit(code)
    os.close(w)
    t0 = time.monotonic()
    status = None
    while True:
        left = timeout - (time.monotonic() - t0)
        done, st = os.waitpid(pid, os.WNOHANG)
        if done:
            status = st
            break
        if left <= 0:
            os.kill(pid, signal.SIGKILL)
            os.waitpid(pid, 0)
            break
        select.select([r], [], [], min(0.05, left))  # the pipe closes when the child exits
    os.close(r)
    res: dict = {"argv": argv, "wall_s": round(time.monotonic() - t0, 3)}
    if status is None:
        res["exit"] = "timeout"
    elif os.WIFSIGNALED(status):
        res["exit"] = f"signal {os.WTERMSIG(status)}"
    else:
        res["exit"] = os.WEXITSTATUS(status)
    for name, f in (("stdout", out), ("stderr", err)):
        f.seek(0)
        res[name] = f.read().decode(errors="replace")[-4000:]
        f.close()
    return res


def main() -> int:
    job = json.load(sys.stdin)
    os.environ.setdefault("MPLBACKEND", "Agg")
    _preload()
    results = [_run_case(c["argv"], c["cwd"], float(job.get("timeout", 120))) for c in
               job["cases"]]
    json.dump(results, sys.stdout)
    return 0


if __name__ == "__main__":
    sys.exit(main())
