"""argparse types of the command line: numbers, counts, and the value grammar's lists.

The lists and grids (``0,1,5``, ``0:10:11``) are read by :mod:`graspsim.experiments.grammar`;
:func:`values` and :func:`one_value` make its parsers argparse types, so a bad value exits 2
with one line naming the option, the value and what is allowed.
"""

from __future__ import annotations

import argparse
import math

from graspsim.errors import ConfigError
from graspsim.experiments import grammar


def number(text: str) -> float:
    """argparse type: a finite float."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"got {text!r}; allowed: a number") from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"got {text!r}; allowed: a finite number")
    return value


def percent(text: str) -> float:
    """argparse type: one noise level in percent of full scale (:data:`grammar.NOISE_LEVELS`)."""
    return one_value(grammar.NOISE_LEVELS)(text)


def natural(text: str) -> int:
    """argparse type: an integer >= 0."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"got {text!r}; allowed: an integer >= 0") from None
    if value < 0:
        raise argparse.ArgumentTypeError(f"got {text!r}; allowed: an integer >= 0")
    return value

def positive_int(text: str) -> int:
    value = natural(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"got {text!r}; allowed: an integer >= 1")
    return value


def positive_float(text: str) -> float:
    """argparse type: a finite number > 0."""
    value = number(text)
    if not value > 0:
        raise argparse.ArgumentTypeError(f"got {text!r}; allowed: a number > 0")
    return value


def values(axis: grammar.Axis):
    """argparse type: the values of ``axis`` in any form of :mod:`graspsim.experiments.grammar`."""

    def parse(text: str) -> tuple[float, ...]:
        try:
            return grammar.parse_values(text, "", axis)
        except ConfigError as exc:
            raise argparse.ArgumentTypeError(f"got {text!r}; {exc.allowed}") from None

    parse.__name__ = axis.what  # argparse names the type in its messages
    return parse


def one_value(axis: grammar.Axis):
    """argparse type: exactly one value of ``axis``, in the grammar's forms (``5``, ``5:5:1``)."""

    def parse(text: str) -> float:
        try:
            return grammar.parse_one(text, "", axis)
        except ConfigError as exc:
            raise argparse.ArgumentTypeError(f"got {text!r}; {exc.allowed}") from None

    parse.__name__ = axis.what
    return parse
