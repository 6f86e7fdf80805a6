"""A fleet of three vehicles on a three-cable payload. Flown with `fly --mock` in real time
(take-off, landing from the climb): the mock starts the fleet's own vehicles and payload,
messages count three, the log and the whole flight's report have three vehicles. The whole
mission (FOLLOW_TRAJ too) in simulated time, logged: three cable columns, and its report's
FOLLOW_TRAJ figures have three. A plan for the four-cable payload is refused before
anything starts."""

from __future__ import annotations

import json
import tomllib
from pathlib import Path

import pytest

from groundstation.cli import main
from groundstation.flightlog import read_flight
from groundstation.mission.machine import State
from groundstation.model import PayloadParams
from groundstation.report.cli import report_for

from .simtime_support import assert_all_down_and_disarmed, fly_recorded, transitions
from .test_model import ring_attachments_params

ROOT = Path(__file__).resolve().parents[1]
FLEET = ROOT / "missions" / "fleet.toml"
PLAN4 = ROOT / "missions" / "plans" / "hardware.plan.json"
# LAND 5 s into the take-off (arming, then 0.5 m/s up: about 2 m). What only the real path
# shows needs no HOVER; the payload lifted and held on three cables, the cable commands'
# three columns (the runner commands tensions in HOVER and FOLLOW_TRAJ only) and FOLLOW_TRAJ
# are the simulated-time flight's below, through the same recorder.
CLIMB_AND_LAND = "TAKE_OFF\nwait TAKE_OFF\nsleep 5\nLAND\nwait GROUND\n"


def _toml(value) -> str:
    if isinstance(value, tuple | list):
        return "[" + ", ".join(_toml(v) for v in value) + "]"
    return repr(value)


@pytest.fixture(scope="module")
def three(tmp_path_factory):
    """(fleet file, plan file) of three vehicles on a ring of three cables: the hardware
    mission planned for that payload."""
    d = tmp_path_factory.mktemp("three")
    params = ring_attachments_params(3)
    model = (
        f"attachments_body_m = {_toml(params.attachments_body_m)}\n"
        f"sector_center_deg = {_toml(params.sector_center_deg)}\n"
    )
    text = FLEET.read_text()
    head, *vehicles = text.split("[[vehicles]]")
    head = head.replace("../firmware_params", str(ROOT / "firmware_params"))
    fleet = d / "fleet3.toml"
    fleet.write_text(
        head
        + "[payload.model]\n"
        + model
        + "\n"
        + "".join("[[vehicles]]" + v for v in vehicles[:3]).replace(
            "../firmware_params", str(ROOT / "firmware_params")
        )
    )
    mission = d / "hardware3.toml"
    mission.write_text((ROOT / "missions" / "hardware.toml").read_text() + "\n[model]\n" + model)
    plan = d / "hardware3.plan.json"
    assert main(["plan", str(mission), "-o", str(plan)]) == 0
    return fleet, plan


def test_a_four_cable_plan_for_three_vehicles_is_refused(three, tmp_path, capsys):
    fleet, _ = three
    logs = tmp_path / "logs"
    argv = [
        "fly",
        "--headless",
        "--mock",
        "--mock-fleet",
        str(fleet),
        "--plan",
        str(PLAN4),
        "--log-dir",
        str(logs),
    ]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert "plan made for a payload on 4 cables; the fleet's payload model has 3" in err, err
    assert "Traceback" not in err and not logs.exists()
    assert len(tomllib.loads(fleet.read_text())["vehicles"]) == 3
    # The mock itself refuses a payload whose cables are not one per vehicle.
    four = json.dumps(PayloadParams().to_dict())
    assert main(["mock", "--vehicles", "3", "--payload-model", four]) == 2
    assert "--payload-model: 4 cables for --vehicles 3" in capsys.readouterr().err


@pytest.mark.wall_s(18)
@pytest.mark.timeout(150)
def test_three_vehicle_fleet_flies_with_mock(three, tmp_path, capsys):
    """`fly --mock --mock-fleet FLEET3`: three mock vehicles and the three-cable payload,
    take-off, landing from the climb; the events count three; the log and its report (the
    whole flight) have three."""
    fleet, plan = three
    script = tmp_path / "climb_and_land.txt"
    script.write_text(CLIMB_AND_LAND)
    argv = [
        "fly",
        "--headless",
        "--mock",
        "--mock-fleet",
        str(fleet),
        "--plan",
        str(plan),
        "--script",
        str(script),
        "--log-dir",
        str(tmp_path),
    ]
    rc = main(argv)
    out = capsys.readouterr().out
    assert rc == 0, out
    assert "arm: all three ok" in out and "offboard: all three ok" in out, out
    assert "four" not in out, out
    (log_path,) = tmp_path.glob("*_hardware3_ldp.mcap")
    log = read_flight(log_path)
    assert log.complete and log.metadata.vehicle_sysids == (1, 2, 3)
    assert [e.fields["to_state"] for e in log.transitions] == [
        s.value for s in (State.TAKE_OFF, State.LANDING, State.GROUND)
    ]
    assert sorted(log.vehicles) == [0, 1, 2] and sorted(log.batteries) == [0, 1, 2]
    assert all(not series.armed[-1] for series in log.vehicles.values())
    assert all(series.pos_ned_m[:, 2].min() < -1.0 for series in log.vehicles.values())
    figures = report_for(str(log_path), True, 0.02).figures
    assert figures.n_vehicles == 3 and len(figures.energy_per_vehicle_wh) == 3
    assert all(e > 0 for e in figures.energy_per_vehicle_wh) and figures.avg_total_power_w > 0


@pytest.mark.alone  # CPU-bound for seconds: beside a real-time flight it starves it
def test_three_vehicle_fleet_flies_the_whole_mission_in_simulated_time(three, tmp_path):
    """The default script on the three-vehicle fleet's mock world, logged: every phase,
    three disarmed on the ground, and the report's FOLLOW_TRAJ figures for three."""
    fleet, plan = three
    flight, log_path = fly_recorded(tmp_path, plan_path=plan, fleet_path=fleet)
    assert flight.result.ok, flight.result
    assert transitions(flight.records) == [
        State.TAKE_OFF,
        State.HOVER,
        State.FOLLOW_TRAJ,
        State.HOVER,
        State.LANDING,
        State.GROUND,
    ]
    assert len(flight.truth["vehicles"]) == 3
    assert_all_down_and_disarmed(flight.truth)
    log = read_flight(log_path)
    assert log.complete and log.metadata.vehicle_sysids == (1, 2, 3)
    assert log.cable.tensions_n.shape[1] == 3
    figures = report_for(str(log_path), False, 0.02).figures
    assert figures.segment == "FOLLOW_TRAJ", figures.segment
    assert figures.n_vehicles == 3 and len(figures.energy_per_vehicle_wh) == 3
    assert figures.avg_total_power_w > 0 and figures.avg_tension_variance_n2 >= 0
