"""The fleet over MAVSDK against the mock: telemetry, setpoints, parameters, system IDs."""

from __future__ import annotations

import asyncio
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from groundstation.fleet.config import load_fleet, with_urls
from groundstation.fleet.fleet import Fleet, FleetError
from groundstation.fleet.params import apply_fleet, compare_fleet
from groundstation.fleet.snapshot import Setpoint
from groundstation.fly.target import fleet_on_mock
from groundstation.mock.link import free_udp_ports
from groundstation.mock.process import MockProcess

FLEET = Path(__file__).resolve().parents[1] / "missions" / "fleet.toml"


def _config(mock: MockProcess, vehicle_urls=None):
    urls = mock.ports.urls()
    return fleet_on_mock(load_fleet(FLEET), [*(vehicle_urls or urls[:4]), urls[4]], "own")


@pytest.mark.wall_s(12)
@pytest.mark.timeout(90)
async def test_telemetry_setpoints_and_parameters_against_the_mock():
    with MockProcess() as mock:
        # Each mock vehicle's local frame starts where it stands, as PX4's EKF does: flown
        # as one shared frame they would be refused, naming two whose origins differ.
        urls = mock.ports.urls()
        refusal = r"'shared', but the local origins of vehicle1 and vehicle2 lie \d\.\d\d m apart"
        with pytest.raises(FleetError, match=refusal):
            await Fleet.connect(with_urls(load_fleet(FLEET), urls[:4], urls[4]))
        fleet = await Fleet.connect(_config(mock))
        try:
            snap = await fleet.wait_for_telemetry()
            truth = mock.truth()
            # Carried into the payload's frame by each vehicle's GPS_GLOBAL_ORIGIN: where it
            # started (GPS_GLOBAL_ORIGIN holds 1e-7 degrees, about a centimetre).
            start = np.array([t["pos_ned_m"] for t in truth["vehicles"]])
            assert np.allclose(fleet.frame_offsets_ned_m(), start, atol=0.03)
            for v, t in zip(snap.vehicles, truth["vehicles"], strict=True):
                assert v.system_id == t["sysid"] and v.link_alive and not v.armed
                assert np.allclose(v.pos_ned_m, t["pos_ned_m"], atol=0.05)
                assert 0.9 < v.battery_remaining_frac <= 1.0 and v.battery_voltage_v > 11
            assert np.allclose(snap.payload.pos_ned_m, truth["payload"]["pos_ned_m"], atol=0.02)
            # streamed (ODOMETRY at 100 Hz): an estimate newer than this snapshot arrives
            for _ in range(100):
                await asyncio.sleep(0.05)
                later = fleet.snapshot()
                if later.payload.age_s < later.t_mono_s - snap.t_mono_s:
                    break
            assert later.payload.age_s < later.t_mono_s - snap.t_mono_s

            # A fresh mock has PX4's defaults: the check names what differs ...
            before = await compare_fleet(fleet)
            bad = {(c.system_id, c.entry.name) for c in before if not c.ok}
            assert (1, "COM_OBL_RC_ACT") in bad and (4, "NAV_DLL_ACT") in bad
            assert (2, "MAV_SYS_ID") not in bad  # INT32 read back bytewise, not as 1.07e9
            # ... and apply makes every value match the files.
            after = await apply_fleet(fleet)
            assert after and all(c.ok for c in after), [c.describe() for c in after if not c.ok]

            # One setpoint per call reaches the vehicle: it climbs in OFFBOARD.
            ground = [v.pos_ned_m for v in snap.vehicles]

            def send(z):
                for link, p in zip(fleet.vehicles, ground, strict=True):
                    link.send_setpoint(Setpoint((p[0], p[1], z)))

            for _ in range(60):
                send(0.0)
                await asyncio.sleep(0.02)
            await asyncio.gather(*(v.arm() for v in fleet.vehicles))
            climbing = asyncio.create_task(_stream(send, -0.8, 3.0))
            await asyncio.gather(*(v.start_offboard() for v in fleet.vehicles))
            await climbing
            snap = fleet.snapshot()
            assert all(v.flight_mode == "OFFBOARD" and v.armed for v in snap.vehicles)
            assert all(v.pos_ned_m[2] < -0.5 for v in snap.vehicles)
            await asyncio.gather(*(v.kill() for v in fleet.vehicles))
            await asyncio.sleep(1.5)
            assert not any(t["armed"] for t in mock.truth()["vehicles"])
        finally:
            fleet.close()


async def _stream(send, z, duration_s):
    loop = asyncio.get_running_loop()
    end = loop.time() + duration_s
    while loop.time() < end:
        send(z)
        await asyncio.sleep(0.02)


@pytest.mark.timeout(60)
async def test_duplicate_system_id_is_refused_naming_both_slots():
    # The mock refuses duplicate IDs within one fleet, so a second one-vehicle mock that
    # also calls itself system 2 stands in for a mis-flashed vehicle on slot 3.
    with MockProcess() as mock, MockProcess(n_vehicles=1, sysids=(2,)) as twin:
        urls = mock.ports.urls()
        vehicle_urls = [urls[0], urls[1], twin.ports.urls()[0], urls[3]]
        with pytest.raises(
            FleetError,
            match=r"system ID 2 answers on 2 slots \(vehicle2, "
            r"vehicle3\)",
        ):
            await Fleet.connect(_config(mock, vehicle_urls))


@pytest.mark.timeout(60)
async def test_missing_vehicle_is_refused():
    with MockProcess(n_vehicles=3) as mock:
        urls = mock.ports.urls()
        # slot 4 points at a port nobody sends to
        vehicle_urls = [*urls[:3], f"udpin://127.0.0.1:{free_udp_ports(1)[0]}"]
        with pytest.raises(
            FleetError,
            match=r"vehicle4 .*no heartbeat heard; expected "
            r"system 4",
        ):
            await Fleet.connect(fleet_on_mock(load_fleet(FLEET), [*vehicle_urls, urls[3]], "own"))


@pytest.mark.timeout(90)
async def test_ground_heights_put_every_grounded_vehicle_at_height_zero_over_mavsdk():
    """`frames.heights = "ground"` against the mock over MAVSDK: the fleet waits for each
    vehicle's position and landed state, takes the horizontal offsets from the GPS origins
    and the vertical from where each vehicle stands, so every grounded vehicle reads height
    0 in the payload's frame."""
    with MockProcess() as mock:
        config = _config(mock)
        config = replace(config, frames=replace(config.frames, heights="ground"))
        fleet = await Fleet.connect(config)
        try:
            snap = await fleet.wait_for_telemetry()
            truth = mock.truth()
            start = np.array([t["pos_ned_m"] for t in truth["vehicles"]])
            offsets = fleet.frame_offsets_ned_m()
            assert np.allclose(offsets[:, :2], start[:, :2], atol=0.03)
            assert np.allclose([v.pos_ned_m[2] for v in snap.vehicles], 0.0, atol=0.02)
            assert not any(v.armed or v.in_air for v in snap.vehicles)
        finally:
            fleet.close()
