"""Readiness handshakes for tests that start processes: wait for a line, never for a time.

:class:`Lines` reads a stream (a child's stdout or stderr) in a thread and lets a test wait
until a line that satisfies a predicate has arrived. Every wait has a deadline, and a deadline
that passes is a failure that says what was awaited and what arrived, not a silent skip.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable


class Lines:
    def __init__(self, stream) -> None:
        self.lines: list[str] = []
        self._cv = threading.Condition()
        self._done = False
        self._t = threading.Thread(target=self._read, args=(stream,), daemon=True)
        self._t.start()

    def _read(self, stream) -> None:
        for raw in iter(stream.readline, ""):
            with self._cv:
                self.lines.append(raw.rstrip("\n"))
                self._cv.notify_all()
        with self._cv:
            self._done = True
            self._cv.notify_all()

    def wait(self, pred: Callable[[str], bool] | str, timeout: float = 60.0) -> str:
        """The first line (from the start) for which ``pred`` holds (a string: equality)."""
        test = (lambda s: s == pred) if isinstance(pred, str) else pred
        end = time.monotonic() + timeout
        seen = 0
        with self._cv:
            while True:
                for line in self.lines[seen:]:
                    if test(line):
                        return line
                seen = len(self.lines)
                left = end - time.monotonic()
                if self._done or left <= 0:
                    raise AssertionError(f"no line {pred!r} within {timeout} s "
                                         f"(stream {'closed' if self._done else 'open'}); got: "
                                         f"{self.lines[-10:]}")
                self._cv.wait(left)

    def text(self) -> str:
        self._t.join(10)
        with self._cv:
            return "\n".join(self.lines)


def wait_until(cond: Callable[[], bool], timeout: float, what: str, poll=None) -> None:
    """Call ``poll()`` (e.g. one bounded LCM handle) until ``cond()``; fail after ``timeout``."""
    end = time.monotonic() + timeout
    while not cond():
        if time.monotonic() > end:
            raise AssertionError(f"timed out after {timeout} s waiting for {what}")
        if poll is not None:
            poll()
        else:
            time.sleep(0.01)
