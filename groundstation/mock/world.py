"""The mock's world without its transport: N autopilots, their batteries, the physics, faults.

:class:`MockWorld` holds everything of the mock that is neither sockets nor pacing: the
parameter stores, :class:`~groundstation.mock.physics.MultiliftPhysics`, one
:class:`~groundstation.mock.autopilot.Autopilot` per vehicle, the batteries and the
:class:`~groundstation.mock.faults.FaultSchedule`. It is stepped by whoever owns the clock:
:class:`~groundstation.mock.fleet.MockFleet` paces it to the wall clock and carries its
messages over UDP, the simulated-time harness (:mod:`groundstation.simtime`) steps it on a
virtual clock and carries them in-process.

Per vehicle it offers "handle these messages" (:meth:`MockWorld.handle`) and "the messages
to send at `now`" (:meth:`MockWorld.telemetry`); times are the world's simulated seconds.
Faults that act on links (down, loss, latency) are applied to whatever transport is
:meth:`attached <MockWorld.attach_links>`, through the small :class:`FaultableLink` interface.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from groundstation.mock import battery as bat
from groundstation.mock.autopilot import Autopilot
from groundstation.mock.faults import Fault, FaultSchedule
from groundstation.mock.link import LinkCondition
from groundstation.mock.payload_link import PAYLOAD_SYSID
from groundstation.mock.physics import (
    CableParams,
    ControlLimits,
    MultiliftPhysics,
    VehicleParams,
)
from groundstation.mock.px4_params import ParamStore
from groundstation.mock.telemetry import VehicleSnapshot
from groundstation.model import PayloadParams

ARM_REFUSAL_TEXT = "Arming denied: Resolve system health failures first"
DISARM_REFUSAL_TEXT = "Disarming denied: Resolve system health failures first"


class FaultableLink(Protocol):
    """What a link fault acts on: the link's condition, set by :meth:`MockWorld.apply_faults`."""

    condition: LinkCondition


@dataclass(frozen=True)
class WorldConfig:
    """The world's vehicles (system IDs), payload (`None`: vehicles without cables, as is a
    payload whose cable count is not the vehicle count), physics rate, faults, parameter
    overrides, frames (`own_origins`: each vehicle's local frame starts where it stands), the
    vehicles' airframe and dynamics (`vehicle`: PX4-like with an attitude loop, or not) and
    the cables (`cable`)."""

    sysids: tuple[int, ...]
    payload: PayloadParams | None = field(default_factory=PayloadParams)
    payload_sysid: int = PAYLOAD_SYSID
    physics_rate_hz: float = 500.0
    faults: tuple[Fault, ...] = ()
    params: dict[str, float | int] = field(default_factory=dict)
    own_origins: bool = True
    vehicle: VehicleParams = field(default_factory=VehicleParams)
    cable: CableParams = field(default_factory=CableParams)

    @property
    def n_vehicles(self) -> int:
        return len(self.sysids)


class MockWorld:
    """N PX4-like vehicles and the payload, coupled by the physics, on the caller's clock."""

    def __init__(self, config: WorldConfig) -> None:
        self.config = config
        n = config.n_vehicles
        self.sysids = list(config.sysids)
        payload = (
            config.payload if config.payload is not None and config.payload.n_cables == n else None
        )
        self.param_stores = [ParamStore({**config.params, "MAV_SYS_ID": s}) for s in self.sysids]
        self.physics = MultiliftPhysics(
            n,
            payload,
            config.vehicle,
            config.cable,
            dt_s=1.0 / config.physics_rate_hz,
            limits=[ControlLimits.from_params(p) for p in self.param_stores],
        )
        homes = self.physics.state.veh_pos_ned_m.copy()
        self.autopilots = [
            Autopilot(s, homes[i], self.param_stores[i], own_origin=config.own_origins)
            for i, s in enumerate(self.sysids)
        ]
        self.pack = bat.LipoParams(n_cells=int(self.param_stores[0]["BAT1_N_CELLS"]))
        self.rotor = bat.RotorPowerParams()
        self.batteries = [bat.battery_step(bat.BatteryState(), 0.0, 0.0, self.pack)] * n
        self.faults = FaultSchedule(config.faults)
        # compiled before the first step (a C compile of seconds on a fresh cache): a mock
        # paced to the wall clock would otherwise start seconds behind it
        self.physics.prepare()
        self._batteries = bat.CompiledBatteries(n, self.pack, self.rotor, self.physics.dt_s)
        self.links: list[FaultableLink] = []
        self.payload_link: FaultableLink | None = None
        self._faults_key: tuple | None = None  # what the last apply_faults applied
        self._faults_version = -1  # the schedule's version then
        self._faults_next_s = -math.inf  # and when its next fault starts or ends
        self.sim_s = 0.0
        self.steps = 0
        self.rejected = 0  # well-formed messages with absurd content, ignored
        self._faults_applied_s = 0.0

    @property
    def has_payload(self) -> bool:
        return self.physics.payload is not None

    def attach_links(self, links: list[FaultableLink], payload: FaultableLink | None) -> None:
        """The transport's links (vehicle order, then the payload's) that link faults act on."""
        self.links = list(links)
        self.payload_link = payload

    # ------------------------------------------------------------------ faults

    def inject(self, fault: Fault) -> None:
        """Arm `fault` now (its `at` is an offset from now)."""
        self.faults.inject(fault, self.sim_s)

    def trigger_state(self, state: str) -> int:
        """Arm the faults declared `at=STATE+s`; returns how many were armed."""
        return self.faults.trigger_state(state, self.sim_s)

    def apply_faults(self) -> None:
        """Apply the faults at the world's time: one-shot effects of those started since the
        last call, the conditions of the links, arming refusals and the wind."""
        now = self.sim_s
        active = self.faults.active(now)
        for f in self.faults.started_between(self._faults_applied_s, now):
            if f.kind == "battery-low":
                for i, s in enumerate(self.sysids):
                    if f.vehicle in (None, s):
                        self.batteries[i] = bat.with_soc(self.batteries[i], f.value)
        self._faults_applied_s = now
        self._faults_version = self.faults.version
        self._faults_next_s = self.faults.next_change_s(now)
        key = (tuple(active), tuple(self.links), self.payload_link)
        if key == self._faults_key:
            return  # the same faults on the same links: their effects stand as applied
        self._faults_key = key
        targets = [*zip(self.sysids, self.links, strict=False)]
        if self.payload_link is not None:
            targets.append((self.config.payload_sysid, self.payload_link))
        for sysid, link in targets:
            mine = [f for f in active if f.vehicle in (None, sysid)]
            link.condition = LinkCondition(
                down=any(f.kind == "link-loss" for f in mine),
                loss_pct=max([f.value for f in mine if f.kind == "packet-loss"], default=0.0),
                latency_ms=max([f.value for f in mine if f.kind == "latency"], default=0.0),
            )
        for sysid, ap in zip(self.sysids, self.autopilots, strict=True):
            refuse = any(f.kind == "arm-refuse" and f.vehicle in (None, sysid) for f in active)
            ap.arm_refusal = ARM_REFUSAL_TEXT if refuse else None
            keep = any(f.kind == "disarm-refuse" and f.vehicle in (None, sysid) for f in active)
            ap.disarm_refusal = DISARM_REFUSAL_TEXT if keep else None
        wind = np.zeros(3)
        for f in active:
            if f.kind == "gust":
                a = math.radians(f.dir_deg)
                wind += f.value * np.array([math.cos(a), math.sin(a), 0.0])
        self.physics.wind_ned_mps = wind

    # ------------------------------------------------------------------ messages

    def next_faults_s(self) -> float:
        """When :meth:`faults_due` next holds, unless a fault is armed before then."""
        return -math.inf if self._faults_key is None else self._faults_next_s

    def faults_due(self) -> bool:
        """Whether :meth:`apply_faults` would change anything now (a fault starts or ends, or
        one was armed since the last call); a round may skip it otherwise."""
        now = self.sim_s
        if self._faults_version != self.faults.version or self._faults_key is None:
            return True
        return self._faults_next_s <= now

    def handle(self, i: int, msg) -> list:
        """Vehicle i's autopilot takes `msg` at the world's time; the messages it answers."""
        try:
            return self.autopilots[i].handle(msg, self.sim_s)
        except Exception:  # a well-formed frame with absurd content: ignore it
            self.rejected += 1
            return []

    def telemetry(self, i: int) -> list:
        """Vehicle i's autopilot advanced to the world's time: the messages now due. Between
        its Commander passes and streams the autopilot has nothing to do (no snapshot)."""
        ap = self.autopilots[i]
        if self.sim_s < ap.next_update_s():
            return []
        return ap.update(self.sim_s, self.snapshot(i, self.sim_s))

    # ------------------------------------------------------------------ physics

    def step_until(self, until_s: float, max_steps: int) -> int:
        """Physics steps while the next one ends by `until_s` (at most `max_steps`); how many."""
        dt = self.physics.dt_s
        n_steps = 0
        while self.sim_s + dt <= until_s and n_steps < max_steps:
            self.step()
            n_steps += 1
        return n_steps

    def step(self) -> None:
        """One physics step of `physics.dt_s`, the batteries paying for the thrust."""
        dt = self.physics.dt_s
        cmds = [ap.command for ap in self.autopilots]
        self.physics.step(cmds)
        armed = [1.0 if cmd.armed else 0.0 for cmd in cmds]
        self.batteries = self._batteries(self.physics.state.veh_thrust_ned_n, armed, self.batteries)
        self.sim_s += dt
        self.steps += 1

    def snapshot(self, i: int, now: float) -> VehicleSnapshot:
        """Vehicle i as its autopilot sees it (its estimate), stamped `now`."""
        s = self.physics.state
        tension = float(s.tension_n[i]) if s.tension_n.size else 0.0
        seen_pos, seen_vel = self.physics.estimate()
        pos = tuple(seen_pos[i].tolist())  # Python floats: cheaper to use than numpy's
        return VehicleSnapshot(
            now,
            pos,
            tuple(seen_vel[i].tolist()),
            self.physics.vehicle_quaternion(i),
            pos[2] >= -0.02,
            self.batteries[i],
            tension,
        )

    # ------------------------------------------------------------------ ground truth

    def truth(self) -> dict:
        """Ground truth now, JSON-able; links say whether they are down, nothing more (the
        transport adds its own counters)."""
        s = self.physics.state
        now = self.sim_s
        thrust = self.physics.thrust_magnitude_n()
        vehicles = []
        for i, ap in enumerate(self.autopilots):
            b = self.batteries[i]
            vehicles.append(
                {
                    "sysid": ap.sysid,
                    "armed": ap.armed,
                    "mode": ap.mode,
                    "failsafe": ap.failsafe,
                    "last_setpoint_s": ap.last_setpoint_s,
                    "disarm_reason": ap.disarm_reason,
                    "in_air": ap.in_air,
                    "pos_ned_m": s.veh_pos_ned_m[i].tolist(),
                    "vel_ned_mps": s.veh_vel_ned_mps[i].tolist(),
                    "thrust_n": float(thrust[i]),
                    "tension_n": float(s.tension_n[i]) if s.tension_n.size else 0.0,
                    "power_w": b.power_w,
                    "voltage_v": b.voltage_v,
                    "current_a": b.current_a,
                    "soc": b.soc,
                    "consumed_mah": b.consumed_mah,
                    "energy_j": b.energy_j,
                    "link_down": i < len(self.links) and self.links[i].condition.down,
                }
            )
        x = s.payload_x
        payload = (
            None
            if not self.has_payload
            else {
                "sysid": self.config.payload_sysid,
                "pos_ned_m": x[0:3].tolist(),
                "euler_rad": x[3:6].tolist(),
                "vel_ned_mps": x[6:9].tolist(),
                "omega_body_radps": x[9:12].tolist(),
            }
        )
        return {
            "time_s": now,
            "sim_time_s": now,
            "physics_steps": self.steps,
            "wind_ned_mps": self.physics.wind_ned_mps.tolist(),
            "faults_active": [f.describe() for f in self.faults.active(now)],
            "faults_pending": self.faults.pending(),
            "vehicles": vehicles,
            "payload": payload,
        }
