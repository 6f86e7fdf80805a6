"""Keys → operator commands, the kill prompts, and the view's folding, over recorded records
(fast: no mock, no clock)."""

from __future__ import annotations

import logging
import math
import time
from collections import deque
from dataclasses import replace
from pathlib import Path

from groundstation.fleet.config import all_of, load_fleet
from groundstation.fly.assembly import FlightSpec
from groundstation.fly.logcapture import captured_logs
from groundstation.fly.plans import list_plans
from groundstation.fly.wire import SideStatus, ToSide
from groundstation.mission.machine import Event, State
from groundstation.mission.records import MissionEvent
from groundstation.operator.commands import Command
from groundstation.tui.app import ConfirmKill, GroundStationApp
from groundstation.tui.link import FlightLink
from groundstation.tui.render import allowed_now, banner
from groundstation.tui.sparkline import sparkline
from groundstation.tui.view import FlightView

from .tui_recorded import RecordedLink, recorded
from .tui_support import panel

ROOT = Path(__file__).resolve().parents[1]

SIZE = (150, 50)


async def test_every_key_sends_its_command():
    link = RecordedLink(State.GROUND)
    app = GroundStationApp(link)
    async with app.run_test(size=SIZE) as pilot:
        await pilot.press("n", "t", "f", "h", "l", "s", "g", "up", "down")
    assert link.sent == [
        (c, "keyboard")
        for c in (
            Command.NEXT,
            Command.TAKE_OFF,
            Command.FOLLOW,
            Command.HOLD,
            Command.LAND,
            Command.SAFETY,
            Command.GOTO,
            Command.PLAN_PREV,
            Command.PLAN_NEXT,
        )
    ]


async def test_kill_needs_the_prompt_twice_and_anything_else_cancels():
    link = RecordedLink(State.FOLLOW_TRAJ)
    app = GroundStationApp(link)
    async with app.run_test(size=SIZE) as pilot:
        await pilot.press("k")
        await pilot.pause()
        assert isinstance(app.screen, ConfirmKill) and link.sent == []
        await pilot.press("n")
        await pilot.pause()  # not y: cancelled, nothing sent, and n is not NEXT here
        assert not isinstance(app.screen, ConfirmKill) and link.sent == []
        await pilot.press("k", "y")
        await pilot.pause()
        assert link.sent == [(Command.KILL, "keyboard")]
        assert isinstance(app.screen, ConfirmKill) and "again" in app.screen.message
        await pilot.press("y")
        await pilot.pause()
        assert link.sent == [(Command.KILL, "keyboard")] * 2
        assert not isinstance(app.screen, ConfirmKill)
        await pilot.press("k", "y")
        await pilot.pause()
        await pilot.press("escape")
        await pilot.pause()  # requested, then the confirmation refused
        assert link.sent == [(Command.KILL, "keyboard")] * 3


async def test_quit_is_refused_in_the_air_and_allowed_on_the_ground():
    link = RecordedLink(State.SAFETY)
    app = GroundStationApp(link)
    async with app.run_test(size=SIZE) as pilot:
        await pilot.press("q")
        await pilot.pause(0.2)
        assert app.is_running and "quit refused: SAFETY" in panel(app, "log")
    ground = GroundStationApp(RecordedLink(State.GROUND))
    async with ground.run_test(size=SIZE) as pilot:
        await pilot.press("q")
        await pilot.pause(0.1)
        assert not ground.is_running


async def test_kill_prompt_and_banner_say_the_fleets_own_count():
    assert [all_of(n) for n in (2, 3, 4, 16)] == ["both", "all three", "all four", "all 16"]
    link = RecordedLink(State.FOLLOW_TRAJ)
    link.fleet_config = replace(link.fleet_config, vehicles=link.fleet_config.vehicles[:3])
    app = GroundStationApp(link)
    async with app.run_test(size=SIZE) as pilot:
        await pilot.press("k")
        await pilot.pause()
        assert "KILL force-disarms all three vehicles" in app.screen.message
        await pilot.press("y")
        await pilot.pause()
        assert "force-disarm all three," in app.screen.message
    view = FlightView(3)
    view.now_s, view.kill_requested_s = 10.0, 9.5
    assert banner(view) == ("warn", "KILL requested: confirm to force-disarm all three")


def test_view_folds_preflight_safety_and_kill():
    view = FlightView()
    for item in recorded(State.SAFETY):
        view.ingest(item)
    assert view.state is State.SAFETY
    assert list(view.preflight) == [
        "plan model",
        "parameters",
        "links",
        "disarmed",
        "health",
        "batteries",
        "payload estimate",
    ]
    assert view.preflight["parameters"].reason == "88 parameters as in the files"
    assert len(view.safety_reasons) == 1 and "vehicle2 (system 2) silent" in view.safety_reasons[0]
    level, text = banner(view)
    assert level == "alarm" and text.startswith("SAFETY") and "vehicle2" in text
    assert not view.last_tick.snapshot.vehicles[1].link_alive
    assert math.isnan(view.tension_n[0][-1]) and not math.isnan(view.tension_n[0][-30])
    assert view.spread(view.power_w)[-1] > 100.0  # 18 A … 27 A at 12 V


def test_allowed_commands_per_state():
    assert allowed_now(State.GROUND) == [Event.TAKE_OFF, Event.KILL]
    assert allowed_now(State.HOVER) == [Event.FOLLOW, Event.LAND, Event.SAFETY, Event.KILL]
    assert allowed_now(State.FOLLOW_TRAJ) == [Event.HOLD, Event.SAFETY, Event.KILL]
    assert allowed_now(State.SAFETY) == [Event.KILL]


def test_sparkline_bins_scales_and_skips_nan():
    assert sparkline([0.0, 1.0], 2, 0.0, 1.0) == "▁█"
    assert sparkline([0.0, 0.0, 1.0, 1.0], 2, 0.0, 1.0) == "▁█"  # two samples per column
    assert sparkline([math.nan, 0.5], 3, 0.0, 1.0) == "  ▅"
    assert sparkline([], 4, 0.0, 1.0) == "    "


def test_library_logs_go_to_the_feed_not_the_terminal(capfd, caplog):
    caplog.set_level(logging.INFO, logger="mavsdk")  # whatever an earlier CLI run configured
    feed: deque = deque()
    with captured_logs(feed):
        logging.getLogger("mavsdk").info("New system on: 127.0.0.1:14540 (system ID: 1)")
        logging.getLogger("groundstation.mission").info("routine")  # below the UI's level
        logging.getLogger("groundstation.fleet").warning("link slow")
    logging.getLogger("mavsdk").warning("after the UI")
    out, err = capfd.readouterr()
    assert [(line.kind, line.text) for line in feed] == [
        ("mavsdk", "info: New system on: 127.0.0.1:14540 (system ID: 1)"),
        ("groundstation.fleet", "warning: link slow"),
    ]
    assert "New system" not in out + err + caplog.text and "link slow" not in caplog.text
    assert "after the UI" in caplog.text  # outside the UI, records propagate as before


def test_lines_are_stamped_in_the_flights_time_not_this_processs():
    """A simulator's clock runs behind the wall clock on a loaded machine: the UI's own notes
    and library lines are stamped as long after the latest record's UTC as it is since that
    record came, so they fall in order among the runner's events."""
    feed: deque = deque()
    with captured_logs(feed, lambda: 7):
        logging.getLogger("mavsdk").warning("stamped by the flight's clock")
    assert [line.t_utc_ns for line in feed] == [7]

    plans = list_plans(ROOT / "missions" / "plans")
    link = FlightLink(
        FlightSpec(load_fleet(ROOT / "missions" / "fleet.toml"), log_dir="/tmp"), plans
    )
    wall_before = time.time_ns()
    assert wall_before <= link.flight_utc_ns() <= time.time_ns()  # no record yet: the wall
    event = next(r for r in recorded(State.HOVER) if isinstance(r, MissionEvent))
    hour_ago_ns = wall_before - 3600 * 10**9  # a flight clock far behind this one
    link._on_batch(SideStatus(), [replace(event, t_utc_ns=hour_ago_ns)])
    link.note("ui", "after the event")
    stamp = link.feed[-1].t_utc_ns
    assert hour_ago_ns <= stamp < hour_ago_ns + 10**9


def test_a_command_carries_when_it_was_pressed_in_the_flights_clock():
    """The runner times a kill's confirmation between the two presses: each command goes to
    the flight side with its press as the flight's time (None before the first record)."""
    plans = list_plans(ROOT / "missions" / "plans")
    link = FlightLink(
        FlightSpec(load_fleet(ROOT / "missions" / "fleet.toml"), log_dir="/tmp"), plans
    )
    link.command(Command.KILL, "keyboard", pressed_s=time.monotonic())
    assert link._commands_in.recv() == (ToSide.COMMAND, Command.KILL, "keyboard", None)
    event = next(r for r in recorded(State.HOVER) if isinstance(r, MissionEvent))
    link._on_batch(SideStatus(), [replace(event, t_mono_s=1000.0)])  # a flight clock far off
    link.command(Command.KILL, "gamepad", pressed_s=time.monotonic() - 2.0)  # 2 s ago
    kind, command, source, pressed_s = link._commands_in.recv()
    assert (kind, command, source) == (ToSide.COMMAND, Command.KILL, "gamepad")
    assert 998.0 <= pressed_s < 998.5  # 2 s before now, in the record's clock
    link.command(Command.HOLD, "keyboard")  # now
    assert 1000.0 <= link._commands_in.recv()[3] < 1000.5
