"""One output policy for every file tauctl writes (docs/errors.md).

Every command that writes a user-named path goes through this module:

- A **regular file**, new or existing, is written to a hidden temporary beside it
  (``.NAME.XXXXXXXX.tmp`` in the same folder, so the final rename is atomic) and renamed over the
  target only when complete. A new file gets the permissions of the user's umask (``0666 &
  ~umask``), an existing one keeps its own. Until the rename the target is untouched; a failure,
  Ctrl-C or SIGTERM removes the temporary and leaves the target as it was.
- A **character device or FIFO** (``/dev/null``, ``/dev/stdout``, a named pipe) is written in
  place, as every Unix tool does; it is never replaced by a file. ``/dev/full`` is an error that
  names the option, and the device stays a device.
- A **directory, socket or block device** in the way is an error; nothing is written.
- ``-`` is standard output, for the options that document it; ``/dev/stdout``, ``/dev/fd/N``
  and ``/proc/self/fd/N`` are written through that descriptor (at its offset: a shell
  redirection to a file is extended, not replaced).
- The **parent folder must exist**: a missing one is an error naming it (tauctl never creates a
  chain of folders from a typo). A folder *output* (``chart --out DIR``, ``verify --report DIR``)
  is itself created when missing (its parent must exist), and removed again when the command
  fails before anything is kept in it.
- Several files of one result (a chart's CSVs and PNG, a report's pages) are written in one
  :class:`Transaction`: they all appear, or none does.

Failures are :class:`~tauctl.errors.OutputError` (also an ``OSError``) naming the option and the
path; the CLI prints them as ``error: …`` with exit status 2.

>>> from tauctl import output
>>> with output.Transaction() as tx:                          # doctest: +SKIP
...     d = tx.directory("charts", option="--out")
...     with_csv = tx.open(d / "grid.csv", option="--out")
...     with_csv.write("x,y\\n")
...     png = tx.open(d / "chart.png", option="--out", binary=True)
...     fig.savefig(png, format="png")
>>> output.write_text("cfg.json", text, option="--out")      # doctest: +SKIP
"""

from __future__ import annotations

import contextlib
import os
import re
import signal
import stat
import sys
import tempfile
import threading
from collections.abc import Iterator
from pathlib import Path
from typing import IO, Any

from .errors import OutputError

__all__ = [
    "Transaction",
    "open_output",
    "write_text",
    "write_bytes",
    "check_output",
    "output_dir",
    "new_file_mode",
    "is_stdout",
    "writes_stdout",
    "deferred_signals",
]

STDOUT = "-"
_FD_PATH = re.compile(r"^/(?:dev/(?:(stdout|stderr)|fd/(\d+))|proc/(self|\d+)/fd/(\d+))$")


def _fd_number(path: str) -> int | None:
    """The descriptor that /dev/stdout, /dev/stderr, /dev/fd/N or /proc/self/fd/N names."""
    m = _FD_PATH.match(os.path.abspath(path))
    if not m:
        return None
    std, devfd, pid, procfd = m.groups()
    if std:
        return 1 if std == "stdout" else 2
    if devfd is not None:
        return int(devfd)
    if pid == "self" or int(pid) == os.getpid():
        return int(procfd)
    return None


def writes_stdout(path: object) -> bool:
    """True when ``path`` is standard output: ``-``, /dev/stdout, /dev/fd/1, /proc/self/fd/1."""
    return is_stdout(path) or (isinstance(path, str) and _fd_number(path) == 1)


def is_stdout(path: object) -> bool:
    """True for the ``-`` that means standard output."""
    return isinstance(path, str) and path == STDOUT


def new_file_mode() -> int:
    """Permission bits of a new file for this process: ``0o666 & ~umask``."""
    try:
        with open("/proc/self/status", encoding="ascii") as fh:
            for line in fh:
                if line.startswith("Umask:"):
                    return 0o666 & ~int(line.split()[1], 8)
    except (OSError, ValueError, IndexError):
        pass
    with _UMASK_LOCK:  # os.umask can only be read by setting it
        um = os.umask(0o022)
        os.umask(um)
    return 0o666 & ~um


_UMASK_LOCK = threading.Lock()


def _strerror(exc: OSError) -> str:
    if exc.errno is not None:
        return os.strerror(exc.errno)
    return str(exc) or type(exc).__name__


def _kind(mode: int) -> str:
    if stat.S_ISDIR(mode):
        return "a directory"
    if stat.S_ISSOCK(mode):
        return "a socket"
    if stat.S_ISBLK(mode):
        return "a block device"
    return "not a regular file, character device or FIFO"


class _Target:
    """Where one output goes: a regular file (via a temporary), a device/FIFO in place, stdout."""

    def __init__(self, path: str | os.PathLike, option: str, overwrite: bool, stdout: bool,
                 exists_hint: str) -> None:
        self.option = option
        self.shown = os.fspath(path)
        self.kind = "file"
        self.fd = -1
        self.mode = 0
        self.ids: tuple[int, int] | None = None
        if stdout and is_stdout(self.shown):
            self.kind = "stdout"
            self.real = Path(STDOUT)
            return
        if self.shown == "":
            raise OutputError(option, self.shown, "expected a file name, got an empty string")
        fd = _fd_number(self.shown)
        if fd is not None:
            # /dev/stdout, /dev/fd/N, /proc/self/fd/N: this process's descriptor N, whatever it
            # points to (a pipe, a terminal, a file the shell redirected): written through it,
            # at its offset, never replaced
            self.kind = "fd"
            self.fd = fd
            self.real = Path(self.shown)
            return
        try:
            st = os.stat(self.shown)  # through symbolic links
        except (FileNotFoundError, NotADirectoryError):
            st = None
        except OSError as exc:
            raise OutputError(option, self.shown, _strerror(exc)) from exc
        if st is not None and (stat.S_ISCHR(st.st_mode) or stat.S_ISFIFO(st.st_mode)):
            self.kind = "device"
            self.real = Path(self.shown)
            return
        # a regular file is replaced where it really is (a link to it stays a link)
        self.real = Path(os.path.realpath(self.shown))
        if st is None:
            self._check_parent()
            self.mode = new_file_mode()
        elif stat.S_ISREG(st.st_mode):
            if not overwrite:
                raise OutputError(option, self.shown, f"exists{exists_hint}")
            self.mode = stat.S_IMODE(st.st_mode)
            self.ids = (st.st_uid, st.st_gid)
        else:
            raise OutputError(option, self.shown, f"is {_kind(st.st_mode)}; tauctl writes only "
                              "regular files, character devices and FIFOs")

    def _check_parent(self) -> None:
        parent = self.real.parent
        shown_parent = os.path.dirname(self.shown) or "."
        try:
            pst = os.stat(parent)
        except (FileNotFoundError, NotADirectoryError):
            raise OutputError(self.option, self.shown,
                              f"the directory {shown_parent} does not exist") from None
        except OSError as exc:
            raise OutputError(self.option, self.shown, _strerror(exc)) from exc
        if not stat.S_ISDIR(pst.st_mode):
            raise OutputError(self.option, self.shown, f"{shown_parent} is not a directory")


class _Item:
    __slots__ = ("target", "tmp", "fh", "backup", "placed")

    def __init__(self, target: _Target) -> None:
        self.target = target
        self.tmp: Path | None = None
        self.fh: Any = None
        self.backup: Path | None = None
        self.placed = False


class _Guarded:
    """A file whose write failures name the option and the path (OutputError). Closing it only
    flushes: the transaction closes (and syncs) the underlying file at commit or abort."""

    def __init__(self, raw: IO, target: _Target, own: bool) -> None:
        self._raw = raw
        self._target = target
        self._own = own
        self.closed = False

    def _fail(self, exc: OSError) -> OutputError:
        return OutputError(self._target.option, self._target.shown,
                           f"cannot write: {_strerror(exc)}")

    def write(self, data):
        try:
            return self._raw.write(data)
        except BrokenPipeError:  # the reader went away (| head): the CLI ends quietly
            raise
        except OSError as exc:
            raise self._fail(exc) from exc

    def writelines(self, lines) -> None:
        for line in lines:
            self.write(line)

    def flush(self) -> None:
        try:
            self._raw.flush()
        except BrokenPipeError:
            raise
        except OSError as exc:
            raise self._fail(exc) from exc

    def fileno(self) -> int:
        return self._raw.fileno()

    @property
    def path(self) -> str:
        """The output as the user named it (``-`` for standard output)."""
        return self._target.shown

    def writable(self) -> bool:
        return True

    def seekable(self) -> bool:
        return False

    def close(self) -> None:
        if not self.closed:
            self.flush()
            self.closed = True

    def __enter__(self) -> _Guarded:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def __getattr__(self, name: str):  # encoding, newlines, name, mode, tell ...
        return getattr(self._raw, name)

    def _finish(self, sync: bool) -> None:
        """Flush, sync a temporary to disk, and close what this transaction opened (standard
        output stays open)."""
        self.closed = True
        try:
            self._raw.flush()
            if sync:
                with contextlib.suppress(OSError):  # not every file system can (pipes, procfs)
                    os.fsync(self._raw.fileno())
            if self._own:
                self._raw.close()
        except OSError as exc:
            if self._own:
                with contextlib.suppress(OSError):
                    self._raw.close()
            raise self._fail(exc) from exc


class Transaction:
    """Files of one result, written beside their targets and renamed into place together when
    the block ends without an exception; on any exception (or :meth:`abort`) every temporary is
    removed, every folder this transaction created is removed if empty, and no target changes.

    Parameters
    ----------
    defer_signals : bool
        Hold SIGINT/SIGTERM while the renames run (they take microseconds), so an interruption
        cannot leave half of a result in place; the signal is acted upon right after.
    """

    def __init__(self, defer_signals: bool = True) -> None:
        self._items: list[_Item] = []
        self._dirs: list[Path] = []
        self._open = True
        self._defer = defer_signals

    # ------------------------------------------------------------------ building
    def __enter__(self) -> Transaction:
        return self

    def __exit__(self, et, ev, tb) -> bool:
        if et is None:
            self.commit()
        else:
            self.abort()
        return False

    def directory(self, path: str | os.PathLike, option: str) -> Path:
        """A folder output: an existing directory, or a new one (its parent must exist), created
        now and removed at :meth:`abort` if still empty. Returns the path as given."""
        self._check_open()
        p = Path(path)
        shown = os.fspath(path)
        try:
            st = os.stat(p)
        except FileNotFoundError:
            st = None
        except OSError as exc:
            raise OutputError(option, shown, _strerror(exc)) from exc
        if st is not None:
            if not stat.S_ISDIR(st.st_mode):
                raise OutputError(option, shown, "exists and is not a directory")
            return p
        parent = p.parent
        if not parent.is_dir():
            what = "does not exist" if not parent.exists() else "is not a directory"
            raise OutputError(option, shown, f"the directory {os.fspath(parent)} {what}")
        with deferred_signals(self._defer):  # no interrupt between create and register
            try:
                os.mkdir(p, 0o777)  # the umask applies
            except FileExistsError:
                if not p.is_dir():
                    raise OutputError(option, shown, "exists and is not a directory") from None
                return p
            except OSError as exc:
                raise OutputError(option, shown,
                                  f"cannot create the directory: {_strerror(exc)}") from exc
            self._dirs.append(p)
        return p

    def open(self, path: str | os.PathLike, option: str, *, binary: bool = False,
             encoding: str = "utf-8", newline: str | None = None, overwrite: bool = True,
             stdout: bool = False, exists_hint: str = "") -> IO:
        """A file to write the output ``path`` into (text unless ``binary``). ``stdout``: ``-``
        means standard output. ``overwrite=False`` refuses an existing file (the message adds
        ``exists_hint``, e.g. " (use --force to overwrite)")."""
        self._check_open()
        item = _Item(_Target(path, option, overwrite, stdout, exists_hint))
        t = item.target
        if t.kind == "stdout":
            raw: IO = getattr(sys.stdout, "buffer", sys.stdout) if binary else sys.stdout
            item.fh = _Guarded(raw, t, own=False)
        elif t.kind == "fd":
            if t.fd == 1:
                sys.stdout.flush()  # what was printed before comes first
            try:
                raw = os.fdopen(os.dup(t.fd), "wb" if binary else "w",
                                **({} if binary else {"encoding": encoding, "newline": newline}))
            except OSError as exc:
                raise OutputError(option, t.shown, f"cannot write: {_strerror(exc)}") from exc
            item.fh = _Guarded(raw, t, own=True)
        elif t.kind == "device":
            try:
                raw = open(t.real, "wb" if binary else "w",  # noqa: SIM115 (closed at commit)
                           **({} if binary else {"encoding": encoding, "newline": newline}))
            except OSError as exc:
                raise OutputError(option, t.shown, f"cannot open: {_strerror(exc)}") from exc
            item.fh = _Guarded(raw, t, own=True)
        else:
            # no interrupt between create, register and handing the descriptor to its file
            with deferred_signals(self._defer):
                fd, tmp = self._mkstemp(t)
                item.tmp = Path(tmp)
                self._items.append(item)  # from here on, abort() removes the temporary
                try:
                    raw = os.fdopen(fd, "wb" if binary else "w",
                                    **({} if binary else {"encoding": encoding,
                                                          "newline": newline}))
                except BaseException:
                    os.close(fd)
                    raise
            item.fh = _Guarded(raw, t, own=True)
            return item.fh
        self._items.append(item)
        return item.fh

    def path(self, path: str | os.PathLike, option: str, *, overwrite: bool = True,
             exists_hint: str = "") -> Path:
        """A path to hand to a library that writes by file name (the temporary beside the target,
        with the target's suffix; a device's own path). The file is renamed into place at
        commit like the others."""
        self._check_open()
        item = _Item(_Target(path, option, overwrite, False, exists_hint))
        t = item.target
        if t.kind in ("device", "fd"):
            self._items.append(item)
            return t.real
        with deferred_signals(self._defer):
            fd, tmp = self._mkstemp(t, suffix=f".tmp{t.real.suffix}")
            os.close(fd)
            item.tmp = Path(tmp)
            self._items.append(item)
        return item.tmp

    def _mkstemp(self, t: _Target, suffix: str = ".tmp") -> tuple[int, str]:
        try:
            fd, tmp = tempfile.mkstemp(prefix=f".{t.real.name}.", suffix=suffix,
                                       dir=str(t.real.parent))
        except OSError as exc:
            raise OutputError(t.option, t.shown, f"cannot create a file in "
                              f"{os.path.dirname(t.shown) or '.'}: {_strerror(exc)}") from exc
        try:
            os.fchmod(fd, t.mode)  # mkstemp creates 0600
            if t.ids is not None and os.geteuid() == 0:
                with contextlib.suppress(OSError):
                    os.fchown(fd, *t.ids)
        except OSError as exc:
            os.close(fd)
            with contextlib.suppress(OSError):
                os.unlink(tmp)
            raise OutputError(t.option, t.shown, _strerror(exc)) from exc
        return fd, tmp

    def _check_open(self) -> None:
        if not self._open:
            raise RuntimeError("the output transaction is already committed or aborted")

    # ------------------------------------------------------------------ ending
    def commit(self) -> None:
        """Close every file and rename the temporaries over their targets, all or none."""
        self._check_open()
        with deferred_signals(self._defer):
            try:
                for it in self._items:
                    if it.fh is not None:
                        it.fh._finish(sync=it.tmp is not None)
                self._place()
            except BaseException:
                self.abort()
                raise
            self._open = False

    def _place(self) -> None:
        files = [it for it in self._items if it.tmp is not None]
        several = len(files) > 1
        for it in files:
            t = it.target
            try:
                st = os.lstat(t.real)
            except FileNotFoundError:
                st = None
            except OSError as exc:
                raise OutputError(t.option, t.shown, _strerror(exc)) from exc
            if st is not None and not stat.S_ISREG(st.st_mode):
                raise OutputError(t.option, t.shown, f"became {_kind(st.st_mode)} while it was "
                                  "being written; nothing replaced")
            if st is not None and several:  # keep the old file until all are in place
                backup = Path(f"{it.tmp}.old")
                try:
                    os.link(t.real, backup)
                    it.backup = backup
                except OSError:
                    it.backup = None
        for it in files:
            t = it.target
            try:
                os.replace(it.tmp, t.real)
            except OSError as exc:
                raise OutputError(t.option, t.shown, f"cannot rename into place: "
                                  f"{_strerror(exc)}") from exc
            it.placed = True
        for it in files:
            if it.backup is not None:
                with contextlib.suppress(OSError):
                    os.unlink(it.backup)
                it.backup = None

    def abort(self) -> None:
        """Remove every temporary (and restore any target already replaced in this commit)."""
        if not self._open:
            return
        self._open = False
        with deferred_signals(self._defer):
            for it in self._items:
                if it.fh is not None and not it.fh.closed:
                    with contextlib.suppress(Exception):
                        it.fh._finish(sync=False)
                elif it.fh is not None and it.fh._own:
                    with contextlib.suppress(Exception):
                        it.fh._raw.close()
                if it.placed:
                    with contextlib.suppress(OSError):
                        if it.backup is not None:
                            os.replace(it.backup, it.target.real)
                        else:
                            os.unlink(it.target.real)
                for p in (it.tmp, it.backup):
                    if p is not None:
                        with contextlib.suppress(OSError):
                            os.unlink(p)
            for d in reversed(self._dirs):
                with contextlib.suppress(OSError):
                    os.rmdir(d)  # only when empty: never anything a user put there


@contextlib.contextmanager
def deferred_signals(enabled: bool) -> Iterator[None]:
    """Hold SIGINT, SIGTERM and SIGHUP for the block (main thread only); deliver them after.

    For the few steps that must not be cut in two by an interrupt: a temporary created and
    registered for removal, a file descriptor handed to its file object, a thread started
    (an interrupted ``Thread.start`` can leave a running thread its caller never joins)."""
    if not enabled or threading.current_thread() is not threading.main_thread():
        yield
        return
    pending: list[int] = []
    old = {}
    for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP):
        try:
            old[sig] = signal.signal(sig, lambda s, _f: pending.append(s))
        except (ValueError, OSError):
            pass
    try:
        yield
    finally:
        for sig, h in old.items():
            signal.signal(sig, h)
        for sig in pending:
            h = old.get(sig)
            if callable(h):
                h(sig, None)
            elif h == signal.SIG_DFL:
                if sig == signal.SIGINT:
                    raise KeyboardInterrupt
                signal.raise_signal(sig)


@contextlib.contextmanager
def open_output(path: str | os.PathLike, option: str, *, binary: bool = False,
                encoding: str = "utf-8", newline: str | None = None, overwrite: bool = True,
                stdout: bool = False, exists_hint: str = "") -> Iterator[IO]:
    """One output file under the policy of this module (a one-file :class:`Transaction`)."""
    with Transaction() as tx:
        yield tx.open(path, option, binary=binary, encoding=encoding, newline=newline,
                      overwrite=overwrite, stdout=stdout, exists_hint=exists_hint)


def write_text(path: str | os.PathLike, text: str, option: str, *, stdout: bool = False) -> None:
    """Write ``text`` (UTF-8) to ``path`` under the policy of this module."""
    with open_output(path, option, stdout=stdout) as fh:
        fh.write(text)


def write_bytes(path: str | os.PathLike, data: bytes, option: str, *,
                stdout: bool = False) -> None:
    """Write ``data`` to ``path`` under the policy of this module."""
    with open_output(path, option, binary=True, stdout=stdout) as fh:
        fh.write(data)


def check_output(path: str | os.PathLike, option: str, *, stdout: bool = False,
                 overwrite: bool = True, exists_hint: str = "") -> None:
    """Refuse now (before long work) an output that :func:`open_output` would refuse later:
    a missing parent folder, a directory or socket in the way, an existing file without
    ``overwrite``. Writes nothing."""
    _Target(path, option, overwrite, stdout, exists_hint)


def output_dir(path: str | os.PathLike, option: str) -> None:
    """Refuse now a folder output that :meth:`Transaction.directory` would refuse later (a file
    in the way, a missing parent). Creates nothing."""
    p = Path(path)
    shown = os.fspath(path)
    if p.exists():
        if not p.is_dir():
            raise OutputError(option, shown, "exists and is not a directory")
        return
    if not p.parent.is_dir():
        what = "does not exist" if not p.parent.exists() else "is not a directory"
        raise OutputError(option, shown, f"the directory {os.fspath(p.parent)} {what}")
