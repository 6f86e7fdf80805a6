"""Snapshots of the GROUND, FOLLOW_TRAJ and SAFETY screens, drawn from fixed recorded records
(no clock, no live data), so any change in what the operator sees shows up as a diff."""

from __future__ import annotations

from groundstation.mission.machine import State
from groundstation.operator.commands import Command
from groundstation.operator.gamepad import GamepadStatus
from groundstation.tui.app import GroundStationApp

from .tui_recorded import T0_MONO_S, RecordedLink

SIZE = (150, 50)
PAD = GamepadStatus(True, "Xbox Wireless Controller", 0, Command.NEXT, T0_MONO_S + 19.0)


def test_ground_screen(snap_compare):
    assert snap_compare(GroundStationApp(RecordedLink(State.GROUND)), terminal_size=SIZE)


def test_follow_traj_screen(snap_compare):
    app = GroundStationApp(RecordedLink(State.FOLLOW_TRAJ, PAD))
    assert snap_compare(app, terminal_size=SIZE)


def test_safety_screen(snap_compare):
    app = GroundStationApp(RecordedLink(State.SAFETY, GamepadStatus(False, last_command=None)))
    assert snap_compare(app, terminal_size=SIZE)
