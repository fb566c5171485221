"""What the subcommands' parsers share: the program's name, the blendings, and the argument
types that refuse a bad value with argparse's usage error (exit status 2)."""

from __future__ import annotations

import argparse
import math

PROG = "jaxinterp"
BLENDS = ("log", "linear", "sqrt")


def _positive_int(text: str) -> int:
    try:
        n = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not an integer: {text!r}") from None
    if n < 1:
        raise argparse.ArgumentTypeError(f"must be at least 1, got {n}")
    return n


def _face_count(text: str) -> int:
    n = _positive_int(text)
    if n < 8:
        raise argparse.ArgumentTypeError(f"must be at least 8, got {n}")
    return n


def _frame_count(text: str) -> int:
    n = _positive_int(text)
    if n < 2:
        raise argparse.ArgumentTypeError(f"must be at least 2 (use --t for one frame), got {n}")
    return n


def _float(text: str, accept, requirement: str) -> float:
    """`text` as a float that `accept`s, else an argparse error saying it `must be ...`."""
    try:
        x = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not accept(x):
        raise argparse.ArgumentTypeError(f"must be {requirement}, got {text}")
    return x


def _positive_float(text: str) -> float:
    return _float(text, lambda x: math.isfinite(x) and x > 0, "a positive number")


def _finite_float(text: str) -> float:
    return _float(text, math.isfinite, "a finite number")
