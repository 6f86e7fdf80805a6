"""The lockstep multilift simulator process: `python -m groundstation.sitl.hil …`.

One step (:data:`~groundstation.sitl.hil.world.LOCKSTEP_DT_S`) at a time: each connected PX4
gets its sensors (HIL_SENSOR every step; HIL_GPS, VISION_POSITION_ESTIMATE under `mocap`,
HIL_STATE_QUATERNION at their rates), every PX4 in lockstep answers with its motor outputs,
the world moves on with them, then the loop sleeps to the wall clock (`speed` × real time; 0:
as fast as the PX4s answer). Beside the lockstep links, each PX4 has a side link of its own
(a MAVLink instance without forwarding, UDP 19450 + i ↔ 19410 + i, started by the run's
`px4-rc.mavlink`): its BATTERY_STATUS from component MAV_COMP_ID_BATTERY (PX4 takes it as an
external battery, as from a power module) and, under `mocap`, the motion-capture frame's
SET_GPS_GLOBAL_ORIGIN (altitude 0, as the virtual payload anchors it); a HITL PX4 (`--serial`)
gets both on its serial link itself (:class:`~groundstation.sitl.hil.lockstep.OnLinkSide`).
The payload's state goes to the ground station as ODOMETRY through the mock's
:class:`~groundstation.mock.payload_link.PayloadLink`.

It prints one JSON ready line (`{"mock": "ready", …}`, so
:class:`~groundstation.mock.process.MockChild` runs it), then a status line every
`--status-interval` s with the real-time factor reached; its control channel answers `truth`
and `stop`.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import socket
import sys
import threading
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from groundstation.clock import ClockWriter
from groundstation.flagtypes import integer_in
from groundstation.geo import GeoOrigin
from groundstation.mock.control import ControlServer, serve_until_stopped
from groundstation.mock.payload_link import PAYLOAD_SYSID, PayloadLink
from groundstation.mock.physics import VehicleParams
from groundstation.model import PayloadParams
from groundstation.sitl.hil.gateway import GCS_BASE_PORT, GcsGateway
from groundstation.sitl.hil.lockstep import Lockstep, OnLinkSide, Px4SimLink
from groundstation.sitl.hil.quadrotor import QuadrotorParams, quaternion_to_rotation
from groundstation.sitl.hil.sensors import Sensors
from groundstation.sitl.hil.serial_flag import SerialSpec, serial_spec
from groundstation.sitl.hil.transport import SerialPort, TransportError
from groundstation.sitl.hil.world import MultiliftWorld, WorldParams

SIDE_LINK_SEND_BASE = 19450  # PX4's side-link instance listens here (+ i)
SIDE_LINK_LISTEN_BASE = 19410  # and sends here (+ i)
NAVIGATIONS = ("mocap", "gps")
GPS_EVERY, VISION_EVERY, TRUTH_EVERY, MAG_BARO_EVERY = 25, 5, 5, 5  # in steps of 4 ms
ORIGIN_REPEATS = 1  # origins sent, on side-link heartbeats (each one resets the EKF origin)
PARTS = ("sensors", "px4", "physics", "links", "sleep")


class SideLink:
    """UDP MAVLink to PX4 instance `instance`'s side link, as its battery (system = the
    vehicle's, component MAV_COMP_ID_BATTERY)."""

    def __init__(self, instance: int, sysid: int) -> None:
        self.sysid = sysid
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._sock.bind(("127.0.0.1", SIDE_LINK_LISTEN_BASE + instance))
        self._sock.setblocking(False)
        self._target = ("127.0.0.1", SIDE_LINK_SEND_BASE + instance)
        self._mav = mavlink.MAVLink(None, sysid, mavlink.MAV_COMP_ID_BATTERY)
        self._mav.robust_parsing = True
        self.heartbeats = 0  # heard from PX4: the link is up

    def poll(self) -> None:
        while True:
            try:
                data = self._sock.recv(65536)
            except BlockingIOError:
                return
            except OSError:
                return
            for msg in self._mav.parse_buffer(data) or ():
                if msg.get_msgId() == mavlink.MAVLINK_MSG_ID_HEARTBEAT:
                    self.heartbeats += 1

    def send(self, msg) -> None:
        if self.heartbeats:
            with contextlib.suppress(OSError):
                self._sock.sendto(msg.pack(self._mav), self._target)

    def close(self) -> None:
        self._sock.close()


def battery_message(battery, pack_cells: int, capacity_ah: float):
    """BATTERY_STATUS of a mock battery: cell voltages (mV), current (cA), consumed (mAh),
    energy (hJ), remaining (%) and time to empty at this current (s; PX4 takes 0 as none
    left and fails safe)."""
    cell_mv = int(battery.voltage_v / pack_cells * 1000)
    cells = [cell_mv] * pack_cells + [65535] * (10 - pack_cells)
    to_empty_s = battery.soc * capacity_ah * 3600.0 / max(battery.current_a, 0.1)
    return mavlink.MAVLink_battery_status_message(
        0,
        mavlink.MAV_BATTERY_FUNCTION_ALL,
        mavlink.MAV_BATTERY_TYPE_LIPO,
        32767,
        cells,
        round(battery.current_a * 100),
        int(battery.consumed_mah),
        int(battery.energy_j / 100),
        round(battery.soc * 100),
        int(to_empty_s),
    )


class MultiliftSimulator:
    """PX4 instances `instances` (system IDs i + 1) flying vehicles spawned at `spawn_ned_m`
    in the world frame anchored at `origin`. Vehicle k (1-based, in instance order) named in
    `serial` is a HITL PX4 on that serial port, its other traffic bridged to the ground
    station on UDP `gcs_base_port` + its instance; the others are PX4 SITL on TCP."""

    def __init__(
        self,
        instances: list[int],
        spawn_ned_m,
        world: WorldParams,
        origin: GeoOrigin,
        navigation: str = "mocap",
        payload_ports: tuple[int, int] | None = None,
        speed: float = 1.0,
        seed: int = 0,
        serial: list[SerialSpec] | None = None,
        gcs_base_port: int = GCS_BASE_PORT,
        clock_path: Path | None = None,
    ) -> None:
        if navigation not in NAVIGATIONS:
            raise ValueError(f"navigation {navigation!r}: allowed {', '.join(NAVIGATIONS)}")
        self.instances = list(instances)
        self.world = MultiliftWorld(spawn_ned_m, world)
        self.navigation = navigation
        self.sensors = Sensors(origin, seed=seed)
        # a motion-capture frame has no altitude datum: anchored at altitude 0 (see the
        # virtual payload), its own frame for every vehicle and the payload alike
        self.frame_origin = replace(origin, alt_m=0.0) if navigation == "mocap" else origin
        self.links = self._links(serial or [], gcs_base_port)
        self.lockstep = Lockstep(self.links)
        self.side = [
            OnLinkSide(link, i + 1) if link.hitl else SideLink(i, i + 1)
            for i, link in zip(self.instances, self.links, strict=True)
        ]
        self.payload_link: PayloadLink | None = None
        if payload_ports is not None and self.world.payload is not None:
            self.payload_link = PayloadLink(payload_ports[1], payload_ports[0], PAYLOAD_SYSID)
            self.payload_link.geo_origin = self.frame_origin
        self.speed = speed
        self.step_count = 0
        self.part_s = dict.fromkeys(PARTS, 0.0)
        self._origins_sent = [0] * len(self.instances)
        self._seen_heartbeats = [0] * len(self.instances)
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._rtf_window = (time.monotonic(), 0.0)
        self.rtf = 0.0
        # PX4's clock is the simulation's; the ground station flies by it too
        self._clock = ClockWriter(clock_path) if clock_path is not None else None

    def _links(self, serial: list[SerialSpec], gcs_base_port: int) -> list[Px4SimLink]:
        """A TCP link per PX4 SITL instance and a serial one per HITL vehicle; a serial port
        that cannot be opened raises TransportError naming its vehicle and device."""
        on_serial = {spec.vehicle: spec for spec in serial}
        links: list[Px4SimLink] = []
        try:
            for k, inst in enumerate(self.instances, start=1):
                spec = on_serial.get(k)
                if spec is None:
                    links.append(Px4SimLink(inst))
                    continue
                try:
                    port = SerialPort(spec.device, spec.baud)
                except TransportError as exc:
                    raise TransportError(f"--serial vehicle{k}: {exc}") from None
                gateway = GcsGateway(gcs_base_port + inst)
                links.append(Px4SimLink(inst, transport=port, gateway=gateway))
        except BaseException:
            for link in links:
                link.close()
            raise
        return links

    # one step -----------------------------------------------------------------------------
    def _messages(self, i: int, time_us: int, rot: np.ndarray) -> list:
        """Vehicle i's messages of this step (`rot`: its attitude matrix)."""
        s, k = self.world.quads.state, self.step_count
        out = []
        if k % TRUTH_EVERY == 0:
            out.append(
                self.sensors.state_quaternion(
                    time_us,
                    s.quat_wxyz[i],
                    s.omega_body_radps[i],
                    s.pos_ned_m[i],
                    s.vel_ned_mps[i],
                    s.acc_ned_mps2[i],
                )
            )
        if k % GPS_EVERY == 0:
            out.append(self.sensors.hil_gps(time_us, s.pos_ned_m[i], s.vel_ned_mps[i], i))
        if self.navigation == "mocap" and k % VISION_EVERY == 0:
            out.append(self.sensors.vision(time_us, s.pos_ned_m[i], s.quat_wxyz[i]))
        out.append(
            self.sensors.hil_sensor(
                time_us,
                rot,
                s.acc_ned_mps2[i],
                s.omega_body_radps[i],
                s.pos_ned_m[i],
                k % MAG_BARO_EVERY == 0,
                i,
            )
        )
        return out

    def step(self) -> None:
        """One lockstep step: sensors out, motor outputs in, physics, the other links."""
        t0 = time.perf_counter()
        connected = self.lockstep.connected()
        time_us = round(self.world.time_s * 1e6) + 1
        rot = quaternion_to_rotation(self.world.quads.state.quat_wxyz)
        msgs = [self._messages(i, time_us, rot[i]) if c else [] for i, c in enumerate(connected)]
        t1 = time.perf_counter()
        self.lockstep.exchange(msgs)
        t2 = time.perf_counter()
        motors = np.array([link.motor_cmd for link in self.links])
        armed = np.array([link.armed for link in self.links])
        with self._lock:
            self.world.step(motors, armed)
        self.step_count += 1
        t3 = time.perf_counter()
        self._side_links()
        if self.payload_link is not None:
            self.payload_link.poll(self.world.time_s)
            self.payload_link.update(self.world.time_s, self._payload_estimate())
        t4 = time.perf_counter()
        for part, dt in zip(PARTS, (t1 - t0, t2 - t1, t3 - t2, t4 - t3), strict=False):
            self.part_s[part] += dt

    def _payload_estimate(self) -> np.ndarray:
        """The payload's state as its source reports it: under `mocap` the truth (motion
        capture, millimetres); under `gps` its horizontal position from a GNSS receiver of
        its own under the vehicles' sky (:class:`~groundstation.sitl.hil.sensors.
        GpsReceivers`, the receiver after the vehicles', its slow error only: an estimator
        fusing it with the payload's IMU smooths the white noise), so the error that sky
        gives every receiver moves the payload with the vehicles, and only each receiver's own
        error sets them apart; its height from the ground it started on (a barometer zeroed
        there, as the fleet takes the vehicles' heights: `frames.heights = "ground"`)."""
        x = self.world.payload_state()
        if self.navigation != "gps" or x is None:
            return x
        x = x.copy()
        x[0:2] += self.sensors.gps.error_ned_m(len(self.instances), self.world.time_s, False)[:2]
        return x

    def _side_links(self) -> None:
        battery_due = (
            self.step_count % round(self.world.params.battery_interval_s / self.world.dt_s) == 0
        )
        pack = self.world.params.pack
        for i, side in enumerate(self.side):
            side.poll()
            if self.navigation == "mocap" and side.heartbeats > self._seen_heartbeats[i]:
                self._seen_heartbeats[i] = side.heartbeats
                if self._origins_sent[i] < ORIGIN_REPEATS:
                    self._origins_sent[i] += 1
                    o = self.frame_origin
                    side.send(
                        mavlink.MAVLink_set_gps_global_origin_message(
                            side.sysid,
                            int(o.lat_deg * 1e7),
                            int(o.lon_deg * 1e7),
                            int(o.alt_m * 1000),
                            int(self.world.time_s * 1e6),
                        )
                    )
            if battery_due:
                side.send(battery_message(self.world.batteries[i], pack.n_cells, pack.capacity_ah))

    # the loop -----------------------------------------------------------------------------
    def run_forever(self) -> None:
        wall0, sim0 = time.monotonic(), self.world.time_s
        while not self._stop.is_set():
            self.step()
            if self._clock is not None:
                self._clock.publish(self.world.time_s)
            if self.speed > 0:
                t = time.perf_counter()
                lag = wall0 + (self.world.time_s - sim0) / self.speed - time.monotonic()
                if lag > 0:
                    time.sleep(lag)
                elif lag < -0.5:  # fell behind (a stall): do not race to catch up
                    wall0, sim0 = time.monotonic(), self.world.time_s
                self.part_s["sleep"] += time.perf_counter() - t
            now = time.monotonic()
            w0, s0 = self._rtf_window
            if now - w0 >= 2.0:
                self.rtf = (self.world.time_s - s0) / (now - w0)
                self._rtf_window = (now, self.world.time_s)

    def start(self) -> MultiliftSimulator:
        self._thread = threading.Thread(target=self.run_forever, name="lockstep", daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(5)
        self.lockstep.close()
        for side in self.side:
            side.close()
        if self.payload_link is not None:
            self.payload_link.close()
        if self._clock is not None:
            self._clock.close()

    # the control channel ------------------------------------------------------------------
    def truth(self) -> dict:
        """Vehicles, cables, payload and batteries (NED, SI), and the real-time factor."""
        with self._lock:
            w, s = self.world, self.world.quads.state
            x = w.payload_state()
            pull = w.cable_pull_ned_n()
            return {
                "time_s": w.time_s,
                "real_time_factor": self.rtf,
                "payload": None
                if x is None
                else {
                    "pos_ned_m": x[0:3].tolist(),
                    "euler_rad": x[3:6].tolist(),
                    "vel_ned_mps": x[6:9].tolist(),
                },
                "vehicles": [
                    {
                        "instance": inst,
                        "connected": link.connected,
                        "link": link.transport.name,
                        "link_problem": link.transport.problem,
                        "armed": link.armed,
                        "answers": link.answers,
                        "pos_ned_m": s.pos_ned_m[i].tolist(),
                        "vel_ned_mps": s.vel_ned_mps[i].tolist(),
                        "motor_cmd": link.motor_cmd.tolist(),
                        "thrust_n": float(s.rotor_thrust_n[i].sum()),
                        "tension_n": float(w.tension_n[i]),
                        "cable_pull_ned_n": pull[i].tolist(),
                        "battery": {
                            "voltage_v": w.batteries[i].voltage_v,
                            "current_a": w.batteries[i].current_a,
                            "soc": w.batteries[i].soc,
                        },
                    }
                    for i, (inst, link) in enumerate(zip(self.instances, self.links, strict=True))
                ],
                "steps": self.step_count,
                "part_s": dict(self.part_s),  # wall time spent in each part, summed
            }

    def inject(self, fault) -> None:
        raise ValueError(f"multilift simulator: fault {fault.kind}: no faults here yet")

    def trigger_state(self, state: str) -> int:
        return 0

    def status_line(self) -> str:
        t = self.truth()
        up = sum(v["connected"] for v in t["vehicles"])
        z = "" if t["payload"] is None else f" payload z={t['payload']['pos_ned_m'][2]:+5.2f}"
        tens = " ".join(f"{v['tension_n']:4.2f}" for v in t["vehicles"])
        gone = "".join(f" [{v['link_problem']}]" for v in t["vehicles"] if v["link_problem"])
        return (
            f"t={t['time_s']:7.1f}s rtf={t['real_time_factor']:4.2f} px4 {up}/"
            f"{len(t['vehicles'])}{z} T={tens}N{gone}"
        )


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    """The flags, checked: a bad one exits 2 naming it and what is allowed."""
    p = argparse.ArgumentParser(prog="python -m groundstation.sitl.hil", description=__doc__)
    p.add_argument("--instances", required=True, help="PX4 instance numbers, comma-separated")
    p.add_argument(
        "--spawn-ned", required=True, help="JSON [[north_m, east_m], …], in instance order"
    )
    p.add_argument("--origin", default=None, help="lat_deg,lon_deg,alt_m of the world frame")
    p.add_argument("--navigation", choices=NAVIGATIONS, default="mocap")
    p.add_argument("--payload-model", default=None, help="PayloadParams as JSON")
    p.add_argument("--no-payload", action="store_true", help="vehicles alone, no cables")
    p.add_argument("--payload-port", type=int, default=None, help="ODOMETRY sent here")
    p.add_argument("--payload-listen-port", type=int, default=None)
    p.add_argument("--mass-kg", type=float, default=VehicleParams().mass_kg)
    p.add_argument("--drag-n-per-mps", type=float, default=VehicleParams().drag_ns_per_m)
    p.add_argument("--speed", type=float, default=1.0, help="× real time; 0: unpaced")
    p.add_argument("--status-interval", type=float, default=5.0)
    p.add_argument("--exit-with-parent", action="store_true")
    p.add_argument(
        "--clock-file",
        type=Path,
        default=None,
        help="publish the simulated time here, for a ground station to fly by",
    )
    p.add_argument(
        "--serial",
        action="append",
        type=serial_spec,
        default=[],
        metavar="vehicleK=DEVICE[:BAUD]",
        help="vehicle K (1-based, in --instances order) is PX4 on a flight controller in HITL "
        "mode on this serial port (e.g. vehicle1=/dev/ttyACM0:921600); repeatable",
    )
    p.add_argument(
        "--gcs-base-port",
        type=integer_in(1, 65535),
        default=GCS_BASE_PORT,
        help="a HITL vehicle's other MAVLink traffic goes to UDP 127.0.0.1:(this + instance)",
    )
    args = p.parse_args(argv)
    _check_serial(p, args)
    return args


def _check_serial(p: argparse.ArgumentParser, args: argparse.Namespace) -> None:
    """--serial names vehicles that exist, each once, each on its own device; HITL runs at
    real time; --gcs-base-port leaves room for every instance."""
    if not args.serial:
        return
    try:
        count = len([v for v in args.instances.split(",") if v.strip()])
        top = max(int(v) for v in args.instances.split(",") if v.strip())
    except ValueError:
        return  # --instances is main's to refuse
    vehicles = [spec.vehicle for spec in args.serial]
    devices = [spec.device for spec in args.serial]
    for spec in args.serial:
        if spec.vehicle > count:
            p.error(
                f"argument --serial: vehicle{spec.vehicle}: allowed vehicle1 to "
                f"vehicle{count} (one per --instances entry)"
            )
    if len(set(vehicles)) != len(vehicles):
        p.error("argument --serial: each vehicle at most once")
    if len(set(devices)) != len(devices):
        p.error("argument --serial: each device at most once (one flight controller each)")
    if args.speed != 1.0:
        p.error(
            f"argument --speed: {args.speed:g}: allowed 1 with --serial (a flight "
            "controller in HITL mode runs on its own clock, in real time)"
        )
    if args.gcs_base_port + top > 65535:
        p.error(
            f"argument --gcs-base-port: {args.gcs_base_port}: allowed 1 to "
            f"{65535 - top} with instance {top}"
        )


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    parent = os.getppid() if args.exit_with_parent else None
    instances = [int(v) for v in args.instances.split(",")]
    spawn = [[float(n), float(e), 0.0] for n, e in json.loads(args.spawn_ned)]
    payload = None
    if not args.no_payload:
        payload = (
            PayloadParams.from_dict(json.loads(args.payload_model))
            if args.payload_model
            else PayloadParams()
        )
    vehicle = replace(VehicleParams(), mass_kg=args.mass_kg, drag_ns_per_m=args.drag_n_per_mps)
    world = WorldParams(quadrotor=QuadrotorParams(vehicle=vehicle), payload=payload)
    origin = GeoOrigin(*map(float, args.origin.split(","))) if args.origin else GeoOrigin()
    ports = None
    if args.payload_port is not None:
        ports = (args.payload_port, args.payload_listen_port or args.payload_port + 40)
    try:
        sim = MultiliftSimulator(
            instances,
            spawn,
            world,
            origin,
            args.navigation,
            ports,
            args.speed,
            serial=args.serial,
            gcs_base_port=args.gcs_base_port,
            clock_path=args.clock_file,
        )
    except TransportError as exc:
        print(f"python -m groundstation.sitl.hil: {exc}", file=sys.stderr, flush=True)
        return 1
    stop = threading.Event()
    server = ControlServer(sim, stop.set).start()
    sim.start()
    ready = {
        "mock": "ready",
        "simulator": "multilift",
        "control_port": server.port,
        "instances": instances,
        "payload_port": args.payload_port,
    }
    print(json.dumps(ready), flush=True)
    try:
        serve_until_stopped(stop, args.status_interval, sim.status_line, parent)
    finally:
        sim.stop()
        server.close()
    return 0
