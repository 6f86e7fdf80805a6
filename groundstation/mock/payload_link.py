"""The payload as a fifth MAVLink system: HEARTBEAT and ODOMETRY, like motion capture.

:class:`PayloadLink` sends, with its own system ID (default 100, component
MAV_COMP_ID_ONBOARD_COMPUTER, heartbeat type ONBOARD_CONTROLLER, autopilot INVALID):

- HEARTBEAT at 1 Hz;
- ODOMETRY at `rate_hz` (default 100, changeable by SET_MESSAGE_INTERVAL): frame_id
  LOCAL_NED (position, NED m), child_frame_id BODY_FRD: quaternion (w, x, y, z) body FRD →
  NED, velocity in the body FRD frame (m/s, as the message defines), body rates (rad/s).
  :func:`payload_state_from_odometry` turns one back into the model's 12-state.

It ACKs commands (SET_MESSAGE_INTERVAL for ODOMETRY accepted; REQUEST_MESSAGE for
GPS_GLOBAL_ORIGIN answered with the geodetic origin of its local frame, `geo_origin`, when
it has one; the rest UNSUPPORTED) and answers TIMESYNC, so a MAVSDK client attached to it
gets prompt replies.
"""

from __future__ import annotations

import math

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from groundstation.geo import GeoOrigin
from groundstation.mock.link import MavlinkLink, MessageLink
from groundstation.mock.physics import rotation_to_quaternion
from groundstation.mock.telemetry import euler_from_quaternion
from groundstation.model import rotation_body_to_ned

PAYLOAD_SYSID = 100
PAYLOAD_COMPID = mavlink.MAV_COMP_ID_ONBOARD_COMPUTER
_NAN_COV = [math.nan] + [0.0] * 20


def _rotation_body_to_ned(phi: float, theta: float, psi: float) -> tuple:
    """:func:`groundstation.model.rotation_body_to_ned` in scalar arithmetic (rows)."""
    cf, sf = math.cos(phi), math.sin(phi)
    ct, st = math.cos(theta), math.sin(theta)
    cp, sp = math.cos(psi), math.sin(psi)
    return (
        (ct * cp, sf * st * cp - cf * sp, cf * st * cp + sf * sp),
        (ct * sp, sf * st * sp + cf * cp, cf * st * sp - sf * cp),
        (-st, sf * ct, cf * ct),
    )


def odometry_message(x: np.ndarray, time_s: float) -> mavlink.MAVLink_message:
    """ODOMETRY for payload state x = [p_ned, Ω, v_ned, ω_body] (model convention)."""
    n, e, d, phi, theta, psi, vn, ve, vd, p, q_rate, r = x.tolist()
    rot = _rotation_body_to_ned(phi, theta, psi)
    q = rotation_to_quaternion(rot)
    v_body = [rot[0][k] * vn + rot[1][k] * ve + rot[2][k] * vd for k in range(3)]  # Rᵀ v
    return mavlink.MAVLink_odometry_message(
        int(time_s * 1e6),
        mavlink.MAV_FRAME_LOCAL_NED,
        mavlink.MAV_FRAME_BODY_FRD,
        n,
        e,
        d,
        list(q),
        *v_body,
        p,
        q_rate,
        r,
        _NAN_COV,
        _NAN_COV,
        0,
        mavlink.MAV_ESTIMATOR_TYPE_MOCAP,
        100,
    )


def payload_state_from_odometry(msg) -> np.ndarray:
    """The model's 12-state [p_ned, Ω (3-2-1), v_ned, ω_body] from an ODOMETRY message."""
    euler = np.array(euler_from_quaternion(tuple(msg.q)))
    rot = rotation_body_to_ned(euler)
    v = np.array([msg.vx, msg.vy, msg.vz])
    v_ned = rot @ v if msg.child_frame_id == mavlink.MAV_FRAME_BODY_FRD else v
    return np.concatenate(
        [[msg.x, msg.y, msg.z], euler, v_ned, [msg.rollspeed, msg.pitchspeed, msg.yawspeed]]
    )


class PayloadLink:
    """The payload's MAVLink endpoint; call :meth:`poll` and :meth:`update` from one loop.

    It binds a UDP :class:`MavlinkLink` on the ports, unless given the `link` to talk on."""

    def __init__(
        self,
        listen_port: int,
        send_port: int,
        sysid: int = PAYLOAD_SYSID,
        rate_hz: float = 100.0,
        host: str = "127.0.0.1",
        link: MessageLink | None = None,
    ) -> None:
        self.link = link or MavlinkLink(sysid, PAYLOAD_COMPID, listen_port, send_port, host)
        self.sysid = sysid
        self.geo_origin: GeoOrigin | None = None
        self.interval_s = 1.0 / rate_hz
        self._next_odom_s = 0.0
        self._next_hb_s = 0.0

    def poll(self, now_s: float) -> None:
        """Answer what clients sent (commands, TIMESYNC)."""
        for msg in self.link.receive(now_s):
            try:
                self._answer(msg, now_s)
            except Exception:  # a well-formed frame with absurd content: ignore it
                continue

    def _answer(self, msg, now_s: float) -> None:
        kind = msg.get_type()
        if kind in ("COMMAND_LONG", "COMMAND_INT") and msg.target_system in (0, self.sysid):
            result = mavlink.MAV_RESULT_UNSUPPORTED
            reply = None
            if (
                msg.command == mavlink.MAV_CMD_SET_MESSAGE_INTERVAL
                and int(msg.param1) == mavlink.MAVLINK_MSG_ID_ODOMETRY
                and msg.param2 > 0
            ):
                self.interval_s = max(msg.param2 / 1e6, 0.005)
                result = mavlink.MAV_RESULT_ACCEPTED
            elif (
                msg.command == mavlink.MAV_CMD_REQUEST_MESSAGE
                and int(msg.param1) == mavlink.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN
                and self.geo_origin is not None
            ):
                o = self.geo_origin
                reply = mavlink.MAVLink_gps_global_origin_message(
                    int(o.lat_deg * 1e7),
                    int(o.lon_deg * 1e7),
                    int(o.alt_m * 1000),
                    int(now_s * 1e6),
                )
                result = mavlink.MAV_RESULT_ACCEPTED
            self.link.send(
                mavlink.MAVLink_command_ack_message(
                    msg.command, result, 0, 0, msg.get_srcSystem(), msg.get_srcComponent()
                ),
                now_s,
            )
            if reply is not None:
                self.link.send(reply, now_s)
        elif kind == "TIMESYNC" and msg.tc1 == 0:
            self.link.send(mavlink.MAVLink_timesync_message(int(now_s * 1e9), msg.ts1), now_s)

    def next_update_s(self) -> float:
        """When :meth:`update` next sends something (a heartbeat or ODOMETRY)."""
        return min(self._next_hb_s, self._next_odom_s)

    def update(self, now_s: float, x: np.ndarray) -> None:
        """Send the heartbeat and ODOMETRY that are due for payload state `x`."""
        if now_s >= self._next_hb_s:
            self._next_hb_s = now_s + 1.0
            self.link.send(
                mavlink.MAVLink_heartbeat_message(
                    mavlink.MAV_TYPE_ONBOARD_CONTROLLER,
                    mavlink.MAV_AUTOPILOT_INVALID,
                    0,
                    0,
                    mavlink.MAV_STATE_ACTIVE,
                    3,
                ),
                now_s,
            )
        if now_s >= self._next_odom_s:
            late = now_s - self._next_odom_s
            self._next_odom_s = (
                now_s if late > self.interval_s else self._next_odom_s
            ) + self.interval_s
            self.link.send(odometry_message(x, now_s), now_s)
        self.link.flush(now_s)

    def close(self) -> None:
        self.link.close()
