"""One whole flight, the way `groundstation fly --headless` runs it (and tests call it).

:func:`fly` runs the runner and a script side by side until the flight is over;
:func:`fly_mock` connects to a running mock first, writes the firmware parameter files to it
(a fresh mock has PX4's defaults, as a freshly flashed vehicle would), lets its
`at=STATE+s` faults follow the mission's transitions, and disconnects at the end.
"""

from __future__ import annotations

import asyncio
import contextlib
from collections.abc import Iterable

from groundstation.fleet.config import FleetConfig, with_urls
from groundstation.fleet.fleet import Fleet
from groundstation.fleet.params import apply_fleet
from groundstation.mission.machine import Event, State
from groundstation.mission.records import EventKind, Listener, MissionEvent
from groundstation.mission.runner import FlightResult, MissionRunner, RunnerConfig
from groundstation.mission.script import ScriptStep, play
from groundstation.planning.planfile import Plan

SETTLE_S = 5.0


async def fly(
    fleet: Fleet,
    plan: Plan,
    steps: tuple[ScriptStep, ...],
    config: RunnerConfig | None = None,
    listeners: Iterable[Listener] = (),
) -> FlightResult:
    """Fly `steps` with a new runner; returns when the flight is over, or when the script
    ends (a script that fails or ends off the ground is SAFETY first: hold, land, disarm)."""
    runner = MissionRunner(fleet, plan, config)
    for listener in listeners:
        runner.add_listener(listener)
    run_task = asyncio.create_task(runner.run())
    try:
        script = asyncio.create_task(_after_ready(runner, steps))
        over = asyncio.create_task(runner.flight_over.wait())
        done, _ = await asyncio.wait({script, over, run_task}, return_when="FIRST_COMPLETED")
        failed = script in done and script.exception() is not None
        in_air = runner.state is not State.GROUND and not runner.flight_over.is_set()
        if script in done and (failed or in_air):
            # A failed script, or one that ends in the air, must not leave it flying.
            runner.submit(Event.SAFETY, "script")
            await asyncio.wait({over, run_task}, timeout=60, return_when="FIRST_COMPLETED")
        for task in (script, over):
            task.cancel()
        if runner.flight_over.is_set():
            # Let the last actions (disarm after a refusal, kill) reach the vehicles.
            await asyncio.sleep(min(SETTLE_S, 1.0))
        # Otherwise it ended on the ground: stopping now cancels a preflight still running.
    finally:
        runner.stop()
        result = await run_task
    if script.done() and not script.cancelled() and script.exception() is not None:
        raise script.exception()
    return result


async def _after_ready(runner: MissionRunner, steps: tuple[ScriptStep, ...]) -> None:
    await runner.started.wait()
    await play(runner, steps)


def mock_trigger_listener(mock) -> Listener:
    """Arm the mock's `at=STATE+s` faults when the mission enters STATE (off the loop)."""

    def listener(record) -> None:
        if isinstance(record, MissionEvent) and record.kind is EventKind.TRANSITION:
            state = record.outcome.after.value
            loop = asyncio.get_running_loop()
            loop.run_in_executor(None, mock.trigger_state, state)

    return listener


async def fly_mock(
    mock,
    fleet_config: FleetConfig,
    plan: Plan,
    steps: tuple[ScriptStep, ...],
    config: RunnerConfig | None = None,
    listeners: Iterable[Listener] = (),
    apply_params: bool = True,
) -> FlightResult:
    """Fly against a running :class:`~groundstation.mock.process.MockProcess`."""
    urls = mock.ports.urls()
    fleet = await Fleet.connect(with_urls(fleet_config, urls[:-1], urls[-1]))
    try:
        if apply_params:
            await apply_fleet(fleet)
        await fleet.wait_for_telemetry()
        return await fly(fleet, plan, steps, config, [mock_trigger_listener(mock), *listeners])
    finally:
        with contextlib.suppress(Exception):
            fleet.close()
