"""One vehicle (or the payload source) over MAVSDK: telemetry cache, commands, setpoints.

Telemetry arrives on MAVSDK's own threads through the synchronous plugins' callbacks, which
only store the latest value and its receive time; nothing hops through the event loop, so a
busy loop cannot delay telemetry and telemetry cannot starve the loop. Blocking calls
(commands, parameters) run on the fleet's dedicated thread pool. Setpoints are sent by
:meth:`VehicleLink.send_setpoint` as one SET_POSITION_TARGET_LOCAL_NED per call through
MavlinkDirect: nothing resends them behind the runner's back (MAVSDK's offboard plugin would
replay the last one at 20 Hz), so a stalled runner means a silent stream and PX4's
offboard-loss failsafe.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import math
import time
from concurrent.futures import Executor

import numpy as np
from mavsdk import System
from mavsdk.plugins.action import Action, ActionError
from mavsdk.plugins.mavlink_direct import MavlinkDirect, MavlinkDirectError, MavlinkMessage
from mavsdk.plugins.param import Param, ParamError
from mavsdk.plugins.telemetry import LandedState, Telemetry, TelemetryError

from groundstation import px4
from groundstation.clock import WALL, Clock
from groundstation.fleet.config import PayloadSource, VehicleSlot
from groundstation.fleet.latest import LatestValues
from groundstation.fleet.snapshot import PayloadEstimate, Setpoint
from groundstation.geo import GeoOrigin
from groundstation.paramfile import ParamEntry

MAV_CMD_DO_SET_MODE = 176
MAV_CMD_REQUEST_MESSAGE = 512
MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN = 49
MAV_FRAME_LOCAL_NED = 1
# Position, velocity and acceleration; yaw and yaw rate ignored (PX4 keeps the heading).
TYPE_MASK_POS_VEL_ACC = 1024 | 2048
_BODY_FRAMES = {8, 12}  # MAV_FRAME_BODY_NED (body-fixed in PX4's use), MAV_FRAME_BODY_FRD


class CommandError(RuntimeError):
    """A vehicle refused or did not answer a command; the message says which and why."""


def command_long(target_system: int, target_component: int, command: int, *params: float):
    """A COMMAND_LONG for MavlinkDirect's `send_command` (params 1–7, missing ones 0)."""
    p = [float(v) for v in params] + [0.0] * (7 - len(params))
    fields = {
        "target_system": target_system,
        "target_component": target_component,
        "command": command,
        "confirmation": 0,
    }
    fields.update({f"param{k + 1}": v for k, v in enumerate(p)})
    return MavlinkMessage(
        message_name="COMMAND_LONG",
        target_system_id=target_system,
        target_component_id=target_component,
        fields_json=json.dumps(fields),
    )


def euler_321_from_quaternion(w: float, x: float, y: float, z: float) -> tuple[float, ...]:
    """(φ, θ, ψ) in rad of R_L2e = Rz(ψ)·Ry(θ)·Rx(φ) from a body→NED unit quaternion."""
    roll = math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = math.asin(max(-1.0, min(1.0, 2 * (w * y - z * x))))
    yaw = math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return roll, pitch, yaw


def rotation_from_quaternion(w: float, x: float, y: float, z: float) -> np.ndarray:
    """Body→NED rotation matrix of a unit quaternion."""
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


def payload_state_from_odometry(fields: dict) -> np.ndarray:
    """The 12-state [p_ned, Ω, v_ned, ω_body] from an ODOMETRY message's fields.

    Position is taken as local NED; velocity is rotated to NED when `child_frame_id` is a
    body frame.
    """
    w, x, y, z = (float(c) for c in fields["q"])
    vel = np.array([fields["vx"], fields["vy"], fields["vz"]], dtype=float)
    if int(fields.get("child_frame_id", MAV_FRAME_LOCAL_NED)) in _BODY_FRAMES:
        vel = rotation_from_quaternion(w, x, y, z) @ vel
    state = np.empty(12)
    state[0:3] = (fields["x"], fields["y"], fields["z"])
    state[3:6] = euler_321_from_quaternion(w, x, y, z)
    state[6:9] = vel
    state[9:12] = (fields["rollspeed"], fields["pitchspeed"], fields["yawspeed"])
    return state


class VehicleLink(LatestValues):
    """One PX4 vehicle of the fleet, keyed by its slot (cable) and its system ID."""

    def __init__(
        self, slot: VehicleSlot, system: System, pool: Executor, clock: Clock = WALL
    ) -> None:
        super().__init__()
        self.slot = slot
        self._clock = clock  # receive times are in the flight's clock
        self._system = system
        self._pool = pool
        self._telemetry = Telemetry(self._system)
        self._action = Action(self._system)
        self._param = Param(self._system)
        self._direct = MavlinkDirect(self._system)
        self._t0_s = time.monotonic()
        self._landed_heard = False
        self._setpoint_fields = {
            "time_boot_ms": 0,
            "target_system": slot.system_id,
            "target_component": 1,
            "coordinate_frame": MAV_FRAME_LOCAL_NED,
            "type_mask": TYPE_MASK_POS_VEL_ACC,
            "yaw": 0.0,
            "yaw_rate": 0.0,
        }
        t = self._telemetry
        t.subscribe_position_velocity_ned(self._on_position)
        t.subscribe_armed(self._on_armed)
        t.subscribe_flight_mode(self._on_mode)
        t.subscribe_landed_state(self._on_landed)
        t.subscribe_health(self._on_health)
        t.subscribe_battery(self._on_battery)
        t.subscribe_status_text(self._on_text)

    # Callbacks on MAVSDK threads: store the value and the receive time, nothing else.
    def _heard(self) -> float:
        now = self._clock.now_s()
        self._heard_s = now
        return now

    def _on_position(self, pv, _ud) -> None:
        p, v = pv.position, pv.velocity
        self._pos = (p.north_m, p.east_m, p.down_m)
        self._vel = (v.north_m_s, v.east_m_s, v.down_m_s)
        self._pos_s = self._heard()

    def _on_armed(self, armed, _ud) -> None:
        self._armed = bool(armed)
        self._heard()

    def _on_mode(self, mode, _ud) -> None:
        self._mode = mode.name
        self._heard()

    def _on_landed(self, state, _ud) -> None:
        self._in_air = state not in (LandedState.ON_GROUND, LandedState.UNKNOWN)
        self._landed_heard = state is not LandedState.UNKNOWN
        self._heard()

    def _on_health(self, health, _ud) -> None:
        self._armable = bool(health.is_armable)
        self._health_missing = tuple(
            what
            for what, ok in (
                ("gyro calibration", health.is_gyrometer_calibration_ok),
                ("accelerometer calibration", health.is_accelerometer_calibration_ok),
                ("magnetometer calibration", health.is_magnetometer_calibration_ok),
                ("local position", health.is_local_position_ok),
                ("global position", health.is_global_position_ok),
                ("home position", health.is_home_position_ok),
            )
            if not ok
        )
        self._heard()

    def _on_battery(self, b, _ud) -> None:
        self._battery = (b.voltage_v, b.current_battery_a, b.remaining_percent / 100.0)
        self._battery_s = self._heard()

    def _on_text(self, text, _ud) -> None:
        self._text = text.text
        self._heard()

    # The control path: a direct, non-blocking send.
    def send_setpoint(self, sp: Setpoint) -> None:
        """Send one position + velocity + acceleration setpoint (fleet frame, NED) now."""
        f = self._setpoint_fields
        f["time_boot_ms"] = int((time.monotonic() - self._t0_s) * 1000) & 0xFFFFFFFF
        o = self._offset_ned_m
        f["x"], f["y"], f["z"] = (sp.pos_ned_m[k] - o[k] for k in range(3))
        f["vx"], f["vy"], f["vz"] = sp.vel_ned_mps
        f["afx"], f["afy"], f["afz"] = sp.acc_ned_mps2
        msg = MavlinkMessage(
            message_name="SET_POSITION_TARGET_LOCAL_NED",
            target_system_id=self.slot.system_id,
            target_component_id=1,
            fields_json=json.dumps(f),
        )
        self._direct.send_message(msg)

    # Commands: blocking in MAVSDK, so on the fleet's pool.
    async def _call(self, what: str, fn, *args):
        loop = asyncio.get_running_loop()
        try:
            return await loop.run_in_executor(self._pool, fn, *args)
        except (ActionError, MavlinkDirectError, ParamError, TelemetryError) as exc:
            msg = f"{self.slot.name} (system {self.slot.system_id}): {what}: {exc}"
            raise CommandError(msg) from exc

    async def gps_origin(self) -> GeoOrigin | None:
        """The vehicle's EKF origin (GPS_GLOBAL_ORIGIN), or None if it gives none."""
        try:
            o = await self._call("GPS origin", self._telemetry.get_gps_global_origin)
        except CommandError:
            return None
        values = (o.latitude_deg, o.longitude_deg, o.altitude_m)
        return GeoOrigin(*values) if all(math.isfinite(v) for v in values) else None

    async def grounded_down_m(self, timeout_s: float = 5.0) -> float | None:
        """Its local down position (m) as it stands on the ground, disarmed: the first
        position within `timeout_s` once its landed state has been heard; None if it is
        armed or in the air, or said nothing in time."""
        deadline = time.monotonic() + timeout_s
        while not (math.isfinite(self._pos[2]) and self._landed_heard):
            if time.monotonic() > deadline:
                return None
            await asyncio.sleep(0.05)
        return None if self._armed or self._in_air else float(self._pos[2])

    async def request_battery_rate(self, rate_hz: float) -> None:
        """Ask for BATTERY_STATUS at `rate_hz` (SET_MESSAGE_INTERVAL): PX4 streams it at
        0.5 Hz by default, too coarse for per-vehicle power in the energy report."""
        await self._call("battery rate", self._telemetry.set_rate_battery, rate_hz)

    async def arm(self) -> None:
        await self._call("arm", self._action.arm)

    async def disarm(self) -> None:
        await self._call("disarm", self._action.disarm)

    async def kill(self) -> None:
        await self._call("kill", self._action.kill)

    async def land(self) -> None:
        """PX4's own Land (NAV_LAND): descend where it is, disarm after touchdown."""
        await self._call("land", self._action.land)

    async def start_offboard(self) -> None:
        """DO_SET_MODE to PX4 OFFBOARD; the setpoint stream must already be running."""
        cmd = command_long(
            self.slot.system_id, 1, MAV_CMD_DO_SET_MODE, *px4.set_mode_params("OFFBOARD")
        )
        ack = await self._call("set mode OFFBOARD", self._direct.send_command, cmd)
        result = json.loads(ack.fields_json or "{}").get("result")
        if result != 0:
            raise CommandError(
                f"{self.slot.name} (system {self.slot.system_id}): set mode OFFBOARD: "
                f"MAV_RESULT {result} {self._text!r}"
            )

    async def get_param(self, entry: ParamEntry) -> float | int:
        get = self._param.get_param_int if entry.is_int else self._param.get_param_float
        return await self._call(f"read {entry.name}", get, entry.name)

    async def set_param(self, entry: ParamEntry) -> None:
        if entry.is_int:
            await self._call(
                f"write {entry.name}", self._param.set_param_int, entry.name, int(entry.value)
            )
        else:
            await self._call(
                f"write {entry.name}", self._param.set_param_float, entry.name, float(entry.value)
            )

    def close(self) -> None:
        for plugin in (self._telemetry, self._action, self._param, self._direct):
            plugin.destroy()


class PayloadLink:
    """The payload's state source: ODOMETRY from its MAVLink system, parsed on arrival."""

    def __init__(
        self, source: PayloadSource, system: System, pool: Executor, clock: Clock = WALL
    ) -> None:
        self.source = source
        self._clock = clock
        self._pool = pool
        self._direct = MavlinkDirect(system)
        self._state = np.full(12, math.nan)
        self._rx_s = -math.inf
        self._origin: GeoOrigin | None = None
        self._direct.subscribe_message("ODOMETRY", self._on_odometry)
        self._direct.subscribe_message("GPS_GLOBAL_ORIGIN", self._on_origin)

    def _on_odometry(self, msg, _ud) -> None:
        try:
            state = payload_state_from_odometry(json.loads(msg.fields_json))
        except (KeyError, TypeError, ValueError):
            return
        self._state, self._rx_s = state, self._clock.now_s()

    def _on_origin(self, msg, _ud) -> None:
        try:
            f = json.loads(msg.fields_json)
            self._origin = GeoOrigin(
                f["latitude"] / 1e7, f["longitude"] / 1e7, f["altitude"] / 1000.0
            )
        except (KeyError, TypeError, ValueError):
            return

    def estimate(self, now_s: float) -> PayloadEstimate:
        return PayloadEstimate(self._state.copy(), now_s - self._rx_s)

    async def gps_origin(self, timeout_s: float = 2.0) -> GeoOrigin | None:
        """The geodetic origin of the payload's frame (GPS_GLOBAL_ORIGIN, asked for with
        REQUEST_MESSAGE to any of its components), or None if none comes in `timeout_s`."""
        request = command_long(
            self.source.system_id, 0, MAV_CMD_REQUEST_MESSAGE, MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN
        )
        loop = asyncio.get_running_loop()
        with contextlib.suppress(MavlinkDirectError):
            await loop.run_in_executor(self._pool, self._direct.send_command, request)
        deadline = loop.time() + timeout_s
        while self._origin is None and loop.time() < deadline:
            await asyncio.sleep(0.02)
        return self._origin

    def close(self) -> None:
        self._direct.destroy()
