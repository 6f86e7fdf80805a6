"""The gamepad wired to a flight session: its commands go to the runner, its loss is an alarm.

The pad lives in the UI process (pygame); its thread calls back here and the
:class:`FlightLink` sends everything on to the flight side's runner. A reader silent for the
fleet file's `limits.gamepad_timeout_s` counts as a lost pad. A reconnected pad (or a reader
polling again) is only reported: it sends nothing until pressed.
"""

from __future__ import annotations

from groundstation.operator.gamepad import GamepadThread
from groundstation.operator.mapping import GamepadMapping
from groundstation.tui.link import FlightLink


def start_gamepad(link: FlightLink, mapping: GamepadMapping) -> GamepadThread:
    """Start a pad thread feeding `link`; the app shows its status."""

    def on_connection(connected: bool, name: str) -> None:
        if connected:
            link.note("gamepad", f"gamepad {name} connected (nothing resumes by itself)")
        else:
            link.gamepad_lost(name)

    thread = GamepadThread(
        mapping,
        lambda command, pressed_s: link.command(command, "gamepad", pressed_s),
        on_connection,
        timeout_s=link.fleet_config.limits.gamepad_timeout_s,
    )
    link.gamepad = thread
    thread.start()
    return thread
