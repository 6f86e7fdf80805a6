"""One whole flight on a connected fleet: :func:`fly` runs a new runner and a script side by
side until the flight is over, and turns Ctrl-C, SIGTERM and SIGHUP into SAFETY
(:class:`SignalRule`). Connecting the fleet, and starting the vehicles behind it, is
:mod:`groundstation.fly`'s.
"""

from __future__ import annotations

import asyncio
import contextlib
import signal
import sys
import threading
import time
from collections.abc import Iterable
from dataclasses import dataclass, field, replace

from groundstation.fleet.fleet import Fleet
from groundstation.flightlog.recorder import FlightRecorder
from groundstation.mission.config import RunnerConfig
from groundstation.mission.machine import Event, State
from groundstation.mission.records import Listener
from groundstation.mission.result import FlightResult
from groundstation.mission.runner import MissionRunner
from groundstation.mission.script import ScriptStep, ScriptTimeout, play
from groundstation.planning.planfile import Plan

FLIGHT_OVER_SETTLE_S = 1.0  # once the flight is over: its last disarm or kill reaches PX4


async def fly(
    fleet: Fleet,
    plan: Plan,
    steps: tuple[ScriptStep, ...],
    config: RunnerConfig | None = None,
    listeners: Iterable[Listener] = (),
    recorder: FlightRecorder | None = None,
) -> FlightResult:
    """Fly `steps` with a new runner (watching the flight's `recorder`, if given: preflight
    log space, its failure an alarm); returns when the flight is over, or when the script
    ends. A script that fails or ends in the air is SAFETY first (hold, land, disarm); one
    that ends on the ground stops the runner, calling off a take-off still in preflight. A
    wait that timed out is in the result (`script_failure`, not ok).
    Ctrl-C, SIGTERM and SIGHUP (a closed terminal) are SAFETY too (on the ground: stop); a
    second one within :data:`SECOND_SIGNAL_GRACE_S` is ignored, a third or a later one
    stops the runner at once, leaving any vehicle in the air to PX4's offboard-loss
    failsafe (:class:`SignalRule`)."""
    runner = MissionRunner(fleet, plan, config)
    for listener in listeners:
        runner.add_listener(listener)
    if recorder is not None:
        runner.watch_recorder(recorder)
    with _signals_are_safety(runner):
        run_task = asyncio.create_task(runner.run())
        try:
            script = asyncio.create_task(_after_ready(runner, steps))
            over = asyncio.create_task(runner.flight_over.wait())
            done, _ = await asyncio.wait({script, over, run_task}, return_when="FIRST_COMPLETED")
            if script in done and not run_task.done():
                failed = script.exception() is not None
                await _land_if_left_flying(runner, run_task, failed)
            for task in (script, over):
                task.cancel()
            if runner.flight_over.is_set():
                # Let the last actions (disarm after a refusal, kill) reach the vehicles.
                await asyncio.sleep(FLIGHT_OVER_SETTLE_S)
            # Otherwise it ended on the ground: stopping now calls off a preflight.
        finally:
            runner.stop()
            result = await run_task
    if script.done() and not script.cancelled() and script.exception() is not None:
        exc = script.exception()
        if not isinstance(exc, ScriptTimeout):
            raise exc
        return replace(result, ok=False, script_failure=str(exc))
    return result


async def _land_if_left_flying(runner: MissionRunner, run_task: asyncio.Task, failed: bool):
    """After the script: once its last command has been applied, a flight still in the air
    is SAFETY (a LANDING or SAFETY under way just goes on), and this waits until it is down
    and disarmed, however long that takes. A failed script on the ground calls off a
    pending take-off."""
    await runner.next_tick()
    if runner.flight_over.is_set():
        return
    state = runner.state
    if state in (State.TAKE_OFF, State.HOVER, State.FOLLOW_TRAJ) or (
        failed and state is State.GROUND
    ):
        runner.submit(Event.SAFETY, "script")  # on the ground: calls off a take-off
        await runner.next_tick()
    if runner.state is not State.GROUND:
        over = asyncio.create_task(runner.flight_over.wait())
        try:
            await asyncio.wait({over, run_task}, return_when="FIRST_COMPLETED")
        finally:
            over.cancel()


SAFETY_SIGNALS = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)
# A second signal this soon after the first SAFETY one is taken as the same panicked press.
SECOND_SIGNAL_GRACE_S = 3.0


@dataclass
class SignalRule:
    """What each Ctrl-C, SIGTERM or SIGHUP does: the first in the air is SAFETY (on the
    ground: stop); a second within :data:`SECOND_SIGNAL_GRACE_S` of a first SAFETY one is
    ignored, the descent going on; a third, or a second after that, stops the ground
    station, leaving any vehicle in the air to PX4's offboard-loss failsafe."""

    times_s: list[float] = field(default_factory=list)
    first_was_safety: bool = False

    def verdict(self, now_s: float, on_ground: bool) -> str:
        """The verdict on a signal at monotonic `now_s`: "safety", "ignore" or "stop"."""
        self.times_s.append(now_s)
        if len(self.times_s) == 1:
            self.first_was_safety = not on_ground
            return "safety" if self.first_was_safety else "stop"
        soon = now_s - self.times_s[0] < SECOND_SIGNAL_GRACE_S
        return "ignore" if self.first_was_safety and len(self.times_s) == 2 and soon else "stop"


@contextlib.contextmanager
def _signals_are_safety(runner: MissionRunner):
    """While flying from the main thread, SIGINT, SIGTERM and SIGHUP follow
    :class:`SignalRule`, each saying on stderr what it did. The handlers in place before
    come back afterwards."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    loop = asyncio.get_running_loop()
    rule = SignalRule()
    grace = f"{SECOND_SIGNAL_GRACE_S:g} s"

    def on_signal(sig: signal.Signals) -> None:
        verdict = rule.verdict(time.monotonic(), runner.state is State.GROUND)
        if verdict == "safety":
            runner.submit(Event.SAFETY, sig.name.lower())
            text = (
                f"{sig.name}: SAFETY (hold, descend, disarm); a second signal within {grace} "
                "is taken as the same press, a third or a later one stops the ground station "
                "and leaves the vehicles to PX4's failsafes"
            )
        elif verdict == "ignore":
            after_s = rule.times_s[-1] - rule.times_s[0]
            text = (
                f"{sig.name} again {after_s:.1f} s after the first: ignored, the SAFETY "
                f"descent goes on; a third signal, or one {grace} after the first, stops the "
                "ground station"
            )
        else:
            runner.stop()
            text = f"{sig.name}: stopping the runner"
        with contextlib.suppress(OSError):  # a closed terminal may have taken stderr too
            print(text, file=sys.stderr, flush=True)

    before = {sig: signal.getsignal(sig) for sig in SAFETY_SIGNALS}
    installed = []
    try:
        for sig in SAFETY_SIGNALS:
            loop.add_signal_handler(sig, on_signal, sig)
            installed.append(sig)
    except (NotImplementedError, RuntimeError):  # no signal handlers on this loop
        pass
    try:
        yield
    finally:
        for sig in installed:
            loop.remove_signal_handler(sig)
            signal.signal(sig, before[sig])  # e.g. asyncio.run's own Ctrl-C handler


async def _after_ready(runner: MissionRunner, steps: tuple[ScriptStep, ...]) -> None:
    await runner.started.wait()
    await play(runner, steps)
