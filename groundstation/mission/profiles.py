"""Pure setpoint profiles for the phases without a payload controller: take-off and descent.

All positions NED (m), arrays (n, 3) in cable order; times on the runner's monotonic clock (s).
Motions follow a minimum-jerk profile so velocity and acceleration setpoints are continuous.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from groundstation import px4
from groundstation.control.kinematics import CableGeometry, VehicleSetpoints, vehicle_setpoints
from groundstation.model import STATE_SIZE, PayloadParams

MIN_JERK_PEAK_SPEED = 1.875  # peak of ds/dτ for s(τ) = 10τ³ − 15τ⁴ + 6τ⁵


def min_jerk(t_s: float, duration_s: float) -> tuple[float, float, float]:
    """s, ds/dt, d²s/dt² of a 0 → 1 minimum-jerk move over `duration_s`, clamped outside."""
    if duration_s <= 0 or t_s >= duration_s:
        return 1.0, 0.0, 0.0
    if t_s <= 0:
        return 0.0, 0.0, 0.0
    tau = t_s / duration_s
    s = tau**3 * (10 - 15 * tau + 6 * tau**2)
    ds = 30 * tau**2 * (1 - tau) ** 2 / duration_s
    dds = 60 * tau * (1 - 3 * tau + 2 * tau**2) / duration_s**2
    return s, ds, dds


def move_duration_s(distance_m: float, speed_mps: float) -> float:
    """Minimum-jerk duration whose peak speed is `speed_mps`."""
    return MIN_JERK_PEAK_SPEED * distance_m / speed_mps


def formation_ned(params: PayloadParams, payload_pos_ned_m, yaw_rad: float = 0.0) -> np.ndarray:
    """Vehicle positions (n, 3) with the payload level at `payload_pos_ned_m`, cables taut at
    the hover input (equal tensions, sector centres)."""
    x = np.zeros(STATE_SIZE)
    x[0:3], x[5] = payload_pos_ned_m, yaw_rad
    u = params.hover_input()
    zero = np.zeros_like(u)
    geometry = CableGeometry.from_params(params)
    return vehicle_setpoints(geometry, x, np.zeros(STATE_SIZE), u, zero, zero).pos_ned_m


def hold(pos_ned_m: np.ndarray) -> VehicleSetpoints:
    """Hold these positions, at rest."""
    pos = np.asarray(pos_ned_m, dtype=float)
    return VehicleSetpoints(pos, np.zeros_like(pos), np.zeros_like(pos))


@dataclass(frozen=True, eq=False)
class TakeoffProfile:
    """Climb from the measured ground positions to the take-off formation (cables taut, the
    payload still on the ground), hold it until `lift_start_s` (the runner sets it once every
    vehicle has reached its formation height), then lift the formation by `lift_m`."""

    t0_s: float
    ground_ned_m: np.ndarray
    formation_ned_m: np.ndarray
    lift_m: float
    climb_s: float
    lift_s: float
    lift_start_s: float = math.inf

    @classmethod
    def plan(
        cls,
        t0_s: float,
        ground_ned_m: np.ndarray,
        formation_ned_m: np.ndarray,
        lift_m: float,
        climb_speed_mps: float,
    ) -> TakeoffProfile:
        dist = float(np.max(np.linalg.norm(formation_ned_m - ground_ned_m, axis=1)))
        return cls(
            t0_s,
            ground_ned_m,
            formation_ned_m,
            lift_m,
            move_duration_s(dist, climb_speed_mps),
            move_duration_s(lift_m, climb_speed_mps / 2),
        )

    @property
    def climb_end_s(self) -> float:
        return self.t0_s + self.climb_s

    @property
    def end_s(self) -> float:
        return max(self.lift_start_s, self.climb_end_s) + self.lift_s

    def lifting_from(self, t_s: float) -> TakeoffProfile:
        """The same climb, the lift starting at `t_s` (not before the climb's end)."""
        return replace(self, lift_start_s=max(t_s, self.climb_end_s))

    def at(self, t_s: float) -> VehicleSetpoints:
        t = t_s - self.t0_s
        if t < self.climb_s:
            s, ds, dds = min_jerk(t, self.climb_s)
            delta = self.formation_ned_m - self.ground_ned_m
            return VehicleSetpoints(self.ground_ned_m + s * delta, ds * delta, dds * delta)
        if t_s < self.lift_start_s:
            return hold(self.formation_ned_m)
        s, ds, dds = min_jerk(t_s - self.lift_start_s, self.lift_s)
        up = np.array([0.0, 0.0, -self.lift_m])
        n = len(self.formation_ned_m)
        return VehicleSetpoints(
            self.formation_ned_m + s * up, np.tile(ds * up, (n, 1)), np.tile(dds * up, (n, 1))
        )


@dataclass(frozen=True, eq=False)
class DescentProfile:
    """Hold `start_ned_m` until `hold_until_s`, then descend all together at `speed_mps`
    down to :data:`~groundstation.px4.GROUND_PUSH_M` below each vehicle's own measured ground
    height, and go on commanding the descent speed there until the vehicle is disarmed: PX4
    lands only while a descent is commanded (:func:`groundstation.px4.descent_commanded`).
    Once down, a vehicle whose own height estimate sinks below its floor is still told to go
    `GROUND_PUSH_M` lower than it thinks it is."""

    start_ned_m: np.ndarray
    ground_down_m: np.ndarray
    hold_until_s: float
    speed_mps: float

    @property
    def floor_down_m(self) -> np.ndarray:
        return self.ground_down_m + px4.GROUND_PUSH_M

    @property
    def end_s(self) -> float:
        """When the last vehicle's position setpoint reaches its floor (monotonic s)."""
        drop = np.max(np.maximum(self.floor_down_m - self.start_ned_m[:, 2], 0.0))
        return self.hold_until_s + float(drop) / self.speed_mps

    def at(self, t_s: float, measured_ned_m: np.ndarray | None = None) -> VehicleSetpoints:
        """The setpoints at `t_s`; with each vehicle's `measured_ned_m` (NaN rows: unknown),
        a vehicle at its floor is pushed on below its own estimate."""
        pos = self.start_ned_m.copy()
        vel = np.zeros_like(pos)
        dt = max(0.0, t_s - self.hold_until_s)
        down = np.minimum(self.start_ned_m[:, 2] + self.speed_mps * dt, self.floor_down_m)
        if measured_ned_m is not None:
            below = np.asarray(measured_ned_m, dtype=float)[:, 2] + px4.GROUND_PUSH_M
            at_floor = (down >= self.floor_down_m) & np.isfinite(below)
            down = np.where(at_floor, np.maximum(down, below), down)
        pos[:, 2] = down
        vel[:, 2] = self.speed_mps if dt > 0 else 0.0
        return VehicleSetpoints(pos, vel, np.zeros_like(pos))
