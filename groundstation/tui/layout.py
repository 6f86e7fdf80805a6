"""Where each panel of the operator's screen goes for one terminal size: a pure function of
the size, so every size can be checked without drawing anything.

Two arrangements, the panels top to bottom in the order of what matters in the air: the
alarm banner, the mission state (the payload's tracking error beside it), the fleet, the
"details" (plots, preflight, plan picker), the event log, the footer's keys.

- **Full** (at least FULL_MIN_COLS × FULL_MIN_ROWS, a desk monitor): every panel at once, in
  rounded boxes, the three details side by side.
- **Compact** (anything smaller: a field laptop's 80×24 or 100×30): panels with only a top
  rule (one row of chrome, not two), one detail at a time (the operator cycles them with a
  key), shown only where the rows left over keep at least DETAIL_MIN_LINES of it.

Rows go to the panels in priority order, each taking what it asks for or what is left, so
a terminal too short for everything loses the least important rows first (the details,
then the footer, then the event log beyond its minimum). Widths are content widths (inside
border and padding), the widths the panels' texts are fitted to.
"""

from __future__ import annotations

from dataclasses import dataclass

from groundstation.tui.render import (
    LOG_MIN_LINES,
    MISSION_LINES,
    MISSION_MIN_COLS,
    PAYLOAD_ALL_COLS,
    PAYLOAD_LINES,
    PAYLOAD_MIN_COLS,
    PLOT_LINES,
)

FULL_MIN_COLS = 140
FULL_MIN_ROWS = 44
FULL_BANNER_MIN_ROWS = 3  # a calm frame around the banner's lines when there is room
DETAIL_MIN_LINES = 3  # a detail panel with less than this is not worth its rows
DETAILS = ("plans", "checks", "plots")  # the order `v` cycles them in compact


@dataclass(frozen=True)
class Chrome:
    """Rows and columns a panel's border and padding take."""

    rows: int
    cols: int


FULL_CHROME = Chrome(rows=2, cols=4)  # rounded box, padding 0 1
COMPACT_CHROME = Chrome(rows=1, cols=2)  # top rule only, padding 0 1
PANEL_GAP_COLS = 1  # between mission and payload in compact (no side borders to part them)


@dataclass(frozen=True)
class Layout:
    """Rows (outer, chrome included) and content widths of every panel; 0 rows is hidden.

    `detail` is the detail shown in compact (all three are shown in full)."""

    width: int
    height: int
    full: bool
    chrome: Chrome
    banner_rows: int
    top_rows: int
    mission_cols: int
    payload_outer_cols: int  # 0: no room for the payload beside the mission
    payload_cols: int
    fleet_rows: int
    fleet_cols: int
    details_rows: int
    detail: str
    detail_outer_cols: tuple[int, ...]  # per shown detail, left to right
    detail_cols: tuple[int, ...]
    log_rows: int
    log_cols: int
    footer_rows: int

    @property
    def shown_details(self) -> tuple[str, ...]:
        if self.details_rows == 0:
            return ()
        return DETAILS if self.full else (self.detail,)

    @property
    def log_lines(self) -> int:
        return max(0, self.log_rows - self.chrome.rows)

    @property
    def details_lines(self) -> int:
        return max(0, self.details_rows - self.chrome.rows)


def plan_layout(
    width: int, height: int, banner_lines: int, n_vehicles: int, detail: str, detail_lines: int
) -> Layout:
    """The layout for a `width`×`height` terminal, a banner of `banner_lines` lines (0: calm)
    and `n_vehicles` fleet rows; in compact the `detail` panel asks for `detail_lines`."""
    if detail not in DETAILS:
        raise ValueError(f"detail: {detail!r} is not one of {', '.join(DETAILS)}")
    if width >= FULL_MIN_COLS and height >= FULL_MIN_ROWS:
        full = _layout(width, height, banner_lines, n_vehicles, detail, detail_lines, True)
        if full.log_lines >= LOG_MIN_LINES and full.details_rows > 0:
            return full
    return _layout(width, height, banner_lines, n_vehicles, detail, detail_lines, False)


def _layout(
    width: int,
    height: int,
    banner_lines: int,
    n_vehicles: int,
    detail: str,
    detail_lines: int,
    full: bool,
) -> Layout:
    chrome = FULL_CHROME if full else COMPACT_CHROME
    left = height

    def take(rows: int) -> int:
        nonlocal left
        got = max(0, min(rows, left))
        left -= got
        return got

    if banner_lines > 0 and full:
        banner_lines = max(banner_lines, FULL_BANNER_MIN_ROWS)
    banner = take(banner_lines)
    top = take(chrome.rows + (PAYLOAD_LINES if full else MISSION_LINES))
    fleet = take(chrome.rows + 1 + n_vehicles)
    log_min = take(chrome.rows + LOG_MIN_LINES)
    footer = take(1)
    if full:
        details = take(chrome.rows + PLOT_LINES)
    else:
        wanted = min(max(detail_lines, 0), left - chrome.rows)
        details = take(chrome.rows + wanted) if wanted >= DETAIL_MIN_LINES else 0
    log = log_min + take(left)

    payload_outer = _payload_outer_cols(width, full, chrome)
    mission_outer = width - payload_outer - (0 if full or payload_outer == 0 else PANEL_GAP_COLS)
    if full:
        third = width // 3
        detail_outer = (third, third, width - 2 * third)
    else:
        detail_outer = (width,)
    return Layout(
        width=width,
        height=height,
        full=full,
        chrome=chrome,
        banner_rows=banner,
        top_rows=top,
        mission_cols=max(0, mission_outer - chrome.cols),
        payload_outer_cols=payload_outer,
        payload_cols=max(0, payload_outer - chrome.cols),
        fleet_rows=fleet,
        fleet_cols=max(0, width - chrome.cols),
        details_rows=details,
        detail=detail,
        detail_outer_cols=detail_outer,
        detail_cols=tuple(max(0, c - chrome.cols) for c in detail_outer),
        log_rows=log,
        log_cols=max(0, width - chrome.cols),
        footer_rows=footer,
    )


def _payload_outer_cols(width: int, full: bool, chrome: Chrome) -> int:
    """As many of the payload's columns as leave the mission its minimum width; 0 if not
    even the error column fits."""
    gap = 0 if full else PANEL_GAP_COLS
    room = width - (MISSION_MIN_COLS + chrome.cols) - gap - chrome.cols
    cols = min(PAYLOAD_ALL_COLS, room)
    return cols + chrome.cols if cols >= PAYLOAD_MIN_COLS else 0
