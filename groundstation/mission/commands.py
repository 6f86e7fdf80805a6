"""Operator commands on their way to the machine: queued from any thread, applied at the
next tick, each with an outcome (done, refused or cancelled, said as a COMMAND event).

A TAKE_OFF on the ground first runs its preflight beside the loop; SAFETY, LAND, KILL or a
lost gamepad calls it off, and so does a stop (then no take-off follows, even if the
preflight answers late). GOTO and FOLLOW in HOVER ask the re-planning first. Commands that
come once the runner has stopped are refused.
"""

from __future__ import annotations

import asyncio
from collections.abc import Callable
from typing import NamedTuple

from groundstation.fleet.snapshot import FleetSnapshot
from groundstation.flightlog.recorder import FlightRecorder
from groundstation.mission.machine import Action, Conditions, Event, State, Verdict
from groundstation.mission.phases import PhaseContext
from groundstation.mission.preflight import run_preflight
from groundstation.mission.records import EventKind
from groundstation.mission.replans import Replans
from groundstation.mission.result import FlightBook

# Operator commands (and the lost gamepad) that, on the ground, call off a TAKE_OFF still
# in its preflight.
CALL_OFF_TAKE_OFF = frozenset({Event.SAFETY, Event.LAND, Event.KILL, Event.GAMEPAD_LOST})
STOPPED_IN_PREFLIGHT = "the runner stopped during the preflight"


class QueuedCommand(NamedTuple):
    """A command waiting for the next tick."""

    event: Event
    source: str
    waypoint: str | None  # GOTO's waypoint
    pressed_s: float | None  # when the operator made it, on the runner's clock


class Commands:
    """The command queue and what each command does before (or instead of) the machine;
    `state()` is the machine's state, `finish(ok, reason)` ends the flight."""

    def __init__(
        self,
        ctx: PhaseContext,
        replans: Replans,
        book: FlightBook,
        state: Callable[[], State],
        finish: Callable[[bool, str], object],
    ) -> None:
        self.ctx = ctx
        self.replans = replans
        self.book = book
        self.recorder: FlightRecorder | None = None  # its free space is a preflight check
        self._state = state
        self._finish = finish
        self._loop: asyncio.AbstractEventLoop | None = None
        self._queue: asyncio.Queue[QueuedCommand] = asyncio.Queue()
        self.stopping = False  # stop() was called: nothing new starts
        self._closed = False  # the last tick has run: everything is refused
        self._preflight: asyncio.Task | None = None
        self._call_off_reason = ""

    def bind(self, loop: asyncio.AbstractEventLoop) -> None:
        """The loop the runner ticks on: commands from other threads are queued through it."""
        self._loop = loop

    def submit(
        self,
        event: Event,
        source: str,
        waypoint: str | None = None,
        pressed_s: float | None = None,
    ) -> None:
        """Queue a command for the next tick; safe to call from any thread."""
        if self._loop is None:
            raise RuntimeError("the runner is not running")
        try:
            on_loop = asyncio.get_running_loop() is self._loop
        except RuntimeError:  # another thread, no loop of its own
            on_loop = False
        command = QueuedCommand(event, source, waypoint, pressed_s)
        if on_loop:  # queued now: the next tick (and next_tick()) sees it
            self.accept(command)
        else:
            self._loop.call_soon_threadsafe(self.accept, command)

    def accept(self, command: QueuedCommand) -> None:
        """On the loop: queue a command for the next tick, or refuse it once closed."""
        if self._closed:
            self._refuse_stopped(command.event, command.source)
        else:
            self._queue.put_nowait(command)

    def close(self) -> None:
        """No tick will come: refuse what is queued and everything from now on."""
        self._closed = True
        while not self._queue.empty():
            command = self._queue.get_nowait()
            self._refuse_stopped(command.event, command.source)

    def not_done(self, event: Event, source: str, verdict: str, why: str) -> None:
        """The outcome of a command the machine never saw: refused, or cancelled."""
        text = f"{event.label} from {source}: {verdict} ({why})"
        self.ctx.bus.event(EventKind.COMMAND, text, ok=False, source=source)

    def _refuse_stopped(self, event: Event, source: str) -> None:
        self.not_done(event, source, "refused", "the runner stopped")

    def drain(self, snap: FleetSnapshot) -> None:
        """Apply every command queued since the last tick."""
        while not self._queue.empty():
            self._on_command(self._queue.get_nowait(), snap)

    def _on_command(self, command: QueuedCommand, snap: FleetSnapshot) -> None:
        event, source, waypoint, pressed_s = command
        apply, state = self.ctx.apply, self._state()
        if self.stopping:  # the tick after stop(): nothing new starts
            self._refuse_stopped(event, source)
        elif event is Event.GOTO:
            cond = Conditions(goto_refusal=self.replans.goto_refusal(waypoint))
            out = apply(Event.GOTO, source, EventKind.COMMAND, f"to {waypoint}", cond)
            if out.action is Action.REPLAN:
                self.replans.request(waypoint, snap)
        elif event is Event.FOLLOW and state is State.HOVER:
            cond = Conditions(follow_refusal=self.replans.follow_refusal(snap))
            apply(event, source, EventKind.COMMAND, conditions=cond)
        elif event is Event.HOLD and state is State.HOVER:
            if apply(event, source, EventKind.COMMAND).verdict is Verdict.STAY:
                self.replans.drop("HOLD")
        elif event is Event.TAKE_OFF and state is State.GROUND:
            self._take_off(source)
        else:
            preflight = self._preflight
            if event in CALL_OFF_TAKE_OFF and state is State.GROUND and self._running(preflight):
                self._call_off_reason = f"called off by {event.label} from {source}"
                preflight.cancel()
            kind = EventKind.ALARM if event.kind.value == "alarm" else EventKind.COMMAND
            apply(event, source, kind, pressed_s=pressed_s)

    @staticmethod
    def _running(task: asyncio.Task | None) -> bool:
        return task is not None and not task.done()

    def _take_off(self, source: str) -> None:
        if self._running(self._preflight) or self.book.result is not None:
            why = "preflight already running" if self._running(self._preflight) else "flight over"
            self.not_done(Event.TAKE_OFF, source, "refused", why)
            return
        self._call_off_reason = ""
        self._preflight = self.ctx.tasks.spawn(self._preflight_then_take_off(source))

    async def _preflight_then_take_off(self, source: str) -> None:
        ctx = self.ctx
        try:
            result = await run_preflight(
                ctx.fleet, self.replans.plan, self.recorder, ctx.config.rate_hz
            )
        except asyncio.CancelledError:
            why = self._call_off_reason or STOPPED_IN_PREFLIGHT
            self.not_done(Event.TAKE_OFF, source, "cancelled", why)
            raise
        if self.stopping:  # the preflight ended after the session did: no take-off
            self.not_done(Event.TAKE_OFF, source, "cancelled", STOPPED_IN_PREFLIGHT)
            return
        self.book.preflight = result
        for c in result.checks:
            ctx.bus.event(EventKind.PREFLIGHT, f"{c.name}: {c.reason}", c.ok)
        first = result.first_failure
        cond = Conditions(result.ok, f"{first.name}: {first.reason}" if first else "")
        out = ctx.apply(Event.TAKE_OFF, source, EventKind.COMMAND, conditions=cond)
        if out.verdict is Verdict.REFUSE:
            self._finish(False, out.reason)
