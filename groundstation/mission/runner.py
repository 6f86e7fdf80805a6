"""The mission runner: the state machine driven by operator commands and monitors, flying
the fleet on a drift-free control schedule.

Each tick (default 50 Hz, up to 100 Hz) takes one fleet snapshot, applies the operator
commands queued since the last tick, asks the current phase what it demands, runs the
monitors on it (an alarm re-plans the same tick into SAFETY before anything is sent),
shapes the demand into setpoints, sends one to each vehicle and publishes one
:class:`TickRecord`. Everything else (state transitions, commands, alarms, preflight
results, actions) is published as :class:`MissionEvent`. Slow work (arming, preflight,
disarming) runs in tasks beside the loop, never inside a tick. If the loop itself stalls, no
setpoints go out at all (PX4's offboard loss takes over) and, once it runs again, the stall
is an alarm. All of it is timed by the fleet's clock (:mod:`groundstation.clock`): the wall
clock on hardware, the simulator's time in simulation.

The pieces: the phases (:mod:`~groundstation.mission.phases`), the commands
(:mod:`~groundstation.mission.commands`), GOTO (:mod:`~groundstation.mission.replans`), the
fleet-wide actions (:mod:`~groundstation.mission.actions`), the shaping pipeline
(:mod:`~groundstation.mission.shaping`) and the schedule
(:mod:`~groundstation.mission.schedule`); this module joins them to the machine.
"""

from __future__ import annotations

import asyncio
import gc
import json
import logging
from collections.abc import Callable

import numpy as np

from groundstation.clock import Clock
from groundstation.control.replanner import Replanner, Replanning
from groundstation.fleet.fleet import Fleet
from groundstation.flightlog.recorder import FlightRecorder
from groundstation.mission import monitors
from groundstation.mission.actions import send_setpoints
from groundstation.mission.alarms import AlarmEdges, command_alarms, snapshot_alarms
from groundstation.mission.commands import Commands
from groundstation.mission.config import RunnerConfig
from groundstation.mission.controllers import FlightControllers
from groundstation.mission.entries import enter
from groundstation.mission.machine import Conditions, Event, Machine, Outcome, State, step
from groundstation.mission.phases import Memory, Phase, PhaseContext
from groundstation.mission.publisher import Publisher
from groundstation.mission.records import EventKind, Listener, TickRecord
from groundstation.mission.replans import Replans
from groundstation.mission.result import FlightBook, FlightResult
from groundstation.mission.schedule import Schedule
from groundstation.mission.shaping import SetpointShaper
from groundstation.mission.swing import SwingWatch
from groundstation.mission.tasks import Tasks
from groundstation.planning.planfile import Plan

LOG = logging.getLogger("groundstation.mission")


class MissionRunner:
    """Flies one fleet along one plan; see the module docstring.

    Attach a recorder or a TUI with :meth:`add_listener`; send operator commands with
    :meth:`submit` (thread-safe); :meth:`run` runs until :meth:`stop`. `replanner` is the
    re-planner worker's maker (GOTO, with `RunnerConfig.replan`; simulated time: an inline one).
    """

    def __init__(
        self,
        fleet: Fleet,
        plan: Plan,
        config: RunnerConfig | None = None,
        replanner: Callable[..., Replanning] = Replanner,
    ) -> None:
        self.fleet = fleet
        self.plan = plan
        self.config = config = config or RunnerConfig()
        self._machine = Machine()
        bus = Publisher(fleet.clock, lambda: self._machine.state)
        fc = fleet.config  # a virtual payload pulls nothing back: no cable pull then
        shaper = SetpointShaper(
            fc.model, fc.vehicle_mass_kg, not fc.payload.virtual, fc.vehicle_drag_n_per_mps
        )
        self._ctx = ctx = PhaseContext(
            fleet, config, shaper, None, bus, Tasks(self._task_failed), self._apply, Memory()
        )
        self._book = FlightBook()
        self._replans = Replans(None, plan, fc.model, ctx.memory, bus, replanner)
        self._commands = Commands(ctx, self._replans, self._book, lambda: self.state, self._finish)
        self._schedule = Schedule(fleet.clock, 1.0 / config.rate_hz)
        self._phase = Phase(ctx)  # on the ground: nothing sent
        self._phase_task: asyncio.Task | None = None
        self._alarms = AlarmEdges(self._raise_alarm)
        self._swing = SwingWatch(config.rate_hz)  # told to the operator
        self.flight_over = asyncio.Event()
        self.started = asyncio.Event()

    # ------------------------------------------------------------------ public API

    @property
    def clock(self) -> Clock:
        """The flight's clock (the fleet's): what a script's sleeps and waits count in."""
        return self.fleet.clock

    @property
    def state(self) -> State:
        return self._machine.state

    @property
    def result(self) -> FlightResult | None:
        return self._book.result

    def add_listener(self, listener: Listener) -> None:
        """Call `listener(record)` for every TickRecord and MissionEvent, on the loop."""
        self._ctx.bus.add(listener)

    def watch_recorder(self, recorder: FlightRecorder) -> None:
        """The flight's recorder: the preflight checks its filesystem's free space, and its
        failure is RECORDER_FAILED (an alarm the operator sees; the flight goes on)."""
        self._commands.recorder = recorder

    def submit(
        self,
        event: Event,
        source: str = "script",
        waypoint: str | None = None,
        pressed_s: float | None = None,
    ) -> None:
        """Queue an operator command (or an external alarm such as GAMEPAD_LOST) for the next
        tick, GOTO with its `waypoint`, made at `pressed_s` on the runner's clock (when it
        is applied if None); safe to call from any thread."""
        self._commands.submit(event, source, waypoint, pressed_s)

    @property
    def replan_status(self) -> str:
        """`pending`, `ready`, or what became of the last re-plan (GOTO)."""
        return self._replans.status

    @property
    def replanner_status(self) -> str:
        """`starting`, `ready`, or why GOTO is refused for good (the worker, re-planning off)."""
        return self._replans.worker_status

    @property
    def goto_targets(self) -> tuple[str, ...]:
        """The waypoints GOTO can go to (none without the re-planner)."""
        return self._replans.targets

    def stop(self) -> None:
        self._commands.stopping = True
        self._schedule.stop()

    async def next_tick(self) -> None:
        """Return once the next tick has run, and with it every command submitted before."""
        await self._schedule.next_tick()

    async def run(self) -> FlightResult:
        """Prepare the controllers, then tick until :meth:`stop`."""
        self._commands.bind(asyncio.get_running_loop())
        c, ctx = self.config, self._ctx
        build = FlightControllers.build
        ctx.controllers = await asyncio.to_thread(build, self.plan, c, ctx.params)
        ctx.bus.info(
            f"controller {c.controller} ready, {c.rate_hz:g} Hz (design {c.design}, "
            f"weights {c.weight_set})"
        )
        if c.replan:
            self._replans.start(c)
        offsets = np.round(self.fleet.frame_offsets_ned_m(), 3).tolist()
        ctx.bus.info(
            f"frames: {json.dumps(offsets)} NED m, each vehicle's origin in the payload's "
            f"frame ({self.fleet.config.frames.origins})"
        )
        # Full garbage collections of 60-545 ms were timed in test processes during flights
        # (longer than the link timeout): what the process holds when the ticks start is
        # moved out of every collection until the flight ends (gc.freeze).
        gc.freeze()
        self.started.set()
        try:
            await self._schedule.run(
                self._tick, lambda text: ctx.bus.info(text, ok=False), self._tick_failed
            )
        finally:
            gc.unfreeze()
            await ctx.tasks.close()  # their last events first
            self._commands.close()
            await asyncio.to_thread(self._replans.close)
        return self.result or self._finish(False, "runner stopped before the flight ended")

    # ------------------------------------------------------------------ the tick

    def _tick(self, index: int, scheduled: float, now: float, late: float) -> None:
        self._book.ticks += 1
        snap = self.fleet.snapshot(now)
        self._commands.drain(snap)
        self._replans.on_tick(snap)
        limits, recorder = self.fleet.config.limits, self._commands.recorder
        if late > limits.stall_timeout_s:
            self._ctx.memory.stalled_at_s = now  # the links' silence so far was partly ours
        self._alarms.apply_new(snapshot_alarms(snap, limits, recorder, index, late), "snapshot")
        tracking = self.state in (State.HOVER, State.FOLLOW_TRAJ)
        out = self._phase.tick(now, snap)
        alarms = command_alarms(out.command, self._ctx.params, limits, tracking)
        if self._alarms.apply_new(alarms, "command"):
            out = self._phase.tick(now, snap)  # SAFETY: hold here
        memory = self._ctx.memory
        if out.command is not None:
            memory.command = out.command
            if self.state is State.FOLLOW_TRAJ:
                self._book.track(out.command.position_error_m)
        setpoints = None if out.demand is None else self._ctx.shaper.shape(out.demand)
        if setpoints is not None:
            memory.setpoints = setpoints
            send_setpoints(self.fleet.vehicles, setpoints, memory.handed_over)
        betas = out.command.betas_rad if tracking and out.command is not None else None
        error_m = None if out.command is None else out.command.position_error_m
        self._swing.watch(now, self.state.value, betas, error_m, self._ctx.bus.info)
        record = TickRecord(
            index, scheduled, late, self.state, snap, setpoints, out.command, out.t_plan_s
        )
        self._ctx.bus.publish(record)
        if out.done and self.state is State.FOLLOW_TRAJ:
            self._apply(Event.TRAJECTORY_DONE, "runner", EventKind.INFO)

    def _tick_failed(self, exc: BaseException, said: bool) -> None:
        """A tick raised: SAFETY (its descent needs no controller). If the SAFETY phase
        itself fails, no setpoints go out and PX4's offboard-loss failsafe lands the
        vehicles."""
        if said:
            LOG.error("control tick failed", exc_info=exc)
            n = self._schedule.failures
            self._ctx.bus.info(f"control tick failed ({n} so far): {exc!r}", ok=False)
        if self.state not in (State.GROUND, State.SAFETY):
            try:
                self._apply(
                    Event.SAFETY, "runner", EventKind.ALARM, f"control tick failed: {exc!r}"
                )
            except Exception:
                LOG.exception("entering SAFETY after a failed tick")

    def _task_failed(self, exc: BaseException) -> None:
        self._ctx.bus.info(f"internal error: {exc!r}", ok=False)
        self._apply(Event.SAFETY, "runner", EventKind.ALARM, f"internal error: {exc}")

    def _raise_alarm(self, alarm: monitors.Alarm) -> bool:
        out = self._apply(alarm.event, "monitor", EventKind.ALARM, alarm.reason)
        return out.moved

    # ------------------------------------------------------------------ the machine

    def _apply(
        self,
        event: Event,
        source: str,
        kind: EventKind,
        reason: str = "",
        conditions: Conditions | None = None,
        pressed_s: float | None = None,
    ) -> Outcome:
        """Step the machine with `event` as of `pressed_s` (when the operator made it; now
        if None, never later than now), say the outcome, and enter the new phase."""
        before = self._machine.state
        now = self.clock.now_s()
        at_s = now if pressed_s is None else min(pressed_s, now)
        self._machine, out = step(self._machine, event, at_s, conditions or Conditions())
        self._ctx.bus.event(kind, out.describe(source, reason), not out.refused, source, out)
        if out.moved:
            if out.after is State.SAFETY:
                self._book.safety_reasons.append(reason or f"{event.label} from {source}")
            if out.after is not before:
                self._ctx.bus.event(
                    EventKind.TRANSITION, f"{before.value} → {out.after.value}", outcome=out
                )
            self._enter(out)
        return out

    def _enter(self, out: Outcome) -> None:
        """Leave the phase (its work cancelled) and enter the one `out` calls for."""
        if self._phase_task is not None and out.after is not out.before:
            self._phase_task.cancel()
            self._phase_task = None
        now = self.clock.now_s()
        entry = enter(self._ctx, out, self._replans, now, self.fleet.snapshot(now))
        if entry.phase is not None:
            self._phase = entry.phase
            if (work := entry.phase.work()) is not None:
                self._phase_task = self._ctx.tasks.spawn(work)
        if entry.ended is not None:
            self._finish(*entry.ended)

    def _finish(self, ok: bool, reason: str) -> FlightResult:
        if self._book.close(ok, reason, self.state, self._ctx.memory.unreachable):
            self._ctx.bus.info(f"flight over: {reason}", ok)
            self.flight_over.set()
        return self._book.result
