"""Exception hierarchy: every user-facing failure is a TauctlError subclass.

Each is also the matching built-in type (as python-control's ``ControlDimension(ValueError)``),
so callers that do not know tauctl can still catch ``ValueError`` or ``RuntimeError``. The CLI
prints ``error: <message>`` and exits with status 2 for any of them.
"""

__all__ = [
    "TauctlError",
    "ScenarioError",
    "ModelError",
    "QuantizationError",
    "SimulationError",
    "LinkError",
    "BudgetError",
    "OutputError",
]


class TauctlError(Exception):
    """Base class; the CLI prints ``error: <message>`` and exits with status 2."""


class FieldError(TauctlError):
    """An input named by ``field`` is not what was expected: ``<field>: expected <what>, got
    <value>`` (the value shown with ``show``: ``repr`` for what the user typed, ``str`` for an
    estimate in words)."""

    def __init__(self, field: str, expected: str, got: object = None, *, show=repr) -> None:
        self.field = field
        self.expected = expected
        self.got = got
        msg = f"{field}: expected {expected}"
        if got is not None:
            msg += f", got {show(got)}"
        super().__init__(msg)


class ScenarioError(FieldError, ValueError):
    """A scenario or input file is invalid; the message names the field and what was expected."""

    def __init__(self, field: str, expected: str, got: object = None) -> None:
        super().__init__(field, expected, got)


class ModelError(TauctlError, ValueError):
    """A model is ill-posed (singular mass matrix, mismatched sizes, negative delay, NaN, ...)."""


class QuantizationError(TauctlError, ValueError):
    """A physical gain or delay cannot be represented in the firmware format."""


class SimulationError(TauctlError, RuntimeError):
    """The native simulator failed or could not be built/loaded."""


class LinkError(TauctlError, RuntimeError):
    """LCM or CAN link failure (bad frame, missing interface, ...)."""


class BudgetError(FieldError, ValueError):
    """An analysis would need more memory than the budget (:mod:`tauctl.budget`); refused before
    anything is allocated. The message names the input that sets the size (``controller.tau``,
    ``loop.rate``, ``--count`` ...), what fits, and the estimate."""

    def __init__(
        self,
        field: str,
        expected: str,
        got: object = None,
        *,
        need: float | None = None,
        budget: int | None = None,
    ) -> None:
        self.need = need
        self.budget = budget
        super().__init__(field, expected, got, show=str)


class OutputError(TauctlError, OSError):
    """An output cannot be written where asked: a missing folder, a directory or socket in the
    way, no permission, a full disk (:mod:`tauctl.output`). Nothing is left behind; the message
    names the option and the path."""

    def __init__(self, option: str, path: str, reason: str) -> None:
        self.option = option
        self.path = path
        self.reason = reason
        super().__init__(f"{option}: {path}: {reason}")
