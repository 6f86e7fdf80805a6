"""`Fleet.connect` leaves nothing open when it fails: MAVSDK, its plugins, the command pool
and the ports. MAVSDK, the guard and the links are fakes by spec; the pool is real."""

from __future__ import annotations

import asyncio
from pathlib import Path
from unittest import mock

import mavsdk
import pytest

from groundstation.fleet import fleet as fleet_module
from groundstation.fleet.config import load_fleet
from groundstation.fleet.fleet import Fleet
from groundstation.fleet.guard import Identified, LinkGuard
from groundstation.fleet.vehicle import CommandError, PayloadLink, VehicleLink

FLEET = Path(__file__).resolve().parents[1] / "missions" / "fleet.toml"


class Fakes:
    """The fakes `Fleet.connect` meets, with every link it made and the pool it gave them;
    `battery_rate` (by vehicle index), `vehicle_fails_at` and `payload_origin` make one
    step fail."""

    def __init__(self, monkeypatch: pytest.MonkeyPatch, config) -> None:
        self.config = config
        self.sdk = mock.create_autospec(mavsdk.Mavsdk, instance=True)
        systems = []
        for sid in [v.system_id for v in config.vehicles] + [config.payload.system_id]:
            system = mock.create_autospec(mavsdk.System, instance=True)
            system.get_system_id.return_value = sid
            systems.append(system)
        self.sdk.get_systems.return_value = systems
        self.guard = mock.create_autospec(LinkGuard, instance=True)
        self.guard.guards.return_value = False
        slots = [(v.name, v.url, v.system_id) for v in config.vehicles]
        slots.append(("payload", config.payload.url, config.payload.system_id))
        self.guard.identify.return_value = [
            Identified(name, url, {sid: (("127.0.0.1", 14000 + sid),)}) for name, url, sid in slots
        ]
        self.vehicles: list = []
        self.payloads: list = []
        self.pools: list = []
        self.battery_rate: dict[int, BaseException] = {}
        self.vehicle_fails_at: int | None = None
        self.payload_origin: BaseException | None = None
        monkeypatch.setattr(mavsdk, "Mavsdk", mock.Mock(return_value=self.sdk))
        monkeypatch.setattr(mavsdk, "Configuration", mock.create_autospec(mavsdk.Configuration))
        monkeypatch.setattr(mavsdk, "log_subscribe", mock.Mock())
        monkeypatch.setattr(fleet_module, "VehicleLink", self._vehicle)
        monkeypatch.setattr(fleet_module, "PayloadLink", self._payload)

    def _vehicle(self, slot, system, pool, clock):
        index = len(self.vehicles)
        if index == self.vehicle_fails_at:
            raise RuntimeError("MAVSDK plugin failed")
        link = mock.create_autospec(VehicleLink, instance=True)
        link.gps_origin.return_value = None
        link.request_battery_rate.side_effect = self.battery_rate.get(index)
        self.vehicles.append(link)
        self.pools.append(pool)
        return link

    def _payload(self, source, system, pool, clock):
        link = mock.create_autospec(PayloadLink, instance=True)
        link.gps_origin.return_value = None
        link.gps_origin.side_effect = self.payload_origin
        self.payloads.append(link)
        return link

    def assert_all_closed(self) -> None:
        self.sdk.destroy.assert_called_once()
        for link in [*self.vehicles, *self.payloads]:
            link.close.assert_called_once()
        self.guard.close.assert_called()
        for pool in self.pools:
            with pytest.raises(RuntimeError, match="shutdown"):
                pool.submit(print)


@pytest.fixture
def fakes(monkeypatch):
    return Fakes(monkeypatch, load_fleet(FLEET))


async def _connect(fakes: Fakes, payload: bool = True) -> Fleet:
    return await Fleet.connect(fakes.config, probe_s=0.0, payload=payload, guard=fakes.guard)


@pytest.mark.parametrize("payload", [True, False])
@pytest.mark.parametrize(
    "failure", [RuntimeError("MAVSDK call failed"), OSError(5, "EIO"), asyncio.CancelledError()]
)
async def test_a_battery_rate_failing_other_than_refused_closes_everything(fakes, failure, payload):
    fakes.battery_rate[2] = failure
    with pytest.raises(type(failure)):
        await _connect(fakes, payload)
    assert len(fakes.vehicles) == 4 and len(fakes.payloads) == int(payload)
    fakes.assert_all_closed()


async def test_a_refused_battery_rate_is_a_warning_and_the_fleet_connects(fakes, caplog):
    fakes.battery_rate[1] = CommandError("vehicle2: battery rate refused")
    fleet = await _connect(fakes)
    try:
        assert len(fleet.vehicles) == 4 and fleet.payload is fakes.payloads[0]
        assert "vehicle2: battery rate refused" in caplog.text
        fakes.sdk.destroy.assert_not_called()
        assert not any(link.close.called for link in fakes.vehicles)
    finally:
        fleet.close()
    fakes.assert_all_closed()


async def test_a_link_that_cannot_be_made_closes_the_ones_made_before(fakes):
    fakes.vehicle_fails_at = 2
    with pytest.raises(RuntimeError, match="MAVSDK plugin failed"):
        await _connect(fakes)
    assert len(fakes.vehicles) == 2 and not fakes.payloads
    fakes.assert_all_closed()


async def test_a_connect_cancelled_while_reading_the_frames_closes_everything(fakes):
    fakes.payload_origin = asyncio.CancelledError()
    with pytest.raises(asyncio.CancelledError):
        await _connect(fakes)
    assert len(fakes.vehicles) == 4 and len(fakes.payloads) == 1
    fakes.assert_all_closed()
