"""The shared argparse types (tauctl.commands._args): every numeric option is checked at the edge
with the wording of every tauctl input error."""

from __future__ import annotations

import argparse

import pytest
from tauctl.commands import _args as A
from tauctl.errors import ScenarioError


def _bad(parse, text: str, message: str) -> None:
    with pytest.raises(argparse.ArgumentTypeError) as exc:
        parse(text)
    assert str(exc.value) == message


@pytest.mark.parametrize("text", ["nan", "inf", "-inf", "1e999", "", "x", "1,2"])
def test_numbers_are_finite(text):
    with pytest.raises(argparse.ArgumentTypeError, match="expected a finite number"):
        A.finite(text)


def test_number_bounds_and_units():
    assert A.seconds("0.5") == 0.5
    _bad(A.seconds, "0", "expected a finite number > 0 [s], got '0'")
    _bad(A.nonneg, "-1", "expected a finite number >= 0, got '-1'")
    band = A.number(0.0, 1.0, lo_open=True, hi_open=True)
    assert band("0.02") == 0.02
    _bad(band, "1", "expected a finite number > 0 and < 1, got '1'")
    _bad(A.number(1.0, 3.0), "4", "expected a finite number in [1, 3], got '4'")


def test_integers():
    node = A.integer(0, 63)
    assert node("63") == 63 and node("0x10") == 16 and node("1e1") == 10
    _bad(node, "64", "expected an integer in [0, 63], got '64'")
    _bad(node, "1.5", "expected an integer in [0, 63], got '1.5'")
    _bad(node, "nan", "expected an integer in [0, 63], got 'nan'")


def test_lists_intervals_and_sweeps():
    assert A.numbers()("1, 2;3") == [1.0, 2.0, 3.0]
    _bad(A.numbers(lo=0.0, lo_open=True, n=5), "1,2",
         "expected finite numbers > 0 separated by ',' (5 of them), got '1,2'")
    assert A.interval()("-1:3") == (-1.0, 3.0)
    _bad(A.interval(), "3:1", "expected LO:HI with finite LO < HI, got '3:1'")
    assert A.sweep(lo=0.0, lo_open=True)("1:1.1:11") == (1.0, 1.1, 11)
    with pytest.raises(argparse.ArgumentTypeError, match=r"N an integer in \[1, 100000\]"):
        A.sweep()("1:1.1:100000000")
    with pytest.raises(argparse.ArgumentTypeError):
        A.sweep()("1:1.1:0")


def test_regex_name_value_and_names():
    assert A.regex("TAU_.*") == "TAU_.*"
    with pytest.raises(argparse.ArgumentTypeError, match="expected a regular expression"):
        A.regex("([a-")
    assert A.name_value()("kp=1500") == ("kp", 1500.0)
    for bad in ("kp", "=1", "kp=nan", "kp=x"):
        with pytest.raises(argparse.ArgumentTypeError):
            A.name_value()(bad)
    assert A.known_names("--fields", ["a"], ["a", "b"]) == ["a"]
    with pytest.raises(ScenarioError, match=r"^--fields: expected names from: a, b, x\[i\], "
                       r"got 'c'"):
        A.known_names("--fields", ["a", "c"], ["a", "b"], also="x[i]")


def test_parser_takes_negative_numbers_as_values_and_words_errors(capsys):
    p = A.Parser(prog="t")
    p.add_argument("--min-re", type=A.finite)
    p.add_argument("--range", type=A.interval())
    ns = p.parse_args(["--min-re", "-1e6", "--range", "-1:-0.5"])
    assert ns.min_re == -1e6 and ns.range == (-1.0, -0.5)
    with pytest.raises(SystemExit) as exc:
        p.parse_args(["--min-re", "-inf"])
    assert exc.value.code == 2
    assert capsys.readouterr().err.startswith(
        "error: --min-re: expected a finite number, got '-inf'")
