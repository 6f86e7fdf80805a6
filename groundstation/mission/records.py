"""What the runner publishes: one :class:`TickRecord` per control tick and a
:class:`MissionEvent` for everything that happens between ticks. Both are immutable; a
listener (recorder, TUI) gets every one, in order, on the runner's event loop, and must
return quickly (copy and queue, never block).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from enum import Enum

from groundstation.control.command import Command
from groundstation.control.kinematics import VehicleSetpoints
from groundstation.fleet.snapshot import FleetSnapshot
from groundstation.mission.machine import Outcome, State


class EventKind(Enum):
    TRANSITION = "transition"  # the machine moved (outcome set)
    COMMAND = "command"  # an operator command and what became of it (outcome set)
    ALARM = "alarm"  # a monitor fired (outcome set)
    PREFLIGHT = "preflight"  # one preflight check (ok, text)
    ACTION = "action"  # arming, offboard, disarm, kill: what was done and how it went
    INFO = "info"


@dataclass(frozen=True)
class MissionEvent:
    """Something that happened, at monotonic time `t_mono_s` / UTC `t_utc_ns`."""

    t_mono_s: float
    t_utc_ns: int
    kind: EventKind
    state: State
    text: str
    ok: bool = True
    source: str = "runner"
    outcome: Outcome | None = None


@dataclass(frozen=True, eq=False)
class TickRecord:
    """One control tick: the telemetry it used, the command and the setpoints it sent.

    `scheduled_s` is the tick's slot on the drift-free schedule, `late_s` how late it ran;
    `setpoints` is None when nothing was streamed, `command` None outside controller phases.
    """

    index: int
    scheduled_s: float
    late_s: float
    state: State
    snapshot: FleetSnapshot
    setpoints: VehicleSetpoints | None
    command: Command | None
    plan_time_s: float | None


Listener = Callable[[TickRecord | MissionEvent], None]
