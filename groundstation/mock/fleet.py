"""The networked mock: a :class:`~groundstation.mock.world.MockWorld` on UDP links, paced.

:class:`MockFleet` runs everything in one loop (physics at `physics_rate_hz`, default
500 Hz, paced to the wall clock; links polled with `select`). Its clock is its simulated
time: every message, fault and PX4 timeout is timed by it, and a mock starved of CPU falls
below real time instead of skipping physics. With `MockConfig.clock_path` it publishes that
time (:class:`~groundstation.clock.ClockWriter`) for a ground station to fly by. Use it in-process
(`with MockFleet(cfg) as fleet:` runs the loop in a daemon thread) or from the CLI
(`run_forever`). Ports come from :class:`MockPorts`: PX4 SITL's convention
(:meth:`MockPorts.px4_sitl`) or free ports (:meth:`MockPorts.free`).

Ground truth: :meth:`MockFleet.truth` returns a JSON-able dict (vehicles: pose, armed,
mode, true cable tension, thrust, battery; payload: state). Faults: :meth:`MockFleet.inject`
(arm one now), :meth:`MockFleet.trigger_state` (arm the `at=STATE+s` ones).
"""

from __future__ import annotations

import select
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

from pymavlink.dialects.v20 import common as mavlink

from groundstation import px4
from groundstation.clock import ClockWriter
from groundstation.mock import telemetry as tm
from groundstation.mock.autopilot import Autopilot
from groundstation.mock.faults import Fault
from groundstation.mock.link import MavlinkLink, free_udp_ports
from groundstation.mock.payload_link import PAYLOAD_SYSID, PayloadLink
from groundstation.mock.physics import MultiliftPhysics, VehicleParams
from groundstation.mock.world import MockWorld, WorldConfig
from groundstation.model import PayloadParams

# Physics steps between two rounds of the links and the published clock (10 ms at 500 Hz):
# a round of 50 let the clock jump 100 ms at once, and the runner skipped four ticks for it.
MAX_CATCHUP_STEPS = 5
MAX_BEHIND_S = 0.1  # further behind the wall clock, the mock goes on from where it is


@dataclass(frozen=True)
class MockPorts:
    """UDP ports on `host`: vehicle i sends to `send_ports[i]` (the ground station listens
    there, `udpin://host:port`) and listens on `listen_ports[i]`; the payload sends to
    `payload_send_port` and listens on `payload_listen_port`."""

    send_ports: tuple[int, ...]
    listen_ports: tuple[int, ...]
    payload_send_port: int
    payload_listen_port: int
    host: str = "127.0.0.1"

    @classmethod
    def px4_sitl(cls, n_vehicles: int = 4, base_port: int = px4.SITL_API_SEND_PORT) -> MockPorts:
        """PX4 SITL: send B+i, listen B+40+i; payload sends B+N, listens B+40+N."""
        listen = base_port + px4.SITL_API_LISTEN_PORT - px4.SITL_API_SEND_PORT
        return cls(
            tuple(base_port + i for i in range(n_vehicles)),
            tuple(listen + i for i in range(n_vehicles)),
            base_port + n_vehicles,
            listen + n_vehicles,
        )

    @classmethod
    def free(cls, n_vehicles: int = 4) -> MockPorts:
        """Distinct ports free right now (for tests running side by side)."""
        p = free_udp_ports(2 * n_vehicles + 2)
        return cls(
            tuple(p[:n_vehicles]),
            tuple(p[n_vehicles : 2 * n_vehicles]),
            p[2 * n_vehicles],
            p[2 * n_vehicles + 1],
        )

    def urls(self) -> list[str]:
        """MAVSDK connection URLs: the vehicles, then the payload."""
        return [f"udpin://{self.host}:{p}" for p in (*self.send_ports, self.payload_send_port)]


@dataclass(frozen=True)
class MockConfig:
    """Everything a mock run needs; `payload=None` flies vehicles without cables.

    `own_origins`: each vehicle's local NED frame starts where it stands (as PX4's EKF puts
    its origin at its first fix) and GPS_GLOBAL_ORIGIN says where; False puts every vehicle
    in the world frame, as motion capture would. The payload's ODOMETRY is in the world
    frame, whose origin its GPS_GLOBAL_ORIGIN gives."""

    ports: MockPorts
    sysids: tuple[int, ...] = ()
    payload: PayloadParams | None = field(default_factory=PayloadParams)
    payload_sysid: int = PAYLOAD_SYSID
    physics_rate_hz: float = 500.0
    odometry_rate_hz: float = 100.0
    faults: tuple[Fault, ...] = ()
    params: dict[str, float | int] = field(default_factory=dict)
    own_origins: bool = True
    clock_path: Path | None = None  # where to publish the simulated time (None: nowhere)
    signing_keys: dict[int, bytes] = field(default_factory=dict)  # system ID → its key
    vehicle: VehicleParams = field(default_factory=VehicleParams)

    @property
    def n_vehicles(self) -> int:
        return len(self.ports.send_ports)

    def sysid_list(self) -> list[int]:
        ids = list(self.sysids) or [i + 1 for i in range(self.n_vehicles)]
        if len(ids) != self.n_vehicles or len(set(ids)) != len(ids):
            raise ValueError(f"sysids {ids}: need {self.n_vehicles} distinct system IDs")
        return ids

    def world_config(self) -> WorldConfig:
        """What the world behind the links needs of this configuration."""
        return WorldConfig(
            tuple(self.sysid_list()),
            self.payload,
            self.payload_sysid,
            self.physics_rate_hz,
            self.faults,
            self.params,
            self.own_origins,
            self.vehicle,
        )


class MockFleet:
    """N PX4-like vehicles and the payload, coupled by the physics, in real time: a
    :class:`~groundstation.mock.world.MockWorld` on UDP links, paced to the wall clock."""

    def __init__(self, config: MockConfig) -> None:
        self.config = config
        self.world = MockWorld(config.world_config())
        self.sysids = self.world.sysids
        ports = config.ports
        self.links = [
            MavlinkLink(
                s,
                1,
                ports.listen_ports[i],
                ports.send_ports[i],
                ports.host,
                forwarding=px4.LINKS_FORWARD,
            )
            for i, s in enumerate(self.sysids)
        ]
        self.payload_link = (
            PayloadLink(
                ports.payload_listen_port,
                ports.payload_send_port,
                config.payload_sysid,
                config.odometry_rate_hz,
                ports.host,
            )
            if self.world.has_payload
            else None
        )
        for sysid, link in zip(self.sysids, self.links, strict=True):
            if sysid in config.signing_keys:  # provisioned before the mock started
                link.set_signing_key(config.signing_keys[sysid])
        if self.payload_link is not None:
            self.payload_link.geo_origin = self.world.autopilots[0].origin
            if config.payload_sysid in config.signing_keys:
                self.payload_link.link.set_signing_key(config.signing_keys[config.payload_sysid])
        self.world.attach_links(
            self.links, self.payload_link.link if self.payload_link is not None else None
        )
        self._lock = threading.RLock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._clock = ClockWriter(config.clock_path) if config.clock_path is not None else None
        self.overruns = 0
        self._rate_window = (time.monotonic(), 0.0)  # (wall s, simulated s) a second ago
        self.real_time_factor = 1.0  # simulated over wall time, over the last second

    @property
    def physics(self) -> MultiliftPhysics:
        return self.world.physics

    # ------------------------------------------------------------------ control

    def now_s(self) -> float:
        """Simulated seconds since the mock started (its clock, for faults and PX4's rules)."""
        return self.world.sim_s

    def inject(self, fault: Fault) -> None:
        """Arm `fault` now (its `at` is an offset from now)."""
        with self._lock:
            self.world.inject(fault)

    def trigger_state(self, state: str) -> int:
        """Arm the faults declared `at=STATE+s`; returns how many were armed."""
        with self._lock:
            return self.world.trigger_state(state)

    def start(self) -> MockFleet:
        """Run the loop in a daemon thread."""
        self._thread = threading.Thread(target=self.run_forever, name="mock-fleet", daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5)
        for link in self.links:
            link.close()
        if self.payload_link is not None:
            self.payload_link.close()
        if self._clock is not None:
            self._clock.close()

    def __enter__(self) -> MockFleet:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()

    # ------------------------------------------------------------------ loop

    def run_forever(self) -> None:
        """Loop until :meth:`stop` (or the stop event) is set: the links, then the physics up
        to the wall clock, never ahead of it; more than :data:`MAX_BEHIND_S` behind, the
        pacing starts again from where the simulation is (an overrun)."""
        fds = [link.fileno() for link in self.links]
        if self.payload_link is not None:
            fds.append(self.payload_link.link.fileno())
        dt = self.physics.dt_s
        wall0, sim0 = time.monotonic(), self.world.sim_s
        while not self._stop.is_set():
            with self._lock:
                self._iterate(sim0 + time.monotonic() - wall0)
            if self._clock is not None:
                self._clock.publish(self.world.sim_s)
            ahead = wall0 + (self.world.sim_s + dt - sim0) - time.monotonic()
            if ahead > 0:
                select.select(fds, [], [], ahead)
            elif ahead < -MAX_BEHIND_S:
                self.overruns += 1
                wall0, sim0 = time.monotonic(), self.world.sim_s

    def _setup_signing(self, ap: Autopilot, link: MavlinkLink, msg, now: float) -> None:
        """PX4's SETUP_SIGNING: a new key (all zeros and timestamp 0: none), refused while
        armed. Once a key is set, an unsigned one never gets here (the link drops it)."""
        if msg.target_system != ap.sysid:
            return
        if ap.armed:
            link.send(
                tm.statustext(
                    mavlink.MAV_SEVERITY_WARNING, "Signing: key change refused while armed"
                ),
                now,
            )
            return
        key = bytes(msg.secret_key)
        if not any(key) and msg.initial_timestamp == 0:
            link.set_signing_key(None)
        else:
            link.set_signing_key(key, int(msg.initial_timestamp))
        ap_text = "Signing: key cleared" if link.signing_key is None else "Signing: key set"
        link.send(tm.statustext(mavlink.MAV_SEVERITY_INFO, ap_text), now)

    def _iterate(self, wall_sim_s: float) -> None:
        """One round: the links at the simulated time, the physics on towards `wall_sim_s`
        (where the wall clock would have it), then telemetry at the new time."""
        world = self.world
        now = world.sim_s
        world.apply_faults()
        for i, (ap, link) in enumerate(zip(world.autopilots, self.links, strict=True)):
            for msg in link.receive(now):
                if msg.get_type() == "SETUP_SIGNING":
                    self._setup_signing(ap, link, msg, now)
                    continue
                for out in world.handle(i, msg):
                    link.send(out, now)
        if self.payload_link is not None:
            self.payload_link.poll(now)
        world.step_until(wall_sim_s, MAX_CATCHUP_STEPS)
        now = world.sim_s
        for i, link in enumerate(self.links):
            for out in world.telemetry(i):
                link.send(out, now)
            link.flush(now)
        if self.payload_link is not None:
            self.payload_link.update(now, world.physics.state.payload_x)
        wall = time.monotonic()
        wall_win, sim_win = self._rate_window
        if wall - wall_win >= 1.0:
            self.real_time_factor = (now - sim_win) / (wall - wall_win)
            self._rate_window = (wall, now)

    # ------------------------------------------------------------------ ground truth

    def truth(self) -> dict:
        """Ground truth now, JSON-able (lists, floats, strings): the world's, with each
        link's counters and the pacing."""
        with self._lock:
            t = self.world.truth()
            for v, link in zip(t["vehicles"], self.links, strict=True):
                stats = link.stats
                v["rx_datagrams"] = stats.rx_datagrams
                v["rx_bad"] = stats.rx_bad
                v["rx_refused"] = stats.rx_refused
                v["signing"] = link.signing_key is not None
            if t["payload"] is not None:
                stats = self.payload_link.link.stats
                t["payload"]["rx_datagrams"] = stats.rx_datagrams
                t["payload"]["rx_bad"] = stats.rx_bad
            t["steps_per_s"] = self.real_time_factor / self.physics.dt_s
            t["real_time_factor"] = self.real_time_factor
            t["overruns"] = self.overruns
            return t

    def status_line(self) -> str:
        """One line for the CLI: simulated time, real-time factor, each vehicle, the payload."""
        t = self.truth()
        parts = [f"t={t['time_s']:6.1f}s rtf={t['real_time_factor']:4.2f}"]
        for v in t["vehicles"]:
            flag = "A" if v["armed"] else "-"
            parts.append(
                f"{v['sysid']}:{flag}{v['mode'][:4]} z={v['pos_ned_m'][2]:+5.2f} "
                f"T={v['tension_n']:4.2f}N P={v['power_w']:5.1f}W "
                f"{100 * v['soc']:3.0f}%"
            )
        if t["payload"] is not None:
            parts.append(f"payload z={t['payload']['pos_ned_m'][2]:+5.2f}")
        if t["faults_active"]:
            parts.append("faults: " + " ".join(t["faults_active"]))
        return " | ".join(parts)
