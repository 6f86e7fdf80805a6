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
    PLAN = "plan"  # FOLLOW started flying a plan: the loaded one or a re-plan (plan set)
    INFO = "info"


@dataclass(frozen=True)
class FlownPlan:
    """A plan FOLLOW started to fly, placed with the mission's frame at `origin_ned_m`.

    `label` names it in the log and the report ("plan hardware", "re-plan to C"); a re-plan
    has the measured payload state it was planned from (`start_state_ned`, NED / body, as
    the payload's 12 states); `first_reference_ned` is the plan's first state placed at the
    origin, `handover_gap_m` how far the payload was from it when FOLLOW took over."""

    label: str
    replanned: bool
    to: str
    origin_ned_m: tuple[float, float, float]
    duration_s: float
    summary: tuple[tuple[str, float], ...]
    first_reference_ned: tuple[float, ...]
    handover_gap_m: float
    start_state_ned: tuple[float, ...] | None = None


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
    plan: FlownPlan | None = None  # kind PLAN only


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
