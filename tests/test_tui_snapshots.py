"""Snapshots of the GROUND, FOLLOW_TRAJ and SAFETY screens at a field laptop's 80×24 and
100×30 and a desk monitor's 160×48, drawn from fixed recorded records (no clock, no live
data), so any change in what the operator sees shows up as a diff."""

from __future__ import annotations

import pytest

from groundstation.mission.machine import State
from groundstation.operator.commands import Command
from groundstation.operator.gamepad import GamepadStatus
from groundstation.tui.app import GroundStationApp

from .tui_recorded import T0_MONO_S, RecordedLink

SIZES = {"80x24": (80, 24), "100x30": (100, 30), "160x48": (160, 48)}
PADS = {
    State.GROUND: GamepadStatus(False),
    State.FOLLOW_TRAJ: GamepadStatus(
        True, "Xbox Wireless Controller", 0, Command.NEXT, T0_MONO_S + 19.0
    ),
    State.SAFETY: GamepadStatus(False, last_command=None),
}


@pytest.mark.parametrize("size", SIZES)
@pytest.mark.parametrize(
    "phase", [State.GROUND, State.FOLLOW_TRAJ, State.SAFETY], ids=lambda s: s.value
)
def test_screen(snap_compare, phase, size):
    app = GroundStationApp(RecordedLink(phase, PADS[phase]))
    assert snap_compare(app, terminal_size=SIZES[size])
