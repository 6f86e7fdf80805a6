"""MAVLink telemetry of one mock vehicle: message builders and their stream rates.

Builders are pure functions of a :class:`VehicleSnapshot` (plus the vehicle's mode) that
return pymavlink message objects; the link packs them with the vehicle's system ID.
:class:`StreamTable` holds PX4-like default rates and honours SET_MESSAGE_INTERVAL.
"""

from __future__ import annotations

import math
from typing import NamedTuple

from pymavlink.dialects.v20 import common as mavlink

from groundstation import px4
from groundstation.geo import GeoOrigin
from groundstation.mock.battery import BatteryState

UINT16_MAX = 65535

_SENSORS = (
    mavlink.MAV_SYS_STATUS_SENSOR_3D_GYRO
    | mavlink.MAV_SYS_STATUS_SENSOR_3D_ACCEL
    | mavlink.MAV_SYS_STATUS_SENSOR_3D_MAG
    | mavlink.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
    | mavlink.MAV_SYS_STATUS_SENSOR_GPS
    | mavlink.MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL
    | mavlink.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION
    | mavlink.MAV_SYS_STATUS_SENSOR_Z_ALTITUDE_CONTROL
    | mavlink.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL
    | mavlink.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
    | mavlink.MAV_SYS_STATUS_AHRS
    | mavlink.MAV_SYS_STATUS_SENSOR_BATTERY
)
_PREARM = mavlink.MAV_SYS_STATUS_PREARM_CHECK


class VehicleSnapshot(NamedTuple):
    """Ground truth of one vehicle as its autopilot would estimate it (NED, SI units); a
    named tuple, as one is made per vehicle per Commander pass."""

    time_s: float
    pos_ned_m: tuple[float, float, float]
    vel_ned_mps: tuple[float, float, float]
    quaternion: tuple[float, float, float, float]  # (w, x, y, z), body FRD → NED
    on_ground: bool
    battery: BatteryState
    cable_tension_n: float = 0.0


class ModeReport(NamedTuple):
    """What the heartbeat and status messages say about the autopilot."""

    armed: bool
    main_mode: int
    sub_mode: int
    system_status: int
    armable: bool
    landed_state: int


def euler_from_quaternion(q) -> tuple[float, float, float]:
    """(roll, pitch, yaw) rad of a (w, x, y, z) quaternion, 3-2-1 convention."""
    w, x, y, z = q
    roll = math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = math.asin(max(-1.0, min(1.0, 2 * (w * y - z * x))))
    yaw = math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return roll, pitch, yaw


def heartbeat(mode: ModeReport) -> mavlink.MAVLink_message:
    base = (
        px4.BASE_MODE_CUSTOM_MODE_ENABLED
        | mavlink.MAV_MODE_FLAG_AUTO_ENABLED
        | mavlink.MAV_MODE_FLAG_GUIDED_ENABLED
        | mavlink.MAV_MODE_FLAG_STABILIZE_ENABLED
    )
    if mode.armed:
        base |= mavlink.MAV_MODE_FLAG_SAFETY_ARMED
    return mavlink.MAVLink_heartbeat_message(
        mavlink.MAV_TYPE_QUADROTOR,
        mavlink.MAV_AUTOPILOT_PX4,
        base,
        px4.custom_mode(mode.main_mode, mode.sub_mode),
        mode.system_status,
        3,
    )


def _boot_ms(s: VehicleSnapshot) -> int:
    return int(s.time_s * 1000) & 0xFFFFFFFF


def attitude(s: VehicleSnapshot, _m: ModeReport) -> mavlink.MAVLink_message:
    r, p, y = euler_from_quaternion(s.quaternion)
    return mavlink.MAVLink_attitude_message(_boot_ms(s), r, p, y, 0.0, 0.0, 0.0)


def attitude_quaternion(s: VehicleSnapshot, _m: ModeReport) -> mavlink.MAVLink_message:
    w, x, y, z = s.quaternion
    return mavlink.MAVLink_attitude_quaternion_message(
        _boot_ms(s), w, x, y, z, 0.0, 0.0, 0.0, [0.0, 0.0, 0.0, 0.0]
    )


def make_local_position_ned(local_origin_ned_m):
    """LOCAL_POSITION_NED in the vehicle's own frame, whose origin lies at
    `local_origin_ned_m` in the mock's world frame."""
    o = tuple(float(v) for v in local_origin_ned_m)

    def build(s: VehicleSnapshot, _m: ModeReport) -> mavlink.MAVLink_message:
        n, e, d = s.pos_ned_m
        return mavlink.MAVLink_local_position_ned_message(
            _boot_ms(s), n - o[0], e - o[1], d - o[2], *s.vel_ned_mps
        )

    return build


def make_gps_global_origin(origin: GeoOrigin, local_origin_ned_m):
    """GPS_GLOBAL_ORIGIN: latitude, longitude and altitude of the vehicle's local (0, 0, 0)."""
    lat, lon, alt = origin.to_global(local_origin_ned_m)

    def build(s: VehicleSnapshot, _m: ModeReport) -> mavlink.MAVLink_message:
        return mavlink.MAVLink_gps_global_origin_message(
            int(lat * 1e7), int(lon * 1e7), int(alt * 1000), int(s.time_s * 1e6)
        )

    return build


def make_global_position_int(origin: GeoOrigin, home_ned_m):
    def build(s: VehicleSnapshot, _m: ModeReport) -> mavlink.MAVLink_message:
        lat, lon, alt = origin.to_global(s.pos_ned_m)
        heading = math.degrees(euler_from_quaternion(s.quaternion)[2]) % 360.0
        vn, ve, vd = s.vel_ned_mps
        return mavlink.MAVLink_global_position_int_message(
            _boot_ms(s),
            int(lat * 1e7),
            int(lon * 1e7),
            int(alt * 1000),
            int((home_ned_m[2] - s.pos_ned_m[2]) * 1000),
            int(vn * 100),
            int(ve * 100),
            int(vd * 100),
            int(heading * 100),
        )

    return build


def make_gps_raw_int(origin: GeoOrigin):
    def build(s: VehicleSnapshot, _m: ModeReport) -> mavlink.MAVLink_message:
        lat, lon, alt = origin.to_global(s.pos_ned_m)
        vn, ve, _ = s.vel_ned_mps
        cog = int((math.degrees(math.atan2(ve, vn)) % 360.0) * 100)
        return mavlink.MAVLink_gps_raw_int_message(
            int(s.time_s * 1e6),
            mavlink.GPS_FIX_TYPE_3D_FIX,
            int(lat * 1e7),
            int(lon * 1e7),
            int(alt * 1000),
            80,
            120,
            int(math.hypot(vn, ve) * 100),
            cog,
            12,
        )

    return build


def make_home_position(origin: GeoOrigin, home_ned_m, local_origin_ned_m=(0.0, 0.0, 0.0)):
    home_local = tuple(h - o for h, o in zip(home_ned_m, local_origin_ned_m, strict=True))

    def build(_s: VehicleSnapshot, _m: ModeReport) -> mavlink.MAVLink_message:
        lat, lon, alt = origin.to_global(home_ned_m)
        return mavlink.MAVLink_home_position_message(
            int(lat * 1e7),
            int(lon * 1e7),
            int(alt * 1000),
            *home_local,
            [1.0, 0.0, 0.0, 0.0],
            0.0,
            0.0,
            0.0,
        )

    return build


def sys_status(s: VehicleSnapshot, m: ModeReport) -> mavlink.MAVLink_message:
    present = _SENSORS | _PREARM
    health = _SENSORS | (_PREARM if m.armable else 0)
    b = s.battery
    return mavlink.MAVLink_sys_status_message(
        present,
        present,
        health,
        250,
        int(b.voltage_v * 1000),
        int(b.current_a * 100),
        round(b.soc * 100),
        0,
        0,
        0,
        0,
        0,
        0,
    )


def battery_status(s: VehicleSnapshot, _m: ModeReport) -> mavlink.MAVLink_message:
    b = s.battery
    cell_mv = int(b.voltage_v * 1000 / 3)
    voltages = [cell_mv] * 3 + [UINT16_MAX] * 7
    if b.soc <= 0.05:
        charge = mavlink.MAV_BATTERY_CHARGE_STATE_EMERGENCY
    elif b.soc <= 0.07:
        charge = mavlink.MAV_BATTERY_CHARGE_STATE_CRITICAL
    elif b.soc <= 0.15:
        charge = mavlink.MAV_BATTERY_CHARGE_STATE_LOW
    else:
        charge = mavlink.MAV_BATTERY_CHARGE_STATE_OK
    time_left = int(b.soc * 5.1 * 3600 / max(b.current_a, 0.1))
    return mavlink.MAVLink_battery_status_message(
        0,
        mavlink.MAV_BATTERY_FUNCTION_ALL,
        mavlink.MAV_BATTERY_TYPE_LIPO,
        32767,
        voltages,
        int(b.current_a * 100),
        int(b.consumed_mah),
        int(b.energy_j / 100),
        round(b.soc * 100),
        time_left,
        charge,
        [0, 0, 0, 0],
    )


def extended_sys_state(_s: VehicleSnapshot, m: ModeReport) -> mavlink.MAVLink_message:
    return mavlink.MAVLink_extended_sys_state_message(
        mavlink.MAV_VTOL_STATE_UNDEFINED, m.landed_state
    )


def autopilot_version(sysid: int) -> mavlink.MAVLink_message:
    caps = (
        mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_FLOAT
        | mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
        | mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_INT
        | mavlink.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
        | mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE
        | mavlink.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
        | mavlink.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET
        | mavlink.MAV_PROTOCOL_CAPABILITY_FLIGHT_TERMINATION
        | mavlink.MAV_PROTOCOL_CAPABILITY_MAVLINK2
    )
    version = (1 << 24) | (14 << 16) | (0 << 8) | 255  # 1.14.0 release
    return mavlink.MAVLink_autopilot_version_message(
        caps,
        version,
        version,
        0,
        0,
        [0] * 8,
        [0] * 8,
        [0] * 8,
        0x26AC,
        0x0011,
        0x4D4F434B00 + sysid,
        [0] * 18,
    )


def statustext(severity: int, text: str) -> mavlink.MAVLink_message:
    return mavlink.MAVLink_statustext_message(severity, text[:50].encode())


# Default stream rates in Hz, per message name (PX4's API link, thinned where MAVSDK
# needs less). HOME_POSITION is also sent on request and whenever home changes.
DEFAULT_RATES_HZ: dict[str, float] = {
    "HEARTBEAT": 1.0,
    "ATTITUDE": 20.0,
    "ATTITUDE_QUATERNION": 50.0,
    "LOCAL_POSITION_NED": 50.0,
    "GLOBAL_POSITION_INT": 20.0,
    "GPS_RAW_INT": 5.0,
    "SYS_STATUS": 5.0,
    "BATTERY_STATUS": 2.0,
    "EXTENDED_SYS_STATE": 1.0,
    "HOME_POSITION": 0.5,
}
MAX_RATE_HZ = 200.0
TIME_EPS_S = 1e-9  # clocks that sum steps reach a due time a few ulps early: still due


class StreamTable:
    """Per-message send intervals and next due times; mutable, owned by one autopilot."""

    def __init__(self, builders: dict[str, object]) -> None:
        self.builders = builders
        self._interval_s = {
            n: 1.0 / DEFAULT_RATES_HZ[n] for n in builders if DEFAULT_RATES_HZ.get(n, 0) > 0
        }
        self._next_s: dict[str, float] = dict.fromkeys(self._interval_s, 0.0)

    def knows(self, msg_id: int) -> str | None:
        name = mavlink.mavlink_map.get(msg_id)
        name = name.msgname if name is not None else None
        return name if name in self.builders else None

    def set_interval(self, name: str, interval_us: float, now_s: float) -> None:
        """MAV_CMD_SET_MESSAGE_INTERVAL semantics: −1 stops, 0 restores the default."""
        if interval_us < 0:
            self._interval_s.pop(name, None)
            self._next_s.pop(name, None)
            return
        if interval_us == 0:
            rate = DEFAULT_RATES_HZ.get(name, 0.0)
            if rate <= 0:
                return
            interval = 1.0 / rate
        else:
            interval = max(interval_us / 1e6, 1.0 / MAX_RATE_HZ)
        self._interval_s[name] = interval
        self._next_s[name] = now_s

    def next_due_s(self) -> float:
        """The earliest time a stream comes due (inf: none streams)."""
        return min(self._next_s.values(), default=math.inf)

    def interval_s(self, name: str) -> float | None:
        return self._interval_s.get(name)

    def due(self, now_s: float) -> list[str]:
        """Names whose time has come; schedules each one's next send."""
        out = []
        for name, nxt in self._next_s.items():
            if now_s >= nxt - TIME_EPS_S:
                out.append(name)
                interval = self._interval_s[name]
                self._next_s[name] = nxt + interval if now_s - nxt < interval else now_s + interval
        return out
