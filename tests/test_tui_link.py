"""The UI process and the flight side (a child process) watch each other: a UI that dies with
the vehicles in the air leaves the flight side to fly SAFETY (hold, descend, disarm) and
exit, recorded in the flight's log; a flight side that dies is an alarm on the UI's screen."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from groundstation.fleet.config import load_fleet, with_urls
from groundstation.flightlog import read_flight
from groundstation.fly.assembly import FlightSpec
from groundstation.fly.plans import list_plans
from groundstation.fly.side import LINK_SOURCE
from groundstation.fly.target import MockTarget
from groundstation.mock.link import free_udp_ports
from groundstation.mock.process import MockProcess
from groundstation.tui.app import GroundStationApp
from groundstation.tui.link import FlightLink

from .procfs import alive
from .tui_support import screen_text, wait_for

ROOT = Path(__file__).resolve().parents[1]
FLEET = ROOT / "missions" / "fleet.toml"


@pytest.mark.wall_s(19)
@pytest.mark.timeout(180)
def test_a_killed_ui_is_safety_and_the_flight_side_lands_disarmed(tmp_path):
    with MockProcess() as mock:
        target = MockTarget.of(mock)
        ui = subprocess.Popen(
            [
                sys.executable,
                "-m",
                "tests.tui_parent",
                ",".join(target.urls),
                str(target.control_port),
                str(tmp_path),
                target.clock_path,
            ],
            cwd=ROOT,
            stdout=subprocess.PIPE,
            text=True,
        )
        side_pid = None
        try:
            first = ui.stdout.readline()
            assert first.startswith("flight side "), first
            side_pid = int(first.split()[-1])
            line = ui.stdout.readline()
            assert line == "airborne\n", line + ui.stdout.read()
            vehicles = mock.truth()["vehicles"]
            assert all(v["armed"] and v["in_air"] for v in vehicles), vehicles
            ui.kill()  # SIGKILL: no goodbye on the pipe, the kernel just closes it
            ui.wait(10)
            deadline = time.monotonic() + 60
            while alive(side_pid) and time.monotonic() < deadline:
                time.sleep(0.2)
            assert not alive(side_pid), "the flight side did not end after SAFETY"
            vehicles = mock.truth()["vehicles"]
            assert not any(v["armed"] or v["in_air"] for v in vehicles), vehicles
            assert all(-v["pos_ned_m"][2] < 0.2 for v in vehicles), vehicles
        finally:
            if ui.poll() is None:
                ui.kill()
                ui.wait()
            if side_pid is not None and alive(side_pid):
                os.kill(side_pid, signal.SIGKILL)
    logs = list(tmp_path.glob("*.mcap"))
    assert len(logs) == 1, logs
    log = read_flight(logs[0])
    assert log.complete, "the flight side did not close its log"
    moves = [(e.fields["from_state"], e.fields["to_state"]) for e in log.transitions]
    assert moves[-2:] == [("TAKE_OFF", "SAFETY"), ("SAFETY", "GROUND")], moves
    commands = [(e.fields["source"], e.fields["command"]) for e in log.operator_commands]
    assert (LINK_SOURCE, "SAFETY (move)") in commands, commands
    assert any("the operator's UI is gone" in e.fields["message"] for e in log.alarms), log.alarms
    assert not any(series.armed[-1] for series in log.vehicles.values())


async def test_a_dead_flight_side_is_an_alarm_on_screen(tmp_path):
    ports = free_udp_ports(5)  # nobody there: the flight side waits for the fleet
    urls = [f"udpin://127.0.0.1:{p}" for p in ports]
    config = with_urls(load_fleet(FLEET), urls[:4], urls[4])
    spec = FlightSpec(config, log_dir=str(tmp_path))
    link = FlightLink(spec, list_plans(ROOT / "missions" / "plans"))
    link.start()
    app = GroundStationApp(link)
    try:
        async with app.run_test(size=(150, 50)) as pilot:
            up = lambda: any("connecting to 4" in line.text for line in app.view.log)  # noqa: E731
            await wait_for(pilot, up, 30, "the flight side up")
            assert "FLIGHT SIDE DOWN" not in screen_text(app)
            os.kill(link.process.pid, signal.SIGKILL)
            await wait_for(pilot, lambda: app.view.side_down != "", 10, "the side down")
            await pilot.pause(0.2)
            screen = screen_text(app)
            assert "FLIGHT SIDE DOWN — no setpoints: PX4 failsafes only" in screen, screen
            assert "the flight side exited (code -9)" in screen
            assert app.query_one("#banner").has_class("alarm")
    finally:
        link.stop()
    assert link.exitcode == -signal.SIGKILL
