"""What a flight flies against, and starting it: the mock, PX4 SITL on SIH or on the
multilift physics, a mock already running, or the fleet file's own vehicles.

A target is a small picklable request (it travels to the UI's flight side);
:func:`start_vehicles` turns it into :class:`Vehicles`: the fleet to connect to, the clock
to fly by and the mock's fault trigger, with whatever it started stopped when the caller's
stack closes.
"""

from __future__ import annotations

import asyncio
import contextlib
from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Protocol

from groundstation.fleet.config import FleetConfig, Frames, with_urls
from groundstation.mission.records import EventKind, Listener, MissionEvent


@dataclass(frozen=True)
class MockTarget:
    """A running mock, as a flight reaches it: its MAVLink URLs (vehicles, then the payload),
    its control port (for `at=STATE+s` faults) and its vehicles' local origins (`own` or
    `shared`, see `groundstation mock --local-origins`)."""

    urls: tuple[str, ...]
    control_port: int
    local_origins: str = "own"
    clock_path: str = ""  # its published simulated time ("": the wall clock)

    @classmethod
    def of(cls, mock) -> MockTarget:
        """From a started :class:`~groundstation.mock.process.MockProcess`."""
        return cls(
            tuple(mock.ports.urls()),
            int(mock.ready["control_port"]),
            str(mock.ready.get("local_origins", "own")),
            str(mock.clock_path),
        )


@dataclass(frozen=True)
class MockRequest:
    """A mock to start for the flight and stop after it (`fly --mock`), with the mock's
    `--fault` specs (`at=STATE+s` allowed), and with the fleet's payload or (not `payload`)
    its vehicles alone."""

    faults: tuple[str, ...] = ()
    payload: bool = True


@dataclass(frozen=True)
class SitlRequest:
    """PX4 SITL vehicles to start for the flight and stop after it (`fly --sitl`), standing
    in for the fleet file's vehicles: `px4_dir` ("" = $GROUNDSTATION_PX4), where they spawn
    (`formation` or `same`), how they navigate (`mocap` or `gps`), on what physics (`sih` or
    `multilift`), where their working folders are kept (None: a temporary one), and whether
    the multilift physics hangs the payload on their cables."""

    px4_dir: str = ""
    spawn: str = "formation"
    navigation: str = "mocap"
    physics: str = "sih"
    run_dir: str | None = None
    cables: bool = True


Target = MockTarget | MockRequest | SitlRequest | None  # None: the fleet file's vehicles


class Narrator(Protocol):
    """How a front end tells its operator that vehicles are being started."""

    def mock_starting(self, faults: tuple[str, ...]) -> None: ...
    def sitl_starting(self, vehicles: int, spawn: str, run_dir: Path) -> None: ...
    def sitl_up(self, fleet_path: Path) -> None: ...


class FaultTrigger(Protocol):
    """A mock's control channel, as far as a flight uses it."""

    def trigger_state(self, state: str) -> int: ...


@dataclass(frozen=True)
class Vehicles:
    """A target's vehicles, running: the fleet to connect to (on a mock's ports and in its
    frames), the simulator's published time to fly by ("": the wall clock), a mock's fault
    trigger (its firmware parameter files are written to it at connect), and PX4's own logs
    to copy after the flight (`collect_ulogs(dir) → files`), if there are any."""

    config: FleetConfig
    clock_path: str = ""
    mock: FaultTrigger | None = None
    collect_ulogs: Callable[[Path], list] | None = None


def fleet_on_mock(fleet_config: FleetConfig, urls: list[str], local_origins: str) -> FleetConfig:
    """`fleet_config`'s vehicles as a running mock stands in for them: on its `urls`
    (vehicles, then the payload), in its frames (`local_origins` "own": each vehicle's own
    origin, as on PX4 with GPS; "shared": one frame, as with motion capture)."""
    config = with_urls(fleet_config, list(urls[:-1]), urls[-1])
    return replace(config, frames=Frames("gps" if local_origins == "own" else "shared"))


def start_vehicles(
    target: Target, fleet_config: FleetConfig, owned: contextlib.ExitStack, say: Narrator
) -> Vehicles:
    """Start what `target` asks for, standing in for `fleet_config`'s vehicles (blocking:
    seconds for the mock, up to minutes for PX4); it stops when `owned` closes. RuntimeError
    or OSError if it does not come up, Px4Error without a PX4 build."""
    if isinstance(target, MockRequest):
        from groundstation.mock.process import MockProcess

        say.mock_starting(target.faults)
        mock = owned.enter_context(
            MockProcess.for_fleet(fleet_config, list(target.faults), target.payload)
        )
        return on_mock(mock, fleet_config)
    if isinstance(target, SitlRequest):
        from groundstation.sitl.fleet import SitlFleet
        from groundstation.sitl.px4 import Px4Build

        sitl = SitlFleet(
            Px4Build.find(target.px4_dir or None),
            fleet_config,
            target.spawn,
            target.run_dir,
            navigation=target.navigation,
            physics=target.physics,
            cables=target.cables,
        )
        say.sitl_starting(len(fleet_config.vehicles), target.spawn, sitl.run_dir)
        owned.callback(sitl.stop)
        sitl.start()
        say.sitl_up(sitl.fleet_path)
        return Vehicles(sitl.config, str(sitl.clock_path or ""), None, sitl.collect_ulogs)
    if isinstance(target, MockTarget):
        config = fleet_on_mock(fleet_config, list(target.urls), target.local_origins)
        return Vehicles(config, target.clock_path, owned.enter_context(MockControl(target)))
    return Vehicles(fleet_config)


def on_mock(mock, fleet_config: FleetConfig) -> Vehicles:
    """The vehicles of a running :class:`~groundstation.mock.process.MockProcess` standing
    in for `fleet_config`'s, its faults triggered through its own control channel."""
    urls, origins = mock.ports.urls(), mock.ready.get("local_origins", "own")
    return Vehicles(fleet_on_mock(fleet_config, urls, origins), str(mock.clock_path), mock)


class MockControl:
    """A running mock's control channel from this process (`trigger_state` only)."""

    def __init__(self, target: MockTarget) -> None:
        from groundstation.mock.control import ControlClient

        self._client = ControlClient("127.0.0.1", target.control_port)

    def trigger_state(self, state: str) -> int:
        return int(self._client.request(cmd="trigger_state", state=state)["armed"])

    def close(self) -> None:
        self._client.close()

    def __enter__(self) -> MockControl:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def mock_trigger_listener(mock: FaultTrigger) -> Listener:
    """Arm the mock's `at=STATE+s` faults when the mission enters STATE (off the loop)."""

    def listener(record) -> None:
        if isinstance(record, MissionEvent) and record.kind is EventKind.TRANSITION:
            state = record.outcome.after.value
            loop = asyncio.get_running_loop()
            loop.run_in_executor(None, mock.trigger_state, state)

    return listener
