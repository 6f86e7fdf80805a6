"""PX4-like vehicle logic of one mock autopilot, free of sockets and clocks.

:class:`Autopilot` takes parsed MAVLink messages (:meth:`Autopilot.handle`) and the
vehicle's ground truth (:meth:`Autopilot.update`), both with the caller's monotonic time in
seconds, and returns the MAVLink messages to send; :attr:`Autopilot.command` is what the
vehicle's position controller follows. What it imitates of PX4 (v1.14), by the rules of
:mod:`groundstation.px4`:

- modes POSCTL, AUTO.TAKEOFF / LOITER (Hold) / LAND / RTL and OFFBOARD, reported in the
  HEARTBEAT's custom_mode = main << 16 | sub << 24, base_mode 29 / 157 (armed);
- COMMAND_LONG / COMMAND_INT with PX4's ACK results: arm (checks, STATUSTEXT reason when
  denied), disarm, kill (param2 = 21196), takeoff (NaN altitude → MIS_TAKEOFF_ALT), land,
  DO_SET_MODE, flight termination, SET_MESSAGE_INTERVAL, REQUEST_MESSAGE,
  REQUEST_AUTOPILOT_CAPABILITIES; anything else UNSUPPORTED;
- OFFBOARD accepted while disarmed, or while the last SET_POSITION_TARGET_LOCAL_NED is
  younger than COM_OF_LOSS_T (one setpoint is enough, as PX4 does), TEMPORARILY_REJECTED
  otherwise; setpoints honoured by type_mask;
- failsafes: offboard loss after COM_OF_LOSS_T (action COM_OBL_RC_ACT), GCS link loss
  (NAV_DLL_ACT, COM_DL_LOSS_T), battery thresholds (BAT_*_THR, COM_LOW_BAT_ACT); system
  status CRITICAL while a failsafe holds;
- land detection only while a descent is commanded (Land, or offboard vz above
  1.1 × LNDMC_Z_VEL_MAX) for 3 × LNDMC_TRIG_TIME on the ground (PX4 triples its land
  detector's hysteresis when a distance sensor sees the ground, as SIH's does);
  auto-disarm COM_DISARM_PRFLT after arming without take-off, COM_DISARM_LAND after
  landing; the parameter protocol with bytewise-encoded INT32 values; TIMESYNC replies.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

from pymavlink.dialects.v20 import common as mavlink

from groundstation import px4
from groundstation.geo import GeoOrigin
from groundstation.mock import telemetry as tm
from groundstation.mock.physics import VehicleCommand
from groundstation.mock.px4_params import (
    PARAMS_BY_NAME,
    ParamStore,
    decode_param_value,
    encode_param_value,
)

SEV_CRITICAL, SEV_WARNING, SEV_INFO = 2, 4, 6
ACCEPTED = mavlink.MAV_RESULT_ACCEPTED
DENIED = mavlink.MAV_RESULT_DENIED
TEMP_REJECTED = mavlink.MAV_RESULT_TEMPORARILY_REJECTED
UNSUPPORTED = mavlink.MAV_RESULT_UNSUPPORTED

_MODE_BY_CODE = {v: k for k, v in px4.MODES.items()}
_FLYABLE = {"POSCTL", "TAKEOFF", "HOLD", "RTL", "LAND", "OFFBOARD"}

#: PX4's Commander pass (COMMANDER_MONITORING_INTERVAL, 10 ms): modes, failsafes, land
#: detection and auto-disarm advance this often, not at every physics step.
COMMANDER_INTERVAL_S = 0.010
_TIME_EPS_S = tm.TIME_EPS_S

# type_mask bits of SET_POSITION_TARGET_LOCAL_NED.
_IGNORE_POS, _IGNORE_VEL, _IGNORE_ACC, _IGNORE_YAW = 0b111, 0b111 << 3, 0b111 << 6, 1 << 10


@dataclass(frozen=True)
class OffboardSetpoint:
    """The last SET_POSITION_TARGET_LOCAL_NED, decoded to NED (None = not controlled)."""

    pos_ned_m: tuple[float, float, float] | None
    vel_ned_mps: tuple[float, float, float] | None
    acc_ned_mps2: tuple[float, float, float] | None
    yaw_rad: float | None


def _setpoint_vector(ignored: int, a, b, c) -> tuple[float, float, float] | None:
    """One vector of a setpoint; None if its mask bits (`ignored`) are set or it is not finite."""
    if ignored or not (math.isfinite(a) and math.isfinite(b) and math.isfinite(c)):
        return None
    return (float(a), float(b), float(c))


def decode_setpoint(msg, yaw_now_rad: float) -> OffboardSetpoint | None:
    """Decode a SET_POSITION_TARGET_LOCAL_NED; None if its frame is not supported."""
    mask = msg.type_mask
    pos = _setpoint_vector(mask & _IGNORE_POS, msg.x, msg.y, msg.z)
    vel = _setpoint_vector(mask & _IGNORE_VEL, msg.vx, msg.vy, msg.vz)
    acc = _setpoint_vector(mask & _IGNORE_ACC, msg.afx, msg.afy, msg.afz)
    if msg.coordinate_frame == mavlink.MAV_FRAME_BODY_NED:
        c, s = math.cos(yaw_now_rad), math.sin(yaw_now_rad)

        def rot(v):
            return None if v is None else (c * v[0] - s * v[1], s * v[0] + c * v[1], v[2])

        pos, vel, acc = None, rot(vel), rot(acc)
    elif msg.coordinate_frame != mavlink.MAV_FRAME_LOCAL_NED:
        return None
    yaw = None if mask & _IGNORE_YAW or not math.isfinite(msg.yaw) else float(msg.yaw)
    if pos is None and vel is None and acc is None:
        return None
    return OffboardSetpoint(pos, vel, acc, yaw)


class Autopilot:
    """One PX4-like autopilot. `home_ned_m` is where it stands at start in the mock's world
    frame (geodetic origin `origin`); everything inside works in that frame.

    `own_origin`: its local NED frame starts where it stands, as PX4's EKF puts its origin at
    the first fix, so LOCAL_POSITION_NED, HOME_POSITION and setpoints are relative to
    `home_ned_m` and GPS_GLOBAL_ORIGIN says so; otherwise they are in the world frame (one
    frame for all, as with motion capture)."""

    def __init__(
        self,
        sysid: int,
        home_ned_m,
        params: ParamStore | None = None,
        origin: GeoOrigin | None = None,
        own_origin: bool = False,
    ) -> None:
        self.sysid = sysid
        self.params = params or ParamStore({"MAV_SYS_ID": sysid})
        self.home_ned_m = tuple(float(v) for v in home_ned_m)
        self.local_origin_ned_m = self.home_ned_m if own_origin else (0.0, 0.0, 0.0)
        self.origin = origin = origin or GeoOrigin()
        self.armed = False
        self.mode = "HOLD"
        self.failsafe: str | None = None
        self.disarm_reason = ""  # the STATUSTEXT of the last disarm (ground truth for tests)
        self.arm_refusal: str | None = None  # set by the arm-refuse fault
        self.disarm_refusal: str | None = None  # set by the disarm-refuse fault
        self.in_air = False
        self._outbox: list = []
        self._snap: tm.VehicleSnapshot | None = None
        self._target: tuple[float, float, float] = self.home_ned_m
        self._yaw_sp = 0.0
        self._mode_t0 = 0.0
        self._mode_start: tuple[float, float, float] = self.home_ned_m
        self._takeoff_z = self.home_ned_m[2] - px4.MIS_TAKEOFF_ALT_M
        self._sp: OffboardSetpoint | None = None
        self._sp_times: deque[float] = deque(maxlen=64)
        self._armed_t = 0.0
        self._ground_since: float | None = None
        self._contact_s: float | None = None  # on the ground with a descent commanded since
        self._landed_t: float | None = None
        self._taken_off = False
        self._last_gcs_s: float | None = None
        self._battery_level = 0  # 0 ok, 1 low, 2 critical, 3 emergency
        self._next_pass_s = -math.inf  # the next Commander pass
        self._next_update_s = -math.inf  # the next pass or stream due
        self._command_key: tuple | None = None
        self._command = VehicleCommand(False)
        builders = {
            "HEARTBEAT": lambda s, m: tm.heartbeat(m),
            "ATTITUDE": tm.attitude,
            "ATTITUDE_QUATERNION": tm.attitude_quaternion,
            "LOCAL_POSITION_NED": tm.make_local_position_ned(self.local_origin_ned_m),
            "GLOBAL_POSITION_INT": tm.make_global_position_int(origin, self.home_ned_m),
            "GPS_RAW_INT": tm.make_gps_raw_int(origin),
            "SYS_STATUS": tm.sys_status,
            "BATTERY_STATUS": tm.battery_status,
            "EXTENDED_SYS_STATE": tm.extended_sys_state,
            "HOME_POSITION": tm.make_home_position(
                origin, self.home_ned_m, self.local_origin_ned_m
            ),
            "GPS_GLOBAL_ORIGIN": tm.make_gps_global_origin(origin, self.local_origin_ned_m),
        }
        self.streams = tm.StreamTable(builders)

    # ------------------------------------------------------------------ state views

    @property
    def armable(self) -> bool:
        return self._arm_denial() is None

    def mode_report(self) -> tm.ModeReport:
        main, sub = px4.MODES[self.mode]
        if self.failsafe is not None:
            status = mavlink.MAV_STATE_CRITICAL
        elif self.armed:
            status = mavlink.MAV_STATE_ACTIVE
        elif self.armable:
            status = mavlink.MAV_STATE_STANDBY
        else:
            status = mavlink.MAV_STATE_UNINIT
        if not self.in_air:
            landed = mavlink.MAV_LANDED_STATE_ON_GROUND
        elif self.mode == "TAKEOFF":
            landed = mavlink.MAV_LANDED_STATE_TAKEOFF
        elif self.mode == "LAND":
            landed = mavlink.MAV_LANDED_STATE_LANDING
        else:
            landed = mavlink.MAV_LANDED_STATE_IN_AIR
        return tm.ModeReport(self.armed, main, sub, status, self.armable, landed)

    @property
    def command(self) -> VehicleCommand:
        """Setpoint for the vehicle's position controller, from the mode and time (the same
        object while it does not change: the physics reuses what it made of it)."""
        if not self.armed:
            key = None
        elif self.mode == "OFFBOARD" and self._sp is not None:
            key = (True, self._sp, self._yaw_sp)
        else:
            key = (False, self._target, self._yaw_sp)
        if key == self._command_key:
            return self._command
        if key is None:
            cmd = VehicleCommand(False)
        elif key[0]:
            sp = self._sp
            cmd = VehicleCommand(True, sp.pos_ned_m, sp.vel_ned_mps, sp.acc_ned_mps2, self._yaw_sp)
        else:
            cmd = VehicleCommand(True, self._target, None, None, self._yaw_sp)
        self._command_key, self._command = key, cmd
        return cmd

    # ------------------------------------------------------------------ inputs

    def handle(self, msg, now_s: float) -> list:
        """React to one received message; returns the messages to send back."""
        kind = msg.get_type()
        src_sys = msg.get_srcSystem()
        if kind == "HEARTBEAT":
            if msg.type == mavlink.MAV_TYPE_GCS:
                self._last_gcs_s = now_s
        elif kind == "SET_POSITION_TARGET_LOCAL_NED":
            if msg.target_system in (0, self.sysid):
                self._on_setpoint(msg, now_s)
        elif kind in ("COMMAND_LONG", "COMMAND_INT"):
            if msg.target_system in (0, self.sysid):
                self._on_command(msg, now_s, src_sys, msg.get_srcComponent())
        elif kind in ("PARAM_REQUEST_READ", "PARAM_REQUEST_LIST", "PARAM_SET"):
            if msg.target_system in (0, self.sysid):
                self._on_param(kind, msg)
        elif kind == "TIMESYNC" and msg.tc1 == 0:
            self._send(mavlink.MAVLink_timesync_message(int(now_s * 1e9), msg.ts1))
        out, self._outbox = self._outbox, []
        self._schedule()
        return out

    def next_update_s(self) -> float:
        """When :meth:`update` next has work: a Commander pass or a stream due (as of the
        last :meth:`update` or :meth:`handle`, the only ways either changes)."""
        return self._next_update_s

    def _schedule(self) -> None:
        self._next_update_s = min(self._next_pass_s, self.streams.next_due_s()) - _TIME_EPS_S

    def update(self, now_s: float, snap: tm.VehicleSnapshot) -> list:
        """Take the vehicle's state; advance modes and failsafes to `now_s` when a Commander
        pass is due (every :data:`COMMANDER_INTERVAL_S`); emit the telemetry that is due."""
        self._snap = snap
        if now_s >= self._next_pass_s - _TIME_EPS_S:
            nxt, interval = self._next_pass_s, COMMANDER_INTERVAL_S
            self._next_pass_s = nxt + interval if now_s - nxt < interval else now_s + interval
            self._track_ground(now_s, snap)
            self._run_mode(now_s, snap)
            self._check_failsafes(now_s, snap)
        due = self.streams.due(now_s)
        if due:
            report = self.mode_report()
            for name in due:
                self._send(self.streams.builders[name](snap, report))
        out, self._outbox = self._outbox, []
        self._schedule()
        return out

    # ------------------------------------------------------------------ helpers

    def _send(self, msg) -> None:
        self._outbox.append(msg)

    def _text(self, severity: int, text: str) -> None:
        self._send(tm.statustext(severity, text))

    def _pos(self) -> tuple[float, float, float]:
        return self._snap.pos_ned_m if self._snap is not None else self.home_ned_m

    def _set_mode(self, mode: str, now_s: float) -> None:
        self.mode = mode
        self._mode_t0 = now_s
        self._mode_start = self._pos()
        if mode in ("HOLD", "POSCTL"):
            p = self._pos()
            self._target = (p[0], p[1], min(p[2], self.home_ned_m[2]))

    def _arm_denial(self) -> str | None:
        if self.arm_refusal is not None:
            return self.arm_refusal
        if self._snap is not None and px4.battery_below(
            self._snap.battery.soc, self.params["BAT_CRIT_THR"]
        ):
            return "Arming denied: battery critically low"
        return None

    def _disarm(self, reason: str) -> None:
        self.armed = False
        self.failsafe = None
        self.disarm_reason = reason
        self._sp = None if self.mode != "OFFBOARD" else self._sp
        self._text(SEV_INFO, reason)

    # ------------------------------------------------------------------ commands

    def _ack(self, command: int, result: int, src_sys: int, src_comp: int) -> None:
        self._send(mavlink.MAVLink_command_ack_message(command, result, 0, 0, src_sys, src_comp))

    def _on_command(self, msg, now_s: float, src_sys: int, src_comp: int) -> None:
        cmd = msg.command
        p = (msg.param1, msg.param2, msg.param3, msg.param4)
        p7 = msg.param7 if msg.get_type() == "COMMAND_LONG" else msg.z
        handlers = {
            mavlink.MAV_CMD_COMPONENT_ARM_DISARM: lambda: self._cmd_arm(p, now_s),
            mavlink.MAV_CMD_NAV_TAKEOFF: lambda: self._cmd_takeoff(p7, now_s),
            mavlink.MAV_CMD_NAV_LAND: lambda: self._cmd_mode("LAND", now_s),
            mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH: lambda: self._cmd_mode("RTL", now_s),
            mavlink.MAV_CMD_DO_SET_MODE: lambda: self._cmd_set_mode(p, now_s),
            mavlink.MAV_CMD_DO_FLIGHTTERMINATION: lambda: self._cmd_terminate(p),
            mavlink.MAV_CMD_SET_MESSAGE_INTERVAL: lambda: self._cmd_interval(p, now_s),
            mavlink.MAV_CMD_REQUEST_MESSAGE: lambda: self._cmd_request(p[0], src_sys, src_comp),
            mavlink.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES: lambda: self._cmd_request(
                mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION, src_sys, src_comp
            ),
        }
        handler = handlers.get(cmd)
        try:
            result = handler() if handler is not None else UNSUPPORTED
        except (ValueError, OverflowError):  # NaN or absurd parameters
            result = DENIED
        if isinstance(result, tuple):
            result, after = result
            self._ack(cmd, result, src_sys, src_comp)
            self._outbox.extend(after)
        else:
            self._ack(cmd, result, src_sys, src_comp)

    def _cmd_arm(self, p, now_s: float) -> int:
        if p[0] >= 0.5:
            if self.armed:
                return ACCEPTED
            denial = self._arm_denial()
            if denial is not None:
                self._text(SEV_CRITICAL, denial)
                return DENIED
            self.armed = True
            self._armed_t = now_s
            self._taken_off = False
            self._landed_t = None
            if self.mode not in ("OFFBOARD",):
                self._set_mode("HOLD", now_s)
            self._text(SEV_INFO, "Armed by external command")
            return ACCEPTED
        if not self.armed:
            return ACCEPTED
        if math.isfinite(p[1]) and round(p[1]) == px4.FORCE_DISARM_MAGIC:
            self._disarm("Disarmed by external command (kill)")
            return ACCEPTED
        if self.in_air or self.disarm_refusal is not None:
            self._text(SEV_CRITICAL, self.disarm_refusal or "Disarming denied: not landed")
            return DENIED
        self._disarm("Disarmed by external command")
        return ACCEPTED

    def _cmd_takeoff(self, alt_amsl_m: float, now_s: float) -> int:
        if not self.armed:
            self._text(SEV_CRITICAL, "Takeoff denied: disarmed")
            return DENIED
        if math.isfinite(alt_amsl_m):
            self._takeoff_z = self.origin.alt_m - alt_amsl_m
        else:
            self._takeoff_z = self.home_ned_m[2] - float(self.params["MIS_TAKEOFF_ALT"])
        self.failsafe = None
        self._set_mode("TAKEOFF", now_s)
        return ACCEPTED

    def _cmd_mode(self, mode: str, now_s: float) -> int:
        if mode in ("LAND", "RTL") and not self.armed:
            return DENIED
        self.failsafe = None
        self._set_mode(mode, now_s)
        if mode == "LAND":
            self._text(SEV_INFO, "Landing at current position")
        return ACCEPTED

    def _cmd_set_mode(self, p, now_s: float) -> int:
        mode = _MODE_BY_CODE.get((int(p[1]), int(p[2])))
        if mode is None and int(p[1]) == 4 and int(p[2]) == 0:
            mode = "HOLD"
        if mode is None or mode not in _FLYABLE:
            self._text(SEV_CRITICAL, "Switching to mode denied: no manual control")
            return TEMP_REJECTED if mode is not None else UNSUPPORTED
        if mode == "OFFBOARD":
            if self.armed and not self._stream_ok(now_s):  # disarmed: PX4 takes the mode
                return TEMP_REJECTED
        elif mode == "TAKEOFF":
            return self._cmd_takeoff(float("nan"), now_s)
        elif mode in ("LAND", "RTL"):
            return self._cmd_mode(mode, now_s)
        self.failsafe = None
        self._set_mode(mode, now_s)
        return ACCEPTED

    def _cmd_terminate(self, p) -> int:
        """DO_FLIGHTTERMINATION as PX4's commander (`Commander.cpp`) answers it: param1 > 0.5
        on an armed vehicle terminates (here: disarms at once, motors off), anything else
        is denied."""
        if p[0] > 0.5 and self.armed:
            self._disarm("Flight termination active")
            return ACCEPTED
        return DENIED

    def _cmd_interval(self, p, now_s: float) -> int:
        name = self.streams.knows(int(p[0]))
        if name is None:
            return UNSUPPORTED
        self.streams.set_interval(name, p[1], now_s)
        return ACCEPTED

    def _cmd_request(self, msg_id: float, src_sys: int, src_comp: int):
        msg_id = int(msg_id)
        if msg_id == mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION:
            return ACCEPTED, [tm.autopilot_version(self.sysid)]
        name = self.streams.knows(msg_id)
        if name is None or self._snap is None:
            return UNSUPPORTED
        return ACCEPTED, [self.streams.builders[name](self._snap, self.mode_report())]

    # ------------------------------------------------------------------ offboard

    def _on_setpoint(self, msg, now_s: float) -> None:
        body = msg.coordinate_frame == mavlink.MAV_FRAME_BODY_NED  # only it needs the yaw
        snap = self._snap
        yaw_now = tm.euler_from_quaternion(snap.quaternion)[2] if snap and body else 0.0
        sp = decode_setpoint(msg, yaw_now)
        if sp is None:
            return
        if sp.pos_ned_m is not None:  # the vehicle's own frame → the world's
            (x, y, z), (ox, oy, oz) = sp.pos_ned_m, self.local_origin_ned_m
            pos = (x + ox, y + oy, z + oz)
            sp = OffboardSetpoint(pos, sp.vel_ned_mps, sp.acc_ned_mps2, sp.yaw_rad)
        self._sp_times.append(now_s)
        self._sp = sp
        if self.mode == "OFFBOARD" and sp.yaw_rad is not None:
            self._yaw_sp = sp.yaw_rad

    @property
    def last_setpoint_s(self) -> float | None:
        """When (its clock, s) the last offboard setpoint came; None before any."""
        return self._sp_times[-1] if self._sp_times else None

    def _stream_ok(self, now_s: float) -> bool:
        """The offboard signal is alive (:func:`groundstation.px4.offboard_signal_lost`)."""
        return bool(self._sp_times) and not px4.offboard_signal_lost(
            now_s - self._sp_times[-1], float(self.params["COM_OF_LOSS_T"])
        )

    # ------------------------------------------------------------------ modes over time

    def _track_ground(self, now_s: float, snap: tm.VehicleSnapshot) -> None:
        if snap.on_ground:
            self._ground_since = self._ground_since if self._ground_since is not None else now_s
        else:
            self._ground_since = None
        if (
            self.armed
            and not self.in_air
            and not snap.on_ground
            and snap.pos_ned_m[2] < self.home_ned_m[2] - 0.3
        ):
            self.in_air = True
            self._taken_off = True
            self._text(SEV_INFO, "Takeoff detected")
        elif self.in_air and self._ground_since is not None and self._descent_commanded():
            self._contact_s = now_s if self._contact_s is None else self._contact_s
            if now_s - self._contact_s > px4.landing_detected_after_s(
                float(self.params["LNDMC_TRIG_TIME"])
            ):
                self.in_air = False
                self._landed_t = now_s
                self._text(SEV_INFO, "Landing detected")
        else:
            self._contact_s = None
        if not self.armed:
            self.in_air = not snap.on_ground
            return
        prflt = float(self.params["COM_DISARM_PRFLT"])
        if not self._taken_off and px4.auto_disarm_due(now_s - self._armed_t, prflt):
            self._disarm("Disarmed by auto preflight disarming")
        land_t = float(self.params["COM_DISARM_LAND"])
        if (
            self._landed_t is not None
            and not self.in_air
            and px4.auto_disarm_due(now_s - self._landed_t, land_t)
        ):
            self._landed_t = None
            self._disarm("Disarmed by landing")

    def _descent_commanded(self) -> bool:
        """Its own Land, or an offboard descent :func:`groundstation.px4.descent_commanded`."""
        if self.mode == "LAND":
            return True
        if self.mode != "OFFBOARD" or self._sp is None or self._sp.vel_ned_mps is None:
            return False
        return px4.descent_commanded(self._sp.vel_ned_mps[2], float(self.params["LNDMC_Z_VEL_MAX"]))

    def _run_mode(self, now_s: float, snap: tm.VehicleSnapshot) -> None:
        if self.mode == "OFFBOARD" and self._sp is not None and self._sp.yaw_rad is not None:
            self._yaw_sp = self._sp.yaw_rad
        elapsed = now_s - self._mode_t0
        x0, y0, z0 = self._mode_start
        if self.mode == "TAKEOFF":
            speed = float(self.params["MPC_TKO_SPEED"])
            z = max(self._takeoff_z, min(z0, self.home_ned_m[2]) - speed * elapsed)
            self._target = (x0, y0, z)
            if abs(snap.pos_ned_m[2] - self._takeoff_z) < 0.15:
                self._set_mode("HOLD", now_s)
                self._target = (x0, y0, self._takeoff_z)
        elif self.mode == "LAND":
            speed = float(self.params["MPC_LAND_SPEED"])
            self._target = (x0, y0, min(z0 + speed * elapsed, self.home_ned_m[2] + 1.0))
        elif self.mode == "RTL":
            hx, hy, _ = self.home_ned_m
            dx, dy = hx - x0, hy - y0
            dist = math.hypot(dx, dy)
            travelled = min(dist, float(self.params["MPC_XY_CRUISE"]) * elapsed)
            f = travelled / dist if dist > 1e-6 else 1.0
            self._target = (x0 + f * dx, y0 + f * dy, z0)
            p = snap.pos_ned_m
            if math.hypot(hx - p[0], hy - p[1]) < 0.3:
                self._set_mode("LAND", now_s)

    def _check_failsafes(self, now_s: float, snap: tm.VehicleSnapshot) -> None:
        if self.mode == "OFFBOARD":
            last = self._sp_times[-1] if self._sp_times else -math.inf
            if px4.offboard_signal_lost(now_s - last, float(self.params["COM_OF_LOSS_T"])):
                if self.armed:
                    self._failsafe(
                        "offboard",
                        int(self.params["COM_OBL_RC_ACT"]),
                        now_s,
                        px4.OFFBOARD_LOSS_MODES,
                    )
                else:
                    self._set_mode("HOLD", now_s)
        dll = int(self.params["NAV_DLL_ACT"])
        if (
            dll
            and self.armed
            and self.failsafe is None
            and self._last_gcs_s is not None
            and now_s - self._last_gcs_s > float(self.params["COM_DL_LOSS_T"])
        ):
            self._failsafe("datalink", dll, now_s, px4.DATALINK_LOSS_MODES)
        self._check_battery(now_s, snap)

    def _failsafe(self, reason: str, action: int, now_s: float, modes: dict[int, str]) -> None:
        self.failsafe = reason
        self._text(SEV_CRITICAL, "Failsafe activated")
        if action in px4.FAILSAFE_DISARM_ACTIONS:
            self._disarm("Disarmed by failsafe")
        else:
            self._set_mode(modes.get(action, "HOLD"), now_s)
            self.failsafe = reason

    def _check_battery(self, now_s: float, snap: tm.VehicleSnapshot) -> None:
        soc, p, below = snap.battery.soc, self.params, px4.battery_below
        level = (
            below(soc, p["BAT_LOW_THR"])
            + below(soc, p["BAT_CRIT_THR"])
            + below(soc, p["BAT_EMERGEN_THR"])
        )  # how many thresholds it is under, 0..3
        if level <= self._battery_level:
            return
        self._battery_level = level
        texts = {
            1: "Low battery level! Return advised",
            2: "Critical battery level! Landing advised",
            3: "Emergency battery level! Landing immediately",
        }
        self._text(SEV_WARNING if level == 1 else SEV_CRITICAL, texts[level])
        mode = px4.low_battery_mode(int(p["COM_LOW_BAT_ACT"]), level)
        if not (self.armed and self.in_air) or mode is None:
            return
        self._failsafe("battery", 0, now_s, {0: mode})

    # ------------------------------------------------------------------ parameters

    def _param_value(self, index: int) -> mavlink.MAVLink_message:
        spec = self.params.spec_at(index)
        value = encode_param_value(self.params[spec.name], spec.param_type)
        return mavlink.MAVLink_param_value_message(
            spec.name.encode(), value, spec.param_type, len(self.params), index
        )

    def _on_param(self, kind: str, msg) -> None:
        if kind == "PARAM_REQUEST_LIST":
            for i in range(len(self.params)):
                self._send(self._param_value(i))
            return
        name = (
            msg.param_id.rstrip("\x00")
            if isinstance(msg.param_id, str)
            else bytes(msg.param_id).rstrip(b"\x00").decode("ascii", "replace")
        )
        if kind == "PARAM_REQUEST_READ":
            if msg.param_index >= 0:
                if self.params.spec_at(msg.param_index) is not None:
                    self._send(self._param_value(msg.param_index))
                return
            if name in PARAMS_BY_NAME:
                self._send(self._param_value(self.params.index_of(name)))
            return  # PX4 does not answer unknown names
        spec = PARAMS_BY_NAME.get(name)
        if spec is None:
            return
        value = decode_param_value(msg.param_value, msg.param_type)
        if not (isinstance(value, int) or math.isfinite(value)):
            return
        self.params.set(name, value)
        self._send(self._param_value(self.params.index_of(name)))
