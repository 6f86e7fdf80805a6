"""The operator's Textual app: panels over the folded view, keys for every command.

The app is a view and a command source, nothing more: it drains the link's feed of runner
records at REFRESH_HZ, folds them into a :class:`FlightView`, redraws the panels, and turns
keys into operator commands on the link. It never talks to MAVSDK.
"""

from __future__ import annotations

import time
from collections import deque
from typing import ClassVar, Protocol

from textual.app import App, ComposeResult
from textual.binding import Binding
from textual.containers import Horizontal
from textual.screen import ModalScreen
from textual.widgets import Footer, Static

from groundstation.fleet.config import FleetConfig
from groundstation.mission.machine import AIRBORNE, KILL_CONFIRM_WINDOW_S, State
from groundstation.operator.commands import Command
from groundstation.operator.gamepad import GamepadStatus
from groundstation.planning.planfile import Plan
from groundstation.tui import render
from groundstation.tui.keys import KEYS
from groundstation.tui.plans import PlanChoice
from groundstation.tui.view import FlightView

REFRESH_HZ = 20.0
PLOT_MIN_WIDTH = 10


class OperatorLink(Protocol):
    """What the app needs from the flight side (a :class:`~groundstation.tui.link.FlightLink`
    in flight; recorded records in the tests)."""

    feed: deque
    plans: tuple[PlanChoice, ...]
    selected: int
    loaded: PlanChoice | None
    fleet_config: FleetConfig | None

    @property
    def state(self) -> State: ...

    @property
    def loaded_plan(self) -> Plan | None: ...

    def gamepad_status(self) -> GamepadStatus: ...

    def command(self, command: Command, source: str) -> None: ...

    def note(self, kind: str, text: str, ok: bool = True) -> None: ...


class ConfirmKill(ModalScreen[bool]):
    """Asks before a kill: `y` confirms, any other key cancels."""

    DEFAULT_CSS = """
    ConfirmKill { align: center middle; }
    ConfirmKill > Static { width: 64; padding: 1 2; border: heavy red; background: $panel; }
    """

    def __init__(self, message: str) -> None:
        super().__init__()
        self.message = message

    def compose(self) -> ComposeResult:
        yield Static(self.message)

    def on_key(self, event) -> None:
        event.stop()
        event.prevent_default()  # no other binding fires while the prompt is open
        self.dismiss(event.key == "y")


class GroundStationApp(App):
    """Fleet, payload, mission, plan, plots, preflight and event log; see the module doc."""

    TITLE = "multilift ground station"
    CSS = """
    Screen { layout: vertical; }
    #banner { width: 100%; height: 3; display: none; content-align: center middle;
              text-style: bold; }
    #banner.alarm { display: block; background: red; color: white; }
    #banner.warn { display: block; background: yellow; color: black; }
    .panel { border: round $secondary; padding: 0 1; }
    #fleet { height: 7; }
    #row1 { height: 14; }
    #row2 { height: 13; }
    #row1 > Static, #row2 > Static { height: 100%; }
    #payload { width: 1fr; }
    #mission { width: 2fr; }
    #plots { width: 1fr; }
    #checks { width: 1fr; }
    #row3 { height: 1fr; }
    #plans { width: 54; height: 1fr; }
    #log { width: 1fr; height: 1fr; }
    #plans, #log, #fleet { text-wrap: nowrap; text-overflow: ellipsis; }
    """
    BINDINGS: ClassVar[list[Binding]] = [
        *(Binding(key, f"command('{cmd.value}')", label) for key, (cmd, label) in KEYS.items()),
        Binding("q", "quit", "quit"),
    ]

    def __init__(self, link: OperatorLink, refresh_hz: float = REFRESH_HZ) -> None:
        super().__init__()
        self.link = link
        self.view = FlightView(len(link.fleet_config.vehicles) if link.fleet_config else 4)
        self._shown: dict[str, object] = {}
        self._panels: dict[str, Static] = {}  # by id, found once: a frame queries nothing
        self.refresh_hz = refresh_hz
        self.frame_times_s: deque[float] = deque(maxlen=200)

    def compose(self) -> ComposeResult:
        yield Static(id="banner")
        yield Static(id="fleet", classes="panel")
        with Horizontal(id="row1"):
            yield Static(id="payload", classes="panel")
            yield Static(id="mission", classes="panel")
        with Horizontal(id="row2"):
            yield Static(id="plots", classes="panel")
            yield Static(id="checks", classes="panel")
        with Horizontal(id="row3"):
            yield Static(id="plans", classes="panel")
            yield Static(id="log", classes="panel")
        yield Footer()

    def on_mount(self) -> None:
        titles = {
            "fleet": "fleet",
            "payload": "payload: state vs reference",
            "mission": "mission",
            "plots": "commanded tension & power",
            "checks": "preflight",
            "plans": "plan",
            "log": "event log",
        }
        self._panels = {w.id: w for w in self.query(Static) if w.id is not None}
        for wid, title in titles.items():
            self._panels[wid].border_title = title
        self._panels["fleet"].styles.height = self.view.n_vehicles + 3
        self.call_after_refresh(self.redraw)  # once the panels have their sizes
        self.set_interval(1.0 / self.refresh_hz, self.redraw)

    # ------------------------------------------------------------------ drawing

    def redraw(self) -> None:
        """Fold what arrived since the last frame, then redraw the panels that changed.

        Panel sizes are fixed by the CSS, so no redraw needs a layout pass (which would
        measure every Rich table again). The panels are the ones found at mount, so a frame
        that fires while the app shuts down draws into them harmlessly."""
        feed, view, link, panels = self.link.feed, self.view, self.link, self._panels
        while feed:
            view.ingest(feed.popleft())
        level, text = render.banner(view)
        if self._changed("banner", level, text):
            widget = panels["banner"]
            widget.set_class(level == "alarm", "alarm")
            widget.set_class(level == "warn", "warn")
            widget.update(text)
        tick = view.last_tick
        plots = panels["plots"]
        if self._changed("tick", tick, view.state, plots.size):
            self._show("fleet", render.fleet_table(view))
            self._show("payload", render.payload_panel(view))
            width = max(PLOT_MIN_WIDTH, plots.size.width - 20)
            plots.update(render.plots(view, width), layout=False)
            self._show("checks", render.checklist(view, link.fleet_config, link.loaded_plan))
        status = link.gamepad_status()
        if self._changed("mission", tick, view.state, status, view.last_command):
            self._show("mission", render.mission_panel(view, status))
        if self._changed("plans", link.selected, link.loaded, view.state):
            plans = render.plan_panel(link.plans, link.selected, link.loaded, view.state)
            self._show("plans", plans)
        log = panels["log"]
        if self._changed("log", len(view.log), view.log[-1] if view.log else None, log.size):
            log.update(render.event_log(view, max(1, log.size.height)), layout=False)
        self.frame_times_s.append(time.monotonic())

    def _changed(self, panel: str, *key: object) -> bool:
        """True (and remember `key`) if the inputs of `panel` differ from the last frame's."""
        if self._shown.get(panel) == key:
            return False
        self._shown[panel] = key
        return True

    def _show(self, panel: str, renderable) -> None:
        self._panels[panel].update(renderable, layout=False)

    @property
    def measured_refresh_hz(self) -> float:
        """Frames per second over the last frames drawn."""
        t = self.frame_times_s
        return (len(t) - 1) / (t[-1] - t[0]) if len(t) > 2 and t[-1] > t[0] else 0.0

    # ------------------------------------------------------------------ commands

    def action_command(self, name: str) -> None:
        command = Command(name)
        if command is Command.KILL:
            self._ask_kill(first=True)
            return
        self.link.command(command, "keyboard")

    def _ask_kill(self, first: bool) -> None:
        if first:
            msg = (
                "KILL force-disarms all four vehicles, in the air too.\n\n"
                "Press y to request the kill, any other key to cancel."
            )
        else:
            msg = (
                f"KILL requested. Press y again within {KILL_CONFIRM_WINDOW_S:g} s to "
                "force-disarm all four, any other key to cancel."
            )

        def answered(yes: bool | None) -> None:
            if not yes:
                self.link.note("keyboard", "kill cancelled")
                return
            self.link.command(Command.KILL, "keyboard")
            if first:
                self._ask_kill(first=False)

        self.push_screen(ConfirmKill(msg), answered)

    async def action_quit(self) -> None:
        if self.link.state in AIRBORNE or self.link.state is State.SAFETY:
            self.link.note(
                "keyboard", f"quit refused: {self.link.state.value}: land first (or KILL)", ok=False
            )
            return
        self.exit()
