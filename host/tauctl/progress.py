"""Progress for long work, on standard error: a tqdm bar on a terminal, plain lines elsewhere.

Standard output stays the command's result (its table or its JSON); progress never mixes in.
"""

from __future__ import annotations

import sys

__all__ = ["progress_bar", "progress_line", "on_terminal"]


def on_terminal() -> bool:
    """True when standard error is a terminal (where a bar can redraw itself in place)."""
    try:
        return sys.stderr.isatty()
    except (AttributeError, ValueError):  # replaced or closed stream
        return False


def progress_bar(
    total: int,
    enabled: bool,
    desc: str,
    unit: str = "pt",
    intro: str | None = None,
    eta: bool = True,
):
    """A tqdm bar on stderr when ``enabled`` and stderr is a terminal, else None (callers guard
    ``bar.update``). Enabled with no terminal (a log, a pipe), one line says what the work is,
    so that a long wait is never silent and a log gets no carriage-return redraws (``intro``;
    by default ``desc: total unit …``). ``eta=False`` drops the rate and the time left, for
    items of very unequal length."""
    if not enabled:
        return None
    if not on_terminal():
        progress_line(intro if intro is not None else f"{desc}: {total} {unit} …")
        return None
    from tqdm import tqdm

    fmt = None if eta else "{desc}: {percentage:3.0f}%|{bar}| {n_fmt}/{total_fmt} [{elapsed}{postfix}]"  # noqa: E501
    return tqdm(total=total, desc=desc, unit=unit, leave=False, file=sys.stderr, bar_format=fmt)


def progress_line(text: str, bar=None) -> None:
    """One line of progress on stderr, printed above ``bar`` (if any) without breaking it."""
    if bar is not None:
        bar.write(text, file=sys.stderr)
    else:
        print(text, file=sys.stderr, flush=True)
