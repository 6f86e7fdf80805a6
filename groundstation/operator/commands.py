"""The operator's command vocabulary, the same whether from gamepad, keyboard or script.

Most commands are mission events; NEXT advances to the natural next state. The picker
commands only move a selection: on the ground the plan to fly, in the air the waypoint GOTO
re-plans to.
"""

from __future__ import annotations

from enum import Enum

from groundstation.mission.machine import Event, State


class Command(Enum):
    NEXT = "NEXT"
    TAKE_OFF = "TAKE_OFF"
    FOLLOW = "FOLLOW"
    HOLD = "HOLD"
    LAND = "LAND"
    SAFETY = "SAFETY"
    KILL = "KILL"
    GOTO = "GOTO"
    PLAN_PREV = "PLAN_PREV"
    PLAN_NEXT = "PLAN_NEXT"

    @classmethod
    def parse(cls, name: str, where: str) -> Command:
        try:
            return cls(name.upper())
        except ValueError:
            allowed = ", ".join(c.value for c in cls)
            raise ValueError(f"{where}: unknown command {name!r}; allowed {allowed}") from None


_NEXT_BY_STATE = {State.GROUND: Event.TAKE_OFF, State.HOVER: Event.FOLLOW}


def mission_event(command: Command, state: State) -> Event | None:
    """The mission event a command means in `state`; None for a UI-only command or a NEXT
    that has no next state here (taking off, following, landing, SAFETY)."""
    if command is Command.NEXT:
        return _NEXT_BY_STATE.get(state)
    if command in (Command.PLAN_PREV, Command.PLAN_NEXT):
        return None
    return Event[command.value]
