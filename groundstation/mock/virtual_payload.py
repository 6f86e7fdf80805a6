"""Virtual-payload mode: the mock's payload and cables hung from real autopilots.

:class:`VirtualPayload` reads each real vehicle's position over MAVLink (pymavlink URLs
such as `udpin:127.0.0.1:19410` or `udpout:127.0.0.1:14580`, one per cable, in cable
order): its true position where the autopilot sends one (HIL_STATE_QUATERNION, which PX4's
SIH simulator streams on its display link), otherwise its own estimate (GLOBAL_POSITION_INT),
as a real payload hangs from where the vehicle is, not from where it thinks it is. It
expresses them in one local NED frame (origin: vehicle 0's first fix; ground: the vehicles'
mean starting altitude), and integrates the same payload and cable physics as the full mock
with the vehicles' motion imposed (one-way coupling: the real vehicles never feel the
cables). With `vision`, it is the vehicles' motion capture too: it sends each vehicle its
true pose in the payload's frame (VISION_POSITION_ESTIMATE) and that frame's geodetic origin
(SET_GPS_GLOBAL_ORIGIN, once), so a PX4 set to fuse it navigates in that one frame
with a global position, as the hardware fleet does under motion capture. Its cables
are soft (:data:`VIRTUAL_CABLE`): a vehicle that feels its cable gives way to it through its
position loop, which the one-way coupling leaves out; on the full mock's
500 N/m cables (5 mm stretch at hover) a centimetre of PX4 position jitter slackens one cable
and overloads another, and the payload tumbles. The payload starts resting on the ground at the
centroid of the vehicles' first positions, and its state goes out as ODOMETRY through a
:class:`~groundstation.mock.payload_link.PayloadLink`, so the flight software can fly real
PX4 vehicles (SITL or hardware) with a simulated payload before a real one is hung.
"""

from __future__ import annotations

import argparse
import json
import math
import select
import threading
import time
from dataclasses import replace

import numpy as np
from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mavlink

from groundstation.geo import GeoOrigin
from groundstation.mock.faults import Fault, FaultSchedule
from groundstation.mock.link import LinkCondition
from groundstation.mock.payload_link import PAYLOAD_SYSID, PayloadLink
from groundstation.mock.physics import CableParams, MultiliftPhysics
from groundstation.mock.telemetry import euler_from_quaternion
from groundstation.model import PayloadParams

SOURCE_SYSID = 252  # what the virtual payload calls itself toward the real autopilots
_UNKNOWN_COVARIANCE = [math.nan] + [0.0] * 20
ORIGIN_SETTLE_S = 0.5  # between a vehicle's EKF origin and its first vision pose
# 4 cm stretch at the hover tension: compliant enough for PX4 SIH's 3–8 cm hover jitter
# (offline: 3 cm vehicle jitter kept every tension within 1.0–3.8 N, attitude std < 1°).
VIRTUAL_CABLE = CableParams(
    length_m=PayloadParams().cable_length_m, stiffness_npm=60.0, damping_nspm=10.0
)
# A vehicle's true state (SIH's display link), else its estimate; both lat/lon/alt + v.
POSITION_MESSAGES = ["HIL_STATE_QUATERNION", "GLOBAL_POSITION_INT"]
POSITION_MESSAGE_IDS = (
    mavlink.MAVLINK_MSG_ID_HIL_STATE_QUATERNION,
    mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT,
)


class VirtualPayload:
    """Payload physics on `urls`' vehicles; ODOMETRY to `send_port` (listens `listen_port`)."""

    def __init__(
        self,
        urls: list[str],
        send_port: int,
        listen_port: int,
        params: PayloadParams | None = None,
        physics_rate_hz: float = 500.0,
        odometry_rate_hz: float = 100.0,
        sysid: int = PAYLOAD_SYSID,
        smoothing_hz: float = 2.0,
        vision: bool = False,
    ) -> None:
        self.params = params or PayloadParams()
        if len(urls) != self.params.n_cables:
            raise ValueError(
                f"--virtual-payload: {len(urls)} URLs; allowed exactly "
                f"{self.params.n_cables} (one per cable)"
            )
        self.conns = [
            mavutil.mavlink_connection(
                u, source_system=SOURCE_SYSID, source_component=191, dialect="common"
            )
            for u in urls
        ]
        self.link = PayloadLink(listen_port, send_port, sysid, odometry_rate_hz)
        self.dt_s = 1.0 / physics_rate_hz
        self.physics: MultiliftPhysics | None = None
        self.origin: GeoOrigin | None = None
        self._fix: list[tuple[float, np.ndarray, np.ndarray] | None] = [None] * len(urls)
        self._truth = [False] * len(urls)  # this vehicle sends its true state
        self.vision = vision
        self._origin_sent_s: list[float | None] = [None] * len(urls)
        self.faults = FaultSchedule()
        self.smoothing_hz = smoothing_hz
        self._smooth: tuple[np.ndarray, np.ndarray] | None = None  # filtered vehicles
        self._lock = threading.RLock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._t0 = time.monotonic()
        self._sim_s = 0.0
        self._next_hb_s = 0.0

    def now_s(self) -> float:
        return time.monotonic() - self._t0

    def _poll(self, now: float) -> None:
        if now >= self._next_hb_s:  # makes udpout peers talk to us, asks for 50 Hz fixes
            self._next_hb_s = now + 1.0
            for c in self.conns:
                c.mav.heartbeat_send(
                    mavlink.MAV_TYPE_ONBOARD_CONTROLLER, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0
                )
                for msg_id in POSITION_MESSAGE_IDS:
                    c.mav.command_long_send(
                        c.target_system or 0,
                        1,
                        mavlink.MAV_CMD_SET_MESSAGE_INTERVAL,
                        0,
                        msg_id,
                        20000,
                        0,
                        0,
                        0,
                        0,
                        0,
                    )

        for i, c in enumerate(self.conns):
            while (msg := c.recv_match(type=POSITION_MESSAGES, blocking=False)) is not None:
                if msg.get_type() == "HIL_STATE_QUATERNION":
                    self._truth[i] = True
                elif self._truth[i]:  # the truth is coming: the estimate is not wanted
                    continue
                lat, lon, alt = msg.lat / 1e7, msg.lon / 1e7, msg.alt / 1000.0
                if self.origin is None and i == 0:
                    self.origin = GeoOrigin(lat, lon, alt)
                if self.origin is None:
                    continue
                pos = np.array(self.origin.to_local(lat, lon, alt))
                vel = np.array([msg.vx, msg.vy, msg.vz]) / 100.0
                self._fix[i] = (now, pos, vel)
                if self.vision and self.physics is not None and self._truth[i]:
                    self._navigate(i, c, msg, now, pos)
        if self.physics is None and all(f is not None for f in self._fix):
            first = np.array([f[1] for f in self._fix])
            ground_down = float(first[:, 2].mean())
            self.origin = GeoOrigin(
                self.origin.lat_deg, self.origin.lon_deg, self.origin.alt_m - ground_down
            )
            # A motion-capture frame has no altitude datum: it is anchored at altitude 0. PX4's
            # EKF, told an origin altitude, keeps its global altitude (0 without GPS) and
            # shifts its local frame by the difference: 489 m on SIH's default home.
            self.link.geo_origin = replace(self.origin, alt_m=0.0) if self.vision else self.origin
            self._fix = [(t, p - np.array([0, 0, ground_down]), v) for t, p, v in self._fix]
            centre = first.mean(axis=0)
            self.physics = self._new_physics((centre[0], centre[1], 0.0))
            self._sim_s = now

    def _new_physics(self, payload_start_ned_m) -> MultiliftPhysics:
        return MultiliftPhysics(
            self.params.n_cables,
            self.params,
            cable=replace(VIRTUAL_CABLE, length_m=self.params.cable_length_m),
            dt_s=self.dt_s,
            payload_start_ned_m=payload_start_ned_m,
        )

    def _navigate(self, i: int, conn, msg, now: float, pos_ned_m: np.ndarray) -> None:
        """Motion capture for vehicle i: the frame's geodetic anchor first (SET_GPS_GLOBAL_
        ORIGIN, once, so PX4 has a global position and can arm in Hold), then, from
        ORIGIN_SETTLE_S on, its true pose in the payload's frame (VISION_POSITION_ESTIMATE;
        covariance unknown, so PX4 uses EKF2_EVP_NOISE)."""
        if self._origin_sent_s[i] is None:
            self._origin_sent_s[i] = now
            o = self.link.geo_origin
            conn.mav.set_gps_global_origin_send(
                msg.get_srcSystem(),
                int(o.lat_deg * 1e7),
                int(o.lon_deg * 1e7),
                int(o.alt_m * 1000),
                int(now * 1e6),
            )
        if now - self._origin_sent_s[i] < ORIGIN_SETTLE_S:
            return
        roll, pitch, yaw = euler_from_quaternion(tuple(msg.attitude_quaternion))
        conn.mav.vision_position_estimate_send(
            int(now * 1e6), *(float(v) for v in pos_ned_m), roll, pitch, yaw, _UNKNOWN_COVARIANCE
        )

    def _vehicles_at(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """Where the cables hang from at `t`: each vehicle's last fix carried forward by its
        velocity, through a critically damped filter (`smoothing_hz`, the velocity fed
        forward so a steady motion has no lag). Fixes come quantised (1e-7° ≈ 1.1 cm,
        1 cm/s) at 25–50 Hz; on 500 N/m cables each step would kick the payload with ~5 N,
        enough to swing it by degrees with the vehicles standing still."""
        pos = np.array([p + v * min(t - t0, 0.2) for t0, p, v in self._fix])
        vel = np.array([v for _, _, v in self._fix])
        if self._smooth is None:
            self._smooth = (pos.copy(), vel.copy())
        p_f, v_f = self._smooth
        w, dt = 2 * np.pi * self.smoothing_hz, self.dt_s
        v_f = v_f + dt * (w * w * (pos - p_f) + 2 * w * (vel - v_f))
        p_f = p_f + dt * v_f
        self._smooth = (p_f, v_f)
        return p_f, v_f

    def iterate(self, now: float) -> None:
        """Poll the sources, step the payload to `now`, send what is due."""
        down = any(f.kind == "link-loss" for f in self.faults.active(now))
        self.link.link.condition = LinkCondition(down=down)
        self._poll(now)
        self.link.poll(now)
        if self.physics is None:
            return
        steps = 0
        while self._sim_s + self.dt_s <= now and steps < 50:
            self.physics.step_payload(*self._vehicles_at(self._sim_s))
            self._sim_s += self.dt_s
            steps += 1
        self._sim_s = max(self._sim_s, now - 0.1)
        self.link.update(now, self.physics.state.payload_x)

    def run_forever(self) -> None:
        self._t0 = time.monotonic()
        fds = [self.link.link.fileno(), *(c.port.fileno() for c in self.conns)]
        while not self._stop.is_set():
            with self._lock:
                self.iterate(self.now_s())
            select.select(fds, [], [], max(0.0, self._sim_s + self.dt_s - self.now_s()))

    def start(self) -> VirtualPayload:
        # the compiled step built now (seconds on a fresh cache), not in the loop's first step
        self._new_physics((0.0, 0.0, 0.0)).prepare_payload()
        self._thread = threading.Thread(target=self.run_forever, daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(5)
        self.link.close()
        for c in self.conns:
            c.close()

    def __enter__(self) -> VirtualPayload:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()

    def inject(self, fault: Fault) -> None:
        """Arm a fault now: only a link loss of the payload's own link (its ODOMETRY stops;
        the vehicles' motion capture goes on); the rest are the full mock's."""
        if fault.kind != "link-loss" or fault.vehicle not in (None, self.link.sysid):
            raise ValueError(
                f"virtual payload: fault {fault.kind} on {fault.vehicle}: allowed only "
                f"link-loss of the payload (vehicle={self.link.sysid})"
            )
        with self._lock:
            self.faults.inject(fault, self.now_s())

    def trigger_state(self, state: str) -> int:
        with self._lock:
            return self.faults.trigger_state(state, self.now_s())

    def truth(self) -> dict:
        """Payload state, cable tensions and the vehicles as received (NED, SI)."""
        with self._lock:
            if self.physics is None:
                return {"time_s": self.now_s(), "ready": False, "payload": None, "vehicles": []}
            s = self.physics.state
            x = s.payload_x
            return {
                "time_s": self.now_s(),
                "ready": True,
                "payload": {
                    "pos_ned_m": x[0:3].tolist(),
                    "euler_rad": x[3:6].tolist(),
                    "vel_ned_mps": x[6:9].tolist(),
                    "omega_body_radps": x[9:12].tolist(),
                },
                "vehicles": [
                    {
                        "pos_ned_m": s.veh_pos_ned_m[i].tolist(),
                        "tension_n": float(s.tension_n[i]),
                        "true_position": self._truth[i],
                    }
                    for i in range(self.physics.n)
                ],
            }

    def status_line(self) -> str:
        t = self.truth()
        if not t["ready"]:
            return f"t={t['time_s']:6.1f}s waiting for positions from every vehicle"
        tens = " ".join(f"{v['tension_n']:4.2f}" for v in t["vehicles"])
        return f"t={t['time_s']:6.1f}s payload z={t['payload']['pos_ned_m'][2]:+5.2f} T={tens}N"


def run_virtual_payload(args: argparse.Namespace) -> int:
    """CLI body of `groundstation mock --virtual-payload URL…`."""
    from groundstation.mock.control import ControlServer, serve_until_stopped

    n = len(args.virtual_payload)
    send = args.payload_port or args.base_port + n
    listen = args.payload_listen_port or args.base_port + 40 + n
    vp = VirtualPayload(
        list(args.virtual_payload),
        send,
        listen,
        params=args.payload_model,
        physics_rate_hz=args.physics_rate,
        odometry_rate_hz=args.odometry_rate,
        vision=args.vehicle_vision,
    )
    stop = threading.Event()
    server = ControlServer(vp, stop.set, port=args.control_port).start()
    vp.start()
    print(
        json.dumps(
            {
                "mock": "ready",
                "control_port": server.port,
                "virtual_payload": True,
                "payload_port": send,
            }
        ),
        flush=True,
    )
    try:
        serve_until_stopped(stop, args.status_interval, vp.status_line, args.parent_pid)
    finally:
        vp.stop()
        server.close()
    return 0
