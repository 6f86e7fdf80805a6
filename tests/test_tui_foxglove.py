"""`groundstation fly --foxglove` with the operator's UI: the flight side (a child process)
serves the live view, and a WebSocket client receives a mock flight's scene and batteries,
each message as the flight side's log has it. The UI is left out (FlightLink is what the
app drives): take off, hover, land."""

from __future__ import annotations

import sys
import time
from pathlib import Path

import pytest
from mcap.reader import make_reader

from groundstation.fleet.config import load_fleet
from groundstation.flightlog.live import LiveAddress
from groundstation.fly.assembly import FlightSpec
from groundstation.fly.plans import list_plans
from groundstation.fly.target import MockTarget
from groundstation.fly.wire import LogLine
from groundstation.mission.machine import State
from groundstation.mock.process import MockProcess
from groundstation.operator.commands import Command
from groundstation.tui.link import FlightLink

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
from foxglove_client import LiveClient

ROOT = Path(__file__).resolve().parents[1]
URL_NOTE = "Foxglove live view: "


def _until(predicate, timeout_s: float, what: str, link: FlightLink) -> None:
    deadline = time.monotonic() + timeout_s
    while not predicate():
        assert time.monotonic() < deadline, f"{what}: still {link.state} ({link.error})"
        time.sleep(0.05)


@pytest.mark.timeout(180)
def test_the_flight_side_serves_the_live_view(tmp_path):
    plans = list_plans(ROOT / "missions" / "plans")
    hardware = next(i for i, c in enumerate(plans) if c.mission == "hardware")
    notes: list[str] = []

    def drain() -> None:
        while link.feed:
            item = link.feed.popleft()
            if isinstance(item, LogLine):
                notes.append(item.text)

    client = None
    with MockProcess() as mock:
        spec = FlightSpec(
            load_fleet(ROOT / "missions" / "fleet.toml"),
            MockTarget.of(mock),
            log_dir=str(tmp_path),
            foxglove=LiveAddress("127.0.0.1", 0),
        )
        link = FlightLink(spec, plans, hardware)
        link.start()
        try:
            assert link.ready.wait(90) and link.runner_started, link.error
            drain()
            (note,) = [n for n in notes if n.startswith(URL_NOTE)]
            client = LiveClient(note.removeprefix(URL_NOTE).split()[0])
            assert client.connected.wait(20), client.error
            link.command(Command.TAKE_OFF, "keyboard")
            _until(lambda: (drain(), link.state is State.HOVER)[1], 90, "HOVER", link)
            time.sleep(1.0)
            link.command(Command.LAND, "keyboard")
            _until(lambda: (drain(), bool(link.results))[1], 90, "landed", link)
        finally:
            link.stop()
            if client is not None:
                client.stop()
    assert link.results[0].ok, link.results[0]
    assert client.error is None, repr(client.error)
    got = client.topics()
    for topic in ("/scene", "/tf", "/scene/static", "/vehicle/0/battery", "/vehicle/3/battery"):
        assert got.get(topic, 0) > 0, (topic, got)
    (log,) = link.log_paths
    logged: dict[tuple[str, int], list[bytes]] = {}
    with open(log, "rb") as f:
        for _, channel, message in make_reader(f).iter_messages():
            logged.setdefault((channel.topic, message.log_time), []).append(message.data)
    stray = [m for m in client.messages if m.data not in logged.get((m.topic, m.log_time_ns), ())]
    assert not stray, stray[:3]
