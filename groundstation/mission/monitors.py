"""Safety monitors: pure checks of one tick's snapshot and command, each naming its reason,
and of the flight recorder.

The runner turns every alarm into a mission event; the state machine decides what it means
in the current state (SAFETY while airborne, nothing on the ground; a failed recorder
changes nothing but is told to the operator).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from groundstation import px4
from groundstation.control.command import Command
from groundstation.fleet.config import Limits
from groundstation.fleet.snapshot import FleetSnapshot
from groundstation.flightlog.recorder import FlightRecorder
from groundstation.mission.machine import Event
from groundstation.model import PayloadParams


@dataclass(frozen=True)
class Alarm:
    """One monitor firing: the event it raises, a stable key (for edge detection), why."""

    event: Event
    key: str
    reason: str


def link_alarms(snap: FleetSnapshot, limits: Limits) -> list[Alarm]:
    return [
        Alarm(
            Event.LINK_LOST,
            f"link:{v.system_id}",
            f"vehicle{v.cable} (system {v.system_id}) silent for {v.heard_age_s:.2f} s "
            f"> {limits.link_timeout_s:g} s",
        )
        for v in snap.vehicles
        if not v.link_alive
    ]


def source_alarms(snap: FleetSnapshot) -> list[Alarm]:
    """A second sender on a fleet port (its datagrams are dropped: the runner never sees
    them), once per slot and source."""
    return [
        Alarm(Event.FOREIGN_SOURCE, f"source:{f.slot}:{f.address}", f.describe())
        for f in snap.foreign_sources
    ]


def payload_alarms(snap: FleetSnapshot, limits: Limits) -> list[Alarm]:
    age = snap.payload.age_s
    if age > limits.payload_stale_s or not np.all(np.isfinite(snap.payload.state)):
        return [
            Alarm(
                Event.PAYLOAD_STALE,
                "payload",
                f"payload estimate {age:.2f} s old > {limits.payload_stale_s:g} s",
            )
        ]
    return []


def battery_alarms(snap: FleetSnapshot, limits: Limits) -> list[Alarm]:
    return [
        Alarm(
            Event.BATTERY_CRITICAL,
            f"battery:{v.system_id}",
            f"vehicle{v.cable} battery {100 * v.battery_remaining_frac:.0f} % "
            f"< {100 * limits.battery_critical_frac:.0f} %",
        )
        for v in snap.vehicles
        if px4.battery_below(v.battery_remaining_frac, limits.battery_critical_frac)
    ]


def command_alarms(
    cmd: Command, params: PayloadParams, limits: Limits, tracking: bool
) -> list[Alarm]:
    """Commanded tensions in [0, T_max], sector angles inside their sectors (± margin), and
    (with `tracking`) the payload position error within its bound."""
    out = []
    tension = cmd.tensions_n
    bad_t = ~np.isfinite(tension) | (tension < 0) | (tension > params.tension_max_n)
    for i in np.flatnonzero(bad_t):
        out.append(
            Alarm(
                Event.TENSION_OUT_OF_BOUNDS,
                f"tension:{i + 1}",
                f"cable {i + 1} commanded {tension[i]:.2f} N outside "
                f"[0, {params.tension_max_n:g}] N",
            )
        )
    lo, hi = params.sector_bounds_rad()
    margin = math.radians(limits.sector_margin_deg)
    beta = cmd.betas_rad
    bad_b = ~np.isfinite(beta) | (beta < lo - margin) | (beta > hi + margin)
    for i in np.flatnonzero(bad_b):
        out.append(
            Alarm(
                Event.SECTOR_OUT_OF_BOUNDS,
                f"sector:{i + 1}",
                f"cable {i + 1} sector angle {math.degrees(beta[i]):.1f}° outside "
                f"[{math.degrees(lo[i]):.1f}, {math.degrees(hi[i]):.1f}]° "
                f"± {limits.sector_margin_deg:g}°",
            )
        )
    err = cmd.position_error_m
    if tracking and not err <= limits.tracking_error_max_m:
        out.append(
            Alarm(
                Event.TRACKING_ERROR,
                "tracking",
                f"payload {err:.2f} m from its reference > {limits.tracking_error_max_m:g} m",
            )
        )
    return out


def recorder_alarms(recorder: FlightRecorder, now_s: float) -> list[Alarm]:
    """The recorder's writer failed (disk full, file gone): the log stopped, naming it, the
    OS error, and how long ago (`now_s` on the wall's monotonic clock, as the writer's)."""
    error = recorder.error
    if error is None:
        return []
    return [
        Alarm(
            Event.RECORDER_FAILED,
            "recorder",
            f"flight log {recorder.path} stopped {now_s - recorder.failed_s:.2f} s ago: {error}",
        )
    ]
