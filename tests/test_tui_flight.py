"""The keyboard drives one whole mock flight through every state, in real time, and the screen
shows it: GROUND (plan picking) → TAKE_OFF → HOVER → FOLLOW_TRAJ → HOVER (HOLD) → LANDING →
SAFETY → GROUND, then a confirmed kill on the ground; in the hover HOLD stopped in, a GOTO
re-plan asked for and shown. One flight (~45 s); every step asserts what the operator sees,
and the flight side (a child process) wrote the flight's MCAP log. It flies on signed links
(every link with a key of its own; no key material in anything it wrote) and serves the
Foxglove live view (`fly --foxglove` with the operator's UI): a WebSocket client receives
the scene and the batteries, each message as the logs have it."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

from groundstation.flightlog import read_flight
from groundstation.flightlog.live import LiveAddress
from groundstation.fly.assembly import FlightSpec
from groundstation.fly.logcapture import captured_logs
from groundstation.fly.plans import list_plans
from groundstation.fly.target import MockTarget
from groundstation.mission.config import RunnerConfig
from groundstation.mission.machine import State
from groundstation.mock.process import MockProcess
from groundstation.tui.app import GroundStationApp
from groundstation.tui.link import FlightLink

from .test_signing_flight import URL_NOTE, logged_messages, signed_fleet
from .tui_support import log_texts, panel, press, screen_text, wait_for, wait_state, wait_thread

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
from foxglove_client import LiveClient

ROOT = Path(__file__).resolve().parents[1]
SIZE = (150, 50)


@pytest.mark.wall_s(50)
@pytest.mark.timeout(240)
async def test_keys_fly_every_state_and_the_screen_shows_it(tmp_path):
    fleet, keys = signed_fleet(tmp_path)
    plans = list_plans(ROOT / "missions" / "plans")
    hardware = next(i for i, c in enumerate(plans) if c.mission == "hardware")
    log_dir = tmp_path / "logs"
    live: list[LiveClient] = []
    shown: list[tuple[int, int, int]] = []  # (first, last tick's UTC ns, ticks taken)
    with MockProcess.for_fleet(fleet) as mock:
        # GOTO's answer is what the screen must show, however long a loaded machine takes
        config = RunnerConfig(replan=True, replan_deadline_s=30.0)
        spec = FlightSpec(
            fleet, MockTarget.of(mock), config, str(log_dir), foxglove=LiveAddress("127.0.0.1", 0)
        )
        session = FlightLink(spec, plans, hardware, output_path=log_dir / "flight_side.out")
        with captured_logs(session.feed, session.flight_utc_ns):
            session.start()
            app = GroundStationApp(session)
            try:
                async with app.run_test(size=SIZE) as pilot:
                    await _fly(pilot, app, session, plans, hardware, live, shown)
                    texts = log_texts(app)
                    truth = mock.truth()
            finally:
                session.stop()
                for client in live:
                    client.stop()
    assert session.error is None
    assert [r.final_state for r in session.results] == [State.GROUND, State.GROUND]
    assert session.results[0].safety_reasons == ("SAFETY from keyboard",)
    assert session.results[1].reason == "killed by the operator"
    assert session.exitcode == 0
    # Both flights recorded, in the order flown: the first through every state.
    assert len(session.log_paths) == 2 and sorted(log_dir.glob("*.mcap")) == sorted(
        session.log_paths
    )
    log = read_flight(session.log_paths[0])
    assert log.complete and log.metadata.mission == "hardware"
    moves = [(e.fields["from_state"], e.fields["to_state"]) for e in log.transitions]
    assert ("HOVER", "FOLLOW_TRAJ") in moves and moves[-1] == ("SAFETY", "GROUND"), moves
    assert log.payload.utc_ns.size > 1000 and log.setpoints.utc_ns.size > 1000
    # The screen follows the records: every tick of that second in FOLLOW_TRAJ (one payload
    # message each in the log) reached the view.
    ((first_utc_ns, last_utc_ns, taken),) = shown
    logged = int(((log.payload.utc_ns > first_utc_ns) & (log.payload.utc_ns <= last_utc_ns)).sum())
    assert taken == logged > 0, (taken, logged)
    commands = [(e.fields["source"], e.fields["command"]) for e in log.operator_commands]
    assert ("keyboard", "SAFETY (move)") in commands, commands
    assert ("keyboard", "HOLD (move: trajectory stopped by the operator)") in commands, commands

    # Signed links: every frame the ground station sent was signed with the vehicle's key.
    assert "signing: 5 links signed with their keys" in texts, texts
    assert all(v["signing"] and v["rx_refused"] == 0 for v in truth["vehicles"]), truth
    assert all(not v["armed"] for v in truth["vehicles"])
    # no key material anywhere the flight wrote: logs and the flight side's output
    written = b"".join(p.read_bytes() for p in log_dir.rglob("*") if p.is_file())
    assert written
    for key in keys:
        assert key not in written and key.hex().encode() not in written
    # The live view (`fly --foxglove` with the operator's UI): the scene and the batteries,
    # each message as one of the two flights' logs has it.
    (client,) = live
    assert client.error is None, repr(client.error)
    got = client.topics()
    for topic in ("/scene", "/tf", "/scene/static", "/vehicle/0/battery", "/vehicle/3/battery"):
        assert got.get(topic, 0) > 0, (topic, got)
    logged = logged_messages(*session.log_paths)
    stray = [m for m in client.messages if m.data not in logged.get((m.topic, m.log_time_ns), ())]
    assert not stray, stray[:3]


async def _fly(pilot, app, session, plans, hardware, live, shown):
    assert await wait_thread(session.ready, 60), "the runner never started"
    await wait_for(pilot, lambda: app.view.last_tick is not None, 10, "a first tick")
    await wait_for(
        pilot, lambda: any(t.startswith(URL_NOTE) for t in log_texts(app)), 10, "the live view"
    )
    (note,) = [t for t in log_texts(app) if t.startswith(URL_NOTE)]
    live.append(LiveClient(note.removeprefix(URL_NOTE).split()[0]))
    assert await wait_thread(live[0].connected, 20), live[0].error
    screen = await wait_state(pilot, State.GROUND, 5)
    assert " GROUND " in screen and "allowed now: [t] TAKE_OFF  [k] KILL" in screen
    assert panel(app, "fleet").count("disarmed") == 4 and "SAFETY —" not in screen
    assert "live (parameters are read at TAKE_OFF)" in screen and "✔ links" in screen, screen
    assert "gamepad: none connected" in screen
    # MAVSDK's own log lines land in the event log, not on the terminal.
    assert any(line.kind == "mavsdk" for line in app.view.log)

    # Plan picking on the ground swaps the runner; back to the hardware plan.
    await press(pilot, "down")
    other = plans[(hardware + 1) % len(plans)]
    await wait_for(
        pilot,
        lambda: session.loaded == other and session.runner_started,
        20,
        "the next plan loaded",
    )
    await pilot.pause(0.3)
    assert f"▶ {other.mission}" in screen_text(app)
    await press(pilot, "up")
    await wait_for(
        pilot,
        lambda: session.loaded == plans[hardware] and session.runner_started,
        20,
        "hardware loaded again",
    )
    await pilot.pause(0.3)
    assert "▶ hardware" in screen_text(app) and "● loaded" in screen_text(app)

    await press(pilot, "t")
    screen = await wait_state(pilot, State.TAKE_OFF, 15)
    assert " TAKE_OFF " in screen and "[h] HOLD  [l] LAND  [s] SAFETY  [k] KILL" in screen
    assert "preflight (at the last TAKE_OFF)" in screen and "✔ parameters" in screen
    await press(pilot, "down")  # the plan is fixed once the take-off is commanded: ↓ now
    await wait_for(
        pilot,
        lambda: any("GOTO waypoint: B" in t for t in log_texts(app)),
        5,
        "GOTO's waypoint picked",
    )
    await wait_for(pilot, lambda: panel(app, "fleet").count("ARMED") == 4, 15, "four armed")
    assert panel(app, "fleet").count("OFFBOARD") == 4

    screen = await wait_state(pilot, State.HOVER, 40)
    assert "[f] FOLLOW" in screen and "fixed in flight" in screen
    await press(pilot, "q")  # quitting in the air is refused
    await wait_for(pilot, lambda: any("quit refused" in t for t in log_texts(app)), 5, "no quit")
    assert app.is_running

    # A first kill request and a cancel change nothing.
    await press(pilot, "k")
    await pilot.pause(0.2)
    assert "KILL force-disarms all four" in screen_text(app)
    await press(pilot, "escape")
    await wait_for(pilot, lambda: "kill cancelled" in log_texts(app), 5, "kill cancelled")

    await press(pilot, "f")
    screen = await wait_state(pilot, State.FOLLOW_TRAJ, 5)
    await pilot.pause(3.0)
    screen = screen_text(app)
    assert " FOLLOW_TRAJ " in screen and "allowed now: [h] HOLD  [s] SAFETY  [k] KILL" in screen
    assert "|Δp| m" in screen and "plan t " in screen and "T1 " in screen and "ΔP " in screen
    assert all(any(v == v for v in s) for s in app.view.tension_n), "tension plots stay empty"
    ticks, first_utc_ns = app.view.ticks, app.view.last_tick.snapshot.t_utc_ns
    await pilot.pause(1.0)
    # the ticks the screen took over this second, checked against the log's after the flight
    shown.append((first_utc_ns, app.view.last_tick.snapshot.t_utc_ns, app.view.ticks - ticks))

    # HOLD from the keyboard, 4 s into the plan (the plan's end by itself, TRAJECTORY_DONE,
    # is the disk-filling flight's, tests/test_flightlog_full_disk.py, and simulated time's)
    await press(pilot, "h")
    screen = await wait_state(pilot, State.HOVER, 5)
    assert "[f] FOLLOW" in screen, screen
    # GOTO before the niced worker has built its NLP is refused (a loaded machine: 30 s)
    await wait_for(
        pilot, lambda: any("re-planner ready" in t for t in log_texts(app)), 120, "the re-planner"
    )
    await press(pilot, "g")  # re-plan from here to B; the operator reads its summary

    def summary_shown() -> bool:
        return any("re-plan to B: " in t and "FOLLOW flies it" in t for t in log_texts(app))

    await wait_for(pilot, summary_shown, 20, "the re-plan's summary")
    await press(pilot, "l")  # landing instead drops it
    await wait_for(
        pilot,
        lambda: any("re-plan to B dropped" in t for t in log_texts(app)),
        5,
        "the re-plan dropped",
    )
    screen = await wait_state(pilot, State.LANDING, 5)
    assert " LANDING " in screen and "[h] HOLD" in screen
    await pilot.pause(1.0)
    await press(pilot, "s")
    screen = await wait_state(pilot, State.SAFETY, 5)
    assert "SAFETY — holding, then descending and disarming" in screen
    assert "SAFETY from keyboard" in screen
    screen = await wait_state(pilot, State.GROUND, 40)
    await wait_for(pilot, lambda: panel(app, "fleet").count("disarmed") == 4, 10, "four disarmed")
    assert any("flight over: landed in SAFETY" in t for t in log_texts(app))

    # On the ground, after the flight: a confirmed kill goes through both prompts.
    await wait_for(
        pilot, lambda: len(session.results) == 1 and session.runner_started, 20, "the next runner"
    )

    # The kill must be confirmed within 3 s of flight time: not while the next runner's
    # re-planner builds its NLP beside the UI (the two KILLs came 3.85 s apart then, on a
    # loaded machine).
    def next_replanner_ready() -> bool:
        texts = log_texts(app)
        over = max(i for i, t in enumerate(texts) if t.startswith("flight over"))
        return any("re-planner ready" in t for t in texts[over:])

    await wait_for(pilot, next_replanner_ready, 120, "the next runner's re-planner")
    # The second y follows the screen's own prompt, as an operator's does. The window is
    # timed between the two presses (each command carries when it was pressed): beside two
    # busy loops the KILLs once reached the runner more than 3 s apart.
    await press(pilot, "k", "y")
    await wait_for(pilot, lambda: "Press y again" in screen_text(app), 5, "the prompt")
    await press(pilot, "y")
    await wait_for(pilot, lambda: any("kill requested" in t for t in log_texts(app)), 10, "ask")
    await wait_for(pilot, lambda: any("kill confirmed" in t for t in log_texts(app)), 10, "kill")
    await wait_for(pilot, lambda: len(session.results) == 2, 10, "the killed flight's result")
