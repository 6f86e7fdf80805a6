"""`groundstation fly --headless`: fly a scripted sequence of operator commands
(:func:`fly_headless`, which the demo's flights go through too).

Exit status: 0 the flight landed through LANDING; 1 it ended in SAFETY, was refused
(preflight, arming) or killed, or its log failed; 2 bad input (fleet file, plan, script,
fault spec).
"""

from __future__ import annotations

import argparse
import asyncio
import logging
import sys
from dataclasses import replace
from pathlib import Path

from groundstation.fleet.config import FleetConfigError, load_fleet
from groundstation.fleet.fleet import FleetError
from groundstation.flightlog.recorder import FlightRecorder, RecorderError
from groundstation.fly.assembly import Flight, FlightSpec
from groundstation.fly.flags import check_inputs, fleet_path, flight_spec
from groundstation.mission.flight import fly
from groundstation.mission.goto import goto_targets
from groundstation.mission.records import MissionEvent
from groundstation.mission.result import FlightResult
from groundstation.mission.script import ScriptError, ScriptStep, check_waypoints, load_script
from groundstation.planning.planfile import Plan, PlanError, load_plan
from groundstation.planning.planner import mission_of_plan
from groundstation.sitl.px4 import Px4Error


def event_printer():
    """Prints each mission event, timed in the flight's clock from the first one."""
    first_s: list[float] = []  # the first event's time, once seen

    def show(record) -> None:
        if isinstance(record, MissionEvent):
            if not first_s:
                first_s.append(record.t_mono_s)
            mark = " " if record.ok else "!"
            print(
                f"{record.t_mono_s - first_s[0]:8.2f} s {mark} [{record.state.value:<11}] "
                f"{record.kind.value}: {record.text}",
                flush=True,
            )

    return show


def flight_summary(result: FlightResult) -> str:
    lines = [f"flight: {'OK' if result.ok else 'FAILED'} — {result.reason}"]
    if result.script_failure:
        lines.append(f"script stopped early: {result.script_failure}")
    if result.safety_reasons:
        lines.append("SAFETY: " + "; ".join(result.safety_reasons))
    if result.max_tracking_error_m == result.max_tracking_error_m:
        lines.append(
            f"payload tracking error over FOLLOW_TRAJ: max "
            f"{result.max_tracking_error_m:.3f} m, rms {result.rms_tracking_error_m:.3f} m"
        )
    if result.unreachable:
        lines.append(
            "unreachable (left to PX4's offboard-loss Land): " + ", ".join(result.unreachable)
        )
    lines.append(f"ticks: {result.ticks}, late: {result.late_ticks}")
    return "\n".join(lines)


async def _run(args: argparse.Namespace) -> int:
    fleet_config = load_fleet(fleet_path(args))
    plan = load_plan(args.plan, fleet_config.model)
    steps = load_script(args.script)
    targets = () if args.no_replan else goto_targets(mission_of_plan(plan, args.plan))
    check_waypoints(steps, targets, args.script or "default script")
    check_inputs(args, fleet_config)
    spec = flight_spec(args, fleet_config)
    result, _ = await fly_headless(spec, plan, args.plan, steps, "groundstation fly")
    return 0 if result.ok else 1


async def fly_headless(
    spec: FlightSpec,
    plan: Plan,
    plan_path: str | Path,
    steps: tuple[ScriptStep, ...],
    command: str,
) -> tuple[FlightResult, Path]:
    """Fly `steps` of `plan` as `spec` asks, the events and the summary on stdout; the
    result (not ok if the log failed, which `command` says on stderr) and the log's path."""
    with Flight(spec, Terminal()) as flight:
        # A fleet file's ports first, then the live view's, before anything flies or is
        # written: a fleet another command holds is refused, naming the holder.
        flight.claim_ports()
        live = flight.serve_live()
        vehicles = await asyncio.to_thread(flight.start_vehicles)
        fleet = await flight.connect()  # a fleet that cannot be flown is refused before any log
        recorder, log_listener = flight.open_log(plan, plan_path, fleet)
        print(f"flight log: {recorder.path}", flush=True)
        if live is not None:
            print(f"Foxglove live view: {live.url}", flush=True)
        listeners = [event_printer(), log_listener, *flight.listeners()]
        result = await fly(fleet, plan, steps, spec.runner_config, listeners, recorder)
        if vehicles.collect_ulogs is not None:  # PX4's own logs beside the flight's
            ulog_dir = recorder.path.with_name(recorder.path.stem + "_ulog")
            copied = await asyncio.to_thread(vehicles.collect_ulogs, ulog_dir)
            print(
                f"PX4 ULogs: {ulog_dir} ({len(copied)} files; groundstation report "
                f"{recorder.path} --ulog-dir {ulog_dir})",
                flush=True,
            )
    print(flight_summary(result), flush=True)
    if log_failure := _close_log(recorder):
        print(f"{command}: {log_failure}", file=sys.stderr)
        result = replace(result, ok=False)
    return result, recorder.path


class Terminal:
    """Starting PX4 SITL said on stdout (a mock starts in a second or two, unannounced): the
    start-up listener of the commands that run without a UI."""

    def mock_starting(self, faults: tuple[str, ...]) -> None:
        pass

    def sitl_starting(self, vehicles: int, spawn: str, run_dir: Path) -> None:
        print(f"starting {vehicles} PX4 SITL vehicles in {run_dir}", flush=True)

    def sitl_up(self, fleet_path: Path) -> None:
        pass


def _close_log(recorder: FlightRecorder) -> str:
    """Close the flight's log; "" if it was written whole, else one line naming the log and
    its error (what was written before the failure stays readable)."""
    try:
        recorder.close()
    except RecorderError as exc:
        return f"{exc}; the log holds the flight up to the failure"
    return ""


def run(args: argparse.Namespace) -> int:
    logging.basicConfig(level=logging.WARNING, format="%(name)s: %(message)s")
    logging.getLogger("mavsdk").setLevel(logging.ERROR)
    try:
        return asyncio.run(_run(args))
    except (FleetConfigError, PlanError, ScriptError, ValueError, OSError) as exc:
        print(f"groundstation fly: {exc}; nothing armed", file=sys.stderr)
        return 2
    except (FleetError, Px4Error) as exc:
        print(f"groundstation fly: {exc}; nothing armed", file=sys.stderr)
        return 1
