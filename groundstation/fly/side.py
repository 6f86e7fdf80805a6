"""The flight side of `groundstation fly`: a child process that owns the fleet, runs one
:class:`MissionRunner` at a time, records every flight, and talks to the UI over two pipes.

The UI (Textual, the gamepad) runs in the parent process (:mod:`groundstation.tui.link`), so
drawing the screen never holds the GIL the control loop needs. Records go to the UI in
batches (:mod:`groundstation.fly.wire`); commands come back. Picking another plan on the
ground, or landing, starts a fresh runner for the next flight on the same fleet. The
vehicles, the fleet, the live view and the logs are the session's
:class:`~groundstation.fly.assembly.Flight`, assembled as `fly --headless` assembles its own.

The operator must never be lost silently: if the UI's pipe closes (the parent died) or the
UI asks to stop, the flight side ends the session — on the ground at once, in the air by
SAFETY (hold, descend, disarm) and only then. SIGTERM does the same; SIGINT and SIGHUP (a
Ctrl-C or a closed terminal reaching the whole process group) are ignored: the pipe decides.
"""

from __future__ import annotations

import asyncio
import contextlib
import os
import signal
import sys
import threading
import traceback
from dataclasses import dataclass
from datetime import datetime
from multiprocessing.connection import Connection
from pathlib import Path

from groundstation.fleet.fleet import Fleet
from groundstation.flightlog.recorder import RecorderError
from groundstation.fly.assembly import Flight, FlightSpec
from groundstation.fly.logcapture import captured_logs
from groundstation.fly.plans import PlanChoice
from groundstation.fly.target import SitlRequest
from groundstation.fly.wire import BatchSender, FlightOver, LogLine, SideStatus, ToSide
from groundstation.mission.flight import FLIGHT_OVER_SETTLE_S
from groundstation.mission.machine import AIRBORNE, Event, State
from groundstation.mission.recording import FlightLogListener
from groundstation.mission.records import EventKind, MissionEvent
from groundstation.mission.runner import MissionRunner
from groundstation.operator.commands import Command, mission_event
from groundstation.planning.planfile import PlanError, load_plan

LINK_SOURCE = "ui-link"  # the source of the SAFETY sent when the operator's UI is gone


@dataclass(frozen=True)
class SideSpec:
    """Everything the child needs (pickled to it at spawn): the flight to assemble, the
    plans the operator can pick and the one picked, and where the child's stdout and stderr
    go (the UI owns the terminal)."""

    flight: FlightSpec
    plans: tuple[PlanChoice, ...]
    selected: int = 0
    output_path: str | None = None


def side_main(spec: SideSpec, commands: Connection, records: Connection) -> None:
    """The child process's entry point."""
    for sig in (signal.SIGINT, signal.SIGHUP):
        signal.signal(sig, signal.SIG_IGN)
    if spec.output_path is not None:
        Path(spec.output_path).parent.mkdir(parents=True, exist_ok=True)
        fd = os.open(spec.output_path, os.O_WRONLY | os.O_CREAT | os.O_APPEND, 0o644)
        os.dup2(fd, 1)
        os.dup2(fd, 2)
        os.close(fd)
    side = FlightSide(spec, records)
    try:
        asyncio.run(side.main(commands))
    except BaseException as exc:
        side.error = f"flight side: {exc!r}"
        side.note("error", side.error, ok=False)
        traceback.print_exc()
    finally:
        side.sender.close()
        sys.stdout.flush()


class FlightSide:
    """Fleet + runner on this process's event loop; see the module docstring."""

    def __init__(self, spec: SideSpec, records: Connection) -> None:
        if not spec.plans:
            raise ValueError("no plans to fly")
        self.spec = spec
        self.selected = spec.selected
        self.loaded: int | None = None
        self.runner: MissionRunner | None = None
        self.error: str | None = None
        self.sender = BatchSender(records, self._status, self._pipe_broken)
        self._loop: asyncio.AbstractEventLoop | None = None
        self._stop = asyncio.Event()
        self._plan_picked = asyncio.Event()  # another plan was picked: a runner for it
        self._ending = False  # the operator is gone or asked to stop: no new runner
        self._takeoff_sent = False
        self._goto_pick = 0  # index into the runner's GOTO waypoints
        self._log: FlightLogListener | None = None
        self._log_close = None
        self._log_path: str | None = None
        # the vehicles, the fleet, the live view and the logs; its clock stamps every line
        self.flight = Flight(spec.flight, self)

    # ------------------------------------------------------------------ any thread

    def _status(self) -> SideStatus:
        runner = self.runner
        return SideStatus(
            runner.state if runner is not None else State.GROUND,
            self.selected,
            self.loaded,
            runner is not None and runner.started.is_set(),
            self.error,
        )

    def note(self, kind: str, text: str, ok: bool = True) -> None:
        self.sender.append(LogLine(self.utc_ns(), kind, text, ok))

    def utc_ns(self) -> int:
        """Now, as the flight's UTC (any thread)."""
        return self.flight.clock.utc_ns()

    def mock_starting(self, faults: tuple[str, ...]) -> None:
        with_faults = f" with faults {', '.join(faults)}" if faults else ""
        self.note("ui", f"starting the SITL mock{with_faults}")

    def sitl_starting(self, vehicles: int, spawn: str, run_dir: Path) -> None:
        self.note("ui", f"starting {vehicles} PX4 SITL vehicles ({spawn}) in {run_dir}")

    def sitl_up(self, fleet_path: Path) -> None:
        self.note("ui", f"PX4 SITL up: fleet file {fleet_path}")

    def _pipe_broken(self) -> None:
        if self._loop is not None:
            why = "the operator's UI is gone (record pipe broke)"  # as the command pipe says it
            self._loop.call_soon_threadsafe(self._end, why)

    def _read_commands(self, conn: Connection) -> None:
        """The command pipe's reader thread: every message onto the loop; EOF ends it all."""
        loop = self._loop
        while True:
            try:
                msg = conn.recv()
            except (EOFError, OSError):
                loop.call_soon_threadsafe(self._end, "the operator's UI is gone (pipe closed)")
                return
            loop.call_soon_threadsafe(self._dispatch, msg)
            if msg[0] == ToSide.STOP:
                return

    # ------------------------------------------------------------------ the loop

    def _dispatch(self, msg: tuple) -> None:
        kind = msg[0]
        if kind == ToSide.COMMAND:
            self._on_command(*msg[1:])
        elif kind == ToSide.GAMEPAD_LOST:
            self._on_gamepad_lost(msg[1])
        elif kind == ToSide.STOP:
            self._end("the operator ended the session")

    def _end(self, why: str) -> None:
        """No operator from now on: on the ground stop now; in the air SAFETY, and the
        session ends once the runner reports the flight over (landed and disarmed)."""
        if self._ending:
            return
        self._ending = True
        _trace(f"session ending: {why}")
        runner = self.runner
        if runner is not None and (runner.state in AIRBORNE or runner.state is State.SAFETY):
            self._safety(runner, why)
        else:
            self._stop.set()

    def _safety(self, runner: MissionRunner, why: str) -> None:
        now = runner.clock.now_s()
        alarm = MissionEvent(
            now,
            runner.clock.utc_ns(now),
            EventKind.ALARM,
            runner.state,
            f"{why}: SAFETY",
            ok=False,
            source=LINK_SOURCE,
        )
        self.sender.append(alarm)
        if self._log is not None:
            self._log(alarm)
        runner.submit(Event.SAFETY, LINK_SOURCE)

    def _on_command(self, command: Command, source: str, pressed_s: float | None) -> None:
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
        if event in (Event.TAKE_OFF, Event.KILL) and self._log is None:
            self._open_log(runner)  # this runner flies (or is killed): record it
        if event is Event.TAKE_OFF and runner.state is State.GROUND:
            self._takeoff_sent = True
        waypoint = None
        if event is Event.GOTO and runner.goto_targets:
            waypoint = runner.goto_targets[self._goto_pick % len(runner.goto_targets)]
        runner.submit(event, source, waypoint, pressed_s)

    def _pick(self, step: int, source: str) -> None:
        """On the ground the plan to fly; once the take-off is commanded, GOTO's waypoint."""
        runner = self.runner
        if runner is not None and (runner.state is not State.GROUND or self._takeoff_sent):
            targets = runner.goto_targets
            if not targets:
                state = runner.state.value
                self.note(
                    source,
                    f"plan: fixed once the take-off is commanded ({state}); "
                    "no GOTO waypoints (re-planning off)",
                    ok=False,
                )
                return
            self._goto_pick = (self._goto_pick + step) % len(targets)
            self.note(source, f"GOTO waypoint: {targets[self._goto_pick]} (GOTO in HOVER)")
            return
        self.selected = (self.selected + step) % len(self.spec.plans)
        self.note(source, f"plan: {self.spec.plans[self.selected].mission} selected")
        self._plan_picked.set()

    def _on_gamepad_lost(self, name: str) -> None:
        self.note("gamepad", f"gamepad {name or '?'} lost", ok=False)
        runner = self.runner
        if runner is not None and runner.started.is_set():
            runner.submit(Event.GAMEPAD_LOST, "gamepad")

    def _open_log(self, runner: MissionRunner) -> None:
        choice = self.spec.plans[self.loaded]
        try:
            recorder, self._log = self.flight.open_log(runner.plan, choice.path, runner.fleet)
        except OSError as exc:
            self.note("error", f"flight log: {exc}: this flight is NOT recorded", ok=False)
            return
        self._log_close, self._log_path = recorder.close, str(recorder.path)
        runner.watch_recorder(recorder)  # before the take-off: its preflight checks the space
        self.note("ui", f"flight log: {recorder.path}")

    def _record(self, record) -> None:
        if self._log is not None:
            self._log(record)

    def _close_log(self) -> str | None:
        path, close = self._log_path, self._log_close
        self._log = self._log_close = self._log_path = None
        if close is not None:
            try:
                close()
            except RecorderError as exc:  # names the log
                self.note("error", str(exc), ok=False)
            except Exception as exc:
                self.note("error", f"flight log {path}: {exc}", ok=False)
        return path

    async def main(self, commands: Connection) -> None:
        self._loop = asyncio.get_running_loop()
        with contextlib.suppress(NotImplementedError):
            self._loop.add_signal_handler(signal.SIGTERM, self._end, "SIGTERM")
        self.sender.start()
        threading.Thread(
            target=self._read_commands, args=(commands,), name="commands", daemon=True
        ).start()
        with captured_logs(self.sender, self.utc_ns), self.flight:
            try:
                await asyncio.to_thread(self.flight.start_vehicles)
            except (RuntimeError, OSError) as exc:
                what = "PX4 SITL" if isinstance(self.spec.flight.target, SitlRequest) else "mock"
                self.error = f"{what}: {exc}"
                self.note("error", self.error, ok=False)
                return
            try:
                live = self.flight.serve_live()
            except OSError as exc:
                self.error = str(exc)
                self.note("error", self.error, ok=False)
                return
            if live is not None:
                self.note("ui", f"Foxglove live view: {live.url} (while a flight records)")
            connecting = asyncio.create_task(self._connect())
            await _first(connecting, self._stop.wait())
            if not connecting.done():  # the session ended before the fleet answered
                connecting.cancel()
                with contextlib.suppress(asyncio.CancelledError, Exception):
                    await connecting
                return
            try:
                fleet = connecting.result()
            except Exception as exc:
                self.error = f"fleet: {exc}"
                self.note("error", self.error, ok=False)
                return
            try:
                while not self._stop.is_set() and not self._ending:
                    await self._one_runner(fleet)
            finally:
                _trace("runners done; closing the fleet")
                self.flight.close_fleet()
                _trace("fleet closed")
        _trace("done (a mock this side started is stopped)")

    async def _connect(self) -> Fleet:
        vehicles = self.flight.vehicles.config.vehicles
        self.note("ui", f"connecting to {len(vehicles)} vehicles and the payload")
        return await self.flight.connect()

    async def _one_runner(self, fleet: Fleet) -> None:
        """Run one runner until the flight is over, a plan is picked, or the session ends."""
        index = self.selected
        choice = self.spec.plans[index]
        try:
            plan = load_plan(choice.path)
        except PlanError as exc:
            self.note("error", str(exc), ok=False)
            self._plan_picked.clear()
            await _first(self._stop.wait(), self._plan_picked.wait())
            return
        runner = MissionRunner(fleet, plan, self.spec.flight.runner_config)
        runner.add_listener(self.sender.append)
        runner.add_listener(self._record)
        for listener in self.flight.listeners():
            runner.add_listener(listener)
        self._plan_picked.clear()
        self._takeoff_sent = False
        self.runner, self.loaded = runner, index
        self.note("ui", f"plan {choice.mission}: {choice.describe()}")
        run = asyncio.create_task(runner.run())
        await _first(runner.started.wait(), run)
        await _first(self._stop.wait(), self._plan_picked.wait(), runner.flight_over.wait(), run)
        took_off = runner.state in AIRBORNE or runner.state is State.SAFETY
        if self._ending and took_off and not runner.flight_over.is_set() and not run.done():
            self._safety(runner, "the session ended during the take-off")  # raced the end
            await _first(runner.flight_over.wait(), run)
        flown = runner.flight_over.is_set()
        if flown:
            await asyncio.sleep(FLIGHT_OVER_SETTLE_S)
        runner.stop()
        result = await run
        self.runner = None  # not started, from the UI's view, until the next one ticks
        path = self._close_log()
        if flown:
            self.sender.append(FlightOver(result, path))


def _trace(text: str) -> None:
    """A line on this side's own output (`flight_side.out` under `groundstation fly`)."""
    print(f"{datetime.now().isoformat(timespec='milliseconds')} flight side: {text}", flush=True)


async def _first(*aws) -> None:
    """Wait for the first of `aws` to finish; cancel the rest (tasks passed in are kept)."""
    tasks = [a if isinstance(a, asyncio.Task) else asyncio.ensure_future(a) for a in aws]
    _, pending = await asyncio.wait(tasks, return_when=asyncio.FIRST_COMPLETED)
    for task in pending:
        if not any(task is a for a in aws):
            task.cancel()
