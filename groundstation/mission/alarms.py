"""Which monitors run at each tick, and which of their alarms are new (edge-triggered: an
alarm still firing at the next check is not raised again)."""

from __future__ import annotations

import time
from collections.abc import Callable

from groundstation.control import Command
from groundstation.fleet.config import Limits
from groundstation.fleet.snapshot import FleetSnapshot
from groundstation.flightlog.recorder import FlightRecorder
from groundstation.mission import monitors
from groundstation.mission.machine import Event
from groundstation.model import PayloadParams


def snapshot_alarms(
    snap: FleetSnapshot,
    limits: Limits,
    recorder: FlightRecorder | None,
    tick: int,
    late_s: float,
) -> list[monitors.Alarm]:
    """The alarms of one tick's snapshot: links, payload, batteries, foreign sources, the
    recorder, and tick `tick` itself if it came more than the stall timeout `late_s`."""
    alarms = monitors.link_alarms(snap, limits)
    alarms += monitors.payload_alarms(snap, limits)
    alarms += monitors.battery_alarms(snap, limits)
    alarms += monitors.source_alarms(snap)
    if recorder is not None:  # RECORDER_FAILED: once, since a writer never recovers
        # the recorder's writer thread times its failure on the wall clock
        alarms += monitors.recorder_alarms(recorder, time.monotonic())
    if late_s > limits.stall_timeout_s:
        text = f"control tick {1000 * late_s:.0f} ms late"
        alarms.append(monitors.Alarm(Event.RUNNER_STALLED, f"stall:{tick}", text))
    return alarms


def command_alarms(
    cmd: Command | None, params: PayloadParams, limits: Limits, tracking: bool
) -> list[monitors.Alarm]:
    """The alarms of a phase's command (none without one): tensions, sectors and, while
    `tracking`, the payload's error."""
    return [] if cmd is None else monitors.command_alarms(cmd, params, limits, tracking)


class AlarmEdges:
    """The alarms firing at each group's last check; `raise_alarm(alarm)` applies one and
    says whether the machine moved."""

    def __init__(self, raise_alarm: Callable[[monitors.Alarm], bool]) -> None:
        self._raise_alarm = raise_alarm
        self._firing: dict[str, set[str]] = {}  # by group: "snapshot", "command"

    def apply_new(self, alarms: list[monitors.Alarm], group: str) -> bool:
        """Apply each alarm of `group` not firing at its last check; True if the machine moved."""
        moved = False
        firing = self._firing.get(group, set())
        for a in alarms:
            if a.key not in firing:
                moved |= self._raise_alarm(a)
        self._firing[group] = {a.key for a in alarms}
        return moved
