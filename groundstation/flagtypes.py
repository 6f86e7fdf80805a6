"""Argument types for the subcommands' flags: a value outside its range is refused by argparse
itself, which names the flag, prints the allowed range and exits 2 before anything runs."""

from __future__ import annotations

import argparse
import math
from collections.abc import Callable


def number_in(
    lo: float, hi: float, unit: str = "", *, lo_open: bool = False
) -> Callable[[str], float]:
    """A finite number in [lo, hi] (or (lo, hi] with `lo_open`); NaN and ±inf are refused."""
    allowed = f"{'(' if lo_open else '['}{lo:g}, {hi:g}]{' ' + unit if unit else ''}"

    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            value = math.nan
        if not math.isfinite(value) or not (lo < value if lo_open else lo <= value) or value > hi:
            raise argparse.ArgumentTypeError(f"{text!r}: allowed a finite number in {allowed}")
        return value

    return parse


def integer_in(lo: int, hi: int) -> Callable[[str], int]:
    """A whole number in [lo, hi]."""

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            value = None
        if value is None or not lo <= value <= hi:
            raise argparse.ArgumentTypeError(f"{text!r}: allowed an integer in [{lo}, {hi}]")
        return value

    return parse


def integers_in(lo: int, hi: int, most: int) -> Callable[[str], tuple[int, ...]]:
    """A comma list of 1 to `most` distinct whole numbers, each in [lo, hi]."""
    one = integer_in(lo, hi)

    def parse(text: str) -> tuple[int, ...]:
        items = [p.strip() for p in text.split(",") if p.strip()]
        if not 1 <= len(items) <= most:
            raise argparse.ArgumentTypeError(
                f"{text[:60]!r}: allowed a comma list of 1 to {most} integers in [{lo}, {hi}]"
            )
        values = tuple(one(p) for p in items)
        if len(set(values)) != len(values):
            raise argparse.ArgumentTypeError(f"{text[:60]!r}: the values must be distinct")
        return values

    return parse
