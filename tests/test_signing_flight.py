"""Signed links: a vehicle that answers unsigned is refused at the preflight, naming it; the
fleet file and its keys the operator's UI flight flies on signed links with
(`tests/test_tui_flight.py`: every frame signed, no key material written, and the Foxglove
live view served beside it, each message as the log has it)."""

from __future__ import annotations

import asyncio
from pathlib import Path

import pytest
from mcap.reader import make_reader

from groundstation.fleet.config import load_fleet, parse_fleet
from groundstation.fleet.signing import create_key_file
from groundstation.fly.assembly import fly_mock
from groundstation.mission.config import RunnerConfig
from groundstation.mission.machine import State
from groundstation.mission.script import load_script
from groundstation.mock.process import MockProcess
from groundstation.planning.planfile import load_plan
from groundstation.tomlfile import read_toml

ROOT = Path(__file__).resolve().parents[1]
FLEET = ROOT / "missions" / "fleet.toml"
URL_NOTE = "Foxglove live view: "  # the line that gives its address


def signed_fleet(tmp_path: Path):
    """The project's fleet file with every link signed, each with a new key of its own."""
    doc = read_toml(FLEET, "fleet file", ValueError)
    keys = []
    for table in [*doc["vehicles"], doc["payload"]]:
        path = tmp_path / "keys" / f"system{table['system_id']}.key"
        path.parent.mkdir(exist_ok=True)
        keys.append(create_key_file(path))
        table["signing"] = {"key": str(path), "link_id": 1}
    return parse_fleet(doc, str(FLEET), FLEET.parent), keys


def logged_messages(*paths: Path) -> dict[tuple[str, int], list[bytes]]:
    """Every message of the logs at `paths`, by (topic, log time)."""
    logged: dict[tuple[str, int], list[bytes]] = {}
    for path in paths:
        with open(path, "rb") as f:
            for _, channel, message in make_reader(f).iter_messages():
                logged.setdefault((channel.topic, message.log_time), []).append(message.data)
    return logged


@pytest.mark.wall_s(5)
@pytest.mark.timeout(120)
def test_a_vehicle_answering_unsigned_is_refused_at_the_preflight(tmp_path):
    fleet, _ = signed_fleet(tmp_path)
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
