"""The mission phases' common ground: what a phase is, what it is given, what it leaves.

A phase owns its state from its entry until the machine moves on: each control tick the
runner asks the current phase for its :class:`PhaseTick` (what it demands of the vehicles),
and a phase with work beside the ticks (arming and climbing, disarming once down) gives
it as :meth:`Phase.work`, a task the runner cancels when the machine leaves the phase.
The state machine's table (:mod:`groundstation.mission.machine`) stays the one authority on
transitions: a phase only reports progress through `PhaseContext.apply`. The phases
themselves live in :mod:`~groundstation.mission.takeoff`, :mod:`~groundstation.mission.tracking`
and :mod:`~groundstation.mission.landing`.
"""

from __future__ import annotations

import asyncio
import math
from collections.abc import Callable, Coroutine
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, NamedTuple

import numpy as np

from groundstation.clock import Clock
from groundstation.control import Command, VehicleSetpoints
from groundstation.fleet.config import Limits
from groundstation.fleet.snapshot import FleetSnapshot
from groundstation.mission.shaping import Demand, SetpointShaper
from groundstation.model import PayloadParams

if TYPE_CHECKING:
    from groundstation.fleet.fleet import Fleet
    from groundstation.mission.config import RunnerConfig
    from groundstation.mission.controllers import FlightControllers
    from groundstation.mission.publisher import Publisher
    from groundstation.mission.tasks import Tasks


class PhaseTick(NamedTuple):
    """One tick of a phase: its demand (None: send nothing), the controller's command and
    the plan's time (s) if a controller flies, and whether the phase's own course is done
    (FOLLOW_TRAJ: the plan's end reached)."""

    demand: Demand | None
    command: Command | None = None
    t_plan_s: float | None = None
    done: bool = False


@dataclass(frozen=True, eq=False)
class GroundPose:
    """Where the vehicles (n, 3) and the payload stood before take-off (NED m), its yaw."""

    vehicles_ned_m: np.ndarray
    payload_ned_m: np.ndarray
    yaw_rad: float


@dataclass(eq=False)
class Memory:
    """What one phase leaves the next: where the flight started and holds, what was last
    commanded and sent, and the vehicles no longer flown by the runner."""

    ground: GroundPose | None = None
    hold_point_ned_m: np.ndarray | None = None
    reference_ned_m: np.ndarray | None = None  # the last reference a plan's controller flew
    setpoints: VehicleSetpoints | None = None  # the last sent
    command: Command | None = None  # the last commanded: a new controller shapes on from it
    mission_origin_ned_m: np.ndarray | None = None  # the mission's frame in NED (m)
    arming: asyncio.Task | None = None  # the arm + OFFBOARD commands, once sent
    handed_over: set[int] = field(default_factory=set)  # cables in PX4's own Land
    unreachable: set[str] = field(default_factory=set)  # vehicles given up as lost
    # when this process was last seen stalled (a tick, or a phase's own loop, later than the
    # stall timeout): a link's silence counts only from then on, not the stall's own
    stalled_at_s: float = -math.inf


@dataclass(eq=False)
class PhaseContext:
    """Everything a phase works with: the fleet, the session's configuration, the shaping
    pipeline, the controllers, where to say things, where to run tasks, how to feed the
    machine an event (`apply(event, source, kind, reason="", conditions=None, pressed_s=None)`),
    and the flight's memory. The controllers are built when the runner starts (None before)."""

    fleet: Fleet
    config: RunnerConfig
    shaper: SetpointShaper
    controllers: FlightControllers | None
    bus: Publisher
    tasks: Tasks
    apply: Callable[..., object]
    memory: Memory

    @property
    def clock(self) -> Clock:
        return self.fleet.clock

    @property
    def limits(self) -> Limits:
        return self.fleet.config.limits

    @property
    def params(self) -> PayloadParams:
        return self.fleet.config.model

    @property
    def period_s(self) -> float:
        return 1.0 / self.config.rate_hz


class Phase:
    """A phase that sends nothing (this base class: on the ground, disarming, killed)."""

    def __init__(self, ctx: PhaseContext) -> None:
        self.ctx = ctx

    def tick(self, now_s: float, snap: FleetSnapshot) -> PhaseTick:
        return PhaseTick(None)

    def work(self) -> Coroutine | None:
        """The phase's work beside the ticks (None: none), run from its entry."""
        return None
