"""Virtual-payload mode: the payload hung from autopilots it only hears over MAVLink."""

from __future__ import annotations

import math
import time

import pytest
from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mavlink

from groundstation.mock.link import free_udp_ports
from groundstation.mock.process import VIRTUAL_PAYLOAD_RATE_HZ, MockProcess
from groundstation.mock.virtual_payload import VirtualPayload

pytestmark = pytest.mark.timeout(90)


@pytest.fixture
def mock_autopilots():
    """Four mock vehicles standing in for real PX4s (their own payload is ignored here)."""
    with MockProcess(n_vehicles=4) as proc:
        yield proc


@pytest.mark.wall_s(8)
def test_virtual_payload_lifts_with_the_vehicles_and_publishes_odometry(mock_autopilots):
    ports = mock_autopilots.ports
    send_port, listen_port = free_udp_ports(2)
    odom = mavutil.mavlink_connection(f"udpin:127.0.0.1:{send_port}", dialect="common")
    urls = [f"udpout:127.0.0.1:{p}" for p in ports.listen_ports]
    # at the rate the SITL fleet runs it (`mock/process.py`): it keeps up beside the vehicles
    with VirtualPayload(
        urls, send_port, listen_port, physics_rate_hz=VIRTUAL_PAYLOAD_RATE_HZ
    ) as vp:
        deadline = time.monotonic() + 5
        while not vp.truth()["ready"] and time.monotonic() < deadline:
            time.sleep(0.1)
        rest = vp.truth()
        assert rest["ready"]
        assert rest["payload"]["pos_ned_m"][2] == pytest.approx(-0.1625, abs=0.01)
        assert all(v["tension_n"] == 0.0 for v in rest["vehicles"])
        # fly the "real" vehicles: arm and take off, as a ground station would
        for sysid in (1, 2, 3, 4):
            vp.conns[sysid - 1].mav.command_long_send(sysid, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0)
            vp.conns[sysid - 1].mav.command_long_send(
                sysid,
                1,
                mavlink.MAV_CMD_NAV_TAKEOFF,
                0,
                0,
                0,
                0,
                math.nan,
                math.nan,
                math.nan,
                math.nan,
            )
        deadline = time.monotonic() + 15
        while time.monotonic() < deadline and vp.truth()["payload"]["pos_ned_m"][2] > -0.35:
            time.sleep(0.2)
        lifted = vp.truth()
        real = mock_autopilots.truth()
        # ODOMETRY of the virtual payload at >= 50 Hz, matching its state; the cables'
        # tensions sampled meanwhile (vehicle positions arrive at 20 Hz, so one instant jumps)
        t0, msgs, tensions = time.monotonic(), [], []
        while time.monotonic() - t0 < 1.0:
            m = odom.recv_match(type="ODOMETRY", blocking=True, timeout=0.2)
            if m is not None:
                msgs.append(m)
            if len(msgs) % 10 == 0:
                tensions.append([v["tension_n"] for v in vp.truth()["vehicles"]])
    odom.close()
    assert lifted["payload"]["pos_ned_m"][2] < -0.35
    mean_tension_n = [sum(col) / len(col) for col in zip(*tensions, strict=True)]
    assert all(1.0 < t < 5.0 for t in mean_tension_n), mean_tension_n
    # one-way coupling, same physics: close to the mock's own (two-way) payload
    assert lifted["payload"]["pos_ned_m"][2] == pytest.approx(
        real["payload"]["pos_ned_m"][2], abs=0.25
    )
    assert len(msgs) >= 50
    assert all(m.get_srcSystem() == 100 for m in msgs)
    assert msgs[-1].z < -0.3
