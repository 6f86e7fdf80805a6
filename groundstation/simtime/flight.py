"""One whole flight in simulated time: the real runner and script on the mock's world.

:func:`fly_simulated` builds a :class:`~groundstation.mock.world.MockWorld` standing in for
the fleet file (its system IDs and payload model, each vehicle's own local origin, as
`fly --mock` flies), connects a :class:`~groundstation.simtime.fleet.SimFleet`, writes the
firmware parameter files to it as `fly --mock` does, and flies the script on a
:class:`~groundstation.simtime.loop.VirtualTimeLoop` through the runner's public API, by the
rules of :func:`groundstation.mission.flight.fly`: a script that ends in the air is SAFETY,
then the flight is waited for, and a second more for the last actions. External events
(GAMEPAD_LOST from the gamepad's reader) are submitted `after_s` into a state. The
mission's transitions arm the world's `at=STATE+s` faults. A :class:`Stall` stands for this
process starved of the CPU: the ground station's loop stops for `duration_s` of the flight's
time while the world's time goes on (the world then catches up, its messages arriving late).
GOTO (`RunnerConfig(replan=True)`) re-plans with
:class:`~groundstation.control.inline_replanner.InlineReplanner`: the worker's solver on a
thread, which holds the virtual time still, so a solve takes no simulated time.
After the flight the world runs on until every vehicle is disarmed and still (a lost one
lands by PX4's own failsafe), at most `settle_s`, and its ground truth is taken.
"""

from __future__ import annotations

import asyncio
import time
from collections.abc import Iterable
from dataclasses import dataclass, replace
from functools import partial
from pathlib import Path

import numpy as np

from groundstation.control.inline_replanner import InlineReplanner
from groundstation.fleet.config import FleetConfig, Frames, load_fleet
from groundstation.fleet.params import apply_fleet
from groundstation.mission.config import RunnerConfig
from groundstation.mission.machine import Event, State
from groundstation.mission.records import EventKind, Listener, MissionEvent
from groundstation.mission.result import FlightResult
from groundstation.mission.runner import MissionRunner
from groundstation.mission.script import ScriptStep, play
from groundstation.mock.faults import parse_fault
from groundstation.mock.physics import CableParams, VehicleParams
from groundstation.mock.world import MockWorld, WorldConfig
from groundstation.planning.planfile import Plan, load_plan
from groundstation.simtime.fleet import SimFleet
from groundstation.simtime.loop import VirtualClock, VirtualTimeLoop

SETTLE_S = 20.0
STILL_MPS = 0.05
ACTIONS_S = 1.0  # after the flight, for the last actions (disarm retries, kill) to land


@dataclass(frozen=True)
class ExternalEvent:
    """`event` from `source` submitted `after_s` seconds after the mission enters `state`,
    made `late_s` before it reaches the runner (an operator's press crossing a loaded UI)."""

    state: State
    after_s: float
    event: Event
    source: str
    late_s: float = 0.0


@dataclass(frozen=True)
class SimFlight:
    """How the flight ended, everything the runner published, the world's truth after it,
    and the simulated and wall seconds it took (the flight and the settling after it)."""

    result: FlightResult
    records: list
    truth: dict
    sim_s: float
    wall_s: float


def world_for(
    config: FleetConfig,
    faults: Iterable[str] = (),
    physics_rate_hz: float = 500.0,
    vehicle_params: dict[int, dict] | None = None,
    vehicle: VehicleParams | None = None,
    cable: CableParams | None = None,
) -> MockWorld:
    """The mock's world standing in for `config`'s fleet, with `faults` (mock syntax), PX4
    parameters set per system ID (`vehicle_params`), the vehicles' dynamics (`vehicle`) and
    the cables (`cable`)."""
    world = MockWorld(
        WorldConfig(
            tuple(v.system_id for v in config.vehicles),
            config.model,
            config.payload.system_id,
            physics_rate_hz,
            tuple(parse_fault(f) for f in faults),
            own_origins=True,
            vehicle=vehicle or VehicleParams(),
            cable=cable or CableParams(),
        )
    )
    for sysid, params in (vehicle_params or {}).items():
        store = world.param_stores[world.sysids.index(sysid)]
        for name, value in params.items():
            store.set(name, value)
    return world


@dataclass(frozen=True)
class Stall:
    """The ground station's process stopped for `duration_s`, `after_s` seconds after the
    mission enters `state`: nothing runs on its loop meanwhile, the world's time goes on."""

    state: State
    after_s: float
    duration_s: float


def _submit_external(runner: MissionRunner, externals: Iterable[ExternalEvent | Stall]) -> Listener:
    """Submit each external event (or stall the loop) `after_s` into its state (once)."""
    pending = list(externals)

    def listener(record) -> None:
        if not (isinstance(record, MissionEvent) and record.kind is EventKind.TRANSITION):
            return
        loop = asyncio.get_running_loop()
        for e in [e for e in pending if e.state is record.outcome.after]:
            pending.remove(e)
            if isinstance(e, Stall):
                loop.call_later(e.after_s, loop.advance, e.duration_s)
            else:
                loop.call_later(e.after_s, _submit_late, runner, e)

    return listener


def _submit_late(runner: MissionRunner, e: ExternalEvent) -> None:
    runner.submit(e.event, e.source, None, runner.clock.now_s() - e.late_s)


async def _fly_runner(fleet, plan, steps, config, listeners, recorder, externals):
    """Fly `steps` with a new runner by :func:`groundstation.mission.flight.fly`'s rules;
    GOTO's re-planner solves inline on the flight's clock (no simulated time per solve)."""
    replanner = partial(InlineReplanner, clock=fleet.clock)
    runner = MissionRunner(fleet, plan, config, replanner=replanner)
    for listener in [*listeners, _submit_external(runner, externals)]:
        runner.add_listener(listener)
    if recorder is not None:
        runner.watch_recorder(recorder)
    run_task = asyncio.create_task(runner.run())
    try:
        await runner.started.wait()
        await play(runner, steps)
        await runner.next_tick()
        if runner.state in (State.TAKE_OFF, State.HOVER, State.FOLLOW_TRAJ):
            runner.submit(Event.SAFETY, "script")
            await runner.next_tick()
        if runner.state is not State.GROUND:
            over = asyncio.create_task(runner.flight_over.wait())
            await asyncio.wait({over, run_task}, return_when="FIRST_COMPLETED")
            over.cancel()
        if runner.flight_over.is_set():
            await asyncio.sleep(ACTIONS_S)
    finally:
        runner.stop()
        result = await run_task
    return result


def _trigger_faults(world: MockWorld) -> Listener:
    """Arm the world's `at=STATE+s` faults when the mission enters STATE (on the loop)."""

    def listener(record) -> None:
        if isinstance(record, MissionEvent) and record.kind is EventKind.TRANSITION:
            world.trigger_state(record.outcome.after.value)

    return listener


def _settled(world: MockWorld) -> bool:
    return all(
        not ap.armed and float(np.linalg.norm(world.physics.state.veh_vel_ned_mps[i])) < STILL_MPS
        for i, ap in enumerate(world.autopilots)
    )


async def _fly(
    config, plan, steps, runner_config, listeners, world, seed, recorder, settle_s, externals
):
    clock = VirtualClock(asyncio.get_running_loop())
    fleet = await SimFleet.connect(replace(config, frames=Frames("gps")), world, clock, seed)
    try:
        await apply_fleet(fleet)
        await fleet.wait_for_telemetry()
        records: list = []
        listeners = [_trigger_faults(world), records.append, *listeners]
        result = await _fly_runner(
            fleet, plan, steps, runner_config, listeners, recorder, externals
        )
        deadline = clock.now_s() + settle_s
        while not _settled(world) and clock.now_s() < deadline:
            await clock.sleep(0.25)
        return result, records, world.truth()
    finally:
        fleet.close()


def fly_simulated(
    config: FleetConfig,
    plan: Plan,
    steps: tuple[ScriptStep, ...],
    runner_config: RunnerConfig | None = None,
    faults: Iterable[str] = (),
    listeners: Iterable[Listener] = (),
    seed: int = 0,
    recorder=None,
    physics_rate_hz: float = 500.0,
    settle_s: float = SETTLE_S,
    vehicle_params: dict[int, dict] | None = None,
    externals: Iterable[ExternalEvent | Stall] = (),
    world: MockWorld | None = None,
) -> SimFlight:
    """Fly `steps` of `plan` on `config`'s fleet in simulated time; see the module docstring.
    `seed` seeds every random draw of the links (packet loss); `vehicle_params` sets PX4
    parameters of the world's vehicles (by system ID) before the fleet's files are written.
    A `world` given (from :func:`world_for`) is flown instead of a new one."""
    world = world or world_for(config, faults, physics_rate_hz, vehicle_params)
    wall0 = time.perf_counter()
    with asyncio.Runner(loop_factory=VirtualTimeLoop) as runner:
        flight = _fly(
            config,
            plan,
            steps,
            runner_config,
            list(listeners),
            world,
            seed,
            recorder,
            settle_s,
            tuple(externals),
        )
        result, records, truth = runner.run(flight)
        sim_s = runner.get_loop().time()
    return SimFlight(result, records, truth, sim_s, time.perf_counter() - wall0)


def load_inputs(fleet_path: Path, plan_path: Path) -> tuple[FleetConfig, Plan]:
    """The fleet file and the plan made for its model."""
    config = load_fleet(fleet_path)
    return config, load_plan(plan_path, config.model)
