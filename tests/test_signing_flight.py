"""Signed links in flight: the hardware mission flown on a mock whose vehicles and payload
require signing, by the TUI's flight path (its flight side, a child process, commanded as
the keyboard commands it), which also serves the Foxglove live view (`fly --foxglove` with
the operator's UI): a WebSocket client receives the scene and batteries, each message as
the flight side's log has it. A vehicle that answers unsigned is refused at the preflight,
naming it."""

from __future__ import annotations

import asyncio
import sys
import time
from pathlib import Path

import pytest
from mcap.reader import make_reader

from groundstation.fleet.config import load_fleet, parse_fleet
from groundstation.fleet.signing import create_key_file
from groundstation.flightlog.live import LiveAddress
from groundstation.fly.assembly import FlightSpec, fly_mock
from groundstation.fly.plans import list_plans
from groundstation.fly.target import MockTarget
from groundstation.fly.wire import LogLine
from groundstation.mission.config import RunnerConfig
from groundstation.mission.machine import State
from groundstation.mission.script import load_script
from groundstation.mock.process import MockProcess
from groundstation.operator.commands import Command
from groundstation.planning.planfile import load_plan
from groundstation.tomlfile import read_toml
from groundstation.tui.link import FlightLink
from tests.simtime_support import TRACKING_BOUNDS_M

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
from foxglove_client import LiveClient

ROOT = Path(__file__).resolve().parents[1]
FLEET = ROOT / "missions" / "fleet.toml"
URL_NOTE = "Foxglove live view: "
TRACKING_MAX_M = TRACKING_BOUNDS_M["ldp"][0]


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


def _notes(fed: list) -> list[str]:
    """The live view's address notes among the feed's items."""
    return [r.text for r in fed if isinstance(r, LogLine) and r.text.startswith(URL_NOTE)]


def _logged_messages(path: Path) -> dict[tuple[str, int], list[bytes]]:
    logged: dict[tuple[str, int], list[bytes]] = {}
    with open(path, "rb") as f:
        for _, channel, message in make_reader(f).iter_messages():
            logged.setdefault((channel.topic, message.log_time), []).append(message.data)
    return logged


@pytest.mark.wall_s(32)
@pytest.mark.timeout(180)
def test_the_tui_flight_path_flies_the_hardware_mission_on_signed_links_and_serves_it_live(
    tmp_path,
):
    fleet, keys = _signed_fleet(tmp_path)
    plans = list_plans(ROOT / "missions" / "plans")
    hardware = next(i for i, c in enumerate(plans) if c.mission == "hardware")
    log_dir = tmp_path / "logs"
    fed: list = []  # the feed's items, in order, as the UI takes them

    def drained(predicate):
        def check() -> bool:
            while link.feed:
                fed.append(link.feed.popleft())
            return predicate()

        return check

    client = None
    with MockProcess.for_fleet(fleet) as mock:
        spec = FlightSpec(
            fleet,
            MockTarget.of(mock),
            RunnerConfig(replan=False),
            str(log_dir),
            foxglove=LiveAddress("127.0.0.1", 0),
        )
        link = FlightLink(spec, plans, hardware, output_path=log_dir / "flight_side.out")
        link.start()
        try:
            assert link.ready.wait(60) and link.runner_started, link.error
            _wait(drained(lambda: bool(_notes(fed))), 10, "the live view's address")
            (note,) = _notes(fed)
            client = LiveClient(note.removeprefix(URL_NOTE).split()[0])
            assert client.connected.wait(20), client.error
            link.command(Command.TAKE_OFF, "keyboard")
            _wait(drained(lambda: link.state is State.HOVER), 60, "HOVER")
            link.command(Command.FOLLOW, "keyboard")
            _wait(drained(lambda: link.state is State.FOLLOW_TRAJ), 10, "FOLLOW_TRAJ")
            _wait(drained(lambda: link.state is State.HOVER), 30, "HOVER after the plan")
            link.command(Command.LAND, "keyboard")
            _wait(drained(lambda: bool(link.results)), 60, "the flight's end")
            truth = mock.truth()
        finally:
            link.stop()
            if client is not None:
                client.stop()
    fed.extend(link.feed)
    (result,) = link.results
    assert result.ok and result.reason == "landed", result
    assert result.max_tracking_error_m <= TRACKING_MAX_M, result.max_tracking_error_m
    assert link.exitcode == 0
    texts = [getattr(r, "text", "") for r in fed]
    assert "signing: 5 links signed with their keys" in texts, texts
    # every frame the ground station sent was signed with the vehicle's key
    assert all(v["signing"] and v["rx_refused"] == 0 for v in truth["vehicles"]), truth
    assert all(not v["armed"] for v in truth["vehicles"])
    # no key material anywhere the flight wrote: logs and the flight side's output
    written = b"".join(p.read_bytes() for p in log_dir.rglob("*") if p.is_file())
    assert len(link.log_paths) == 1 and written
    for key in keys:
        assert key not in written and key.hex().encode() not in written
    # the live view: the scene and the batteries, each message as the log has it
    assert client.error is None, repr(client.error)
    got = client.topics()
    for topic in ("/scene", "/tf", "/scene/static", "/vehicle/0/battery", "/vehicle/3/battery"):
        assert got.get(topic, 0) > 0, (topic, got)
    logged = _logged_messages(link.log_paths[0])
    stray = [m for m in client.messages if m.data not in logged.get((m.topic, m.log_time_ns), ())]
    assert not stray, stray[:3]


@pytest.mark.wall_s(5)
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
