"""The keyboard's operator commands: one key per command, the same vocabulary as the pad."""

from __future__ import annotations

from groundstation.operator.commands import Command

# key → (command, what the footer says). KILL opens a confirmation prompt first.
KEYS: dict[str, tuple[Command, str]] = {
    "n": (Command.NEXT, "next"),
    "t": (Command.TAKE_OFF, "take off"),
    "f": (Command.FOLLOW, "follow"),
    "h": (Command.HOLD, "hold"),
    "l": (Command.LAND, "land"),
    "s": (Command.SAFETY, "SAFETY"),
    "k": (Command.KILL, "kill…"),
    "g": (Command.GOTO, "goto"),
    "up": (Command.PLAN_PREV, "pick ↑"),
    "down": (Command.PLAN_NEXT, "pick ↓"),
}


def key_for(command: Command) -> str:
    return next(k for k, (c, _) in KEYS.items() if c is command)
