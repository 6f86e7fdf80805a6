"""The runner's side of the UI: a thread with its own event loop that owns the fleet, runs one
:class:`MissionRunner` at a time and takes operator commands from any thread.

The UI and the runner never share a loop, so drawing the screen never delays a control tick.
Everything the runner publishes goes onto :attr:`FlightSession.feed` (a deque: appends are
thread-safe) for the UI to drain. Picking another plan on the ground, or landing, starts a
fresh runner for the next flight on the same fleet.
"""

from __future__ import annotations

import asyncio
import contextlib
import threading
import time
from collections import deque

from groundstation.fleet.config import FleetConfig, with_urls
from groundstation.fleet.fleet import Fleet
from groundstation.fleet.params import apply_fleet
from groundstation.mission.flight import SETTLE_S, mock_trigger_listener
from groundstation.mission.machine import Event, State
from groundstation.mission.runner import FlightResult, MissionRunner, RunnerConfig
from groundstation.operator.commands import Command, mission_event
from groundstation.operator.gamepad import GamepadStatus, GamepadThread
from groundstation.planning.planfile import Plan, PlanError, load_plan
from groundstation.tui.plans import PlanChoice
from groundstation.tui.view import LogLine

FLIGHT_OVER_SETTLE_S = min(SETTLE_S, 1.0)  # let the last disarm or kill reach the vehicles


class FlightSession:
    """Fleet + runner in a background thread; see the module docstring.

    `mock` is a started :class:`~groundstation.mock.process.MockProcess` (or None for real
    vehicles); with it the fleet is reached on the mock's ports and the firmware parameter
    files are written first, as to freshly flashed vehicles.
    """

    def __init__(
        self,
        fleet_config: FleetConfig,
        plans: tuple[PlanChoice, ...],
        selected: int = 0,
        runner_config: RunnerConfig | None = None,
        mock=None,
    ) -> None:
        if not plans:
            raise ValueError("no plans to fly")
        self.fleet_config = fleet_config
        self.plans = plans
        self.selected = selected
        self.loaded: PlanChoice | None = None
        self.runner_config = runner_config or RunnerConfig()
        self.mock = mock
        self.feed: deque = deque()
        self.results: list[FlightResult] = []
        self.runner: MissionRunner | None = None
        self.error: BaseException | None = None
        self.gamepad: GamepadThread | None = None
        self.ready = threading.Event()  # the first runner is ticking (or the fleet failed)
        self._loop: asyncio.AbstractEventLoop | None = None
        self._stop: asyncio.Event | None = None
        self._replan: asyncio.Event | None = None
        self._takeoff_sent = False
        self._thread = threading.Thread(target=self._thread_main, name="runner", daemon=True)

    # ------------------------------------------------------------------ any thread

    @property
    def state(self) -> State:
        runner = self.runner
        return runner.state if runner is not None else State.GROUND

    @property
    def loaded_plan(self) -> Plan | None:
        runner = self.runner
        return runner.plan if runner is not None else None

    def gamepad_status(self) -> GamepadStatus:
        return self.gamepad.status if self.gamepad is not None else GamepadStatus(False)

    def start(self) -> None:
        self._thread.start()

    def stop(self, timeout_s: float = 30.0) -> None:
        if self._loop is not None and self._stop is not None:
            self._loop.call_soon_threadsafe(self._stop.set)
        self._thread.join(timeout_s)

    def command(self, command: Command, source: str) -> None:
        """An operator command from the keyboard, the gamepad or a script."""
        self._call(self._on_command, command, source)

    def gamepad_lost(self, name: str) -> None:
        """The active pad disappeared: an alarm (SAFETY while airborne, nothing on the
        ground). Reconnecting sends nothing: the operator decides what happens next."""
        self._call(self._on_gamepad_lost, name)

    def note(self, kind: str, text: str, ok: bool = True) -> None:
        self.feed.append(LogLine(time.time_ns(), kind, text, ok))

    def _call(self, fn, *args) -> None:
        if self._loop is None:
            self.note("ui", f"{fn.__name__.strip('_')}: the runner is not started", ok=False)
            return
        self._loop.call_soon_threadsafe(fn, *args)

    # ------------------------------------------------------------------ the loop thread

    def _on_command(self, command: Command, source: str) -> None:
        runner = self.runner
        if command in (Command.PLAN_PREV, Command.PLAN_NEXT):
            self._pick(+1 if command is Command.PLAN_NEXT else -1, source)
            return
        if runner is None or not runner.started.is_set():
            self.note(source, f"{command.value}: the runner is not ready yet", ok=False)
            return
        event = mission_event(command, runner.state)
        if event is None:
            self.note(source, f"{command.value}: nothing next in {runner.state.value}", ok=False)
            return
        if event is Event.TAKE_OFF and runner.state is State.GROUND:
            self._takeoff_sent = True
        runner.submit(event, source)

    def _pick(self, step: int, source: str) -> None:
        runner = self.runner
        if runner is not None and (runner.state is not State.GROUND or self._takeoff_sent):
            self.note(
                source, f"plan: fixed once the take-off is commanded ({self.state.value})", ok=False
            )
            return
        self.selected = (self.selected + step) % len(self.plans)
        self.note(source, f"plan: {self.plans[self.selected].mission} selected")
        if self._replan is not None:
            self._replan.set()

    def _on_gamepad_lost(self, name: str) -> None:
        self.note("gamepad", f"gamepad {name or '?'} lost", ok=False)
        runner = self.runner
        if runner is not None and runner.started.is_set():
            runner.submit(Event.GAMEPAD_LOST, "gamepad")

    def _thread_main(self) -> None:
        try:
            asyncio.run(self._main())
        except BaseException as exc:
            self.error = exc
            self.note("error", f"runner thread: {exc!r}", ok=False)
        finally:
            self.ready.set()

    async def _main(self) -> None:
        self._loop = asyncio.get_running_loop()
        self._stop, self._replan = asyncio.Event(), asyncio.Event()
        try:
            fleet = await self._connect()
        except Exception as exc:
            self.error = exc
            self.note("error", f"fleet: {exc}", ok=False)
            return
        try:
            while not self._stop.is_set():
                await self._one_runner(fleet)
        finally:
            with contextlib.suppress(Exception):
                fleet.close()

    async def _connect(self) -> Fleet:
        config = self.fleet_config
        if self.mock is not None:
            urls = self.mock.ports.urls()
            config = with_urls(config, urls[:-1], urls[-1])
        self.note("ui", f"connecting to {len(config.vehicles)} vehicles and the payload")
        fleet = await Fleet.connect(config)
        if self.mock is not None:
            await apply_fleet(fleet)
        await fleet.wait_for_telemetry()
        return fleet

    async def _one_runner(self, fleet: Fleet) -> None:
        """Run one runner until the flight is over, a plan is picked, or the session stops."""
        choice = self.plans[self.selected]
        try:
            plan = load_plan(choice.path)
        except PlanError as exc:
            self.note("error", str(exc), ok=False)
            self.ready.set()
            self._replan.clear()
            await _first(self._stop.wait(), self._replan.wait())
            return
        runner = MissionRunner(fleet, plan, self.runner_config)
        runner.add_listener(self.feed.append)
        if self.mock is not None:
            runner.add_listener(mock_trigger_listener(self.mock))
        self._replan.clear()
        self._takeoff_sent = False
        self.runner, self.loaded = runner, choice
        self.note("ui", f"plan {choice.mission}: {choice.describe()}")
        run = asyncio.create_task(runner.run())
        await _first(runner.started.wait(), run)
        self.ready.set()
        await _first(self._stop.wait(), self._replan.wait(), runner.flight_over.wait(), run)
        flown = runner.flight_over.is_set()
        if flown:
            await asyncio.sleep(FLIGHT_OVER_SETTLE_S)
        runner.stop()
        result = await run
        if flown:
            self.results.append(result)


async def _first(*aws) -> None:
    """Wait for the first of `aws` to finish; cancel the rest (tasks passed in are kept)."""
    tasks = [a if isinstance(a, asyncio.Task) else asyncio.ensure_future(a) for a in aws]
    _, pending = await asyncio.wait(tasks, return_when=asyncio.FIRST_COMPLETED)
    for task in pending:
        if not any(task is a for a in aws):
            task.cancel()
