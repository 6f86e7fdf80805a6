"""Text sparklines: a series of numbers as one line of block characters."""

from __future__ import annotations

import math
from collections.abc import Sequence

BLOCKS = "▁▂▃▄▅▆▇█"


def sparkline(values: Sequence[float], width: int, lo: float, hi: float) -> str:
    """The last values binned into `width` columns (mean per bin), scaled to [lo, hi].

    NaN samples are skipped; a bin with none is a blank. Right-aligned: the newest sample is
    the last column.
    """
    n = len(values)
    if width <= 0:
        return ""
    per_bin = max(1, math.ceil(n / width))
    columns = []
    stop = n
    while stop > 0 and len(columns) < width:
        chunk = [v for v in values[max(0, stop - per_bin) : stop] if v == v]
        columns.append(_block(sum(chunk) / len(chunk), lo, hi) if chunk else " ")
        stop -= per_bin
    return "".join(reversed(columns)).rjust(width)


def _block(value: float, lo: float, hi: float) -> str:
    if hi <= lo:
        return BLOCKS[0]
    frac = min(1.0, max(0.0, (value - lo) / (hi - lo)))
    return BLOCKS[min(len(BLOCKS) - 1, int(frac * len(BLOCKS)))]
