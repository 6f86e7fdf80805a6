"""The gamepad flies the mock through the UI with real pygame joystick events (an SDL virtual
joystick): A takes off, the D-pad is refused in the air, pulling the pad while airborne (in
the take-off's climb) is SAFETY, and plugging it back in resumes nothing."""

from __future__ import annotations

import os
import re
import time
from pathlib import Path

import pytest

os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
os.environ.setdefault("SDL_AUDIODRIVER", "dummy")

from groundstation.fleet.config import load_fleet
from groundstation.fly.assembly import FlightSpec
from groundstation.fly.logcapture import captured_logs
from groundstation.fly.plans import list_plans
from groundstation.fly.target import MockTarget
from groundstation.mission.machine import Event, State
from groundstation.mission.records import EventKind
from groundstation.mock.process import MockProcess
from groundstation.operator.commands import Command
from groundstation.operator.mapping import load_mapping
from groundstation.tui.app import GroundStationApp
from groundstation.tui.gamepad_link import start_gamepad
from groundstation.tui.link import FlightLink

from .tui_support import (
    TappedFeed,
    log_texts,
    panel,
    screen_text,
    wait_for,
    wait_state,
    wait_thread,
)
from .virtual_gamepad import VirtualGamepad

ROOT = Path(__file__).resolve().parents[1]
A, HAT_DOWN, HAT_UP, CENTRE = 0, (0, -1), (0, 1), (0, 0)


@pytest.mark.wall_s(24)
@pytest.mark.timeout(240)
async def test_gamepad_flies_loss_is_safety_and_reconnect_resumes_nothing(tmp_path):
    plans = list_plans(ROOT / "missions" / "plans")
    hardware = next(i for i, c in enumerate(plans) if c.mission == "hardware")
    with MockProcess() as mock:
        spec = FlightSpec(
            load_fleet(ROOT / "missions" / "fleet.toml"), MockTarget.of(mock), log_dir=str(tmp_path)
        )
        session = FlightLink(spec, plans, hardware)
        session.feed = feed = TappedFeed()
        with captured_logs(session.feed, session.flight_utc_ns):
            session.start()
            pad_thread = start_gamepad(session, load_mapping())
            app = GroundStationApp(session)
            try:
                async with app.run_test(size=(150, 50)) as pilot:
                    await _fly(pilot, app, session, pad_thread, plans, hardware, feed.events)
            finally:
                pad_thread.stop()
                session.stop()
    assert session.error is None and session.exitcode == 0 and len(session.results) == 1
    result = session.results[0]
    assert result.final_state is State.GROUND and not result.ok
    assert any("GAMEPAD_LOST from gamepad" in r for r in result.safety_reasons)


async def _fly(pilot, app, session, pad_thread, plans, hardware, events):
    assert await wait_thread(session.ready, 60), "the runner never started"
    pad = VirtualGamepad()
    await wait_for(pilot, lambda: pad_thread.status.connected, 5, "the pad connected")
    await pilot.pause(0.2)
    assert pad_thread.status.name
    assert f"gamepad: {pad_thread.status.name} connected" in panel(app, "mission")

    # D-pad on the ground picks the plan (and back).
    pad.hat(HAT_DOWN)
    pad.hat(CENTRE)
    nxt = plans[(hardware + 1) % len(plans)]
    await wait_for(
        pilot,
        lambda: session.loaded == nxt and session.runner_started,
        20,
        "the D-pad's plan loaded",
    )
    pad.hat(HAT_UP)
    pad.hat(CENTRE)
    await wait_for(
        pilot,
        lambda: session.loaded == plans[hardware] and session.runner_started,
        20,
        "hardware again",
    )

    pad.button(A, True)  # NEXT on the ground: take off
    pad.button(A, False)
    screen = await wait_state(pilot, State.TAKE_OFF, 15)
    assert "TAKE_OFF from gamepad: move → TAKE_OFF" in screen
    assert pad_thread.status.last_command is Command.NEXT
    # pressed in this process, shown against the flight's clock (the mock's simulated time)
    ago = re.search(r"last NEXT \((-?\d+\.\d) s ago\)", panel(app, "mission"))
    assert ago is not None and 0.0 <= float(ago.group(1)) < 5.0, panel(app, "mission")
    pad.hat(HAT_DOWN)  # refused in the air
    pad.hat(CENTRE)
    await wait_for(pilot, lambda: any("plan: fixed" in t for t in log_texts(app)), 5, "refusal")
    assert session.loaded == plans[hardware]

    # airborne: 4 s after the four armed, in the take-off's climb (1 s after, still on the
    # ground, SAFETY disarms them at once)
    await wait_for(pilot, lambda: panel(app, "fleet").count("ARMED") == 4, 15, "four armed")
    await pilot.pause(4.0)
    pad.detach()
    lost_s = time.monotonic()
    screen = await wait_state(pilot, State.SAFETY, 5)
    assert time.monotonic() - lost_s < 2.0
    assert "SAFETY — holding, then descending and disarming" in screen
    assert "GAMEPAD_LOST from gamepad" in screen and "gamepad: none connected" in screen

    again = VirtualGamepad()
    await wait_for(pilot, lambda: pad_thread.status.connected, 5, "the pad back")
    assert any("nothing resumes by itself" in t for t in log_texts(app))
    reconnected, reconnected_log = len(events), len(app.view.log)
    await wait_state(pilot, State.GROUND, 40)
    await pilot.pause(2.0)  # on the ground and nothing more happens
    after = events[reconnected:]
    assert not [e for e in after if e.kind is EventKind.COMMAND], "the pad sent something"
    later = list(app.view.log)[reconnected_log:]
    assert not [line for line in later if line.kind == "command"], "a command after reconnect"
    moves = [e.outcome.after for e in after if e.kind is EventKind.TRANSITION]
    assert moves == [State.GROUND], "SAFETY must only end on the ground"
    assert app.view.state is State.GROUND and session.state is State.GROUND
    lost = [
        e for e in events if e.kind is EventKind.ALARM and e.outcome.event is Event.GAMEPAD_LOST
    ]
    assert len(lost) == 1 and lost[0].outcome.after is State.SAFETY
    assert panel(app, "fleet").count("disarmed") == 4
    again.detach()
    await wait_for(pilot, lambda: not pad_thread.status.connected, 5, "the pad gone")
    # Lost on the ground: shown, and the machine stays on the ground.
    await pilot.pause(0.5)
    assert "gamepad: none connected" in screen_text(app)
