"""Random bytes and malformed MAVLink frames to every port: ignored, no crash, no stall.

25 000 hostile datagrams reach each port (about 5 000 of each of the five kinds), counted by
the mock itself (sending is paced by its counters, so none is lost to a full socket buffer);
afterwards the mock still answers pymavlink and MAVSDK on every port."""

from __future__ import annotations

import asyncio
import json
import random
import socket
import struct
import time
from pathlib import Path

import pytest
from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mavlink

from groundstation.fleet.config import load_fleet
from groundstation.fleet.fleet import Fleet
from groundstation.fleet.params import compare_fleet
from groundstation.fly.target import fleet_on_mock
from groundstation.mock.process import MockProcess

pytestmark = pytest.mark.timeout(900)
ROOT = Path(__file__).resolve().parents[1]
# 10⁵ took twice as long here (20-23 s against 11.5 s, the MAVSDK checks after it alike),
# through the same parser paths on the same five kinds
DATAGRAMS_PER_PORT = 25_000
BATCH = 500  # per port, then wait for the mock to have read them
BACKLOG = 2_000  # datagrams per port the mock may be behind before sending pauses


def garbage(rng: random.Random, frames: list[bytes]) -> bytes:
    """One hostile datagram: random bytes, or a real frame truncated / bit-flipped /
    re-lengthed, or a well-formed frame of a random message id with a random payload."""
    kind = rng.randrange(5)
    if kind == 0:
        return rng.randbytes(rng.randrange(1, 300))
    frame = bytearray(rng.choice(frames))
    if kind == 1:
        return bytes(frame[: rng.randrange(1, len(frame))])
    if kind == 2:
        i = rng.randrange(len(frame))
        frame[i] ^= 1 << rng.randrange(8)
        return bytes(frame)
    if kind == 3:
        frame[1] = rng.randrange(256)  # payload length that lies
        return bytes(frame) + rng.randbytes(rng.randrange(0, 40))
    payload = rng.randbytes(rng.randrange(0, 255))
    msgid = rng.randrange(1 << 24)
    header = struct.pack(
        "<BBBBBBBHB", 0xFD, len(payload), 0, 0, 0, 250, 190, msgid & 0xFFFF, msgid >> 16
    )
    return header + payload + rng.randbytes(2)


def sample_frames() -> list[bytes]:
    mav = mavlink.MAVLink(None, srcSystem=250, srcComponent=190)
    msgs = [
        mavlink.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3),
        mavlink.MAVLink_command_long_message(1, 1, 512, 0, 148, 0, 0, 0, 0, 0, 0),
        mavlink.MAVLink_param_set_message(1, 1, b"NAV_RCL_ACT", 2.0, 6),
        mavlink.MAVLink_set_position_target_local_ned_message(
            0, 1, 1, 1, 0, 1, 2, -3, 0, 0, 0, 0, 0, 0, 0, 0
        ),
        mavlink.MAVLink_timesync_message(0, 123),
    ]
    return [m.pack(mav) for m in msgs]


@pytest.fixture
def mock_fuzzed():
    with MockProcess(n_vehicles=4) as proc:
        yield proc


def received(proc: MockProcess) -> list[int]:
    """Datagrams each port has read so far (vehicles in order, then the payload)."""
    truth = proc.truth()
    return [v["rx_datagrams"] for v in truth["vehicles"]] + [truth["payload"]["rx_datagrams"]]


@pytest.mark.wall_s(12)
def test_hostile_datagrams_are_ignored(mock_fuzzed):
    ports = mock_fuzzed.ports
    targets = [*ports.listen_ports, ports.payload_listen_port]
    rng = random.Random(4)
    frames = sample_frames()
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    start = received(mock_fuzzed)
    sent = 0
    read = [0] * len(targets)
    while min(read) < DATAGRAMS_PER_PORT:
        for _ in range(BATCH):
            for port in targets:
                sock.sendto(garbage(rng, frames), ("127.0.0.1", port))
        sent += BATCH
        # pace by what the mock has read: a full socket buffer would drop the surplus
        deadline = time.monotonic() + 10
        while True:
            read = [n - n0 for n, n0 in zip(received(mock_fuzzed), start, strict=True)]
            if min(read) >= sent - BACKLOG or time.monotonic() > deadline:
                break
            time.sleep(0.005)
    sock.close()
    assert min(read) >= DATAGRAMS_PER_PORT, read

    # The control channel shrugs off a garbage line and still answers.
    with socket.create_connection(("127.0.0.1", mock_fuzzed.ready["control_port"]), 3) as c:
        f = c.makefile("rwb")
        f.write(b"\x00\xffnot json\n")
        f.flush()
        assert json.loads(f.readline())["ok"] is False

    # Still alive, not stalled (simulated time keeps pace), answering on every port.
    assert mock_fuzzed.alive()
    before = mock_fuzzed.truth()
    time.sleep(1.0)
    truth = mock_fuzzed.truth()
    assert truth["sim_time_s"] - before["sim_time_s"] > 0.5
    assert not any(v["armed"] for v in truth["vehicles"])  # no frame here arms
    for i, port in enumerate(ports.listen_ports):
        conn = mavutil.mavlink_connection(
            f"udpout:127.0.0.1:{port}", source_system=251, dialect="common"
        )
        conn.mav.heartbeat_send(6, 8, 0, 0, 0)
        conn.mav.param_request_read_send(i + 1, 1, b"MAV_SYS_ID", -1)
        deadline = time.monotonic() + 3
        got = set()
        while time.monotonic() < deadline and got != {"HEARTBEAT", "PARAM_VALUE"}:
            msg = conn.recv_match(type=["HEARTBEAT", "PARAM_VALUE"], blocking=True, timeout=0.5)
            if msg is not None and msg.get_srcSystem() == i + 1:
                got.add(msg.get_type())
        conn.close()
        assert got == {"HEARTBEAT", "PARAM_VALUE"}, (port, got)

    # MAVSDK connects to all five systems, gets their telemetry and reads every parameter.
    asyncio.run(_mavsdk_answers(mock_fuzzed))


async def _mavsdk_answers(proc: MockProcess) -> None:
    fleet_file = load_fleet(ROOT / "missions" / "fleet.toml")
    config = fleet_on_mock(fleet_file, proc.ports.urls(), proc.ready.get("local_origins", "own"))
    fleet = await Fleet.connect(config)
    try:
        await fleet.wait_for_telemetry()
        params = await compare_fleet(fleet)
        assert params and all(c.vehicle_value is not None for c in params)
    finally:
        fleet.close()
