"""Resizing the terminal during a recorded flight: the records arrive phase by phase (GROUND,
FOLLOW_TRAJ, SAFETY) while the terminal goes 160×48 → 100×30 → 80×24 and back up. At every
size the banner, the mission state with the commands allowed and the last command's outcome,
the four fleet rows (each on one line), the latest events and the tracking error are on
screen; the columns that do not fit are gone with their headers; and nothing the app holds
is lost to a resize: the folded view, the detail the operator chose, an open kill prompt and
the keys it takes."""

from __future__ import annotations

from groundstation.mission.machine import State
from groundstation.operator.commands import Command
from groundstation.operator.gamepad import GamepadStatus
from groundstation.tui.app import ConfirmKill, GroundStationApp
from groundstation.tui.layout import DETAILS
from groundstation.tui.render import LOG_MIN_LINES

from .tui_recorded import T0_MONO_S, RecordedLink, flight
from .tui_support import fleet_rows, press, screen_text, wait_for

SIZES = [(160, 48), (100, 30), (80, 24), (100, 30), (160, 48)]
PAD = GamepadStatus(True, "Xbox Wireless Controller", 0, Command.NEXT, T0_MONO_S + 19.0)
ALLOWED = {
    State.GROUND: "allowed now: [t] TAKE_OFF  [k] KILL",
    State.FOLLOW_TRAJ: "allowed now: [h] HOLD  [s] SAFETY  [k] KILL",
    State.SAFETY: "allowed now: [k] KILL",
}
# The optional fleet columns each width keeps (the required ones are always there).
COLUMNS = {80: ("A", "W"), 100: ("A", "W", "N m"), 160: ("A", "W", "N m", "sys")}


async def _resize(pilot, app: GroundStationApp, width: int, height: int) -> list[str]:
    """Resize, wait until the panels have the new layout's sizes, return the screen's lines."""
    await pilot.resize_terminal(width, height)
    await wait_for(pilot, lambda: _laid_out(app, width, height), 5, f"the {width}×{height} layout")
    return screen_text(app).split("\n")


def _laid_out(app: GroundStationApp, width: int, height: int) -> bool:
    lay = app.layout
    if (
        lay is None
        or (lay.width, lay.height) != (width, height)
        or app.screen.size
        != (
            width,
            height,
        )
    ):
        return False
    return all(
        app.query_one(f"#{wid}").outer_size == (width, rows)
        for wid, rows in (("fleet", lay.fleet_rows), ("log", lay.log_rows), ("top", lay.top_rows))
    )


def _assert_screen(app: GroundStationApp, phase: State, lines: list[str], size) -> None:
    width, height = size
    where = f"{phase.value} at {width}×{height}"
    text = "\n".join(lines)
    assert len(lines) >= height and all(len(line) <= width for line in lines), where
    if phase is State.SAFETY:
        assert "SAFETY — holding, then descending and disarming" in lines[0], where
        assert "vehicle2 (system 2) silent" in text, where
    assert f" {phase.value} " in text and ALLOWED[phase] in text, where
    if phase is not State.GROUND:
        assert "last command: FOLLOW from gamepad: move → FOLLOW_TRAJ" in text, where
    # The fleet: its header with exactly the columns that fit, four rows of one line each.
    (head,) = [line for line in lines if "link s" in line and "status" in line]
    for column in ("veh", "armed", "mode", " V ", " % "):
        assert column in head, (where, column)
    for column in ("A", "W", "N m", "sys"):
        assert (f" {column} " in head) == (column in COLUMNS[width]), (where, column)
    vehicles = app.view.last_tick.snapshot.vehicles
    rows = fleet_rows(lines)
    assert [int(m["veh"]) for m in rows] == [1, 2, 3, 4], where
    for m, v in zip(rows, vehicles, strict=True):
        assert float(m["volts"]) == round(v.battery_voltage_v, 2), where
        assert int(m["pct"]) == round(v.battery_remaining_frac * 100), where
        assert (m["armed"] == "ARMED") == v.armed, where
    if phase is not State.GROUND:  # the status, at the row's end, is on the row's line
        assert sum(m.string.rstrip(" │").endswith("Takeoff detected") for m in rows) == 4
    # The latest events, newest last, each on a line of its own.
    at = []
    for entry in list(app.view.log)[-LOG_MIN_LINES:]:
        start = f"{entry.kind:<10} {entry.text[:30]}"
        found = [i for i, line in enumerate(lines) if start in line]
        assert found, (where, start)
        at.append(found[-1])
    assert at == sorted(at), where
    # The tracking error.
    (error,) = [line for line in lines if "|Δp| m" in line]
    assert ("0.045" in error) == (phase is State.FOLLOW_TRAJ), (where, error)


async def test_resizing_in_flight_keeps_state_focus_and_what_matters_on_screen():
    link = RecordedLink(State.GROUND, PAD)
    link.feed.clear()
    app = GroundStationApp(link)
    async with app.run_test(size=SIZES[0]) as pilot:
        await press(pilot, "v")  # the operator picks the preflight as the compact detail
        assert app.detail == "checks"
        view = app.view
        for phase, records in flight():
            link.state = phase
            link.feed.extend(records)
            await wait_for(pilot, lambda p=phase: view.state is p and not link.feed, 5, phase)
            ticks, log_lines = view.ticks, len(view.log)
            for size in SIZES:
                lines = await _resize(pilot, app, *size)
                _assert_screen(app, phase, lines, size)
                assert app.view is view and (view.ticks, len(view.log)) == (ticks, log_lines)
                assert app.detail == "checks"
                details = app.layout.shown_details
                if app.layout.full:
                    assert details == DETAILS, size
                elif size == (80, 24) and phase is State.SAFETY:
                    assert details == (), size  # the banner took the detail's rows
                else:
                    assert details == ("checks",), (phase, size)
                assert ("preflight: " in "\n".join(lines)) == bool(details), (phase, size)
            if phase is State.FOLLOW_TRAJ:
                await _kill_prompt_survives_resizes(pilot, app, link)


async def _kill_prompt_survives_resizes(pilot, app: GroundStationApp, link) -> None:
    await press(pilot, "k")
    await wait_for(pilot, lambda: isinstance(app.screen, ConfirmKill), 5, "the kill prompt")
    await pilot.resize_terminal(80, 24)
    await wait_for(pilot, lambda: _laid_out(app, 80, 24), 5, "80 columns")
    assert "KILL force-disarms all four" in screen_text(app)
    await press(pilot, "y")  # the prompt still has the keys
    await wait_for(pilot, lambda: link.sent == [(Command.KILL, "keyboard")], 5, "a kill")
    await wait_for(pilot, lambda: isinstance(app.screen, ConfirmKill), 5, "the second prompt")
    await pilot.resize_terminal(160, 48)
    await wait_for(pilot, lambda: _laid_out(app, 160, 48), 5, "160 columns")
    assert "Press y again" in screen_text(app)
    await press(pilot, "escape")
    await wait_for(pilot, lambda: not isinstance(app.screen, ConfirmKill), 5, "no prompt")
    assert link.sent == [(Command.KILL, "keyboard")]
    await wait_for(pilot, lambda: "kill cancelled" in [e.text for e in app.view.log], 5, "note")
    await press(pilot, "n")  # and the main screen has them again
    await wait_for(pilot, lambda: link.sent[-1] == (Command.NEXT, "keyboard"), 5, "NEXT")
