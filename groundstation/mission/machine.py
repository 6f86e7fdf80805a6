"""The mission state machine (paper §V.B plus SAFETY), a pure transition table with guards.

Every (state, event) pair has exactly one row in :data:`TABLE`; :func:`step` looks the pair
up, applies its guard and returns an :class:`Outcome`: *stay* (accepted, nothing changes),
*move* (to another state, with the action the runner performs on entry) or *refuse* (an
operator command that is not allowed now, with the reason to show). One stay carries an
action: GOTO in HOVER re-plans while the vehicles keep hovering; the re-plan is flown by the
next FOLLOW. Nothing here does I/O
or reads a clock: time comes in with the event.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace
from enum import Enum

KILL_CONFIRM_WINDOW_S = 3.0


class State(Enum):
    GROUND = "GROUND"
    TAKE_OFF = "TAKE_OFF"
    HOVER = "HOVER"
    FOLLOW_TRAJ = "FOLLOW_TRAJ"
    LANDING = "LANDING"
    SAFETY = "SAFETY"


AIRBORNE = frozenset({State.TAKE_OFF, State.HOVER, State.FOLLOW_TRAJ, State.LANDING})


class EventKind(Enum):
    COMMAND = "command"  # from the operator: gamepad, keyboard or script, the same set
    PROGRESS = "progress"  # from the runner: a phase finished or failed
    ALARM = "alarm"  # from a monitor: SAFETY while airborne
    WARNING = "warning"  # from a monitor: shown to the operator, nothing moves by itself


class Event(Enum):
    """Everything that can happen to the mission; `kind` says who sends it."""

    TAKE_OFF = ("TAKE_OFF", EventKind.COMMAND)
    FOLLOW = ("FOLLOW", EventKind.COMMAND)
    HOLD = ("HOLD", EventKind.COMMAND)
    LAND = ("LAND", EventKind.COMMAND)
    SAFETY = ("SAFETY", EventKind.COMMAND)
    KILL = ("KILL", EventKind.COMMAND)
    GOTO = ("GOTO", EventKind.COMMAND)  # re-plan from the measured state to a waypoint
    LIFTED = ("LIFTED", EventKind.PROGRESS)
    TRAJECTORY_DONE = ("TRAJECTORY_DONE", EventKind.PROGRESS)
    LANDED = ("LANDED", EventKind.PROGRESS)
    ARM_FAILED = ("ARM_FAILED", EventKind.PROGRESS)
    LINK_LOST = ("LINK_LOST", EventKind.ALARM)
    GAMEPAD_LOST = ("GAMEPAD_LOST", EventKind.ALARM)
    BATTERY_CRITICAL = ("BATTERY_CRITICAL", EventKind.ALARM)
    TENSION_OUT_OF_BOUNDS = ("TENSION_OUT_OF_BOUNDS", EventKind.ALARM)
    SECTOR_OUT_OF_BOUNDS = ("SECTOR_OUT_OF_BOUNDS", EventKind.ALARM)
    TRACKING_ERROR = ("TRACKING_ERROR", EventKind.ALARM)
    PAYLOAD_STALE = ("PAYLOAD_STALE", EventKind.ALARM)
    RUNNER_STALLED = ("RUNNER_STALLED", EventKind.ALARM)
    # a second source on a fleet port: its datagrams never reach the runner
    FOREIGN_SOURCE = ("FOREIGN_SOURCE", EventKind.WARNING)
    RECORDER_FAILED = ("RECORDER_FAILED", EventKind.WARNING)  # the flight log stopped

    def __init__(self, label: str, kind: EventKind) -> None:
        self.label = label
        self.kind = kind


COMMANDS = tuple(e for e in Event if e.kind is EventKind.COMMAND)
ALARMS = tuple(e for e in Event if e.kind is EventKind.ALARM)
WARNINGS = tuple(e for e in Event if e.kind is EventKind.WARNING)


class Action(Enum):
    """What the runner does on entering a state (or on a kill)."""

    NONE = "none"
    ARM_AND_CLIMB = "arm_and_climb"  # arm every vehicle, offboard, take-off formation, lift 0.5 m
    HOLD_HERE = "hold_here"  # hold the formation where the payload is
    START_TRAJECTORY = "start_trajectory"
    DESCEND = "descend"  # descend together, land, disarm
    SAFETY_HOLD_THEN_DESCEND = "safety_hold_then_descend"
    DISARM = "disarm"  # arming refused by one: disarm everyone now
    KILL_ALL = "kill_all"  # force-disarm every vehicle
    REPLAN = "replan"  # (staying in HOVER) plan from the measured state to the GOTO waypoint
    END = "end"  # on the ground and disarmed


class Verdict(Enum):
    STAY = "stay"
    MOVE = "move"
    REFUSE = "refuse"


@dataclass(frozen=True)
class Conditions:
    """Facts the guards read, gathered by the runner at the event's time: the preflight's
    verdict, and why a GOTO or a FOLLOW cannot be done now ("" = it can; e.g. the re-planner
    is still starting, a re-plan is under way, the payload has left a re-plan's start)."""

    preflight_ok: bool = True
    preflight_reason: str = ""
    goto_refusal: str = ""
    follow_refusal: str = ""


@dataclass(frozen=True)
class Machine:
    """The machine's whole state: where it is and whether a kill awaits confirmation."""

    state: State = State.GROUND
    kill_requested_s: float | None = None


@dataclass(frozen=True)
class Outcome:
    """The result of one event: the verdict, the new state, the entry action and why."""

    event: Event
    verdict: Verdict
    before: State
    after: State
    action: Action = Action.NONE
    reason: str = ""

    @property
    def moved(self) -> bool:
        return self.verdict is Verdict.MOVE

    @property
    def refused(self) -> bool:
        return self.verdict is Verdict.REFUSE

    def describe(self, source: str, detail: str = "") -> str:
        """ "EVENT from source: verdict[ → state][ (reason)][: detail]", as the event log says."""
        text = f"{self.event.label} from {source}: {self.verdict.value}"
        text += f" → {self.after.value}" if self.moved else ""
        text += f" ({self.reason})" if self.reason else ""
        return text + (f": {detail}" if detail else "")


@dataclass(frozen=True)
class Rule:
    """One row: the target (None = stay), the entry action, an optional guard, the reason.

    A guard returns "" to allow or a reason to refuse; `refuse` rows always refuse.
    """

    to: State | None = None
    action: Action = Action.NONE
    reason: str = ""
    refuse: bool = False
    guard: Callable[[Conditions], str] | None = None


def _preflight(c: Conditions) -> str:
    return "" if c.preflight_ok else f"preflight failed: {c.preflight_reason}"


def _goto(c: Conditions) -> str:
    return c.goto_refusal


def _follow(c: Conditions) -> str:
    return c.follow_refusal


def _stay(reason: str) -> Rule:
    return Rule(reason=reason)


def _refuse(reason: str) -> Rule:
    return Rule(reason=reason, refuse=True)


def _to(state: State, action: Action, reason: str = "") -> Rule:
    return Rule(to=state, action=action, reason=reason)


_SAFETY = _to(State.SAFETY, Action.SAFETY_HOLD_THEN_DESCEND)


_G, _T, _H, _F, _L, _S = State  # GROUND, TAKE_OFF, HOVER, FOLLOW_TRAJ, LANDING, SAFETY


def _alarm_rows() -> dict[tuple[State, Event], Rule]:
    """Alarms: SAFETY while airborne; warnings and a failed recorder change nothing."""
    table: dict[tuple[State, Event], Rule] = {}
    for alarm in ALARMS:
        table[_G, alarm] = _stay("on the ground: nothing to save; preflight re-checks")
        for airborne in AIRBORNE:
            table[airborne, alarm] = _SAFETY
        table[_S, alarm] = _stay("already in SAFETY")
    for warning in WARNINGS:
        for state in State:
            table[state, warning] = _stay("for the operator to judge; SAFETY is one command away")
    for state in State:  # an unrecorded flight is still flyable: SAFETY is the operator's call
        table[state, Event.RECORDER_FAILED] = _stay("the flight goes on unrecorded")
    return table


def _on_the_ground_rows() -> dict[tuple[State, Event], Rule]:
    """GROUND and TAKE_OFF."""
    return {
        # GROUND
        (_G, Event.TAKE_OFF): Rule(to=_T, action=Action.ARM_AND_CLIMB, guard=_preflight),
        (_G, Event.FOLLOW): _refuse("on the ground: take off first"),
        (_G, Event.HOLD): _refuse("on the ground: take off first"),
        (_G, Event.GOTO): _refuse("on the ground: take off first"),
        (_G, Event.LAND): _stay("already on the ground"),
        (_G, Event.SAFETY): _stay("on the ground and disarmed"),
        (_G, Event.LIFTED): _stay("not taking off"),
        (_G, Event.TRAJECTORY_DONE): _stay("no trajectory running"),
        (_G, Event.LANDED): _stay("already on the ground"),
        (_G, Event.ARM_FAILED): _stay("not arming"),
        # TAKE_OFF
        (_T, Event.TAKE_OFF): _stay("already taking off"),
        (_T, Event.FOLLOW): _refuse("taking off: wait for HOVER"),
        (_T, Event.HOLD): _to(_H, Action.HOLD_HERE, "take-off stopped by the operator"),
        (_T, Event.GOTO): _refuse("taking off: wait for HOVER"),
        (_T, Event.LAND): _to(_L, Action.DESCEND, "take-off aborted"),
        (_T, Event.SAFETY): _SAFETY,
        (_T, Event.LIFTED): _to(_H, Action.HOLD_HERE),
        (_T, Event.TRAJECTORY_DONE): _stay("no trajectory running"),
        (_T, Event.LANDED): _to(_G, Action.END, "on the ground before lift-off"),
        (_T, Event.ARM_FAILED): _to(_G, Action.DISARM, "arming refused"),
    }


def _tracking_rows() -> dict[tuple[State, Event], Rule]:
    """HOVER and FOLLOW_TRAJ."""
    return {
        # HOVER
        (_H, Event.TAKE_OFF): _stay("already airborne"),
        (_H, Event.FOLLOW): Rule(to=_F, action=Action.START_TRAJECTORY, guard=_follow),
        (_H, Event.HOLD): _stay("already holding"),
        (_H, Event.GOTO): Rule(action=Action.REPLAN, reason="re-planning from here", guard=_goto),
        (_H, Event.LAND): _to(_L, Action.DESCEND),
        (_H, Event.SAFETY): _SAFETY,
        (_H, Event.LIFTED): _stay("already hovering"),
        (_H, Event.TRAJECTORY_DONE): _stay("no trajectory running"),
        (_H, Event.LANDED): _stay("hovering: a landing is commanded with LAND"),
        (_H, Event.ARM_FAILED): _stay("already armed"),
        # FOLLOW_TRAJ
        (_F, Event.TAKE_OFF): _stay("already airborne"),
        (_F, Event.FOLLOW): _stay("already following the plan"),
        (_F, Event.HOLD): _to(_H, Action.HOLD_HERE, "trajectory stopped by the operator"),
        (_F, Event.GOTO): _refuse("following the plan: HOLD first"),
        (_F, Event.LAND): _refuse("following the plan: HOLD first, or SAFETY"),
        (_F, Event.SAFETY): _SAFETY,
        (_F, Event.LIFTED): _stay("already airborne"),
        (_F, Event.TRAJECTORY_DONE): _to(_H, Action.HOLD_HERE, "plan finished"),
        (_F, Event.LANDED): _stay("following the plan: landing is not detected in flight"),
        (_F, Event.ARM_FAILED): _stay("already armed"),
    }


def _descending_rows() -> dict[tuple[State, Event], Rule]:
    """LANDING and SAFETY."""
    return {
        # LANDING
        (_L, Event.TAKE_OFF): _refuse("landing: wait for GROUND"),
        (_L, Event.FOLLOW): _refuse("landing: wait for GROUND"),
        (_L, Event.HOLD): _to(_H, Action.HOLD_HERE, "landing stopped by the operator"),
        (_L, Event.GOTO): _refuse("landing: HOLD first"),
        (_L, Event.LAND): _stay("already landing"),
        (_L, Event.SAFETY): _SAFETY,
        (_L, Event.LIFTED): _stay("landing"),
        (_L, Event.TRAJECTORY_DONE): _stay("no trajectory running"),
        (_L, Event.LANDED): _to(_G, Action.END),
        (_L, Event.ARM_FAILED): _stay("already armed"),
        # SAFETY: only the ground (or a kill) ends it
        (_S, Event.TAKE_OFF): _refuse("SAFETY: descending, wait for GROUND"),
        (_S, Event.FOLLOW): _refuse("SAFETY: descending, wait for GROUND"),
        (_S, Event.HOLD): _refuse("SAFETY: descending, wait for GROUND"),
        (_S, Event.GOTO): _refuse("SAFETY: descending, wait for GROUND"),
        (_S, Event.LAND): _stay("SAFETY is already descending"),
        (_S, Event.SAFETY): _stay("already in SAFETY"),
        (_S, Event.LIFTED): _stay("SAFETY"),
        (_S, Event.TRAJECTORY_DONE): _stay("SAFETY"),
        (_S, Event.LANDED): _to(_G, Action.END, "landed in SAFETY"),
        (_S, Event.ARM_FAILED): _stay("SAFETY"),
    }


def _build_table() -> dict[tuple[State, Event], Rule]:
    return _alarm_rows() | _on_the_ground_rows() | _tracking_rows() | _descending_rows()


TABLE: dict[tuple[State, Event], Rule] = _build_table()


def step(
    machine: Machine, event: Event, now_s: float, conditions: Conditions = Conditions()
) -> tuple[Machine, Outcome]:
    """Apply one event at monotonic time `now_s`; returns the new machine and the outcome.

    KILL is the same in every state and needs confirming: the first KILL only asks, a second
    within :data:`KILL_CONFIRM_WINDOW_S` force-disarms every vehicle and ends on the GROUND.
    """
    before = machine.state
    if event is Event.KILL:
        pending = machine.kill_requested_s
        if pending is not None and 0.0 <= now_s - pending <= KILL_CONFIRM_WINDOW_S:
            out = Outcome(
                event, Verdict.MOVE, before, State.GROUND, Action.KILL_ALL, "kill confirmed"
            )
            return Machine(State.GROUND), out
        reason = f"kill requested: send KILL again within {KILL_CONFIRM_WINDOW_S:g} s to confirm"
        return replace(machine, kill_requested_s=now_s), Outcome(
            event, Verdict.STAY, before, before, Action.NONE, reason
        )
    rule = TABLE[before, event]
    refusal = rule.reason if rule.refuse else (rule.guard(conditions) if rule.guard else "")
    if refusal:
        return machine, Outcome(event, Verdict.REFUSE, before, before, Action.NONE, refusal)
    if rule.to is None:  # a stay; GOTO's stays with an action (REPLAN)
        return machine, Outcome(event, Verdict.STAY, before, before, rule.action, rule.reason)
    after = Machine(rule.to, machine.kill_requested_s)
    return after, Outcome(event, Verdict.MOVE, before, rule.to, rule.action, rule.reason)
