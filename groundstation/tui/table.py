"""Fixed-width text tables fitted to a width: a row is never wider than the panel (so it never
wraps), and a column that does not fit is dropped from the right together with its header.

Plain text rather than Rich tables: the panels are redrawn every frame, and a Rich table
measures every cell again each time.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

from rich.cells import cell_len, set_cell_size
from rich.text import Text


@dataclass(frozen=True)
class Column:
    """One column: its header and, for each row, a cell of exactly `width` cells as (text,
    style). Columns are parted by one space."""

    header: str
    width: int
    cell: Callable[[Any], tuple[str, str]]
    align_left: bool = False

    def head(self) -> str:
        return self.header.ljust(self.width) if self.align_left else self.header.rjust(self.width)


def table_width(columns: Sequence[Column]) -> int:
    """Cells a row of `columns` takes, the parting spaces included."""
    return sum(c.width for c in columns) + max(0, len(columns) - 1)


def fit_columns(
    required: Sequence[Column], optional: Sequence[Column], width: int, reserve: int = 0
) -> tuple[Column, ...]:
    """The required columns, then the optional ones in order for as long as they fit in
    `width` and leave `reserve` cells (plus a parting space, if reserve > 0) for a free text
    after them. The first optional column that does not fit ends the list: the columns
    dropped are always the rightmost ones."""
    out = list(required)
    tail = reserve + 1 if reserve > 0 else 0
    for column in optional:
        if table_width([*out, column]) + tail > width:
            break
        out.append(column)
    return tuple(out)


def header(columns: Sequence[Column]) -> str:
    return " ".join(c.head() for c in columns)


def append_row(out: Text, columns: Sequence[Column], row: Any) -> None:
    """One row's cells, styled, onto `out` (no newline)."""
    for i, column in enumerate(columns):
        text, style = column.cell(row)
        if i:
            out.append(" ")
        out.append(text, style)


def number(value: float, width: int, fmt: str = ".2f") -> str:
    """`value` right-aligned in exactly `width` cells ("—" if not finite): with fewer decimals
    if it is too wide, as `#`s if even the integer part is, so a column never pushes the
    next one."""
    if not math.isfinite(value):
        return "—".rjust(width)
    decimals = int(fmt[1]) if fmt[:1] == "." and fmt[1:2].isdigit() else 0
    kind = fmt[2:] if fmt[:1] == "." else fmt
    text = format(value, fmt)
    while len(text) > width and decimals > 0:
        decimals -= 1
        text = format(value, f".{decimals}{kind}")
    return text.rjust(width) if len(text) <= width else "#" * width


def fit(text: str, width: int) -> str:
    """`text` cut to `width` terminal cells with a trailing … if it is longer."""
    if width <= 0:
        return ""
    return text if cell_len(text) <= width else set_cell_size(text, width - 1) + "…"
