"""Simulated over wall time of a whole flight in simulated time, and where the wall time goes.

    .venv/bin/python benchmarks/simtime.py [--physics-rate 500] [--plan PLAN] [--fleet FLEET]

Flies the default script of the hardware mission (take-off, hover, the plan, hover, land),
as `tests/test_simtime_mission.py` does, on the mock's world in simulated time
(:func:`groundstation.simtime.flight.fly_simulated`), and prints the simulated seconds, the
wall seconds and CPU seconds of the same run, their ratios (on a shared machine the CPU's
is the harness's own), and the wall time spent in the
world's physics steps, in its autopilots' rounds (telemetry and failsafes) and everywhere
else (the runner, its preflight and controllers' build, the links, the loop), each timed
around the call in this run.
"""

from __future__ import annotations

import argparse
import functools
import time
from pathlib import Path

from groundstation.mission.script import load_script
from groundstation.simtime.flight import fly_simulated, load_inputs, world_for

ROOT = Path(__file__).resolve().parents[1]


def timed(fn, totals: dict, key: str):
    """`fn`, adding the wall time of each call to `totals[key]`."""

    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        t0 = time.perf_counter()
        try:
            return fn(*args, **kwargs)
        finally:
            totals[key] += time.perf_counter() - t0

    return wrapper


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--physics-rate", type=float, default=500.0, help="Hz (the mock's default)")
    ap.add_argument("--plan", type=Path, default=ROOT / "missions/plans/hardware.plan.json")
    ap.add_argument("--fleet", type=Path, default=ROOT / "missions/fleet.toml")
    args = ap.parse_args()
    config, plan = load_inputs(args.fleet, args.plan)
    world = world_for(config, physics_rate_hz=args.physics_rate)
    totals = {"physics": 0.0, "autopilots": 0.0}
    world.step = timed(world.step, totals, "physics")
    world.telemetry = timed(world.telemetry, totals, "autopilots")
    cpu0 = time.process_time()
    flight = fly_simulated(config, plan, load_script(None), world=world)
    cpu_s = time.process_time() - cpu0
    assert flight.result.ok, flight.result
    rest = flight.wall_s - totals["physics"] - totals["autopilots"]
    print(f"plan {plan.mission_name}, physics {args.physics_rate:g} Hz, "
          f"{world.steps} steps, result: {flight.result.reason}")  # fmt: skip
    ratio, cpu_ratio = flight.sim_s / flight.wall_s, flight.sim_s / cpu_s
    print(f"simulated {flight.sim_s:.2f} s in {flight.wall_s:.2f} s wall ({cpu_s:.2f} s CPU): "
          f"sim/wall = {ratio:.2f}, sim/CPU = {cpu_ratio:.2f}")  # fmt: skip
    for name, s in (*totals.items(), ("everything else", rest)):
        print(f"  {name:16s} {s:7.2f} s wall  {100 * s / flight.wall_s:5.1f} %  "
              f"{1e6 * s / world.steps:7.1f} µs per physics step")  # fmt: skip


if __name__ == "__main__":
    main()
