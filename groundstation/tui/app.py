"""The operator's Textual app: panels over the folded view, keys for every command.

The app is a view and a command source, nothing more: it drains the link's feed of runner
records at REFRESH_HZ, folds them into a :class:`FlightView`, redraws the panels, and turns
keys into operator commands on the link. It never talks to MAVSDK.
"""

from __future__ import annotations

import time
from collections import deque
from typing import ClassVar, Protocol

from rich.text import Text
from textual import events
from textual.app import App, ComposeResult
from textual.binding import Binding
from textual.containers import Horizontal
from textual.geometry import Size
from textual.screen import ModalScreen
from textual.widget import Widget
from textual.widgets import Footer, Static

from groundstation.fleet.config import FleetConfig, all_of
from groundstation.fly.plans import PlanChoice
from groundstation.mission.machine import AIRBORNE, KILL_CONFIRM_WINDOW_S, State
from groundstation.operator.commands import Command
from groundstation.operator.gamepad import GamepadStatus
from groundstation.planning.planfile import Plan
from groundstation.tui import render
from groundstation.tui.keys import KEYS
from groundstation.tui.layout import COMPACT_CHROME, DETAILS, Layout, plan_layout
from groundstation.tui.view import FlightView

REFRESH_HZ = 20.0
TAIL_KEYS = ("g", "up", "down")  # last in the footer: GOTO and the pickers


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
    """Mission, payload, fleet, plots, preflight, plans and event log, laid out for the
    terminal's size (:mod:`groundstation.tui.layout`); see the module doc."""

    TITLE = "multilift ground station"
    ENABLE_COMMAND_PALETTE = False  # no overlay that could hide the screen; frees the footer
    CSS = """
    Screen { layout: vertical; }
    #banner { width: 100%; display: none; content-align: center middle; text-align: center;
              text-style: bold; }
    #banner.alarm { background: red; color: white; }
    #banner.warn { background: yellow; color: black; }
    .panel { border: round $secondary; border-title-color: $text; border-title-style: bold;
             padding: 0 1; height: 100%; text-wrap: nowrap; text-overflow: ellipsis; }
    Screen.-compact .panel { border: none; border-top: round $secondary; }
    Screen.-compact #payload { margin-left: 1; }
    #mission { width: 1fr; }
    """
    # The footer lists them in this order and a narrow one cuts the last: GOTO and the
    # pickers (the plan on the ground, GOTO's waypoint in the air) go there.
    BINDINGS: ClassVar[list[Binding]] = [
        *(
            Binding(key, f"command('{cmd.value}')", label)
            for key, (cmd, label) in KEYS.items()
            if key not in TAIL_KEYS
        ),
        Binding("v", "next_detail", "details"),
        Binding("q", "quit", "quit"),
        *(Binding(key, f"command('{KEYS[key][0].value}')", KEYS[key][1]) for key in TAIL_KEYS),
    ]
    PANEL_TITLES: ClassVar[dict[str, str]] = {
        "mission": "mission",
        "payload": "payload: tracking",
        "fleet": "fleet",
        "plots": "commanded tension & power",
        "checks": "preflight",
        "plans": "plan",
        "log": "event log",
    }

    def __init__(self, link: OperatorLink, refresh_hz: float = REFRESH_HZ) -> None:
        super().__init__()
        self.link = link
        self.view = FlightView(len(link.fleet_config.vehicles) if link.fleet_config else 4)
        self._shown: dict[str, object] = {}
        self._panels: dict[str, Widget] = {}  # by id, found once: a frame queries nothing
        self.refresh_hz = refresh_hz
        self.frame_times_s: deque[float] = deque(maxlen=200)
        self.detail = DETAILS[0]  # the detail a compact layout shows (`v` cycles)
        self.layout: Layout | None = None
        self._banner_lines = 0
        self._checks_title = "preflight"
        self._checks_lines: int | None = None  # of the preflight list last drawn

    def compose(self) -> ComposeResult:
        yield Static(id="banner")
        with Horizontal(id="top"):
            yield Static(id="mission", classes="panel")
            yield Static(id="payload", classes="panel")
        yield Static(id="fleet", classes="panel")
        with Horizontal(id="details"):
            for name in DETAILS:
                yield Static(id=name, classes="panel")
        yield Static(id="log", classes="panel")
        yield Footer()

    def on_mount(self) -> None:
        self._main = self.screen
        self._panels = {w.id: w for w in self.query("Static, Horizontal, Footer") if w.id}
        self._panels["footer"] = self.query_one(Footer)
        self.relayout()
        self.call_after_refresh(self.redraw)  # once the panels have their sizes
        self.set_interval(1.0 / self.refresh_hz, self.redraw)

    def on_resize(self, event: events.Resize) -> None:
        """A new terminal size: a new layout, the same view, prompt and keys."""
        if self._panels:
            self.relayout(event.size)
            self.redraw()

    # ------------------------------------------------------------------ layout

    def relayout(self, size: Size | None = None) -> Layout:
        """Fit the panels to the terminal (`size`, else the size last laid out for) and the
        banner's lines; styles are set only when the layout changed. (On a resize the app's
        own `size` is still the old one: this handler runs before App's.)"""
        if size is None:
            size = Size(self.layout.width, self.layout.height) if self.layout else self.size
        width, height = size
        layout = plan_layout(
            width,
            height,
            self._banner_lines,
            self.view.n_vehicles,
            self.detail,
            self._detail_lines_wanted(width),
        )
        if layout != self.layout:
            self.layout = layout
            self._apply(layout)
        return layout

    def _detail_lines_wanted(self, width: int) -> int:
        """The lines the compact layout's detail would fill."""
        if self.detail == "plans":
            return len(self.link.plans) + 1
        if self.detail == "checks":
            if self._checks_lines is None:  # not drawn yet
                _, text = render.checklist(self.view, self.link.fleet_config, self.link.loaded_plan)
                self._checks_lines = len(text.plain.splitlines())
            return self._checks_lines
        return render.plot_lines_wanted(width - COMPACT_CHROME.cols)

    def _apply(self, layout: Layout) -> None:
        p = self._panels
        self._main.set_class(not layout.full, "-compact")
        p["footer"].compact = not layout.full
        for wid, rows in (
            ("banner", layout.banner_rows),
            ("top", layout.top_rows),
            ("fleet", layout.fleet_rows),
            ("details", layout.details_rows),
            ("log", layout.log_rows),
            ("footer", layout.footer_rows),
        ):
            p[wid].display = rows > 0
            p[wid].styles.height = rows
        p["payload"].display = layout.payload_outer_cols > 0
        p["payload"].styles.width = layout.payload_outer_cols
        shown = layout.shown_details
        for name in DETAILS:
            p[name].display = name in shown
        for name, cols in zip(shown, layout.detail_outer_cols, strict=False):
            p[name].styles.width = cols
        self._set_titles()

    def _set_titles(self) -> None:
        titles = dict(self.PANEL_TITLES, checks=self._checks_title)
        layout = self.layout
        if layout is not None and not layout.full:  # one detail: say what `v` shows next
            after = DETAILS[(DETAILS.index(self.detail) + 1) % len(DETAILS)]
            titles[self.detail] += f" · v: {self.PANEL_TITLES[after]}"
        for wid, title in titles.items():
            self._panels[wid].border_title = title

    # ------------------------------------------------------------------ drawing

    def redraw(self) -> None:
        """Fold what arrived since the last frame, then redraw the panels that changed.

        Panel sizes are set by the layout, so no redraw needs a layout pass (which would
        measure every Rich table again); only a banner of another height relays out. The
        panels are the ones found at mount, so a frame that fires while the app shuts down
        draws into them harmlessly."""
        feed, view, link, panels = self.link.feed, self.view, self.link, self._panels
        while feed:
            view.ingest(feed.popleft())
        layout = self.layout or self.relayout()
        level, text = render.banner(view)
        if self._changed("banner", level, text, layout.width):
            lines = render.banner_lines(text, layout.width)
            widget = panels["banner"]
            widget.set_class(level == "alarm", "alarm")
            widget.set_class(level == "warn", "warn")
            widget.update(Text("\n".join(lines)))
            if len(lines) != self._banner_lines:
                self._banner_lines = len(lines)
                layout = self.relayout()
        shown = layout.shown_details
        tick = view.last_tick
        if self._changed("tick", tick, view.state, layout):
            self._show("fleet", render.fleet_table(view, layout.fleet_cols))
            if layout.payload_cols:
                lines = layout.top_rows - layout.chrome.rows
                self._show("payload", render.payload_panel(view, layout.payload_cols, lines))
            for name, cols in zip(shown, layout.detail_cols, strict=False):
                if name == "plots":
                    self._show("plots", render.plots(view, cols, layout.details_lines))
                elif name == "checks":
                    self._draw_checks()
        status = link.gamepad_status()
        if self._changed(
            "mission", tick, view.state, status, view.last_command, link.loaded, layout
        ):
            mission = render.mission_panel(view, status, link.loaded, layout.mission_cols)
            self._show("mission", mission)
        if "plans" in shown and self._changed(
            "plans", link.selected, link.loaded, view.state, layout
        ):
            plans = render.plan_panel(
                link.plans, link.selected, link.loaded, view.state, layout.details_lines
            )
            self._show("plans", plans)
        if self._changed("log", len(view.log), view.log[-1] if view.log else None, layout):
            self._show("log", render.event_log(view, layout.log_lines))
        self.frame_times_s.append(time.monotonic())

    def _draw_checks(self) -> None:
        title, text = render.checklist(self.view, self.link.fleet_config, self.link.loaded_plan)
        self._show("checks", text)
        if title != self._checks_title:
            self._checks_title = title
            self._set_titles()
        lines = len(text.plain.splitlines())
        if lines != self._checks_lines:  # a longer list may want more rows (compact)
            self._checks_lines = lines
            self.relayout()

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
                f"KILL force-disarms {all_of(self.view.n_vehicles)} vehicles, in the air too.\n\n"
                "Press y to request the kill, any other key to cancel."
            )
        else:
            msg = (
                f"KILL requested. Press y again within {KILL_CONFIRM_WINDOW_S:g} s to "
                f"force-disarm {all_of(self.view.n_vehicles)}, any other key to cancel."
            )

        def answered(yes: bool | None) -> None:
            if not yes:
                self.link.note("keyboard", "kill cancelled")
                return
            self.link.command(Command.KILL, "keyboard")
            if first:
                self._ask_kill(first=False)

        self.push_screen(ConfirmKill(msg), answered)

    def action_next_detail(self) -> None:
        """Cycle the detail a compact layout shows: plan picker, preflight, plots."""
        self.detail = DETAILS[(DETAILS.index(self.detail) + 1) % len(DETAILS)]
        layout = self.relayout()
        self._set_titles()
        if not layout.full and layout.details_rows == 0:
            self.link.note(
                "keyboard",
                f"{self.detail}: no room at {layout.width}×"
                f"{layout.height}; a taller terminal shows it",
            )
        self.redraw()

    async def action_quit(self) -> None:
        if self.link.state in AIRBORNE or self.link.state is State.SAFETY:
            self.link.note(
                "keyboard", f"quit refused: {self.link.state.value}: land first (or KILL)", ok=False
            )
            return
        self.exit()
