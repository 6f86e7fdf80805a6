"""Immutable telemetry values: one per vehicle, the payload estimate, and the fleet snapshot.

Frames: local NED, metres, seconds. Ages are measured on the ground station's monotonic
clock from the moment a message was received, so they include link latency.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from groundstation import px4

Vec3 = tuple[float, float, float]
NAN3: Vec3 = (math.nan, math.nan, math.nan)
Address = tuple[str, int]  # a UDP source: host, port


@dataclass(frozen=True)
class ForeignSource:
    """A sender on a fleet port other than the slot's own vehicle: its datagrams are dropped.

    `system_ids` are the MAVLink systems its messages claim to be; `pinned` is the source the
    slot was pinned to (its vehicle's, as identified); times are monotonic s."""

    slot: str
    url: str
    address: Address
    system_ids: tuple[int, ...]
    datagrams: int
    first_s: float
    last_s: float
    pinned: Address | None = None

    def describe(self) -> str:
        claims = ", ".join(map(str, self.system_ids)) or "no MAVLink system"
        own = "" if self.pinned is None else f"; the slot's pinned source: {_address(self.pinned)}"
        return (
            f"{self.slot} ({self.url}): a second source {_address(self.address)} "
            f"sends as system {claims}; dropped ({self.datagrams} datagrams so far){own}"
        )


def _address(address: Address) -> str:
    return f"{address[0]}:{address[1]}"


@dataclass(frozen=True)
class VehicleTelemetry:
    """What one vehicle last told us, and how long ago (s) we last heard from it at all."""

    cable: int
    system_id: int
    link_alive: bool
    heard_age_s: float
    armed: bool
    flight_mode: str
    in_air: bool
    armable: bool
    pos_ned_m: Vec3
    vel_ned_mps: Vec3
    position_age_s: float
    battery_voltage_v: float
    battery_current_a: float
    battery_remaining_frac: float
    status_text: str
    battery_age_s: float = math.inf  # since the battery values last arrived
    health_missing: tuple[str, ...] = ()  # what PX4's health reports as not ok

    @property
    def current_measured(self) -> bool:
        """Whether the battery current is a measurement
        (:func:`groundstation.px4.battery_current_measured`)."""
        return px4.battery_current_measured(self.battery_current_a)

    @property
    def battery_power_w(self) -> float:
        """Battery voltage × current (W); NaN without a measured current."""
        if not self.current_measured:
            return math.nan
        return self.battery_voltage_v * self.battery_current_a

    def not_armable_reason(self) -> str:
        """Why PX4 says this vehicle is not armable, as far as its telemetry tells."""
        missing = ", ".join(self.health_missing) or "PX4 reports it not armable"
        said = f"; last said: {self.status_text!r}" if self.status_text else ""
        return f"vehicle{self.cable} ({missing}{said})"


@dataclass(frozen=True, eq=False)
class PayloadEstimate:
    """The payload state x = [p_ned, Ω (3-2-1 Euler), v_ned, ω_body] from ODOMETRY."""

    state: np.ndarray
    age_s: float

    @property
    def pos_ned_m(self) -> np.ndarray:
        return self.state[0:3]

    @property
    def yaw_rad(self) -> float:
        return float(self.state[5])


@dataclass(frozen=True, eq=False)
class FleetSnapshot:
    """All vehicles (cable order) and the payload at one instant (monotonic s, UTC ns)."""

    t_mono_s: float
    t_utc_ns: int
    vehicles: tuple[VehicleTelemetry, ...]
    payload: PayloadEstimate
    foreign_sources: tuple[ForeignSource, ...] = ()  # other senders on the fleet's ports

    def positions_ned_m(self) -> np.ndarray:
        """Vehicle positions, shape (n, 3)."""
        return np.array([v.pos_ned_m for v in self.vehicles])


@dataclass(frozen=True)
class Setpoint:
    """One vehicle's offboard setpoint: position, velocity, acceleration, all NED."""

    pos_ned_m: Vec3
    vel_ned_mps: Vec3 = (0.0, 0.0, 0.0)
    acc_ned_mps2: Vec3 = (0.0, 0.0, 0.0)
