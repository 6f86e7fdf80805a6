"""The lockstep multilift simulator for PX4: cost of one step by part, real-time factor.

Measured side by side in one run, for 1 and for 4 vehicles:

1. the simulator alone in this process (no PX4): one 4 ms step of the world (cable pull,
   payload RK4 through the model's CasADi function, the quadrotors, the battery
   accounting) and of each vehicle's sensor messages (built and packed), µs;
2. the simulator process with real PX4 SITL instances (airframe 10016, on the ground,
   disarmed: their estimators and controllers run as in flight), paced to the wall clock
   and unpaced: the real-time factor reached and the wall time per step by part (sensors
   out, waiting for PX4's answers, physics, the side links and ODOMETRY, sleep).

Runs PX4: take the flight lock, `flock /tmp/gs-flight.lock .venv/bin/python
benchmarks/multilift_sim.py [--px4 DIR] [--seconds 20]` (DIR default: $GROUNDSTATION_PX4).
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from groundstation.geo import GeoOrigin
from groundstation.mock.process import MockChild
from groundstation.model import PayloadParams
from groundstation.sitl.hil.quadrotor import quaternion_to_rotation
from groundstation.sitl.hil.sensors import Sensors
from groundstation.sitl.hil.world import MultiliftWorld, WorldParams
from groundstation.sitl.px4 import Px4Build, Px4Instance, take_instances

PARTS = ("sensors", "px4", "physics", "links", "sleep")


def spawn(n: int) -> list[list[float]]:
    """Vehicles 2 m apart (4: a square around the payload)."""
    if n == 4:
        return [[1.15, -0.82, 0.0], [1.15, 0.82, 0.0], [-1.15, 0.82, 0.0], [-1.15, -0.82, 0.0]]
    return [[2.0 * k, 0.0, 0.0] for k in range(n)]


def world_alone(n: int, steps: int = 2000) -> dict[str, float]:
    """µs per step of each part of the world, hovering at the hover thrust."""
    payload = PayloadParams() if n == PayloadParams().n_cables else None
    world = MultiliftWorld(spawn(n), WorldParams(payload=payload))
    motors, armed = np.full((n, 4), 0.46), np.ones(n, bool)
    sensors = Sensors(GeoOrigin())
    mav = mavlink.MAVLink(None, 1, 51)
    cost = dict.fromkeys(("cable pull", "payload", "quadrotors", "batteries", "sensors"), 0.0)
    s = world.quads.state
    for _ in range(steps):
        t0 = time.perf_counter()
        pull = world.cable_pull_ned_n()
        t1 = time.perf_counter()
        if world.payload is not None:
            world.payload.step_payload(s.pos_ned_m.copy(), s.vel_ned_mps.copy())
        t2 = time.perf_counter()
        world.quads.step(world.dt_s, motors, pull)
        t3 = time.perf_counter()
        world.account_power(armed)
        t4 = time.perf_counter()
        rot = quaternion_to_rotation(s.quat_wxyz)
        for i in range(n):
            sensors.hil_sensor(
                1, rot[i], s.acc_ned_mps2[i], s.omega_body_radps[i], s.pos_ned_m[i], True
            ).pack(mav)
        t5 = time.perf_counter()
        cost["cable pull"] += t1 - t0
        cost["payload"] += t2 - t1
        cost["quadrotors"] += t3 - t2
        cost["batteries"] += t4 - t3
        cost["sensors"] += t5 - t4
    return {k: v / steps * 1e6 for k, v in cost.items()}


def with_px4(build: Px4Build, n: int, seconds: float, speed: float) -> dict:
    """Real-time factor and wall time per step by part, n PX4 instances on the ground."""
    locks = take_instances(n)
    run = Path(tempfile.mkdtemp(prefix="multilift-bench-"))
    bin_dir = build.make_bin(run / "bin", "multilift")
    args = [
        sys.executable,
        "-m",
        "groundstation.sitl.hil",
        "--instances",
        ",".join(str(lock.instance) for lock in locks),
        "--spawn-ned",
        json.dumps([p[:2] for p in spawn(n)]),
        "--speed",
        str(speed),
        "--status-interval",
        "0",
        "--exit-with-parent",
    ]
    if n != PayloadParams().n_cables:
        args.append("--no-payload")
    sim = MockChild(args).start()
    px4s = []
    try:
        for lock in locks:
            px4 = Px4Instance(
                build, lock, run / f"px4-{lock.instance}", bin_dir, None, "mocap", "multilift"
            )
            px4s.append(px4.start())
        for px4 in px4s:
            px4.wait_ready(120)
        time.sleep(3.0)
        a, wall_a = sim.truth(), time.monotonic()
        time.sleep(seconds)
        b, wall_b = sim.truth(), time.monotonic()
    finally:
        for px4 in px4s:
            px4.stop()
        sim.stop()
    steps = b["steps"] - a["steps"]
    return {
        "rtf": (b["time_s"] - a["time_s"]) / (wall_b - wall_a),
        "steps_per_s": steps / (wall_b - wall_a),
        "part_us": {k: (b["part_s"][k] - a["part_s"][k]) / steps * 1e6 for k in PARTS},
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--px4", default=None, help="PX4 SITL build (default $GROUNDSTATION_PX4)")
    parser.add_argument("--seconds", type=float, default=20.0)
    args = parser.parse_args()
    print("1. the simulator alone, µs per 4 ms step")
    for n in (1, 4):
        cost = world_alone(n)
        total = sum(cost.values())
        parts = ", ".join(f"{k} {v:.0f} ({100 * v / total:.0f} %)" for k, v in cost.items())
        print(f"  {n} vehicle(s): {total:.0f} µs = {parts}; {4000 / total:.1f}× real time")
    build = Px4Build.find(args.px4)
    print(f"2. with PX4 SITL ({build.binary}), {args.seconds:g} s each, wall µs per step")
    for n in (1, 4):
        for speed, label in ((1.0, "paced"), (0.0, "unpaced")):
            r = with_px4(build, n, args.seconds, speed)
            parts = ", ".join(f"{k} {v:.0f}" for k, v in r["part_us"].items())
            print(
                f"  {n} PX4 {label:8s}: real-time factor {r['rtf']:.2f} "
                f"({r['steps_per_s']:.0f} steps/s); {parts}",
                flush=True,
            )


if __name__ == "__main__":
    main()
