"""A multilift in PX4 SITL: N PX4 instances (SIH quadrotors), the virtual payload on their
display links, and the fleet file that flies them; or, with `physics="multilift"`, the same
N PX4 instances on the project's lockstep multilift simulator (groundstation/sitl/hil: PX4
feels the cables and reports batteries fed by its rotors' power), started before them and
stopped after them, the payload a real source (`virtual = false`) and the airframe the
fleet file's.

:class:`SitlFleet` takes N free PX4 instances, spawns vehicle k either on its take-off
formation spot around the payload (`formation`, 1.6–2.3 m apart, the way a team lays them
out) or all at one point (`same`), sets the firmware parameter files at boot, waits until
every PX4 is ready for take-off, starts the virtual payload (`groundstation mock
--virtual-payload`) on SIH's display links (which do not forward: the payload simulator never
shows up on the links the fleet connects to), and writes `RUN/fleet.toml`::

    with SitlFleet(Px4Build.find(), load_fleet("missions/fleet.toml")) as sitl:
        sitl.fleet_path        # fly --fleet this; params check this
        sitl.kill_vehicle(2)   # PX4 of cable 2 dies (SIGKILL)
        sitl.cut_link(3)       # with radios=True: cable 3's radio dies (its PX4 flies on)
        sitl.silence_payload() # the payload estimate goes silent

Each PX4 instance sets its MAV_SYS_ID at every boot
(:func:`groundstation.px4.sitl_system_id`), so vehicle k's copy of its parameter file
(`RUN/params/vehicle{k}.params`) carries that ID, and the fleet file expects it; every other
value is the file's own. Frames: each vehicle's EKF origin is its own first
fix, so the fleet file says `frames.origins = "gps"`; the payload is `virtual` (the vehicles
feel no cables); the airframe is SIH's (`SIH_MASS`, linear drag `SIH_KDV`); the tracking
bound is that of GPS navigation (:data:`GPS_TRACKING_ERROR_MAX_M`).
"""

from __future__ import annotations

import contextlib
import json
import shutil
import subprocess
import sys
import tempfile
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import replace
from pathlib import Path

from groundstation.fleet.config import FleetConfig, Frames, PayloadSource, dump_fleet, load_fleet
from groundstation.geo import GeoOrigin
from groundstation.mock.link import free_udp_ports
from groundstation.mock.physics import hover_formation_ned
from groundstation.mock.process import MockChild, VirtualPayloadProcess
from groundstation.paramfile import read_params_file, write_params_file
from groundstation.px4 import NAVIGATION_PARAMS, sitl_system_id
from groundstation.sitl.px4 import (
    LOGGER_TOPICS_FILE,
    PHYSICS,
    Px4Build,
    Px4Error,
    Px4Instance,
    take_instances,
)
from groundstation.sitl.radio import Radio

SPAWNS = ("formation", "same")
READY_TIMEOUT_S = 60.0
# The payload's tracking bound for GPS-navigated SIH vehicles. Measured here (2-core VM): one
# PX4 SIH vehicle holding a setpoint keeps its own estimate within 0.1–0.3 m (std), and that
# estimate is 0.2–0.7 m off the truth; the payload under four of them reached 0.48–0.82 m
# from its reference while hovering. The hardware fleet's 0.8 m (motion capture) would trip on
# navigation noise alone; a fault (a lost vehicle, a runaway) still trips this. On the
# multilift physics with its receiver model (groundstation/sitl/README.md) the hardware
# mission's payload tracking reached 0.38–1.14 m max in five flights.
GPS_TRACKING_ERROR_MAX_M = 1.2
PARAMS_TIMEOUT_S = 90.0
PAYLOAD_SYSID = 100


def spawn_points_ned_m(config: FleetConfig, spawn: str) -> list[tuple[float, float]]:
    """Each vehicle's spawn point (north, east) in m around the payload's rest point."""
    if spawn not in SPAWNS:
        raise ValueError(f"spawn {spawn!r}: allowed {', '.join(SPAWNS)}")
    if spawn == "same":
        return [(0.0, 0.0)] * len(config.vehicles)
    spots = hover_formation_ned(config.model, (0.0, 0.0, 0.0))
    return [(float(n), float(e)) for n, e, _ in spots]


class SitlFleet:
    """PX4 SITL vehicles for every slot of `template` plus the virtual payload (see above).

    `navigation`: `mocap` (the virtual payload is the vehicles' motion capture too, every
    vehicle navigates in the payload's frame: `frames.origins = "shared"`, the template's
    limits) or `gps` (PX4's own GPS: `frames.origins = "gps"`, the tracking bound of GPS
    navigation). `run_dir` holds each instance's working folder, the parameter copies and the
    fleet file; by default a fresh temporary folder, removed on :meth:`stop` unless `keep` is
    set. `apply_params=False` leaves PX4's own defaults (to try `params apply` by hand).
    `cables=False` flies the multilift physics' vehicles alone, no payload on cables (SIH's
    vehicles feel no cables anyway)."""

    def __init__(
        self,
        build: Px4Build,
        template: FleetConfig,
        spawn: str = "formation",
        run_dir: str | Path | None = None,
        apply_params: bool = True,
        keep: bool = False,
        home: GeoOrigin | None = None,
        navigation: str = "mocap",
        physics: str = "sih",
        radios: bool = False,
        cables: bool = True,
    ) -> None:
        if navigation not in NAVIGATION_PARAMS:
            raise ValueError(f"navigation {navigation!r}: allowed {', '.join(NAVIGATION_PARAMS)}")
        if physics not in PHYSICS:
            raise ValueError(f"physics {physics!r}: allowed {', '.join(PHYSICS)}")
        self.physics = physics
        self.cables = cables
        self.build = build
        self.template = template
        self.navigation = navigation
        self.spawn = spawn
        self.spawn_points = spawn_points_ned_m(template, spawn)
        self._own_dir = run_dir is None
        self.run_dir = Path(run_dir or tempfile.mkdtemp(prefix="groundstation-sitl-"))
        self.apply_params = apply_params
        self.keep = keep or not self._own_dir
        self.home = home or GeoOrigin()
        self.instances: list[Px4Instance] = []
        self.with_radios = radios
        self.radios: list[Radio] = []  # with `radios`: each API link through one, to cut
        self.payload: VirtualPayloadProcess | MockChild | None = None
        self.fleet_path = self.run_dir / "fleet.toml"
        # on the multilift physics PX4's clock is the simulator's, published here; SIH
        # keeps the wall clock (None)
        self.clock_path = self.run_dir / "clock" if physics == "multilift" else None
        self.config: FleetConfig | None = None
        # PX4 gets SIGTERM when the thread that started it ends: one thread of this fleet's
        # own starts them all and ends only with :meth:`stop` (or with the process).
        self._spawner = ThreadPoolExecutor(1, "px4-spawner")

    def start(self) -> SitlFleet:
        try:
            self._start()
        except BaseException:
            self.stop()
            raise
        return self

    def _start(self) -> None:
        self.run_dir.mkdir(parents=True, exist_ok=True)
        bin_dir = self.build.make_bin(self.run_dir / "bin", self.physics)
        locks = take_instances(len(self.template.vehicles))
        mocap = self.navigation == "mocap"
        multilift = self.physics == "multilift"
        send, listen = free_udp_ports(2)
        if multilift:  # PX4 connects to its simulator: it must listen first
            self.payload = self._multilift_simulator(locks, send, listen).start()
        slots = []
        for slot, lock, (n, e) in zip(
            self.template.vehicles, locks, self.spawn_points, strict=True
        ):
            sysid = sitl_system_id(lock.instance)
            entries = read_params_file(slot.params_path) if slot.params_path else []
            entries = [
                replace(p, vehicle_id=sysid, value=sysid if p.name == "MAV_SYS_ID" else p.value)
                for p in entries
            ]
            params_copy = self.run_dir / "params" / f"{slot.name}.params"
            params_copy.parent.mkdir(exist_ok=True)
            write_params_file(params_copy, entries)
            lat, lon, _ = self.home.to_global((n, e, 0.0))
            # PX4's logger topics beside the vehicle's parameter file, as on its SD card
            topics = slot.params_path.parent / LOGGER_TOPICS_FILE if slot.params_path else None
            topics = topics if topics is not None and topics.is_file() else None
            px4 = Px4Instance(
                self.build,
                lock,
                self.run_dir / f"px4-{lock.instance}",
                bin_dir,
                (lat, lon),
                self.navigation,
                self.physics,
                topics,
            )
            self.instances.append(px4)
            self._spawner.submit(px4.start).result()
            port = px4.ports.api_send
            if self.with_radios:
                self.radios.append(Radio(port))
                port = self.radios[-1].ground_port
            slots.append(
                replace(
                    slot, url=f"udpin://127.0.0.1:{port}", system_id=sysid, params_path=params_copy
                )
            )
        if not multilift:
            # The virtual payload first: under motion capture PX4 has no position until it
            # sends.
            self.payload = VirtualPayloadProcess(
                [f"udpin:127.0.0.1:{px4.ports.display_send}" for px4 in self.instances],
                send,
                listen,
                vehicle_vision=mocap,
            ).start()
        for px4 in self.instances:
            px4.wait_ready(READY_TIMEOUT_S)
        if not mocap:  # "home set" can come before EKF2 has a position from its GPS
            for px4 in self.instances:
                px4.wait_position(READY_TIMEOUT_S)
        limits = self.template.limits
        if not mocap:
            bound = max(limits.tracking_error_max_m, GPS_TRACKING_ERROR_MAX_M)
            limits = replace(limits, tracking_error_max_m=bound)
        if multilift:  # the simulator flies the fleet file's airframe
            mass_kg = self.template.vehicle_mass_kg
            drag = self.template.vehicle_drag_n_per_mps
        else:
            sih = self.instances[0]
            mass_kg, drag = sih.param("SIH_MASS"), sih.param("SIH_KDV")
        self.config = replace(
            self.template,
            limits=limits,
            vehicle_mass_kg=mass_kg,
            vehicle_drag_n_per_mps=drag,
            vehicles=tuple(slots),
            payload=PayloadSource(
                f"udpin://127.0.0.1:{send}", PAYLOAD_SYSID, virtual=not multilift
            ),
            frames=self._frames(),
            source=str(self.fleet_path),
        )
        self.fleet_path.write_text(dump_fleet(self.config, self.run_dir))
        self.config = load_fleet(self.fleet_path)
        if self.apply_params:
            self._apply_params()

    def _frames(self) -> Frames:
        """Motion capture: one frame. GPS: a frame of each EKF's own; on the multilift physics
        with heights from the ground (the vehicles and the payload start on it, and the
        simulator's receivers are metres off in height: see :class:`Frames`)."""
        if self.navigation == "mocap":
            return Frames("shared")
        return Frames("gps", "ground" if self.physics == "multilift" else "origins")

    def _multilift_simulator(self, locks, send_port: int, listen_port: int) -> MockChild:
        """The lockstep multilift simulator for these instances (not yet started): the
        fleet's airframe and payload model, the vehicles on their spawn points in the home
        frame, the payload's ODOMETRY to `send_port`."""
        t = self.template
        o = self.home
        args = [
            sys.executable,
            "-m",
            "groundstation.sitl.hil",
            "--instances",
            ",".join(str(lock.instance) for lock in locks),
            "--spawn-ned",
            json.dumps([list(p) for p in self.spawn_points]),
            "--origin",
            f"{o.lat_deg!r},{o.lon_deg!r},{o.alt_m!r}",
            "--navigation",
            self.navigation,
            *(
                ["--payload-model", json.dumps(t.model.to_dict())]
                if self.cables
                else ["--no-payload"]
            ),
            "--payload-port",
            str(send_port),
            "--payload-listen-port",
            str(listen_port),
            "--mass-kg",
            repr(t.vehicle_mass_kg),
            "--drag-n-per-mps",
            repr(t.vehicle_drag_n_per_mps),
            "--status-interval",
            "5",
            "--exit-with-parent",
            "--clock-file",
            str(self.clock_path),
        ]
        return MockChild(args)

    def _apply_params(self) -> None:
        """`groundstation params apply RUN/fleet.toml`, in a process of its own."""
        cmd = [sys.executable, "-m", "groundstation", "params", "apply", str(self.fleet_path)]
        try:
            done = subprocess.run(cmd, capture_output=True, text=True, timeout=PARAMS_TIMEOUT_S)
        except subprocess.TimeoutExpired as exc:
            raise Px4Error(f"params apply: no answer within {PARAMS_TIMEOUT_S:g} s") from exc
        if done.returncode != 0:
            raise Px4Error(f"params apply failed ({done.returncode}):\n{done.stdout}{done.stderr}")

    def collect_ulogs(self, dest: Path, timeout_s: float = 10.0) -> list[Path]:
        """Copy every instance's ULogs into `dest/px4-I/…`, as a team copies the SD cards
        after a flight; returns the copies. PX4 logs until its vehicle's first disarm (SITL's
        SDLOG_MODE 1): a running PX4 is given `timeout_s` to close its log (the ULog of a
        PX4 that died is copied as it was left)."""
        deadline = time.monotonic() + timeout_s
        for px4 in self.instances:
            while px4.alive() and "closed logfile" not in px4.output():
                if time.monotonic() > deadline:
                    break
                time.sleep(0.2)
        copied = []
        for px4 in self.instances:
            for ulog in sorted(px4.log_dir.rglob("*.ulg")):
                target = dest / px4.work_dir.name / ulog.relative_to(px4.log_dir)
                target.parent.mkdir(parents=True, exist_ok=True)
                shutil.copyfile(ulog, target)
                copied.append(target)
        return copied

    def instance_of(self, cable: int) -> Px4Instance:
        return self.instances[cable - 1]

    def kill_vehicle(self, cable: int) -> None:
        """SIGKILL the PX4 of `cable` (1-based): the vehicle goes silent at once."""
        self.instance_of(cable).kill()

    def cut_link(self, cable: int) -> None:
        """`cable`'s radio (1-based; the fleet started with `radios=True`) goes silent both
        ways; the vehicle flies on under PX4's own failsafes."""
        if not self.radios:
            raise Px4Error("cut_link needs a SitlFleet started with radios=True")
        self.radios[cable - 1].cut()

    def silence_payload(self, seconds: float = 600.0) -> None:
        """The payload's link goes down for `seconds`: its ODOMETRY stops (the vehicles' motion
        capture, from the same simulator, goes on)."""
        self.payload.inject(f"link-loss:vehicle={PAYLOAD_SYSID},duration={seconds:g}")

    def stop_payload(self) -> None:
        """Stop the virtual payload: its ODOMETRY ends, and with it the vehicles' motion
        capture."""
        if self.payload is not None:
            self.payload.stop()

    def alive(self) -> list[bool]:
        return [px4.alive() for px4 in self.instances]

    def stop(self) -> None:
        """Stop the payload and every PX4 this fleet started; free their instances. The
        multilift simulator goes last: PX4's clock is its, and a PX4 whose clock stands
        still cannot finish its shutdown."""
        if self.physics == "sih":
            self.stop_payload()
        for px4 in self.instances:
            with contextlib.suppress(OSError, Px4Error):
                px4.stop()
        self.stop_payload()
        for radio in self.radios:
            radio.close()
        self._spawner.shutdown()
        if not self.keep:
            shutil.rmtree(self.run_dir, ignore_errors=True)

    def __enter__(self) -> SitlFleet:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()
