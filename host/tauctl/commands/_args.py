"""Argument helpers shared by every command: the parser class and the argparse types.

Every numeric option is parsed by one of these types, so each is checked at the edge (finite,
sign, range) with the same wording as every other tauctl input error::

    error: --duration: expected a finite number > 0 [s], got 'inf'

and exit status 2. :class:`Parser` makes negative numbers values (``--min-re -1e6``,
``--kp-range -1:3``), not options, and prints argparse's own errors in that form.

This module imports only the standard library: building the whole CLI parser stays cheap.
"""

from __future__ import annotations

import argparse
import math
import re
import sys
from collections.abc import Callable, Iterable, Sequence

__all__ = [
    "Parser",
    "number",
    "integer",
    "finite",
    "positive",
    "nonneg",
    "seconds",
    "rate_hz",
    "count",
    "numbers",
    "interval",
    "sweep",
    "regex",
    "name_value",
    "nonempty",
    "known_names",
    "renamed",
    "output",
    "MAX_SWEEP",
]

#: Largest N of a LO:HI:N sweep (a sweep point is a full analysis; more is a typo).
MAX_SWEEP = 100_000

# A dash followed by a digit, a dot, or inf/nan starts a value, never an option.
_NEGATIVE = re.compile(r"^-(\.?\d|inf|nan)", re.I)
_ARGUMENT = re.compile(r"^argument ([^:]+): ")


class Parser(argparse.ArgumentParser):
    """argparse with negative numbers as values and errors as ``error: OPTION: …`` (exit 2)."""

    def __init__(self, *args: object, **kwargs: object) -> None:
        super().__init__(*args, **kwargs)
        self._negative_number_matcher = _NEGATIVE

    def error(self, message: str) -> None:  # type: ignore[override]
        m = _ARGUMENT.match(message)
        if m:
            opts = m.group(1).split("/")
            message = f"{opts[-1] if opts[-1].startswith('--') else opts[0]}: {message[m.end():]}"
        sys.stderr.write(f"error: {message}\n(`{self.prog} --help` lists the options)\n")
        raise SystemExit(2)


def _fail(expected: str, got: object) -> argparse.ArgumentTypeError:
    return argparse.ArgumentTypeError(f"expected {expected}, got {got!r}")


def _describe(lo: float | None, hi: float | None, lo_open: bool, hi_open: bool,
              what: str, unit: str | None) -> str:
    parts = []
    if lo is not None and hi is not None and not lo_open and not hi_open:
        parts.append(f"{what} in [{lo:g}, {hi:g}]")
    else:
        parts.append(what)
        if lo is not None:
            parts.append(f"{'>' if lo_open else '>='} {lo:g}")
        if hi is not None:
            parts.append(f"{'<' if hi_open else '<='} {hi:g}")
    text = " ".join(parts) if len(parts) < 3 else f"{parts[0]} {parts[1]} and {parts[2]}"
    return text + (f" [{unit}]" if unit else "")


def number(lo: float | None = None, hi: float | None = None, *, lo_open: bool = False,
           hi_open: bool = False, unit: str | None = None) -> Callable[[str], float]:
    """A finite float within [lo, hi] (``lo_open``/``hi_open`` make a bound strict)."""
    expected = _describe(lo, hi, lo_open, hi_open, "a finite number", unit)

    def parse(text: str) -> float:
        try:
            v = float(text)
        except (TypeError, ValueError):
            raise _fail(expected, text) from None
        if (not math.isfinite(v) or (lo is not None and (v < lo or (lo_open and v == lo)))
                or (hi is not None and (v > hi or (hi_open and v == hi)))):
            raise _fail(expected, text)
        return v

    parse.__name__ = "number"
    return parse


def integer(lo: int | None = None, hi: int | None = None, *,
            unit: str | None = None) -> Callable[[str], int]:
    """An integer within [lo, hi] (decimal, or 0x… hexadecimal)."""
    expected = _describe(lo, hi, False, False, "an integer", unit)

    def parse(text: str) -> int:
        try:
            v = int(text, 0)
        except (TypeError, ValueError):
            try:  # "1e3" and "10.0" are integers a user may type
                f = float(text)
            except (TypeError, ValueError):
                raise _fail(expected, text) from None
            if not (math.isfinite(f) and f == int(f)):
                raise _fail(expected, text) from None
            v = int(f)
        if (lo is not None and v < lo) or (hi is not None and v > hi):
            raise _fail(expected, text)
        return v

    parse.__name__ = "integer"
    return parse


finite = number()
positive = number(0.0, lo_open=True)
nonneg = number(0.0)
seconds = number(0.0, lo_open=True, unit="s")
rate_hz = number(0.0, lo_open=True, unit="Hz")


def count(lo: int = 1, hi: int | None = None) -> Callable[[str], int]:
    """An integer count >= lo (and <= hi)."""
    return integer(lo, hi)


def numbers(*, lo: float | None = None, hi: float | None = None, lo_open: bool = False,
            n: int | Sequence[int] | None = None, sep: str = ",",
            unit: str | None = None) -> Callable[[str], list[float]]:
    """A list of finite numbers separated by ``sep`` (commas; ';' too), each within the bounds;
    ``n`` fixes the length (or the allowed lengths)."""
    item = _describe(lo, hi, lo_open, False, "finite numbers", unit)
    lengths = None if n is None else ((n,) if isinstance(n, int) else tuple(n))
    shape = "" if lengths is None else " (" + " or ".join(str(k) for k in lengths) + " of them)"
    expected = f"{item} separated by '{sep}'{shape}"

    def parse(text: str) -> list[float]:
        parts = [p for p in re.split(r"[,;]" if sep == "," else re.escape(sep), text)
                 if p.strip()]
        try:
            vals = [float(p) for p in parts]
        except ValueError:
            raise _fail(expected, text) from None
        bad = [v for v in vals if not math.isfinite(v) or (lo is not None and (
            v < lo or (lo_open and v == lo))) or (hi is not None and v > hi)]
        if not vals or bad or (lengths is not None and len(vals) not in lengths):
            raise _fail(expected, text)
        return vals

    parse.__name__ = "numbers"
    return parse


def interval(*, lo: float | None = None, unit: str | None = None
             ) -> Callable[[str], tuple[float, float]]:
    """``LO:HI`` with finite LO < HI (and LO >= lo)."""
    expected = "LO:HI with finite LO < HI" + (f" and LO >= {lo:g}" if lo is not None else "") + \
        (f" [{unit}]" if unit else "")

    def parse(text: str) -> tuple[float, float]:
        try:
            a, b = (float(x) for x in text.split(":"))
        except ValueError:
            raise _fail(expected, text) from None
        if not (math.isfinite(a) and math.isfinite(b) and a < b) or (lo is not None and a < lo):
            raise _fail(expected, text)
        return a, b

    parse.__name__ = "interval"
    return parse


def sweep(*, lo: float | None = None, lo_open: bool = False, max_n: int = MAX_SWEEP
          ) -> Callable[[str], tuple[float, float, int]]:
    """``LO:HI:N``: finite LO <= HI (each > lo, or >= lo), 1 <= N <= max_n points."""
    bound = "" if lo is None else f", LO {'>' if lo_open else '>='} {lo:g}"
    expected = f"LO:HI:N with finite LO <= HI{bound} and N an integer in [1, {max_n}]"

    def parse(text: str) -> tuple[float, float, int]:
        try:
            a_s, b_s, n_s = text.split(":")
            a, b = float(a_s), float(b_s)
            n = int(n_s)
        except ValueError:
            raise _fail(expected, text) from None
        ok = math.isfinite(a) and math.isfinite(b) and a <= b and 1 <= n <= max_n
        if lo is not None:
            ok = ok and (a > lo if lo_open else a >= lo)
        if not ok:
            raise _fail(expected, text)
        return a, b, n

    parse.__name__ = "sweep"
    return parse


def regex(text: str) -> str:
    """A regular expression that compiles."""
    try:
        re.compile(text)
    except re.error as exc:
        raise _fail(f"a regular expression ({exc})", text) from None
    return text


def name_value(*, lo: float | None = None) -> Callable[[str], tuple[str, float]]:
    """``NAME=VALUE`` with a non-empty NAME and a finite VALUE."""
    expected = "NAME=VALUE with a finite number VALUE" + (f" >= {lo:g}" if lo is not None else "")

    def parse(text: str) -> tuple[str, float]:
        name, sep, val = text.partition("=")
        try:
            v = float(val)
        except ValueError:
            raise _fail(expected, text) from None
        if not sep or not name.strip() or not math.isfinite(v) or (lo is not None and v < lo):
            raise _fail(expected, text)
        return name.strip(), v

    parse.__name__ = "name_value"
    return parse


def nonempty(text: str) -> str:
    """A non-empty string (names, channels, URLs)."""
    if not text.strip():
        raise _fail("a non-empty value", text)
    return text


def output(text: str) -> str:
    """An output path: non-empty (the policy of :mod:`tauctl.output` applies when written)."""
    if text == "":
        raise _fail("a file name", text)
    return text


def known_names(option: str, given: Iterable[str], known: Iterable[str],
                also: str = "") -> list[str]:
    """Check that every name in ``given`` is in ``known``; otherwise an error that lists the
    known ones (``also`` describes accepted patterns, e.g. "measured[i]")."""
    from ..errors import ScenarioError

    known = list(known)
    names = list(given)
    bad = [g for g in names if g not in known]
    if bad:
        listing = ", ".join(known) + (f", {also}" if also else "")
        raise ScenarioError(option, f"names from: {listing}", ",".join(bad))
    return names


class renamed:
    """Within the block, a BudgetError about ``field`` (an engine's name for the input that
    sets a size, e.g. "delay") is raised again under ``option``, the name the user typed."""

    def __init__(self, field: str, option: str) -> None:
        self.field, self.option = field, option

    def __enter__(self) -> renamed:
        return self

    def __exit__(self, et, exc, tb) -> bool:
        from ..errors import BudgetError

        if isinstance(exc, BudgetError) and exc.field == self.field:
            raise BudgetError(self.option, exc.expected, exc.got, need=exc.need,
                              budget=exc.budget) from exc
        return False
