"""The mock against real PX4: one scenario, run on both, must give the same outcomes.

For the PX4 rules the flight software depends on: each vehicle's local frame starting where
it stands (GPS_GLOBAL_ORIGIN says where), OFFBOARD accepted as soon as a setpoint is alive and
refused when none is, land detection only while a descent is commanded, a disarm on the
ground accepted, and a link that forwards another system's messages to its other links.
"""

from __future__ import annotations

import asyncio
import socket
import threading
import time

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink

from groundstation import px4
from groundstation.fleet.config import load_fleet
from groundstation.fleet.fleet import Fleet
from groundstation.fleet.guard import LinkGuard
from groundstation.fleet.snapshot import Setpoint
from groundstation.fleet.vehicle import CommandError
from groundstation.fly.target import fleet_on_mock
from groundstation.mission.config import RunnerConfig
from groundstation.mission.profiles import DescentProfile
from groundstation.mock.process import MockProcess
from groundstation.sitl.fleet import SitlFleet

from .px4_flights import FLEET

pytestmark = [pytest.mark.px4, pytest.mark.xdist_group("px4"), pytest.mark.timeout(400)]

DESCENT_MPS = 0.5  # MPC_LAND_SPEED in firmware_params/


def forwarded(listen_url: str, other_link: tuple[str, int]) -> bool:
    """A HEARTBEAT of system 252 (a simulator, autopilot INVALID) sent to the vehicle's other
    link reaches the ground station's link."""
    enc = mavlink.MAVLink(None, srcSystem=252, srcComponent=191)
    beat = mavlink.MAVLink_heartbeat_message(
        mavlink.MAV_TYPE_ONBOARD_CONTROLLER, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0, 3
    ).pack(enc)
    stop = time.monotonic() + 4.0
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:

        def send_for_a_while() -> None:
            while time.monotonic() < stop:
                s.sendto(beat, other_link)
                time.sleep(0.2)

        t = threading.Thread(target=send_for_a_while)
        t.start()
        guard = LinkGuard.claim([("vehicle1", listen_url, False)])
        try:
            heard = asyncio.run(guard.identify(3.5))[0]
        finally:
            guard.close()
        t.join()
    return 252 in heard.system_ids


async def px4_rules(fleet: Fleet) -> dict:
    """Run the scenario on vehicle 1 of a connected fleet; its outcomes (and the seconds PX4's
    land detector took, under "landing_s", compared apart)."""
    v = fleet.vehicles[0]
    out: dict = {}
    snap = await fleet.wait_for_telemetry()
    for _ in range(60):  # PX4 with NAV_DLL_ACT ≠ 0: armable once it has heard us
        if fleet.snapshot().vehicles[0].armable:
            break
        await asyncio.sleep(0.1)
    start = np.array(snap.vehicles[0].pos_ned_m)
    raw = start - np.array(v.frame_offset_ned_m)  # in the vehicle's own local frame
    out["local frame starts where it stands"] = bool(np.linalg.norm(raw[:2]) < 0.5)
    await v.arm()  # on the ground, in Hold: PX4 disarms by itself 10 s later
    out["OFFBOARD armed, no setpoint ever"] = await _offboard(v)
    target = {"pos": tuple(start), "vel": (0.0, 0.0, 0.0)}
    descent: list[DescentProfile] = []  # the runner's own descent, once commanded

    async def stream() -> None:
        while True:
            if descent:
                sp = descent[0].at(time.monotonic(), fleet.snapshot().positions_ned_m()[:1])
                target["pos"], target["vel"] = tuple(sp.pos_ned_m[0]), tuple(sp.vel_ned_mps[0])
            v.send_setpoint(Setpoint(target["pos"], target["vel"]))
            await asyncio.sleep(0.05)

    streamer = asyncio.create_task(stream())
    try:
        await asyncio.sleep(0.1)  # one live setpoint
        out["OFFBOARD armed, a live setpoint"] = await _offboard(v)
        target["pos"] = tuple(start + np.array([0.0, 0.0, -1.5]))
        await _until(lambda: fleet.snapshot().vehicles[0].in_air, 15)
        await asyncio.sleep(6.0)
        # below the ground, no commanded descent: PX4 never calls it landed
        target["pos"] = tuple(start + np.array([0.0, 0.0, 0.5]))
        await _until(lambda: fleet.snapshot().vehicles[0].pos_ned_m[2] > start[2] - 0.15, 15)
        await asyncio.sleep(6.0)
        s = fleet.snapshot().vehicles[0]
        out["landed holding below the ground at vz = 0"] = not s.in_air
        t0 = time.monotonic()
        descent.append(
            DescentProfile(np.array([target["pos"]]), np.array([start[2]]), t0, DESCENT_MPS)
        )
        out["landed with the descent commanded"] = await _until(
            lambda: not fleet.snapshot().vehicles[0].in_air, 20
        )
        out["landing_s"] = time.monotonic() - t0
        try:
            await v.disarm()
            out["disarm on the ground"] = "accepted"
        except CommandError:
            out["disarm on the ground"] = "refused"
    finally:
        streamer.cancel()
    await asyncio.sleep(1.6)  # the last setpoint is older than COM_OF_LOSS_T
    out["OFFBOARD disarmed, no live setpoint"] = await _offboard(v)
    return out


async def _offboard(v) -> str:
    try:
        await v.start_offboard()
    except CommandError:
        return "refused"
    return "accepted"


async def _until(condition, timeout_s: float) -> bool:
    deadline = time.monotonic() + timeout_s
    while not condition():
        if time.monotonic() > deadline:
            return False
        await asyncio.sleep(0.05)
    return True


def _run(config) -> dict:
    async def main() -> dict:
        fleet = await Fleet.connect(config)
        try:
            return await px4_rules(fleet)
        finally:
            fleet.close()

    return asyncio.run(main())


def test_the_mock_keeps_the_px4_rules_the_flight_software_relies_on(px4_build):
    template = load_fleet(FLEET)
    with MockProcess() as mock:
        urls = mock.ports.urls()
        mock_forwarded = forwarded(urls[0], ("127.0.0.1", mock.ports.listen_ports[0]))
        mock_out = _run(fleet_on_mock(template, urls, "own"))
    with SitlFleet(px4_build, template, "formation", navigation="gps") as sitl:
        gcs_port = sitl.instances[0].ports.gcs_listen
        px4_forwarded = forwarded(sitl.config.vehicles[0].url, ("127.0.0.1", gcs_port))
        px4_out = _run(sitl.config)
    mock_out["another system's heartbeat forwarded"] = mock_forwarded
    px4_out["another system's heartbeat forwarded"] = px4_forwarded
    seconds = {"mock": mock_out.pop("landing_s"), "px4": px4_out.pop("landing_s")}
    print(f"outcomes: {px4_out}; land detection after the descent command: {seconds}")
    assert px4_out == mock_out, {"mock": mock_out, "px4": px4_out}
    assert px4_out["OFFBOARD armed, a live setpoint"] == "accepted"
    assert not px4_out["landed holding below the ground at vz = 0"]
    assert px4_out["landed with the descent commanded"]
    # PX4's land detector never lands sooner than the mock's model of it (its three stages,
    # 3 × LNDMC_TRIG_TIME) and, like the mock, lands well inside the time the runner waits
    # before handing a vehicle to PX4's Land. Alone it took 3.8-4.0 s (the mock 3.7 s); in a
    # CI run 6.3 s, on a machine shared with three more SIH instances.
    model_s = px4.landing_detected_after_s()
    assert model_s <= seconds["mock"] < model_s + 1.0, seconds
    assert model_s <= seconds["px4"] < RunnerConfig().land_escalation_s, seconds
