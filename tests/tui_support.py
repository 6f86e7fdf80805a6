"""Helpers for the TUI tests: the screen as plain text, waiting on the mission state."""

from __future__ import annotations

import asyncio
import io
import re
import time
import unicodedata
from collections import deque

from rich.console import Console
from textual import events

from groundstation.mission.machine import State
from groundstation.mission.records import MissionEvent
from groundstation.tui.app import GroundStationApp


class TappedFeed(deque):
    """A link's feed that also keeps every MissionEvent the app drains from it (the runner
    is in another process: this is where the tests can see its events)."""

    def __init__(self) -> None:
        super().__init__()
        self.events: list[MissionEvent] = []

    def popleft(self):
        item = super().popleft()
        if isinstance(item, MissionEvent):
            self.events.append(item)
        return item


def screen_text(app: GroundStationApp) -> str:
    """What the terminal shows right now, as plain text (the SVG screenshot's content)."""
    width, height = app.size
    console = Console(
        width=width,
        height=height,
        file=io.StringIO(),
        force_terminal=True,
        color_system=None,
        record=True,
        legacy_windows=False,
        safe_box=False,
    )
    console.print(
        app.screen._compositor.render_update(full=True, screen_stack=app._background_screens)
    )
    return console.export_text()


def log_texts(app: GroundStationApp) -> list[str]:
    return [line.text for line in app.view.log]


async def wait_for(pilot, predicate, timeout_s: float, what: str) -> None:
    """Let the app run until `predicate()` holds; fail naming `what` and the log's tail."""
    deadline = time.monotonic() + timeout_s
    while not predicate():
        if time.monotonic() > deadline:
            tail = "\n".join(log_texts(pilot.app)[-25:])
            raise AssertionError(f"timed out after {timeout_s:g} s waiting for {what}:\n{tail}")
        await pilot.pause(0.05)


async def press(pilot, *keys: str) -> None:
    """Press `keys` one after another, each handled by the app before the next: the Key
    events `Pilot.press` sends (names as it takes them: "k", "escape", "down"), without its
    wait for the process's CPU to go idle, which an app fed a flight's records never does
    (that wait then runs out its second, twice a key)."""
    for key in keys:
        try:
            char = unicodedata.lookup(key.upper()) if len(key) > 1 else key
        except KeyError:  # "down", "up": keys without a character
            char = None
        pilot.app.post_message(events.Key(key, char))
        await pilot.pause(0.02)  # the app and its screen have handled it


async def wait_state(pilot, state: State, timeout_s: float) -> str:
    """Wait until the screen's view is in `state`; returns the screen text a frame later."""
    await wait_for(pilot, lambda: pilot.app.view.state is state, timeout_s, state.value)
    await pilot.pause(0.15)
    return screen_text(pilot.app)


async def wait_thread(event, timeout_s: float) -> bool:
    return await asyncio.to_thread(event.wait, timeout_s)


def panel(app: GroundStationApp, widget_id: str) -> str:
    """The plain text one panel shows (its whole content, even lines scrolled out of view)."""
    content = app.query_one(f"#{widget_id}").content
    return getattr(content, "plain", str(content))


# One row of the fleet table as the screen shows it (inside a full layout's box or not):
# vehicle, link age, armed, mode, battery V and %.
FLEET_ROW = re.compile(
    r"(?:^|│) +(?P<veh>[1-9]) +\d+\.\d\d (?P<armed>ARMED|disarmed) +(?P<mode>\S+) +"
    r"(?P<volts>\d+\.\d\d) +(?P<pct>\d+) "
)


def fleet_rows(lines: list[str]) -> list[re.Match]:
    """The screen lines that are whole fleet rows, top to bottom."""
    return [m for line in lines if (m := FLEET_ROW.search(line))]
