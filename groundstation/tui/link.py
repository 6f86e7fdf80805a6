"""The UI's end of the flight: the flight side (:mod:`groundstation.fly.side`) in a
child process, mirrored here as the app's :class:`~groundstation.tui.app.OperatorLink`.

A receiver thread puts the child's batches of records on :attr:`FlightLink.feed` (for the
app to drain) and keeps the mirrored state (mission state, plan selection, results) current;
commands go to the child over a pipe. If the child dies, a :class:`SideDown` goes on the feed:
the app shows it as an alarm for the rest of the session.
"""

from __future__ import annotations

import multiprocessing as mp
import threading
import time
from collections import deque
from dataclasses import replace
from pathlib import Path

from groundstation.fly.assembly import FlightSpec
from groundstation.fly.plans import PlanChoice
from groundstation.fly.side import SideSpec, side_main
from groundstation.fly.wire import FlightOver, LogLine, SideStatus, ToSide, receive_batches
from groundstation.mission.machine import State
from groundstation.mission.records import MissionEvent, TickRecord
from groundstation.mission.result import FlightResult
from groundstation.operator.commands import Command
from groundstation.operator.gamepad import GamepadStatus, GamepadThread
from groundstation.planning.planfile import Plan, PlanError, load_plan
from groundstation.tui.view import SideDown


class FlightLink:
    """Starts and mirrors the flight side; see the module docstring.

    The flight side assembles `flight` (its target: a running mock, or a mock or PX4 SITL
    vehicles it starts and owns, or the fleet file's vehicles) and flies the `plans`, the
    `selected` one first; `output_path` takes the child's stdout and stderr (where the UI
    owns the terminal).
    """

    def __init__(
        self,
        flight: FlightSpec,
        plans: tuple[PlanChoice, ...],
        selected: int = 0,
        output_path: str | Path | None = None,
    ) -> None:
        if not plans:
            raise ValueError("no plans to fly")
        self.fleet_config = flight.fleet_config
        self.plans = plans
        self.selected = selected
        self.loaded: PlanChoice | None = None
        self.state = State.GROUND
        self.runner_started = False  # the runner of `loaded` is ticking and takes commands
        self.results: list[FlightResult] = []
        self.log_paths: list[Path] = []
        self.error: str | None = None
        self.feed: deque = deque()
        self.gamepad: GamepadThread | None = None
        self.ready = threading.Event()  # the first runner is ticking (or the side failed)
        output = str(output_path) if output_path is not None else None
        self._spec = SideSpec(flight, tuple(plans), selected, output)
        self._plan_cache: tuple[PlanChoice, Plan | None] | None = None
        # the latest record's time: (flight s, flight UTC ns, monotonic s when it came)
        self._flight_time: tuple[float, int, float] | None = None
        self._send_lock = threading.Lock()
        self._stopping = False
        ctx = mp.get_context("spawn")  # a fresh interpreter: no Textual, no pygame, no threads
        self._commands_in, self._commands = ctx.Pipe(duplex=False)
        self._records, self._records_out = ctx.Pipe(duplex=False)
        self.process = ctx.Process(
            target=side_main,
            args=(self._spec, self._commands_in, self._records_out),
            name="flight-side",
            daemon=True,  # at exit multiprocessing sends SIGTERM: SAFETY if airborne, joined
        )
        self._receiver = threading.Thread(target=self._receive, name="records", daemon=True)

    # ------------------------------------------------------------------ OperatorLink

    @property
    def loaded_plan(self) -> Plan | None:
        choice = self.loaded
        if choice is None:
            return None
        if self._plan_cache is None or self._plan_cache[0] != choice:
            try:
                plan = load_plan(choice.path)
            except PlanError:
                plan = None  # the flight side says why in the log
            self._plan_cache = (choice, plan)
        return self._plan_cache[1]

    def gamepad_status(self) -> GamepadStatus:
        """The pad's status, its last press timed in the flight's clock (a simulator's may
        not be this process's monotonic clock): as long before the latest record's time as
        it was pressed before that record came."""
        if self.gamepad is None:
            return GamepadStatus(False)
        status = self.gamepad.status
        if status.last_command_s is None or self._flight_time is None:
            return status
        return replace(status, last_command_s=self._flight_s_at(status.last_command_s))

    def _flight_s_at(self, monotonic_s: float) -> float | None:
        """A moment of this process's monotonic clock in the flight's clock: as long before
        (or after) the latest record's time as it was before that record came."""
        if self._flight_time is None:
            return None
        flight_s, _, came_s = self._flight_time
        return flight_s - (came_s - monotonic_s)

    def flight_utc_ns(self) -> int:
        """Now, as the flight's UTC (a simulator's clock may not be this process's): as long
        after the latest record's UTC as it is since that record came (any thread)."""
        if self._flight_time is None:
            return time.time_ns()
        _, utc_ns, came_s = self._flight_time
        return utc_ns + round((time.monotonic() - came_s) * 1e9)

    def command(self, command: Command, source: str, pressed_s: float | None = None) -> None:
        """An operator command from the keyboard or the gamepad (any thread), pressed at
        `pressed_s` on this process's monotonic clock (now if None). It carries that moment
        in the flight's clock: the runner times a kill's confirmation between the operator's
        two presses, not between their arrivals (under load the trip spent the window)."""
        at_s = time.monotonic() if pressed_s is None else pressed_s
        self._send((ToSide.COMMAND, command, source, self._flight_s_at(at_s)))

    def gamepad_lost(self, name: str) -> None:
        """The active pad disappeared: SAFETY while airborne (the runner's GAMEPAD_LOST),
        nothing on the ground. Reconnecting sends nothing: the operator decides."""
        self._send((ToSide.GAMEPAD_LOST, name))

    def note(self, kind: str, text: str, ok: bool = True) -> None:
        self.feed.append(LogLine(self.flight_utc_ns(), kind, text, ok))

    @property
    def exitcode(self) -> int | None:
        """The flight side's exit code once it has ended (negative: killed by a signal)."""
        return self.process.exitcode

    # ------------------------------------------------------------------ life

    def start(self) -> None:
        self.process.start()
        self._commands_in.close()  # the child holds these ends now: EOF reaches each side
        self._records_out.close()
        self._receiver.start()

    def stop(self, timeout_s: float = 60.0) -> None:
        """End the session: the flight side stops (after SAFETY, if airborne) and exits."""
        self._stopping = True
        self._send((ToSide.STOP,), quiet=True)
        self.process.join(timeout_s)
        if self.process.is_alive():  # it did not land in time: PX4's failsafes from here
            self.process.kill()
            self.process.join(5)
        self._receiver.join(5)
        self._commands.close()
        self._records.close()

    def _send(self, msg: tuple, quiet: bool = False) -> None:
        with self._send_lock:
            try:
                self._commands.send(msg)
            except (OSError, ValueError):
                if not quiet:
                    self.note("ui", f"{msg[0]}: the flight side is gone", ok=False)

    def _receive(self) -> None:
        receive_batches(self._records, self._on_batch)
        if not self._stopping:  # (stopping, `stop` joins the process)
            self.process.join(10)
            why = self.error or "no error reported"
            text = f"the flight side exited (code {self.exitcode}): {why}"
            self.feed.append(SideDown(self.flight_utc_ns(), text))
        self.ready.set()

    def _on_batch(self, status: SideStatus, batch: list) -> None:
        for item in batch:
            if isinstance(item, FlightOver):
                self.results.append(item.result)
                if item.log_path is not None:
                    self.log_paths.append(Path(item.log_path))
            else:
                self.feed.append(item)
                if isinstance(item, TickRecord):
                    snap = item.snapshot
                    self._flight_time = (snap.t_mono_s, snap.t_utc_ns, time.monotonic())
                elif isinstance(item, MissionEvent):
                    self._flight_time = (item.t_mono_s, item.t_utc_ns, time.monotonic())
        self.state = status.state
        self.selected = status.selected
        self.loaded = self.plans[status.loaded] if status.loaded is not None else None
        self.runner_started = status.runner_started
        self.error = status.error
        if status.runner_started or status.error is not None:
            self.ready.set()
