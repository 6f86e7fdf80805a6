"""A flight assembled from what the flags ask for (:class:`FlightSpec`): the fleet file's
ports held, the live view served, the vehicles started, the fleet connected, the flight's
log opened; and all of it closed again, whatever happened (:class:`Flight`).

`groundstation fly --headless` (:mod:`groundstation.fly.headless`) and the UI's flight side
(:mod:`groundstation.fly.side`) each take the steps in their own order and word them to
their operator in their own way. :func:`fly_mock` and :func:`fly_fleet` fly a script
against a running mock or a fleet file's vehicles in one call (tests).
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path

from groundstation.clock import Clock, clock_at
from groundstation.fleet.config import FleetConfig
from groundstation.fleet.fleet import Fleet, claim_ports
from groundstation.fleet.guard import LinkGuard
from groundstation.fleet.params import apply_fleet
from groundstation.flightlog.live import LiveAddress, LiveServer
from groundstation.flightlog.recorder import FlightRecorder, RecorderError, flight_channels
from groundstation.fly.target import (
    MockTarget,
    Narrator,
    Target,
    Vehicles,
    mock_trigger_listener,
    on_mock,
    start_vehicles,
)
from groundstation.mission.config import RunnerConfig
from groundstation.mission.flight import fly
from groundstation.mission.recording import FlightLogListener, open_flight_log
from groundstation.mission.records import Listener
from groundstation.mission.result import FlightResult
from groundstation.mission.script import ScriptStep
from groundstation.planning.planfile import Plan


@dataclass(frozen=True)
class FlightSpec:
    """A flight as the flags ask for it (picklable: it travels to the UI's flight side):
    the fleet file's config (what a mock or SITL stands in for), the target, the runner's
    config, where its MCAP logs go and where the live view is served (None: not)."""

    fleet_config: FleetConfig
    target: Target = None
    runner_config: RunnerConfig = field(default_factory=RunnerConfig)
    log_dir: str = "logs"
    foxglove: LiveAddress | None = None


class Flight:
    """One flight's (or one UI session's) assembly; a `with` block closes everything it
    opened, last first: the logs, the fleet's links, the vehicles it started, the live
    view, the ports."""

    def __init__(self, spec: FlightSpec, say: Narrator) -> None:
        self.spec = spec
        self.guard: LinkGuard | None = None
        self.live: LiveServer | None = None
        self.vehicles: Vehicles | None = None  # once started
        self.fleet: Fleet | None = None  # once connected, until closed
        target = spec.target
        # the flight's clock: a running mock's from the start, a started simulator's once up
        self.clock: Clock = clock_at(target.clock_path if isinstance(target, MockTarget) else "")
        self._say = say
        self._stack = contextlib.ExitStack()

    def __enter__(self) -> Flight:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        self._stack.close()

    def claim_ports(self) -> None:
        """Hold a fleet file's ports for this flight, or PortHeldError naming the holder (a
        target this flight starts is on free ports of its own)."""
        if self.spec.target is None:
            self.guard = claim_ports(self.spec.fleet_config)
            self._stack.callback(self.guard.close)

    def serve_live(self) -> LiveServer | None:
        """The live view's server, if asked for (OSError if its port is taken)."""
        if self.spec.foxglove is not None:
            channels = flight_channels(len(self.spec.fleet_config.vehicles))
            self.live = self._stack.enter_context(LiveServer(self.spec.foxglove, channels))
        return self.live

    def start_vehicles(self) -> Vehicles:
        """Start the target's vehicles (blocking; see
        :func:`~groundstation.fly.target.start_vehicles`); they stop with the flight."""
        spec = self.spec
        self.vehicles = start_vehicles(spec.target, spec.fleet_config, self._stack, self._say)
        self.clock = clock_at(self.vehicles.clock_path)
        return self.vehicles

    async def connect(self) -> Fleet:
        """The started vehicles' fleet connected, telemetry flowing (a mock's parameter
        files written to it first); closed with the flight."""
        vehicles = self.vehicles
        self.fleet = await _connect_fleet(
            vehicles.config, self.guard, self.clock, apply_params=vehicles.mock is not None
        )
        self._stack.callback(self.close_fleet)
        return self.fleet

    def close_fleet(self) -> None:
        """Close the fleet's links now (once; closing the flight does it otherwise)."""
        fleet, self.fleet = self.fleet, None
        if fleet is not None:
            _close_quietly(fleet)

    def listeners(self) -> list[Listener]:
        """The flight's own listeners for every runner: a mock's fault trigger."""
        mock = self.vehicles.mock if self.vehicles is not None else None
        return [mock_trigger_listener(mock)] if mock is not None else []

    def open_log(
        self, plan: Plan, plan_path: str | Path, fleet: Fleet
    ) -> tuple[FlightRecorder, FlightLogListener]:
        """A new MCAP log of a flight of `plan` by `fleet` in the spec's log directory,
        mirrored to the live view; closed with the flight at the latest (its failure is
        for the caller to tell, from its own `close()`)."""
        config = self.spec.runner_config
        recorder, listener = open_flight_log(
            self.spec.log_dir,
            plan,
            plan_path,
            config.controller,
            fleet.config,
            config.rate_hz,
            self.live,
        )
        self._stack.callback(_close_quietly, recorder)
        return recorder, listener


def _close_quietly(thing: Fleet | FlightRecorder) -> None:
    with contextlib.suppress(RecorderError, Exception):
        thing.close()


async def _connect_fleet(
    config: FleetConfig, guard: LinkGuard | None, clock: Clock, apply_params: bool
) -> Fleet:
    """The fleet of `config` connected (on the ports `guard` holds, if given) and its
    telemetry flowing, by `clock`; the firmware parameter files written to it first if
    `apply_params` (a fresh mock has PX4's defaults, like a freshly flashed vehicle)."""
    fleet = await Fleet.connect(config, guard=guard, clock=clock)
    try:
        if apply_params:
            await apply_fleet(fleet)
        await fleet.wait_for_telemetry()
    except BaseException:
        _close_quietly(fleet)
        raise
    return fleet


async def _fly_vehicles(
    vehicles: Vehicles,
    apply_params: bool,
    plan: Plan,
    steps: tuple[ScriptStep, ...],
    config: RunnerConfig | None,
    listeners: Iterable[Listener],
    recorder: FlightRecorder | None,
) -> FlightResult:
    fleet = await _connect_fleet(vehicles.config, None, clock_at(vehicles.clock_path), apply_params)
    try:
        if vehicles.mock is not None:
            listeners = [mock_trigger_listener(vehicles.mock), *listeners]
        return await fly(fleet, plan, steps, config, listeners, recorder)
    finally:
        _close_quietly(fleet)


async def fly_mock(
    mock,
    fleet_config: FleetConfig,
    plan: Plan,
    steps: tuple[ScriptStep, ...],
    config: RunnerConfig | None = None,
    listeners: Iterable[Listener] = (),
    apply_params: bool = True,
    recorder: FlightRecorder | None = None,
) -> FlightResult:
    """Fly `steps` (:func:`~groundstation.mission.flight.fly`) against a running
    :class:`~groundstation.mock.process.MockProcess` standing in for `fleet_config`'s
    vehicles (its parameter files written to it unless not `apply_params`; its `at=STATE+s`
    faults following the mission's transitions)."""
    vehicles = on_mock(mock, fleet_config)
    return await _fly_vehicles(vehicles, apply_params, plan, steps, config, listeners, recorder)


async def fly_fleet(
    fleet_config: FleetConfig,
    plan: Plan,
    steps: tuple[ScriptStep, ...],
    config: RunnerConfig | None = None,
    listeners: Iterable[Listener] = (),
    recorder: FlightRecorder | None = None,
    clock_path: Path | str | None = None,
) -> FlightResult:
    """Fly `steps` with the fleet of `fleet_config` by the clock a simulator publishes at
    `clock_path` (default: the wall clock)."""
    vehicles = Vehicles(fleet_config, str(clock_path or ""))
    return await _fly_vehicles(vehicles, False, plan, steps, config, listeners, recorder)
