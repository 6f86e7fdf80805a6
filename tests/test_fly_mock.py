"""Whole flights against the mock, in real time, through the operator's command line: what
only the real process shows (its signals, its exit code and printed lines, its log on disk,
its live view over WebSocket, the telemetry rates the fleet asks PX4 for), and the refusals
before anything flies.

Each scenario flies once and asserts everything it shows. The mission's phases and faults
are flown in simulated time (`tests/test_simtime_*.py`), on the same mock vehicles without
the MAVLink sockets: both controllers' end-to-end flights and their energy comparison, a
vehicle's lost link, a refused arm, a low battery, a stale payload estimate, a failing
control tick, a KILL, a script that ends in LAND or in the air.
"""

from __future__ import annotations

import asyncio
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from groundstation.cli import main as groundstation_main
from groundstation.fleet.config import load_fleet
from groundstation.flightlog import read_flight
from groundstation.flightlog import scene as sc
from groundstation.flightlog import schemas as s
from groundstation.fly.assembly import fly_mock
from groundstation.mission.config import RunnerConfig
from groundstation.mission.machine import State
from groundstation.mission.records import EventKind, MissionEvent
from groundstation.mission.script import load_script
from groundstation.mock.process import MockProcess
from groundstation.planning.planfile import load_plan
from tests.log_validation import log_channels, log_messages

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
from foxglove_client import LiveClient

ROOT = Path(__file__).resolve().parents[1]
FLEET = ROOT / "missions" / "fleet.toml"
PLAN = ROOT / "missions" / "plans" / "hardware.plan.json"


def _hover_through_the_command_line(
    tmp_path, on_line, own_session=False, live: list | None = None
) -> str:
    """`groundstation fly --headless --mock` with a script that hovers for a minute; each
    output line goes to `on_line(proc, line)` until it returns True. Exit 1 expected; the
    whole output is returned. With `live` (a list), `--foxglove 127.0.0.1:0` too, and a
    WebSocket client on the live view from the moment the server is up, stopped when the
    command has exited, is appended to it."""
    script = tmp_path / "hover.txt"
    script.write_text("TAKE_OFF\nwait HOVER\nsleep 60\n")
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "groundstation",
            "fly",
            "--headless",
            "--mock",
            "--plan",
            str(PLAN),
            "--script",
            str(script),
            "--log-dir",
            str(tmp_path),
            *(["--foxglove", "127.0.0.1:0"] if live is not None else []),
        ],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        start_new_session=own_session,
    )
    out = []
    try:
        for line in proc.stdout:
            out.append(line)
            if live is not None and line.startswith("Foxglove live view: "):
                live.append(LiveClient(line.split(": ", 1)[1].strip()))
            if on_line(proc, line):
                break
        out += proc.stdout.readlines()
        assert proc.wait(60) == 1, "".join(out)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        for client in live or ():
            client.stop()
    return "".join(out)


@pytest.mark.wall_s(21)
@pytest.mark.timeout(120)
def test_double_ctrl_c_in_the_air_is_one_safety_landing(tmp_path, capsys):
    """`groundstation fly --headless --mock`, two Ctrl-C 0.3 s apart while the vehicles
    climb in TAKE_OFF: the first is SAFETY, the second is ignored (said so), and the ground
    station flies the descent and disarms every vehicle itself (none left to PX4's Land);
    exit 1. The log, which never reached HOVER, reports with --whole-flight. A WebSocket
    client on `--foxglove` during the flight: it is offered every channel of the log (same
    schema and encoding), and receives the scene and battery channels, each message byte
    for byte as the log has it at the same log time. The batteries came at the 10 Hz the
    fleet asks PX4 for (its default is 0.5 Hz)."""

    def double_ctrl_c_in_the_climb(proc, line) -> bool:
        if "offboard: all four ok" in line:
            time.sleep(4.0)  # half-way up the climb to the formation (≈ 7 s at 0.5 m/s)
            os.killpg(proc.pid, signal.SIGINT)  # as a terminal does: the whole group
            time.sleep(0.3)
            os.killpg(proc.pid, signal.SIGINT)
            return True
        return False

    live: list = []
    text = _hover_through_the_command_line(
        tmp_path, double_ctrl_c_in_the_climb, own_session=True, live=live
    )
    assert "SIGINT: SAFETY" in text and "SAFETY from sigint: move → SAFETY" in text, text
    assert "SIGINT again" in text and "ignored, the SAFETY descent goes on" in text, text
    assert "stopping the runner" not in text and "runner stopped" not in text, text
    assert "SAFETY → GROUND" in text and "flight over: landed in SAFETY" in text, text
    (log_path,) = tmp_path.glob("*_hardware_ldp.mcap")
    log = read_flight(log_path)
    assert log.complete
    assert [e.fields["to_state"] for e in log.transitions] == ["TAKE_OFF", "SAFETY", "GROUND"]
    commands = [(e.fields["source"], e.fields["command"]) for e in log.operator_commands]
    assert commands.count(("sigint", "SAFETY (move)")) == 1, commands
    safety_ns = log.transitions[1].utc_ns
    for series in log.vehicles.values():
        before = series.utc_ns <= safety_ns
        # airborne: how high 4 s of wall time takes the climb depends on the mock's
        # real-time factor (0.32 m at the slowest seen, 1 m at 1.0)
        assert series.armed[before].any() and series.pos_ned_m[before, 2].min() < -0.15
        assert not series.armed[-1] and series.pos_ned_m[-1, 2] > -0.05  # down, disarmed
        assert "LAND" not in set(series.flight_mode)  # never handed to PX4's Land
    out = tmp_path / "report"
    assert (
        groundstation_main(["report", str(log_path), "--whole-flight", "--json", "--out", str(out)])
        == 0
    )
    figures = json.loads(capsys.readouterr().out)
    assert figures["segment"] == "whole flight" and figures["n_vehicles"] == 4
    assert figures["avg_tension_variance_n2"] is None
    assert all(e > 0 for e in figures["energy_per_vehicle_wh"])
    assert figures["avg_total_power_w"] > 0 and figures["energy_spread_wh"] >= 0
    assert any("never reached HOVER" in n for n in figures["notes"]), figures["notes"]
    for battery in log.batteries.values():  # the fleet asked for 10 Hz, PX4's default is 0.5
        span_s = (battery.utc_ns[-1] - battery.utc_ns[0]) / 1e9
        assert len(battery.utc_ns) / span_s > 8.0

    (client,) = live
    assert client.error is None, repr(client.error)
    logged = log_messages(log_path)
    advertised = {c["topic"]: (c["schemaName"], c["encoding"]) for c in client.channels.values()}
    assert advertised == log_channels(log_path)
    got = client.topics()
    for topic in (
        sc.SCENE_TOPIC,
        sc.TF_TOPIC,
        sc.STATIC_TOPIC,
        "/vehicle/0/battery",
        "/vehicle/3/battery",
        s.PAYLOAD_STATE_TOPIC,
    ):
        assert got.get(topic, 0) > 0, (topic, got)
    stray = [m for m in client.messages if m.data not in logged.get((m.topic, m.log_time_ns), ())]
    assert not stray, stray[:3]
    first = min(m.log_time_ns for m in client.messages)
    for topic in (sc.SCENE_TOPIC, "/vehicle/0/battery"):
        in_log = sum(1 for (t, lt), v in logged.items() if t == topic and lt >= first for _ in v)
        assert got[topic] >= 0.95 * in_log, (topic, got[topic], in_log)


@pytest.mark.wall_s(13)
@pytest.mark.timeout(120)
def test_a_third_signal_stops_the_ground_station_in_the_air(tmp_path):
    """SIGTERM in the air (4 s into the climb, as the double Ctrl-C) is SAFETY; a second one
    at once is ignored, a third 0.3 s later stops the ground station at once, in the SAFETY
    hold, and says so."""

    def three_sigterms(proc, line) -> bool:
        if "offboard: all four ok" in line:
            time.sleep(4.0)  # off the ground: 1 s was not, and SAFETY disarmed them at once
            proc.send_signal(signal.SIGTERM)
        if "TAKE_OFF → SAFETY" in line:
            proc.send_signal(signal.SIGTERM)
            time.sleep(0.3)
            proc.send_signal(signal.SIGTERM)
            return True
        return False

    text = _hover_through_the_command_line(tmp_path, three_sigterms)
    assert "SAFETY from sigterm: move → SAFETY" in text
    assert "SIGTERM again" in text and "ignored" in text and "SIGTERM: stopping the runner" in text
    assert "runner stopped before the flight ended" in text, text
    (log_path,) = tmp_path.glob("*_hardware_ldp.mcap")
    log = read_flight(log_path)
    assert log.complete  # the log is closed even when the flight is abandoned
    assert [e.fields["to_state"] for e in log.transitions] == ["TAKE_OFF", "SAFETY"]


@pytest.mark.wall_s(5)
@pytest.mark.timeout(60)
def test_parameter_mismatch_refuses_take_off():
    """The fleet's parameter files not written to the vehicles: the preflight refuses."""
    config = load_fleet(FLEET)
    records: list = []
    with MockProcess() as mock:
        result = asyncio.run(
            fly_mock(
                mock,
                config,
                load_plan(PLAN, config.model),
                load_script(None),
                RunnerConfig(),
                [records.append],
                apply_params=False,
            )
        )
        truth = mock.truth()
    assert not result.ok and result.final_state is State.GROUND
    assert result.preflight.first_failure.name == "parameters"
    assert "COM_OBL_RC_ACT" in result.reason and "MISMATCH" in result.reason
    assert not [
        r for r in records if isinstance(r, MissionEvent) and r.kind is EventKind.TRANSITION
    ]
    assert not any(v["armed"] for v in truth["vehicles"])


def test_invalid_plan_is_refused_before_anything_connects(tmp_path, capsys):
    doc = json.loads(PLAN.read_text())
    doc["model"]["params"]["cable_length_m"] = 3.0  # hash no longer matches
    bad = tmp_path / "bad.plan.json"
    bad.write_text(json.dumps(doc))
    rc = groundstation_main(["fly", "--headless", "--mock", "--plan", str(bad)])
    err = capsys.readouterr().err
    assert rc == 2
    assert "model.hash does not match" in err and "nothing armed" in err
