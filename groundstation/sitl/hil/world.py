"""The multilift world PX4 flies in: quadrotors, the cables and the payload, the batteries.

The payload and its cables are the mock's (:class:`~groundstation.mock.physics.
MultiliftPhysics`: the project's one model, elastic unilateral cables, ground contact),
stepped with the vehicles' true motion; each cable's tension pulls its vehicle back along the
cable (felt both ways, coupled explicitly at the lockstep step: both sides move from the same
start state). Each vehicle's battery is the mock's (:mod:`groundstation.mock.battery`) fed by
its rotors' power (momentum theory on the total rotor thrust, so a more loaded cable costs
more).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from groundstation.mock.battery import (
    BatteryState,
    LipoParams,
    RotorPowerParams,
    battery_step,
    electrical_power_w,
    open_circuit_voltage_v,
)
from groundstation.mock.physics import MultiliftPhysics
from groundstation.model import PayloadParams
from groundstation.sitl.hil.quadrotor import QuadrotorParams, Quadrotors

LOCKSTEP_DT_S = 0.004  # 250 Hz: PX4's IMU rate in SITL (IMU_INTEG_RATE)


@dataclass(frozen=True)
class WorldParams:
    """What the world is made of (vehicles, payload or none, batteries)."""

    quadrotor: QuadrotorParams = field(default_factory=QuadrotorParams)
    payload: PayloadParams | None = field(default_factory=PayloadParams)
    rotor_power: RotorPowerParams = field(default_factory=RotorPowerParams)
    pack: LipoParams = field(default_factory=LipoParams)
    battery_interval_s: float = 0.1


class MultiliftWorld:
    """Vehicles starting on the ground at `spawn_ned_m` (n, 3); the payload, if any, resting
    on the ground at their centroid."""

    def __init__(self, spawn_ned_m, params: WorldParams | None = None, dt_s: float = LOCKSTEP_DT_S):
        self.params = params or WorldParams()
        spawn = np.array(spawn_ned_m, dtype=float)
        spawn[:, 2] = 0.0
        self.n = len(spawn)
        self.dt_s = dt_s
        self.time_s = 0.0
        self.quads = Quadrotors(spawn, self.params.quadrotor)
        self.payload: MultiliftPhysics | None = None
        p = self.params.payload
        if p is not None:
            centre = spawn.mean(axis=0)
            self.payload = MultiliftPhysics(
                self.n,
                p,
                vehicle=self.params.quadrotor.vehicle,
                dt_s=dt_s,
                payload_start_ned_m=(centre[0], centre[1], 0.0),
            )
        full = open_circuit_voltage_v(1.0, self.params.pack)
        self.batteries = [BatteryState(soc=1.0, voltage_v=full)] * self.n
        self.tension_n = np.zeros(self.n)
        self._energy_acc_j = np.zeros(self.n)
        self._battery_elapsed_s = 0.0

    def cable_pull_ned_n(self) -> np.ndarray:
        """Force of each cable on its vehicle (n, 3), N: tension toward the payload."""
        if self.payload is None:
            return np.zeros((self.n, 3))
        s = self.quads.state
        tension, unit, _ = self.payload.cable_state(
            s.pos_ned_m, s.vel_ned_mps, self.payload.state.payload_x
        )
        self.tension_n = tension
        return -tension[:, None] * unit

    def step(self, motor_cmd: np.ndarray, armed: np.ndarray) -> None:
        """Advance one step with each vehicle's motor commands (n, 4) held."""
        s = self.quads.state
        pull = self.cable_pull_ned_n()
        if self.payload is not None:
            self.payload.step_payload(s.pos_ned_m.copy(), s.vel_ned_mps.copy())
        self.quads.step(self.dt_s, motor_cmd, pull)
        self.time_s += self.dt_s
        self.account_power(armed)

    def account_power(self, armed: np.ndarray) -> None:
        """Charge each battery for this step's rotor power (the pack is stepped every
        `battery_interval_s` with the mean power since)."""
        thrust = self.quads.total_thrust_n()
        rotor = self.params.rotor_power
        for i in range(self.n):
            self._energy_acc_j[i] += (
                electrical_power_w(thrust[i], bool(armed[i]), rotor) * self.dt_s
            )
        self._battery_elapsed_s += self.dt_s
        if self._battery_elapsed_s >= self.params.battery_interval_s:
            dt = self._battery_elapsed_s
            self.batteries = [
                battery_step(b, e / dt, dt, self.params.pack)
                for b, e in zip(self.batteries, self._energy_acc_j, strict=True)
            ]
            self._energy_acc_j[:] = 0.0
            self._battery_elapsed_s = 0.0

    def payload_state(self) -> np.ndarray | None:
        """The payload's 12-state (model convention), or None without a payload."""
        return None if self.payload is None else self.payload.state.payload_x
