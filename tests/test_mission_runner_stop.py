"""A runner stopped on the ground, against the mock: every command still gets an outcome.

The session can end (the operator's UI quits, a script ends) while a TAKE_OFF waits on its
preflight, or while commands are still on their way: the take-off is cancelled and said so,
later commands are refused and said so, and nothing arms.
"""

from __future__ import annotations

import asyncio
from pathlib import Path

import pytest

from groundstation.fleet.config import load_fleet, with_urls
from groundstation.fleet.fleet import Fleet
from groundstation.mission import runner as runner_module
from groundstation.mission.machine import Event, State
from groundstation.mission.records import EventKind, MissionEvent
from groundstation.mission.runner import MissionRunner
from groundstation.mock.process import MockProcess
from groundstation.planning.planfile import load_plan

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.timeout(60)
def test_stopping_during_the_preflight_cancels_the_take_off_and_refuses_later_commands(
    monkeypatch,
):
    preflight_started = asyncio.Event()

    async def slow_preflight(fleet, plan):  # a parameter download that outlasts the session
        preflight_started.set()
        await asyncio.sleep(3600)

    monkeypatch.setattr(runner_module, "run_preflight", slow_preflight)
    config = load_fleet(ROOT / "missions" / "fleet.toml")
    plan = load_plan(ROOT / "missions" / "plans" / "hardware.plan.json", config.model)
    events: list[MissionEvent] = []

    async def session(mock) -> None:
        urls = mock.ports.urls()
        fleet = await Fleet.connect(with_urls(config, urls[:-1], urls[-1]))
        try:
            await fleet.wait_for_telemetry()
            runner = MissionRunner(fleet, plan)
            runner.add_listener(lambda r: events.append(r) if isinstance(r, MissionEvent) else 0)
            run = asyncio.create_task(runner.run())
            await runner.started.wait()
            runner.submit(Event.TAKE_OFF, "keyboard")
            await asyncio.wait_for(preflight_started.wait(), 5)
            runner.stop()
            result = await run
            runner.submit(Event.FOLLOW, "gamepad")  # after the runner ended
            await asyncio.sleep(0.1)
            assert not result.ok and result.final_state is State.GROUND
            assert result.reason == "runner stopped before the flight ended"
        finally:
            fleet.close()

    with MockProcess() as mock:
        asyncio.run(session(mock))
        truth = mock.truth()
    commands = [(e.source, e.text, e.ok) for e in events if e.kind is EventKind.COMMAND]
    assert commands == [
        ("keyboard", "TAKE_OFF from keyboard: cancelled (the runner stopped during the preflight)",
         False),
        ("gamepad", "FOLLOW from gamepad: refused (the runner stopped)", False),
    ]  # fmt: skip
    assert not any(e.kind is EventKind.TRANSITION for e in events)
    assert not any(v["armed"] for v in truth["vehicles"])
