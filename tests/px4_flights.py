"""Flights against real PX4 SITL for the `px4` tests: fly one, and read what it showed.

:func:`fly_sitl` starts PX4 SITL vehicles with the virtual payload (:class:`SitlFleet`),
flies a script with the flight software as `groundstation fly --headless` does, records the
MCAP log, and keeps PX4's own output, where each vehicle says who disarmed it.
:func:`figures` reads a flight back into the figures the closing notes table.
"""

from __future__ import annotations

import asyncio
import json
import re
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from groundstation.fleet.config import FleetConfig, load_fleet
from groundstation.fly.assembly import fly_fleet
from groundstation.mission.config import RunnerConfig
from groundstation.mission.machine import State
from groundstation.mission.recording import open_flight_log
from groundstation.mission.records import EventKind, MissionEvent
from groundstation.mission.result import FlightResult
from groundstation.mission.script import load_script, parse_script
from groundstation.planning.planfile import load_plan
from groundstation.sitl.fleet import SitlFleet
from groundstation.sitl.px4 import Px4Build

ROOT = Path(__file__).resolve().parents[1]
FLEET = ROOT / "missions" / "fleet.toml"
PLAN = ROOT / "missions" / "plans" / "hardware.plan.json"
# PX4's own words for a disarm (commander's STATUSTEXT, in its output)
_DISARM = re.compile(r"Disarmed by ([a-z ]+)")
_LIFTED = re.compile(r"payload lifted (-?\d+\.\d+) m")


@dataclass(frozen=True)
class SitlFlight:
    """One PX4 SITL flight: the result, its events, its log, and each PX4's last disarm."""

    result: FlightResult
    events: tuple[MissionEvent, ...]
    log_path: Path
    disarmed_by: tuple[str, ...]  # per vehicle: "external command", "landing", … or ""
    config: FleetConfig
    frame_offsets_ned_m: tuple[tuple[float, ...], ...]  # where each vehicle's origin lay
    ulog_dir: Path | None = None  # each PX4's ULogs, copied after the flight (px4-I/…)


def last_disarm(px4_output: str) -> str:
    """Who disarmed the vehicle last, in PX4's words ("" if it never was after arming)."""
    armed = px4_output.rfind("Armed by external command")
    found = _DISARM.findall(px4_output[armed:] if armed >= 0 else px4_output)
    return found[-1].strip() if found else ""


def fly_sitl(
    build: Px4Build,
    log_dir: Path,
    controller: str = "ldp",
    spawn: str = "formation",
    script: str | None = None,
    during: Callable[[MissionEvent, SitlFleet], None] | None = None,
    navigation: str = "mocap",
    physics: str = "sih",
    after: Callable[[SitlFleet], None] | None = None,
    radios: bool = False,
    design: str = "paper",
) -> SitlFlight:
    """Fly `script` (default: the default script) on PX4 SITL (`physics`: SIH or the
    multilift simulator); `during(event, sitl)` sees every mission event as it happens (e.g.
    to kill a vehicle on a transition); `after(sitl)` runs once the flight is over, before
    the vehicles stop (e.g. to watch PX4's own failsafe land one); `radios`: each API link
    through a :class:`~groundstation.sitl.radio.Radio`, for `sitl.cut_link`; `design`: what
    the controller is designed for (`fly --design`)."""
    template = load_fleet(FLEET)
    events: list[MissionEvent] = []
    with SitlFleet(
        build, template, spawn, navigation=navigation, physics=physics, radios=radios
    ) as sitl:
        plan = load_plan(PLAN, sitl.config.model)

        def listen(record) -> None:
            if isinstance(record, MissionEvent):
                events.append(record)
                if during is not None:
                    during(record, sitl)

        recorder, log_listener = open_flight_log(log_dir, plan, PLAN, controller, sitl.config, 50.0)
        steps = parse_script(script, "test script") if script else load_script(None)
        try:
            runner_config = RunnerConfig(controller=controller, design=design)
            flight = fly_fleet(
                sitl.config,
                plan,
                steps,
                runner_config,
                [listen, log_listener],
                clock_path=sitl.clock_path,
            )
            result = asyncio.run(flight)
        finally:
            recorder.close()
        if after is not None:
            after(sitl)
        disarmed = tuple(last_disarm(px4.output()) for px4 in sitl.instances)
        config = sitl.config
        ulog_dir = recorder.path.with_name(recorder.path.stem + "_ulog")
        sitl.collect_ulogs(ulog_dir)
    offsets = tuple(tuple(o) for o in _offsets(events))
    return SitlFlight(result, tuple(events), recorder.path, disarmed, config, offsets, ulog_dir)


def _offsets(events) -> list[list[float]]:
    """The frame offsets the runner reported at its start ("frames: …" event)."""
    for e in events:
        if e.text.startswith("frames: "):
            return json.loads(e.text.split(": ", 1)[1].split(" NED m")[0])
    return []


def figures(flight: SitlFlight) -> dict:
    """What the closing note's table shows of a flight."""
    r, events = flight.result, flight.events
    lifted = [float(m.group(1)) for e in events if (m := _LIFTED.search(e.text))]
    moves = [
        (e.t_mono_s, e.outcome.after)
        for e in events
        if e.kind is EventKind.TRANSITION and e.outcome is not None
    ]
    down = next((t for t, s in moves if s in (State.LANDING, State.SAFETY)), None)
    ground = next(
        (t for t, s in moves if s is State.GROUND and down is not None and t > down), None
    )
    return {
        "ok": r.ok,
        "final": r.final_state.value,
        "reason": r.reason,
        "lift_m": lifted[0] if lifted else None,
        "max_err_m": r.max_tracking_error_m,
        "rms_err_m": r.rms_tracking_error_m,
        "disarmed_by": flight.disarmed_by,
        "land_to_disarmed_s": (ground - down) if down is not None and ground is not None else None,
        "safety": r.safety_reasons,
        "unreachable": r.unreachable,
    }
