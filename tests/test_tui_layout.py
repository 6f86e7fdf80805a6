"""The screen's layout for every terminal size from 80×24 to 200×60, and each panel's text
fitted to its width, over the recorded records (pure functions: no app, no clock).

What must hold at every size: the rows add up to the terminal's; the banner, the whole
mission panel, the fleet and at least four event lines are there; no table row is wider than
its panel (so none wraps); a column that does not fit is dropped from the right, header and
all, and the required ones never are."""

from __future__ import annotations

import dataclasses
import math

import pytest
from rich.cells import cell_len

from groundstation.mission.machine import State
from groundstation.operator.commands import Command
from groundstation.operator.gamepad import GamepadStatus
from groundstation.tui import render
from groundstation.tui.layout import (
    COMPACT_CHROME,
    DETAIL_MIN_LINES,
    DETAILS,
    FULL_MIN_COLS,
    FULL_MIN_ROWS,
    plan_layout,
)
from groundstation.tui.table import number
from groundstation.tui.view import FlightView, LogLine

from .tui_recorded import T0_MONO_S, T0_UTC_NS, RecordedLink, recorded

WIDTHS = range(80, 201)
HEIGHTS = range(24, 61)
FLEET_REQUIRED = ("veh", "link s", "armed", "mode", "V", "%")


def _view(phase: State) -> FlightView:
    view = FlightView()
    for item in recorded(phase):
        view.ingest(item)
    return view


def _widths(text) -> list[int]:
    return [cell_len(line) for line in text.plain.split("\n")]


@pytest.mark.parametrize("banner_lines", [0, 2, 3, 4])
def test_every_size_fills_the_terminal_and_keeps_what_matters(banner_lines):
    for width in WIDTHS:
        for height in HEIGHTS:
            for detail, wanted in (("plans", 5), ("checks", 8), ("plots", 6)):
                lay = plan_layout(width, height, banner_lines, 4, detail, wanted)
                where = f"{width}×{height}, banner {banner_lines}, {detail}"
                rows = (
                    lay.banner_rows,
                    lay.top_rows,
                    lay.fleet_rows,
                    lay.details_rows,
                    lay.log_rows,
                    lay.footer_rows,
                )
                assert sum(rows) == height, (where, lay)
                assert lay.banner_rows >= banner_lines, where
                assert lay.top_rows - lay.chrome.rows >= render.MISSION_LINES, where
                assert lay.fleet_rows == lay.chrome.rows + 1 + 4, where
                assert lay.log_lines >= render.LOG_MIN_LINES, where
                assert lay.footer_rows == 1, where
                assert lay.mission_cols >= render.MISSION_MIN_COLS, where
                assert lay.payload_cols >= render.PAYLOAD_MIN_COLS, where
                assert lay.full == (width >= FULL_MIN_COLS and height >= FULL_MIN_ROWS), where
                if lay.full:
                    assert lay.shown_details == DETAILS and sum(lay.detail_outer_cols) == width
                    assert lay.payload_cols == render.PAYLOAD_ALL_COLS, where
                    continue
                assert lay.chrome == COMPACT_CHROME, where
                spare = lay.log_lines - render.LOG_MIN_LINES  # rows the log took beyond
                if lay.details_rows:  # shown: whole, or at least DETAIL_MIN_LINES of it
                    assert lay.shown_details == (detail,), where
                    assert DETAIL_MIN_LINES <= lay.details_lines <= wanted, where
                    assert lay.details_lines == wanted or spare == 0, where
                else:  # hidden only for want of rows: they went to the log
                    assert spare - COMPACT_CHROME.rows < DETAIL_MIN_LINES, where


def test_laptop_sizes():
    """The two sizes of the issue, calm and in SAFETY: what each keeps and drops."""
    calm = plan_layout(80, 24, 0, 4, "plans", 5)
    assert not calm.full and calm.details_rows == 5 and calm.log_lines == 4
    assert calm.payload_cols == render.PAYLOAD_MIN_COLS + 4  # the error column only
    alarm = plan_layout(80, 24, 3, 4, "plans", 5)
    assert alarm.details_rows == 0 and alarm.log_lines == 6  # the plan picker gives way
    mid = plan_layout(100, 30, 2, 4, "plots", render.PLOT_PAIRED_LINES)
    assert mid.details_lines == render.PLOT_PAIRED_LINES and mid.log_lines == 6
    assert mid.payload_cols == render.PAYLOAD_ALL_COLS  # measured and reference too
    desk = plan_layout(160, 48, 2, 4, "plans", 5)
    assert desk.full and desk.banner_rows == 3 and desk.log_lines == 8


def test_a_terminal_too_small_loses_the_least_important_rows_first():
    tiny = plan_layout(60, 16, 3, 4, "plans", 5)
    assert (
        sum(
            (
                tiny.banner_rows,
                tiny.top_rows,
                tiny.fleet_rows,
                tiny.details_rows,
                tiny.log_rows,
                tiny.footer_rows,
            )
        )
        == 16
    )
    assert tiny.banner_rows == 3 and tiny.top_rows == 7 and tiny.fleet_rows == 6
    assert tiny.details_rows == 0 and tiny.footer_rows == 0 and tiny.log_rows == 0
    assert tiny.payload_outer_cols == 0  # no room beside the mission: the mission stays whole
    with pytest.raises(ValueError, match="detail: 'graphs' is not one of plans, checks, plots"):
        plan_layout(80, 24, 0, 4, "graphs", 5)


@pytest.mark.parametrize("phase", [State.GROUND, State.FOLLOW_TRAJ, State.SAFETY])
def test_fleet_rows_fit_every_width_and_columns_drop_from_the_right(phase):
    view = _view(phase)
    previous: list[str] = []
    for width in range(60, 201):
        text = render.fleet_table(view, width)
        lines = text.plain.split("\n")
        assert len(lines) == 5 and max(_widths(text)) <= width, width
        head = lines[0].split()
        names = _header_names(lines[0])
        assert names[: len(FLEET_REQUIRED)] == list(FLEET_REQUIRED), (width, head)
        assert names[-1] == "status"
        assert names[:-1][: len(previous)] == previous, "a column came back in another place"
        previous = names[:-1]
        status_at = lines[0].index("status")  # each row's status starts under its header
        for v, row in zip(view.last_tick.snapshot.vehicles, lines[1:], strict=True):
            cells = row[:status_at].split()
            assert cells[0] == str(v.cable) and f"{v.battery_voltage_v:.2f}" in cells
            assert ("ARMED" if v.armed else "disarmed") in cells
            assert row[status_at - 1] == " "
            status = row[status_at:]
            assert status == v.status_text or (
                width - status_at < render.STATUS_MIN_COLS and status.endswith("…")
            ), (width, status)
    assert previous == [*FLEET_REQUIRED, "A", "W", "N m", "E m", "D m", "sys"]


def _header_names(header: str) -> list[str]:
    """The fleet header's column names (the position's three in one column)."""
    out, words = [], header.split()
    i = 0
    while i < len(words):
        if words[i] in ("link", "N", "E", "D") and i + 1 < len(words):
            out.append(f"{words[i]} {words[i + 1]}")
            i += 2
        else:
            out.append(words[i])
            i += 1
    return out


def test_fleet_rows_fit_with_values_out_of_every_range():
    view = _view(State.FOLLOW_TRAJ)
    v = view.last_tick.snapshot.vehicles[0]
    wild = dataclasses.replace(
        v,
        heard_age_s=12345.678,
        flight_mode="POSITION_CONTROL_LONG",
        battery_voltage_v=math.nan,
        battery_current_a=-1234.5,
        battery_remaining_frac=math.inf,
        pos_ned_m=(-12345.6, 99999.0, math.nan),
        status_text="Preflight Fail: ekf2 missing data, compass 0 uncalibrated " * 3,
    )
    snapshot = dataclasses.replace(
        view.last_tick.snapshot, vehicles=(wild, *view.last_tick.snapshot.vehicles[1:])
    )
    view.last_tick = dataclasses.replace(view.last_tick, snapshot=snapshot)
    for width in range(78, 201, 7):
        lines = render.fleet_table(view, width).plain.split("\n")
        assert all(cell_len(line) <= width for line in lines), width
        assert len(lines[1]) == width and lines[1].endswith("…"), "the status is cut to fit"
        assert "POSITION_CON " in lines[1] and "—" in lines[1]
        status_at = lines[0].index("status")
        assert lines[1][status_at:].startswith("Preflight Fail")  # the columns still align


def test_a_vehicle_without_a_current_sensor_shows_none_not_minus_one_amp():
    """PX4 reports −1 A without a current sensor (SIH): the A column says "none", the W
    column and the power plot show no value, not −1 A × V as if measured."""
    view = _view(State.HOVER)
    vehicles = view.last_tick.snapshot.vehicles
    sih = dataclasses.replace(vehicles[0], battery_voltage_v=12.15, battery_current_a=-1.0)
    snapshot = dataclasses.replace(view.last_tick.snapshot, vehicles=(sih, *vehicles[1:]))
    view.last_tick = dataclasses.replace(view.last_tick, snapshot=snapshot)
    header, row = render.fleet_table(view, 200).plain.split("\n")[:2]
    names = _header_names(header)
    cells = row.split()
    at = names.index("A")
    assert cells[at] == "none" and cells[at + 1] == "—", row
    assert "-1.0" not in row and "-12" not in row
    assert math.isnan(sih.battery_power_w) and not sih.current_measured
    measured = vehicles[1]
    assert measured.current_measured and measured.battery_power_w > 0


def test_number_fills_exactly_its_width():
    for value in (0.0, -0.004, 1.5, -12.345, 123.456, -1234.5, 1e9, -1e12, math.nan, math.inf):
        for width in range(1, 10):
            for fmt in (".2f", ".1f", ".0f", ".3f"):
                text = number(value, width, fmt)
                assert len(text) == width, (value, width, fmt, text)
                if math.isfinite(value) and "#" not in text:
                    assert abs(float(text) - value) <= 0.5 + 1e-9, (value, width, text)


@pytest.mark.parametrize("phase", [State.GROUND, State.FOLLOW_TRAJ])
def test_payload_keeps_the_error_first(phase):
    view = _view(phase)
    for width in range(render.PAYLOAD_MIN_COLS, render.PAYLOAD_ALL_COLS + 5):
        for lines in range(1, render.PAYLOAD_LINES + 1):
            text = render.payload_panel(view, width, lines)
            rows = text.plain.split("\n")
            assert len(rows) == lines and max(_widths(text)) <= width, (width, lines)
            heads = rows[0].split()
            assert heads[0] == "error"
            assert ("measured" in heads) == (width >= render.PAYLOAD_MIN_COLS + 9)
            assert ("reference" in heads) == (width >= render.PAYLOAD_ALL_COLS)
            if lines >= 2:
                assert rows[1].startswith("|Δp| m")
            if lines >= 5:
                assert [r.split()[0] for r in rows[2:5]] == ["N", "E", "D"]
    full = render.payload_panel(view, render.PAYLOAD_ALL_COLS, render.PAYLOAD_LINES)
    assert "vD m/s" in full.plain and "ψ °" in full.plain and "estimate 0.02 s old" in full.plain
    if phase is State.FOLLOW_TRAJ:
        assert "0.045" in full.plain.split("\n")[1]


def test_mission_panel_fits_its_width_and_keeps_the_outcome():
    view = _view(State.FOLLOW_TRAJ)
    pad = GamepadStatus(True, "Xbox Wireless Controller", 0, Command.NEXT, T0_MONO_S + 19.0)
    plan = RecordedLink(State.GROUND).loaded
    refused = (
        "TAKE_OFF from keyboard: refused (preflight: parameters: COM_OBL_RC_ACT is 0,"
        " the file says 4; MPC_XY_VEL_MAX is 12, the file says 2)"
    )
    view.ingest(LogLine(T0_UTC_NS, "command", refused, ok=False))
    view.last_command = view.log[-1]
    for width in range(render.MISSION_MIN_COLS, 160):
        text = render.mission_panel(view, pad, plan, width)
        lines = text.plain.split("\n")
        assert len(lines) <= render.MISSION_LINES and max(_widths(text)) <= width, width
        assert lines[0].strip().startswith("FOLLOW_TRAJ")
        assert lines[1] == "allowed now: [h] HOLD  [s] SAFETY  [k] KILL"
        assert lines[2].startswith("last command: TAKE_OFF from keyboard: refused")
        assert lines[-2].startswith("plan: hardware (10.5 s) · plan t")
        assert lines[-1].startswith("gamepad: Xbox") and lines[-1].endswith("(3.0 s ago)")
    view.state = State.HOVER  # the longest list of commands
    allowed = "allowed now: [f] FOLLOW  [l] LAND  [s] SAFETY  [k] KILL"
    assert allowed in render.mission_panel(view, pad, plan, render.MISSION_MIN_COLS).plain


def test_plots_fit_and_a_short_panel_keeps_the_spreads():
    view = _view(State.FOLLOW_TRAJ)
    for width in range(render.PLOT_PAIRED_MIN_COLS, 160, 3):
        paired = render.plots(view, width, render.PLOT_PAIRED_LINES)
        lines = paired.plain.split("\n")
        assert len(lines) == render.PLOT_PAIRED_LINES and max(_widths(paired)) <= width
        assert lines[0].startswith("ΔT ") and "  ΔP " in lines[0]
        assert lines[1].startswith("T1 ") and "  P1 " in lines[1]
        tall = render.plots(view, width, render.PLOT_LINES)
        assert len(tall.plain.split("\n")) == render.PLOT_LINES and max(_widths(tall)) <= width
    assert render.plot_lines_wanted(78) == render.PLOT_PAIRED_LINES
    assert render.plot_lines_wanted(render.PLOT_PAIRED_MIN_COLS - 1) == render.PLOT_LINES


def test_plan_list_keeps_the_selected_plan_in_view():
    link = RecordedLink(State.GROUND)
    plans = link.plans * 3  # more plans than lines
    for selected in range(len(plans)):
        text = render.plan_panel(plans, selected, link.loaded, State.GROUND, 4).plain
        lines = text.split("\n")
        assert len(lines) == 4 and lines[-1].startswith("● loaded · ↑/↓")
        assert sum(line.startswith("▶") for line in lines) == 1


def test_checklist_puts_failures_first_and_counts_them_in_the_title():
    view = _view(State.FOLLOW_TRAJ)
    link = RecordedLink(State.FOLLOW_TRAJ)
    title, text = render.checklist(view, link.fleet_config, link.loaded_plan)
    assert title == "preflight: 7 ✔" and text.plain.startswith("preflight (at the last TAKE_OFF)")
    failing = dataclasses.replace(view.preflight["links"], ok=False, reason="vehicle2 silent")
    view.preflight["links"] = failing
    title, text = render.checklist(view, link.fleet_config, link.loaded_plan)
    assert title == "preflight: 6 ✔ 1 ✘"
    assert text.plain.split("\n")[1] == "✘ links: vehicle2 silent"


def test_banner_lines_wrap_to_the_width_and_keep_every_word():
    view = _view(State.SAFETY)
    _, text = render.banner(view)
    for width in range(20, 201):
        lines = render.banner_lines(text, width)
        assert all(len(line) <= width for line in lines), width
        assert " ".join(lines).split() == text.split()
    assert render.banner_lines("", 80) == []
