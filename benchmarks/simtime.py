"""Simulated over wall time of a whole flight in simulated time, and where the time goes.

    .venv/bin/python benchmarks/simtime.py [--physics-rate 500] [--plan PLAN] [--fleet FLEET]

Flies the default script of the hardware mission (take-off, hover, the plan, hover, land),
as `tests/test_simtime_mission.py` does, on the mock's world in simulated time
(:func:`groundstation.simtime.flight.fly_simulated`), and prints the simulated seconds, the
wall seconds and CPU seconds of the same run and their ratios (on a shared machine the
CPU's is the harness's own). Then the wall and CPU time, each measured around the call in
this run, spent in the world's physics steps, in its autopilots' rounds, in the rest of the
harness's rounds (links, faults, the payload's ODOMETRY, deliveries to the ground
station) and everywhere else (the runner, its preflight and controllers' build, the loop).

Baseline from the same run: every :data:`SAMPLE_EVERY` steps the physics is copied with
its commands; after the flight both the compiled step and the numpy formulation it
replaced (`MultiliftPhysics.step_reference`) step each copy, timed alike.
"""

from __future__ import annotations

import argparse
import copy
import functools
import time
from pathlib import Path

from groundstation.mission.script import load_script
from groundstation.simtime.fleet import SimFleet
from groundstation.simtime.flight import fly_simulated, load_inputs, world_for

ROOT = Path(__file__).resolve().parents[1]
SAMPLE_EVERY = 250  # physics steps between the states sampled for the baseline
BASELINE_STEPS = 20  # steps per sampled state, per formulation


def timed(fn, totals: dict, key: str):
    """`fn`, adding the wall and CPU time of each call to `totals[key]` ([wall, cpu])."""

    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        t0, c0 = time.perf_counter(), time.process_time()
        try:
            return fn(*args, **kwargs)
        finally:
            acc = totals[key]
            acc[0] += time.perf_counter() - t0
            acc[1] += time.process_time() - c0

    return wrapper


def step_cost_us(samples: list, method: str) -> tuple[float, float]:
    """(wall, CPU) µs per step of `method` over copies of the sampled states."""
    wall = cpu = 0.0
    n = 0
    for physics, cmds in samples:
        p = copy.deepcopy(physics)
        getattr(p, method)(cmds)  # the compiled step builds its buffers on first use
        t0, c0 = time.perf_counter(), time.process_time()
        for _ in range(BASELINE_STEPS):
            getattr(p, method)(cmds)
        wall += time.perf_counter() - t0
        cpu += time.process_time() - c0
        n += BASELINE_STEPS
    return 1e6 * wall / n, 1e6 * cpu / n


def fly(config, plan, physics_rate_hz: float, instrument: bool):
    """One flight: (flight, world, CPU s, totals, samples); timed parts when `instrument`."""
    world = world_for(config, physics_rate_hz=physics_rate_hz)
    totals = {k: [0.0, 0.0] for k in ("physics", "autopilots", "round")}
    samples: list = []
    original_round = SimFleet._round
    if instrument:
        physics_step = world.physics.step

        def sampled_step(cmds):
            if world.steps % SAMPLE_EVERY == 0:
                samples.append((copy.deepcopy(world.physics), list(cmds)))
            physics_step(cmds)

        world.physics.step = sampled_step
        world.step = timed(world.step, totals, "physics")
        world.telemetry = timed(world.telemetry, totals, "autopilots")
        SimFleet._round = timed(original_round, totals, "round")
    try:
        cpu0 = time.process_time()
        flight = fly_simulated(config, plan, load_script(None), world=world)
        cpu_s = time.process_time() - cpu0
    finally:
        SimFleet._round = original_round
    assert flight.result.ok, flight.result
    return flight, world, cpu_s, totals, samples


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--physics-rate", type=float, default=500.0, help="Hz (the mock's default)")
    ap.add_argument("--plan", type=Path, default=ROOT / "missions/plans/hardware.plan.json")
    ap.add_argument("--fleet", type=Path, default=ROOT / "missions/fleet.toml")
    args = ap.parse_args()
    config, plan = load_inputs(args.fleet, args.plan)
    flight, world, cpu_s, _, _ = fly(config, plan, args.physics_rate, instrument=False)
    print(
        f"plan {plan.mission_name}, physics {args.physics_rate:g} Hz, "
        f"{world.steps} steps, result: {flight.result.reason}"
    )
    ratio, cpu_ratio = flight.sim_s / flight.wall_s, flight.sim_s / cpu_s
    print(
        f"simulated {flight.sim_s:.2f} s in {flight.wall_s:.2f} s wall ({cpu_s:.2f} s CPU): "
        f"sim/wall = {ratio:.2f}, sim/CPU = {cpu_ratio:.2f}"
    )
    flight, world, cpu_s, totals, samples = fly(config, plan, args.physics_rate, instrument=True)
    print(
        f"the same flight again, each part timed (the timing's own cost included): "
        f"{flight.wall_s:.2f} s wall, {cpu_s:.2f} s CPU"
    )
    harness = [totals["round"][k] - totals["physics"][k] - totals["autopilots"][k] for k in (0, 1)]
    parts = {
        "physics": totals["physics"],
        "autopilots": totals["autopilots"],
        "rest of rounds": harness,
        "everything else": [flight.wall_s - totals["round"][0], cpu_s - totals["round"][1]],
    }
    print(f"  {'':16s} {'wall s':>7s} {'%':>5s} {'µs/step':>8s}   {'CPU s':>6s} {'µs/step':>8s}")
    n = world.steps
    for name, (wall, cpu) in parts.items():
        print(
            f"  {name:16s} {wall:7.2f} {100 * wall / flight.wall_s:5.1f} {1e6 * wall / n:8.1f}"
            f"   {cpu:6.2f} {1e6 * cpu / n:8.1f}"
        )
    new_wall, new_cpu = step_cost_us(samples, "step")
    old_wall, old_cpu = step_cost_us(samples, "step_reference")
    print(
        f"physics step alone on {len(samples)} states of this flight: compiled "
        f"{new_wall:.1f} µs wall ({new_cpu:.1f} CPU), numpy formulation {old_wall:.1f} µs "
        f"wall ({old_cpu:.1f} CPU): {old_cpu / new_cpu:.0f}x"
    )


if __name__ == "__main__":
    main()
