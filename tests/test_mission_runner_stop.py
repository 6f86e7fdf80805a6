"""A runner stopped on the ground, against the mock: every command still gets an outcome.

The session can end (the operator's UI quits, a script ends) while a TAKE_OFF waits on its
preflight, or while commands are still on their way: the take-off is called off and said so
(even when the preflight answers right after the stop), SAFETY on the ground calls it off
too, and so does a headless script that fails on the ground; later commands are refused and
said so, and nothing arms.
"""

from __future__ import annotations

import asyncio
import re
from pathlib import Path

import pytest

from groundstation.fleet.config import load_fleet
from groundstation.fleet.fleet import Fleet
from groundstation.fly.target import fleet_on_mock
from groundstation.mission import commands as commands_module
from groundstation.mission.flight import fly
from groundstation.mission.machine import Event, State
from groundstation.mission.preflight import PreflightResult
from groundstation.mission.records import EventKind, MissionEvent
from groundstation.mission.runner import MissionRunner
from groundstation.mission.script import parse_script
from groundstation.mock.process import MockProcess
from groundstation.planning.planfile import load_plan

ROOT = Path(__file__).resolve().parents[1]


class HeldPreflight:
    """A preflight that passes, but only once released (a slow parameter download)."""

    def __init__(self) -> None:
        self.started = asyncio.Event()
        self.release = asyncio.Event()

    async def __call__(self, fleet, plan, *_recorder_and_rate) -> PreflightResult:
        self.started.set()
        await self.release.wait()
        return PreflightResult(checks=())  # every check passed: the take-off would go on


@pytest.mark.wall_s(7)
@pytest.mark.timeout(90)
def test_a_take_off_in_preflight_is_called_off_by_a_stop_or_safety(monkeypatch):
    config = load_fleet(ROOT / "missions" / "fleet.toml")
    plan = load_plan(ROOT / "missions" / "plans" / "hardware.plan.json", config.model)
    runs: list[list[MissionEvent]] = []

    async def one_runner(fleet, finish) -> None:
        preflight = HeldPreflight()
        monkeypatch.setattr(commands_module, "run_preflight", preflight)
        events: list[MissionEvent] = []
        runs.append(events)
        runner = MissionRunner(fleet, plan)
        runner.add_listener(lambda r: events.append(r) if isinstance(r, MissionEvent) else 0)
        run = asyncio.create_task(runner.run())
        await runner.started.wait()
        runner.submit(Event.TAKE_OFF, "keyboard")
        await asyncio.wait_for(preflight.started.wait(), 5)
        await finish(runner, preflight)
        result = await run
        runner.submit(Event.FOLLOW, "gamepad")  # after the runner ended
        await asyncio.sleep(0.3)  # a take-off that went ahead would be in TAKE_OFF by now
        assert not result.ok and result.final_state is State.GROUND
        assert runner.state is State.GROUND

    async def stop_then_answer(runner, preflight) -> None:
        runner.stop()
        preflight.release.set()  # the preflight passes just after the session ended

    async def safety_then_stop(runner, preflight) -> None:
        runner.submit(Event.SAFETY, "keyboard")
        await runner.next_tick()
        await asyncio.sleep(0.05)
        preflight.release.set()  # too late: called off
        await asyncio.sleep(0.3)
        runner.stop()

    async def failed_script(fleet) -> None:
        """Headless: a script whose wait fails while the preflight still runs."""
        preflight = HeldPreflight()
        monkeypatch.setattr(commands_module, "run_preflight", preflight)
        events: list[MissionEvent] = []
        runs.append(events)
        record = [lambda r: events.append(r) if isinstance(r, MissionEvent) else 0]
        steps = parse_script("TAKE_OFF\nwait HOVER 0.5\n", "failing script")
        result = await fly(fleet, plan, steps, listeners=record)
        assert not result.ok
        assert re.search(r"still GROUND after 0\.5 s waiting for HOVER", result.script_failure)
        preflight.release.set()  # too late: called off, and the runner is gone
        await asyncio.sleep(0.3)

    async def session(mock) -> None:
        urls = mock.ports.urls()
        fleet = await Fleet.connect(fleet_on_mock(config, urls, "own"))
        try:
            await fleet.wait_for_telemetry()
            await one_runner(fleet, stop_then_answer)
            await one_runner(fleet, safety_then_stop)
            await failed_script(fleet)
        finally:
            fleet.close()

    with MockProcess() as mock:
        asyncio.run(session(mock))
        truth = mock.truth()
    stopped, called_off, failed = (
        [(e.source, e.text, e.ok) for e in events if e.kind is EventKind.COMMAND] for events in runs
    )
    assert stopped == [
        (
            "keyboard",
            "TAKE_OFF from keyboard: cancelled (the runner stopped during the preflight)",
            False,
        ),
        ("gamepad", "FOLLOW from gamepad: refused (the runner stopped)", False),
    ]
    assert called_off[1:] == [
        (
            "keyboard",
            "TAKE_OFF from keyboard: cancelled (called off by SAFETY from keyboard)",
            False,
        ),
        ("gamepad", "FOLLOW from gamepad: refused (the runner stopped)", False),
    ]
    assert called_off[0][1].startswith("SAFETY from keyboard")
    assert failed[0][1].startswith("SAFETY from script")
    assert failed[1:] == [
        ("script", "TAKE_OFF from script: cancelled (called off by SAFETY from script)", False)
    ]
    for events in runs:
        assert not any(e.kind is EventKind.TRANSITION for e in events)
        assert not any(e.kind is EventKind.ACTION for e in events)  # no arm, no offboard
    assert not any(v["armed"] for v in truth["vehicles"])
