"""The ground station's side of one in-process link, as MAVSDK would read and command it.

:class:`SimVehicleLink` is :class:`~groundstation.fleet.vehicle.VehicleLink` on an
:class:`~groundstation.simtime.transport.InProcessLink`: it keeps the latest telemetry from
the autopilot's messages (HEARTBEAT: armed, flight mode; LOCAL_POSITION_NED; EXTENDED_SYS_STATE:
landed state; SYS_STATUS: health; BATTERY_STATUS; STATUSTEXT; every message counts as
heard), sends SET_POSITION_TARGET_LOCAL_NED, and sends commands (COMMAND_LONG) and
parameters (PARAM_REQUEST_READ, PARAM_SET) the way MAVSDK does: an answer awaited for
:data:`ANSWER_TIMEOUT_S`, :data:`ATTEMPTS` attempts, then CommandError, as is any result
but ACCEPTED. :class:`SimPayloadLink` reads the payload's ODOMETRY. Both are fed by the fleet
(:meth:`on_message`) with the messages the link delivers, at the simulation's time.
"""

from __future__ import annotations

import asyncio
import math

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from groundstation.clock import Clock
from groundstation.fleet.config import PayloadSource, VehicleSlot
from groundstation.fleet.latest import LatestValues
from groundstation.fleet.snapshot import PayloadEstimate, Setpoint
from groundstation.fleet.vehicle import (
    MAV_FRAME_LOCAL_NED,
    TYPE_MASK_POS_VEL_ACC,
    CommandError,
    payload_state_from_odometry,
)
from groundstation.geo import GeoOrigin
from groundstation.mock.px4_params import decode_param_value, encode_param_value
from groundstation.paramfile import ParamEntry
from groundstation.simtime.transport import InProcessLink

ANSWER_TIMEOUT_S = 0.5  # MAVSDK's command and parameter timeout
ATTEMPTS = 3  # MAVSDK's command retries, the first send included
KILL_MAGIC = 21196  # ARM_DISARM param2 of MAVSDK's kill: disarm in the air
# PX4 (main, sub) mode → MAVSDK's FlightMode name.
FLIGHT_MODES = {
    (1, 0): "MANUAL",
    (2, 0): "ALTCTL",
    (3, 0): "POSCTL",
    (4, 1): "READY",
    (4, 2): "TAKEOFF",
    (4, 3): "HOLD",
    (4, 4): "MISSION",
    (4, 5): "RETURN_TO_LAUNCH",
    (4, 6): "LAND",
    (5, 0): "ACRO",
    (6, 0): "OFFBOARD",
    (7, 0): "STABILIZED",
    (8, 0): "RATTITUDE",
}
_RESULTS = {
    mavlink.MAV_RESULT_DENIED: "COMMAND_DENIED",
    mavlink.MAV_RESULT_TEMPORARILY_REJECTED: "COMMAND_DENIED_TEMPORARILY_REJECTED",
    mavlink.MAV_RESULT_UNSUPPORTED: "UNSUPPORTED",
    mavlink.MAV_RESULT_FAILED: "FAILED",
}
_HEALTH_SENSORS = (
    ("gyro calibration", mavlink.MAV_SYS_STATUS_SENSOR_3D_GYRO),
    ("accelerometer calibration", mavlink.MAV_SYS_STATUS_SENSOR_3D_ACCEL),
    ("magnetometer calibration", mavlink.MAV_SYS_STATUS_SENSOR_3D_MAG),
)
_POSITION_MESSAGES = (
    ("local position", "LOCAL_POSITION_NED"),
    ("global position", "GLOBAL_POSITION_INT"),
    ("home position", "HOME_POSITION"),
)


def _text(field) -> str:
    raw = field if isinstance(field, bytes) else str(field).encode()
    return raw.rstrip(b"\x00").decode("utf-8", "replace")


class _Answers:
    """Futures waiting for a message that matches (ACK of a command, PARAM_VALUE of a name)."""

    def __init__(self) -> None:
        self._waiting: list[tuple[object, asyncio.Future]] = []

    def expect(self, match) -> asyncio.Future:
        future = asyncio.get_running_loop().create_future()
        self._waiting.append((match, future))
        return future

    def offer(self, msg) -> None:
        keep = []
        for match, future in self._waiting:
            if future.done():
                continue
            if match(msg):
                future.set_result(msg)
            else:
                keep.append((match, future))
        self._waiting = keep


async def _ask(link: InProcessLink, clock: Clock, answers: _Answers, request, match):
    """Send `request` until a matching answer comes (ATTEMPTS × ANSWER_TIMEOUT_S); None if
    none does."""
    for _ in range(ATTEMPTS):
        future = answers.expect(match)
        link.post(request, clock.now_s())
        try:
            return await asyncio.wait_for(future, ANSWER_TIMEOUT_S)
        except TimeoutError:
            continue
    return None


class SimVehicleLink(LatestValues):
    """One mock vehicle seen from the ground station; see the module docstring."""

    def __init__(self, slot: VehicleSlot, link: InProcessLink, clock: Clock) -> None:
        super().__init__()
        self.slot = slot
        self._link = link
        self._clock = clock
        self._answers = _Answers()
        self._sensors_missing: tuple[str, ...] = ()
        self._heard_kinds: set[str] = set()

    # ------------------------------------------------------------------ telemetry in

    def on_message(self, msg, now_s: float) -> None:
        """Take one message from the vehicle, received at `now_s`."""
        self._heard_s = now_s
        kind = msg.get_type()
        new_kind = kind not in self._heard_kinds
        if new_kind:
            self._heard_kinds.add(kind)
        if kind == "HEARTBEAT":
            self._armed = bool(msg.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
            main, sub = (msg.custom_mode >> 16) & 0xFF, (msg.custom_mode >> 24) & 0xFF
            self._mode = FLIGHT_MODES.get((main, sub), "UNKNOWN")
        elif kind == "LOCAL_POSITION_NED":
            self._pos, self._vel = (msg.x, msg.y, msg.z), (msg.vx, msg.vy, msg.vz)
            self._pos_s = now_s
        elif kind == "EXTENDED_SYS_STATE":
            self._in_air = msg.landed_state not in (
                mavlink.MAV_LANDED_STATE_ON_GROUND,
                mavlink.MAV_LANDED_STATE_UNDEFINED,
            )
        elif kind == "SYS_STATUS":
            prearm = mavlink.MAV_SYS_STATUS_PREARM_CHECK
            self._armable = bool(msg.onboard_control_sensors_health & prearm)
            self._sensors_missing = tuple(
                what
                for what, bit in _HEALTH_SENSORS
                if msg.onboard_control_sensors_present & bit
                and not msg.onboard_control_sensors_health & bit
            )
        elif kind == "BATTERY_STATUS":
            cells = [v for v in msg.voltages if v != 0xFFFF]
            amps = msg.current_battery / 100.0 if msg.current_battery != -1 else -1.0
            self._battery = (sum(cells) / 1000.0, amps, msg.battery_remaining / 100.0)
            self._battery_s = now_s
        elif kind == "STATUSTEXT":
            self._text = _text(msg.text)
        if new_kind or kind == "SYS_STATUS":  # else what is missing stands
            self._health_missing = self._sensors_missing + tuple(
                what for what, needed in _POSITION_MESSAGES if needed not in self._heard_kinds
            )
        self._answers.offer(msg)

    # ------------------------------------------------------------------ out

    def send_setpoint(self, sp: Setpoint) -> None:
        """Send one position + velocity + acceleration setpoint (fleet frame, NED) now."""
        now = self._clock.now_s()
        o = self._offset_ned_m
        p = [sp.pos_ned_m[k] - o[k] for k in range(3)]
        msg = mavlink.MAVLink_set_position_target_local_ned_message(
            int(now * 1000) & 0xFFFFFFFF,
            self.slot.system_id,
            1,
            MAV_FRAME_LOCAL_NED,
            TYPE_MASK_POS_VEL_ACC,
            *p,
            *sp.vel_ned_mps,
            *sp.acc_ned_mps2,
            0.0,
            0.0,
        )
        self._link.post(msg, now)

    def _fail(self, what: str, why: str) -> CommandError:
        return CommandError(f"{self.slot.name} (system {self.slot.system_id}): {what}: {why}")

    async def _command(self, what: str, command: int, *params: float) -> None:
        p = [float(v) for v in params] + [0.0] * (7 - len(params))
        request = mavlink.MAVLink_command_long_message(self.slot.system_id, 1, command, 0, *p)

        def is_ack(m) -> bool:
            return m.get_type() == "COMMAND_ACK" and m.command == command

        ack = await _ask(self._link, self._clock, self._answers, request, is_ack)
        if ack is None:
            raise self._fail(what, "TIMEOUT")
        if ack.result != mavlink.MAV_RESULT_ACCEPTED:
            said = f" {self._text!r}" if self._text else ""
            raise self._fail(what, f"{_RESULTS.get(ack.result, ack.result)}{said}")

    async def arm(self) -> None:
        await self._command("arm", mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1)

    async def disarm(self) -> None:
        await self._command("disarm", mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0)

    async def kill(self) -> None:
        await self._command("kill", mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0, KILL_MAGIC)

    async def land(self) -> None:
        """PX4's own Land (NAV_LAND): descend where it is, disarm after touchdown."""
        nan = math.nan
        await self._command("land", mavlink.MAV_CMD_NAV_LAND, 0, 0, 0, nan, nan, nan, nan)

    async def start_offboard(self) -> None:
        """DO_SET_MODE to PX4 OFFBOARD; the setpoint stream must already be running."""
        flag = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        await self._command("set mode OFFBOARD", mavlink.MAV_CMD_DO_SET_MODE, flag, 6)

    async def request_message_rate(self, msg_id: int, rate_hz: float) -> None:
        """SET_MESSAGE_INTERVAL for `msg_id` at `rate_hz`."""
        await self._command(
            "message rate", mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, msg_id, 1e6 / rate_hz
        )

    async def gps_origin(self) -> GeoOrigin | None:
        """The vehicle's EKF origin (GPS_GLOBAL_ORIGIN, asked for with REQUEST_MESSAGE)."""
        return await _request_origin(self._link, self._clock, self._answers, self.slot.system_id)

    async def _param(self, what: str, request, name: str) -> mavlink.MAVLink_message:
        def is_value(m) -> bool:
            return m.get_type() == "PARAM_VALUE" and _text(m.param_id) == name

        answer = await _ask(self._link, self._clock, self._answers, request, is_value)
        if answer is None:
            raise self._fail(what, "TIMEOUT")
        return answer

    async def get_param(self, entry: ParamEntry) -> float | int:
        request = mavlink.MAVLink_param_request_read_message(
            self.slot.system_id, 1, entry.name.encode(), -1
        )
        answer = await self._param(f"read {entry.name}", request, entry.name)
        value = decode_param_value(answer.param_value, answer.param_type)
        return int(value) if entry.is_int else float(value)

    async def set_param(self, entry: ParamEntry) -> None:
        kind = mavlink.MAV_PARAM_TYPE_INT32 if entry.is_int else mavlink.MAV_PARAM_TYPE_REAL32
        value = encode_param_value(entry.value, kind)
        request = mavlink.MAVLink_param_set_message(
            self.slot.system_id, 1, entry.name.encode(), value, kind
        )
        await self._param(f"write {entry.name}", request, entry.name)

    def close(self) -> None:
        self._link.close()


async def _request_origin(link, clock, answers, system_id: int) -> GeoOrigin | None:
    """REQUEST_MESSAGE GPS_GLOBAL_ORIGIN; the origin it answers with, or None."""
    request = mavlink.MAVLink_command_long_message(
        system_id,
        0,
        mavlink.MAV_CMD_REQUEST_MESSAGE,
        0,
        mavlink.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN,
        0,
        0,
        0,
        0,
        0,
        0,
    )
    origin = await _ask(
        link, clock, answers, request, lambda m: m.get_type() == "GPS_GLOBAL_ORIGIN"
    )
    if origin is None:
        return None
    return GeoOrigin(origin.latitude / 1e7, origin.longitude / 1e7, origin.altitude / 1000.0)


class _Fields:
    """A message's fields by name, as its `to_dict()` would give them, read on demand."""

    __slots__ = ("_msg",)

    def __init__(self, msg) -> None:
        self._msg = msg

    def __getitem__(self, name: str):
        return getattr(self._msg, name)

    def get(self, name: str, default=None):
        return getattr(self._msg, name, default)


class SimPayloadLink:
    """The payload's state source: ODOMETRY from its mock system, parsed when first read
    (it arrives at twice the runner's rate; most are never read)."""

    def __init__(self, source: PayloadSource, link: InProcessLink, clock: Clock) -> None:
        self.source = source
        self._link = link
        self._clock = clock
        self._answers = _Answers()
        self._state = np.full(12, math.nan)
        self._odometry = None  # the last ODOMETRY, until parsed into `_state`
        self._rx_s = -math.inf

    def on_message(self, msg, now_s: float) -> None:
        if msg.get_type() == "ODOMETRY":
            self._odometry, self._rx_s = msg, now_s
        self._answers.offer(msg)

    def estimate(self, now_s: float) -> PayloadEstimate:
        if self._odometry is not None:
            self._state = payload_state_from_odometry(_Fields(self._odometry))
            self._odometry = None
        return PayloadEstimate(self._state.copy(), now_s - self._rx_s)

    async def gps_origin(self, timeout_s: float = 2.0) -> GeoOrigin | None:
        """The geodetic origin of the payload's frame (GPS_GLOBAL_ORIGIN)."""
        return await _request_origin(self._link, self._clock, self._answers, self.source.system_id)

    def close(self) -> None:
        self._link.close()
