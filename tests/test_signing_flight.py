"""Signed links in flight: the hardware mission flown on a mock whose vehicles and payload
require signing, by the TUI's flight path (its flight side, commanded as the keyboard
commands it); and a vehicle that answers unsigned refused at the preflight, naming it."""

from __future__ import annotations

import asyncio
import time
from pathlib import Path

import pytest

from groundstation.fleet.config import load_fleet, parse_fleet
from groundstation.fleet.signing import create_key_file
from groundstation.fly.assembly import FlightSpec, fly_mock
from groundstation.fly.plans import list_plans
from groundstation.fly.target import MockTarget
from groundstation.mission.config import RunnerConfig
from groundstation.mission.machine import State
from groundstation.mission.script import load_script
from groundstation.mock.process import MockProcess
from groundstation.operator.commands import Command
from groundstation.planning.planfile import load_plan
from groundstation.tomlfile import read_toml
from groundstation.tui.link import FlightLink

ROOT = Path(__file__).resolve().parents[1]
FLEET = ROOT / "missions" / "fleet.toml"


def _signed_fleet(tmp_path: Path):
    """The project's fleet file with every link signed, each with a new key of its own."""
    doc = read_toml(FLEET, "fleet file", ValueError)
    keys = []
    for table in [*doc["vehicles"], doc["payload"]]:
        path = tmp_path / "keys" / f"system{table['system_id']}.key"
        path.parent.mkdir(exist_ok=True)
        keys.append(create_key_file(path))
        table["signing"] = {"key": str(path), "link_id": 1}
    return parse_fleet(doc, str(FLEET), FLEET.parent), keys


def _wait(predicate, timeout_s: float, what: str) -> None:
    deadline = time.monotonic() + timeout_s
    while not predicate():
        assert time.monotonic() < deadline, f"no {what} within {timeout_s} s"
        time.sleep(0.05)


@pytest.mark.timeout(180)
def test_the_tui_flight_path_flies_the_hardware_mission_on_signed_links(tmp_path):
    fleet, keys = _signed_fleet(tmp_path)
    plans = list_plans(ROOT / "missions" / "plans")
    hardware = next(i for i, c in enumerate(plans) if c.mission == "hardware")
    log_dir = tmp_path / "logs"
    with MockProcess.for_fleet(fleet) as mock:
        spec = FlightSpec(fleet, MockTarget.of(mock), RunnerConfig(replan=False), str(log_dir))
        link = FlightLink(spec, plans, hardware, output_path=log_dir / "flight_side.out")
        link.start()
        try:
            assert link.ready.wait(60) and link.runner_started, link.error
            link.command(Command.TAKE_OFF, "keyboard")
            _wait(lambda: link.state is State.HOVER, 60, "HOVER")
            link.command(Command.FOLLOW, "keyboard")
            _wait(lambda: link.state is State.FOLLOW_TRAJ, 10, "FOLLOW_TRAJ")
            _wait(lambda: link.state is State.HOVER, 30, "HOVER after the plan")
            link.command(Command.LAND, "keyboard")
            _wait(lambda: bool(link.results), 60, "the flight's end")
            truth = mock.truth()
        finally:
            link.stop()
    (result,) = link.results
    assert result.ok and result.reason == "landed", result
    assert link.exitcode == 0
    texts = [getattr(r, "text", "") for r in link.feed]
    assert "signing: 5 links signed with their keys" in texts, texts
    # every frame the ground station sent was signed with the vehicle's key
    assert all(v["signing"] and v["rx_refused"] == 0 for v in truth["vehicles"]), truth
    assert all(not v["armed"] for v in truth["vehicles"])
    # no key material anywhere the flight wrote: logs and the flight side's output
    written = b"".join(p.read_bytes() for p in log_dir.rglob("*") if p.is_file())
    assert len(link.log_paths) == 1 and written
    for key in keys:
        assert key not in written and key.hex().encode() not in written


@pytest.mark.timeout(120)
def test_a_vehicle_answering_unsigned_is_refused_at_the_preflight(tmp_path):
    fleet, _ = _signed_fleet(tmp_path)
    unprovisioned = [
        f"--signing-key={v.system_id}={v.signing.key_path}"
        for v in [*fleet.vehicles, fleet.payload]
        if v.system_id != 3
    ]
    plan = load_plan(ROOT / "missions" / "plans" / "hardware.plan.json", fleet.model)
    with MockProcess(sysids=(1, 2, 3, 4), extra_args=unprovisioned) as mock:
        result = asyncio.run(
            fly_mock(mock, fleet, plan, load_script(None), RunnerConfig(replan=False))
        )
        truth = mock.truth()
    assert not result.ok and result.final_state is State.GROUND
    assert "signing" in result.reason and "vehicle3 answers unsigned" in result.reason, result
    assert not any(v["armed"] for v in truth["vehicles"])
    assert load_fleet(FLEET).vehicles[0].signing is None  # the project's own file signs nothing
