"""`groundstation response` flown: on the mock's world in simulated time (every axis measured
and written, a stop, a lost link, a refused arm), once through the CLI on the mock in real
time (Ctrl-C: the signal reaches the landing), and on PX4 SIH. Whatever ends the test, the
vehicle is landed and disarmed."""

from __future__ import annotations

import asyncio
import json
import shutil
import signal
import subprocess
import sys
import time
import tomllib
from pathlib import Path

import pytest

from groundstation.cli import main
from groundstation.fleet.config import load_fleet
from groundstation.fleet.params import apply_fleet
from groundstation.fleet.vehicle import CommandError
from groundstation.mock.faults import parse_fault
from groundstation.mock.world import MockWorld, WorldConfig
from groundstation.response.analysis import analyse
from groundstation.response.cli import one_vehicle
from groundstation.response.flight import ResponseAborted, fly_response
from groundstation.response.record import load_records, save_records
from groundstation.response.signals import AXES, AxisTest
from groundstation.simtime.fleet import SimFleet
from groundstation.simtime.loop import VirtualClock, VirtualTimeLoop

ROOT = Path(__file__).resolve().parents[1]
FLEET = ROOT / "missions" / "fleet.toml"
COMMAND = [sys.executable, "-m", "groundstation", "response"]
SHORT = ["--hover-height", "1.0", "--step-hold", "2.5", "--step-pairs", "1"]
SHORT += ["--chirp-start", "0.25", "--chirp-duration", "6"]


def _short(axis: str, **over) -> AxisTest:
    step = -0.3 if axis == "down" else 0.5
    return AxisTest(axis, step, 4.0, 1, chirp_start_hz=0.25, chirp_s=8.0, **over)


def _fly_sim(tests, faults=(), stop_at_s=None, hover_m=1.0, send_fails_at_s=None):
    """Fly `tests` on one mock vehicle alone in simulated time; (records or the exception
    raised, what was said, the world after, the simulated seconds). From `send_fails_at_s`
    on, sending a setpoint raises OSError (a socket gone)."""
    said: list[str] = []

    async def flight():
        config = one_vehicle(load_fleet(FLEET), 1)
        world = MockWorld(WorldConfig((1,), None, faults=tuple(map(parse_fault, faults))))
        loop = asyncio.get_running_loop()
        clock = VirtualClock(loop)
        fleet = await SimFleet.connect(config, world, clock, payload=False)
        stop = asyncio.Event()
        vehicle = fleet.vehicles[0]
        if send_fails_at_s is not None:
            send = vehicle.send_setpoint

            def failing_send(sp):
                if clock.now_s() >= send_fails_at_s:
                    raise OSError("socket closed")
                send(sp)

            vehicle.send_setpoint = failing_send
        if stop_at_s is not None:
            loop.call_later(stop_at_s, stop.set)
        try:
            await apply_fleet(fleet)
            try:
                out = await fly_response(
                    vehicle, clock, tests, hover_m, 50.0, 0.5, stop, said.append
                )
            except (ResponseAborted, CommandError) as exc:
                out = exc
            return out, said, world, clock.now_s()
        finally:
            fleet.close()

    with asyncio.Runner(loop_factory=VirtualTimeLoop) as runner:
        return runner.run(flight())


def _landed(world: MockWorld) -> bool:
    truth = world.truth()["vehicles"][0]
    return not truth["armed"] and world.physics.on_ground(0)


def _fleet_copy(tmp_path: Path) -> Path:
    fleet = tmp_path / "missions" / "fleet.toml"
    fleet.parent.mkdir()
    shutil.copy(FLEET, fleet)
    shutil.copytree(ROOT / "firmware_params", tmp_path / "firmware_params")
    return fleet


def test_every_axis_is_measured_fitted_written_and_the_vehicle_lands(tmp_path, capsys):
    records, said, world, _ = _fly_sim([_short(a) for a in AXES])
    assert said[-1] == "vehicle1: landed and disarmed" and _landed(world)
    results = [analyse(r) for r in records]
    for result in results:
        assert len(result.steps) == 2, result  # away and back, both counted
        # the mock's IRIS-like vehicle: 1.4–1.7 s rise, < 2 % overshoot (measured)
        assert 0.8 < result.rise_time_s < 2.5 and result.overshoot_percent < 10.0, result
        assert result.step_fit.fit_percent > 80.0, result
        assert result.chirp_fit.fit_percent > 50.0, result
        assert 0.0 <= result.chirp_fit.model.delay_s < 0.15, result
    # the record as saved, analysed and written by the command
    record = tmp_path / "record.json"
    save_records(record, "the mock", records)
    fleet = _fleet_copy(tmp_path)
    assert main(["response", "--analyse", str(record), "--write", str(fleet)]) == 0
    out = capsys.readouterr().out
    assert f"written: {fleet} [airframe.response]" in out
    written = load_fleet(fleet).vehicle_response
    assert written.measured_on == "the mock"
    north = results[0]
    assert written.north.rise_time_s == pytest.approx(north.rise_time_s, abs=1e-4)
    assert written.north.natural_frequency_radps == pytest.approx(
        north.chirp_fit.model.natural_frequency_radps, abs=1e-4
    )
    assert tomllib.loads(fleet.read_text())["airframe"]["mass_kg"] == 1.5  # the rest kept
    assert [r.test for r in load_records(record)[1]] == [r.test for r in records]


def test_analyse_refuses_to_write_a_response_missing_an_axis(tmp_path, capsys):
    records, _, _, _ = _fly_sim([_short("east")])
    record = tmp_path / "record.json"
    save_records(record, "the mock", records)
    fleet = _fleet_copy(tmp_path)
    before = fleet.read_text()
    assert main(["response", "--analyse", str(record), "--write", str(fleet)]) == 1
    assert "needs every axis (north, down not measured)" in capsys.readouterr().err
    assert fleet.read_text() == before


def test_a_stop_in_the_test_lands_and_disarms():
    out, said, world, sim_s = _fly_sim([_short("north")], stop_at_s=12.0)
    assert isinstance(out, ResponseAborted) and str(out) == "stopped by signal"
    assert "vehicle1: north: step +0.5 m, chirp 0.25–2 Hz (18 s)" in said
    assert said[-2:] == ["vehicle1: landing", "vehicle1: landed and disarmed"]
    assert _landed(world) and sim_s < 12.0 + 30.0


def test_a_lost_link_aborts_the_test_and_the_vehicle_is_landed():
    out, said, world, _ = _fly_sim(
        [_short("north", chirp_acceleration_mps2=1.0)],
        faults=["link-loss:vehicle=1,at=12,duration=4"],
    )
    assert isinstance(out, ResponseAborted) and "vehicle1: link lost" in str(out)
    assert said[-1] == "vehicle1: landed and disarmed" and _landed(world)


def test_a_setpoint_stream_that_breaks_aborts_the_test_and_the_vehicle_is_landed():
    out, said, world, _ = _fly_sim([_short("north")], send_fails_at_s=12.0)
    assert isinstance(out, ResponseAborted), out
    assert "the setpoint stream stopped: OSError('socket closed')" in str(out)
    assert said[-2:] == ["vehicle1: landing", "vehicle1: landed and disarmed"]
    assert _landed(world)


def test_a_refused_arm_arms_nothing_and_ends_disarmed():
    out, said, world, _ = _fly_sim([_short("north")], faults=["arm-refuse:vehicle=1"])
    assert isinstance(out, CommandError), out
    assert "vehicle1: north" not in " ".join(said)
    assert said[-1] == "vehicle1: landed and disarmed" and _landed(world)


@pytest.mark.wall_s(15)
@pytest.mark.timeout(180)
def test_ctrl_c_on_the_command_lands_and_disarms():
    """The real path: the mock process, MAVSDK, the signal handler."""
    proc = subprocess.Popen(
        [*COMMAND, "--mock", *SHORT, "--axes", "north"],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    out = []
    for line in proc.stdout:
        out.append(line)
        if "climbing to" in line:  # in the air by the signal: the land is what it shows
            time.sleep(1.0)
            proc.send_signal(signal.SIGINT)
            break
    rest, _ = proc.communicate(timeout=120)
    text = "".join(out) + rest
    assert proc.returncode == 1, text
    assert "vehicle1: landing" in text and "vehicle1: landed and disarmed" in text
    assert "groundstation response: stopped by signal" in text
    assert "north: step" not in text


@pytest.mark.px4
@pytest.mark.xdist_group("px4")
@pytest.mark.timeout(420)
def test_px4_sih_response_is_measured_and_the_vehicle_lands(px4_build, tmp_path):
    record = tmp_path / "record.json"
    done = subprocess.run(
        [
            *COMMAND,
            "--sitl",
            str(px4_build.binary.parent.parent),
            *SHORT,
            "--step-hold",
            "4",
            "--axes",
            "north",
            "--step",
            "1.0",
            "--record",
            str(record),
        ],
        capture_output=True,
        text=True,
        timeout=400,
    )
    assert done.returncode == 0, done.stdout + done.stderr
    assert "vehicle1: landed and disarmed" in done.stdout
    (north,) = json.loads(record.read_text())["results"]
    rise = [s["rise_time_s"] for s in north["steps"]]
    # 4 s holds: 1.6–2.3 s measured; 2.5 s holds, too short to settle, read 1.0–1.3 s
    assert rise and all(0.8 < r < 3.5 for r in rise), north
