"""What the mission runner and the preflight use of a fleet, as `typing.Protocol`s.

:class:`~groundstation.fleet.fleet.Fleet` (MAVSDK links) and
:class:`~groundstation.simtime.fleet.SimFleet` (the mock's world in simulated time) both
satisfy them; so do their vehicle and payload links. Times are the fleet clock's seconds,
positions the fleet's NED frame in metres.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Protocol, runtime_checkable

import numpy as np

from groundstation.clock import Clock
from groundstation.fleet.config import FleetConfig, LinkSigning, VehicleSlot
from groundstation.fleet.snapshot import FleetSnapshot, PayloadEstimate, Setpoint, VehicleTelemetry
from groundstation.geo import GeoOrigin
from groundstation.paramfile import ParamEntry


@runtime_checkable
class VehicleProtocol(Protocol):
    """One vehicle: telemetry, setpoints, commands (CommandError on a refusal or silence),
    parameters, its local frame's place in the fleet's."""

    slot: VehicleSlot

    @property
    def heard_s(self) -> float: ...

    @property
    def frame_offset_ned_m(self) -> tuple[float, float, float]: ...

    def set_frame_offset(self, offset_ned_m) -> None: ...

    def telemetry(self, now_s: float, link_timeout_s: float) -> VehicleTelemetry: ...

    def send_setpoint(self, sp: Setpoint) -> None: ...

    async def arm(self) -> None: ...

    async def disarm(self) -> None: ...

    async def kill(self) -> None: ...

    async def land(self) -> None: ...

    async def start_offboard(self) -> None: ...

    async def get_param(self, entry: ParamEntry) -> float | int: ...

    async def set_param(self, entry: ParamEntry) -> None: ...

    async def gps_origin(self) -> GeoOrigin | None: ...

    def close(self) -> None: ...


@runtime_checkable
class PayloadProtocol(Protocol):
    """The payload's state source."""

    def estimate(self, now_s: float) -> PayloadEstimate: ...

    async def gps_origin(self, timeout_s: float = 2.0) -> GeoOrigin | None: ...

    def close(self) -> None: ...


@runtime_checkable
class FleetProtocol(Protocol):
    """The vehicles in cable order, the payload source, the flight's clock."""

    config: FleetConfig
    clock: Clock
    vehicles: Sequence[VehicleProtocol]
    payload: PayloadProtocol | None

    def snapshot(self, now_s: float | None = None) -> FleetSnapshot: ...

    async def wait_for_telemetry(self, timeout_s: float = 5.0) -> FleetSnapshot: ...

    def frame_offsets_ned_m(self) -> np.ndarray: ...

    def signatures(self) -> dict[str, tuple[LinkSigning, tuple[int, int, int]]]: ...

    def close(self) -> None: ...
