"""`groundstation fly --headless`: fly a scripted sequence of operator commands.

Exit status: 0 the flight landed through LANDING; 1 it ended in SAFETY, was refused
(preflight, arming) or killed; 2 bad input (fleet file, plan, script, fault spec).
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import logging
import sys
import time
from pathlib import Path

from groundstation.flagtypes import number_in
from groundstation.fleet.config import FleetConfig, FleetConfigError, load_fleet
from groundstation.fleet.fleet import Fleet, FleetError
from groundstation.fleet.params import check_param_files
from groundstation.mission.flight import fly, fly_mock
from groundstation.mission.machine import State
from groundstation.mission.recording import open_flight_log
from groundstation.mission.records import MissionEvent
from groundstation.mission.runner import MAX_RATE_HZ, FlightResult, RunnerConfig
from groundstation.mission.script import ScriptError, load_script
from groundstation.planning.planfile import PlanError, load_plan

DEFAULT_FLEET = Path(__file__).resolve().parents[2] / "missions" / "fleet.toml"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--headless",
        action="store_true",
        help="no TUI: run the script and print events (without it: the operator's UI)",
    )
    parser.add_argument("--plan", required=True, help="plan file (missions/plans/*.plan.json)")
    src = parser.add_mutually_exclusive_group(required=True)
    src.add_argument("--fleet", help="fleet file (missions/fleet.toml)")
    src.add_argument(
        "--mock", action="store_true", help="start the SITL-mock on free ports and fly against it"
    )
    parser.add_argument(
        "--script", help="operator script (default: take off, hover, follow the plan, land)"
    )
    parser.add_argument("--controller", choices=("ldp", "baseline"), default="ldp")
    parser.add_argument(
        "--rate",
        type=number_in(1.0, MAX_RATE_HZ, "Hz"),
        default=50.0,
        help=f"control rate, Hz (50, ≤ {MAX_RATE_HZ:g})",
    )
    parser.add_argument(
        "--mock-fault",
        action="append",
        default=[],
        metavar="SPEC",
        help="fault for the mock in its --fault syntax; at=STATE+s allowed",
    )
    parser.add_argument(
        "--log-dir", default="logs", help="where the flight's MCAP log goes (default: logs)"
    )
    parser.add_argument(
        "--mock-fleet",
        default=str(DEFAULT_FLEET),
        help="fleet file whose vehicles the mock stands in for",
    )
    from groundstation.tui.options import add_ui_arguments  # argparse only, no Textual

    add_ui_arguments(parser)


def event_printer(t0: float):
    def show(record) -> None:
        if isinstance(record, MissionEvent):
            mark = " " if record.ok else "!"
            print(
                f"{record.t_mono_s - t0:8.2f} s {mark} [{record.state.value:<11}] "
                f"{record.kind.value}: {record.text}",
                flush=True,
            )

    return show


def flight_summary(result: FlightResult) -> str:
    lines = [f"flight: {'OK' if result.ok else 'FAILED'} — {result.reason}"]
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


def check_inputs(args: argparse.Namespace, fleet_config: FleetConfig) -> None:
    """What `fly` checks before anything connects or is written, with or without the UI: the
    fleet's parameter files, the fault specs, the log directory. Raises ValueError."""
    from groundstation.mock.faults import parse_fault

    check_param_files(fleet_config)
    if args.mock_fault and not args.mock:
        raise ValueError("--mock-fault needs --mock")
    for spec in args.mock_fault:
        parse_fault(spec, [s.value for s in State])
    log_dir = Path(args.log_dir)
    if log_dir.exists() and not log_dir.is_dir():
        raise ValueError(f"--log-dir {log_dir}: is not a directory")


async def _run(args: argparse.Namespace) -> int:
    config_path = args.mock_fleet if args.mock else args.fleet
    fleet_config = load_fleet(config_path)
    plan = load_plan(args.plan, fleet_config.model)
    steps = load_script(args.script)
    check_inputs(args, fleet_config)
    runner_config = RunnerConfig(rate_hz=args.rate, controller=args.controller)
    recorder, log_listener = open_flight_log(
        args.log_dir, plan, args.plan, args.controller,
        tuple(slot.system_id for slot in fleet_config.vehicles), args.rate,
    )  # fmt: skip
    print(f"flight log: {recorder.path}", flush=True)
    try:
        result = await _fly(args, fleet_config, plan, steps, runner_config,
                            [event_printer(time.monotonic()), log_listener])  # fmt: skip
    finally:
        recorder.close()
    print(flight_summary(result), flush=True)
    return 0 if result.ok else 1


async def _fly(args, fleet_config, plan, steps, runner_config, listeners) -> FlightResult:
    if args.mock:
        from groundstation.mock.process import MockProcess

        with MockProcess(faults=args.mock_fault) as mock:
            return await fly_mock(mock, fleet_config, plan, steps, runner_config, listeners)
    fleet = await Fleet.connect(fleet_config)
    try:
        await fleet.wait_for_telemetry()
        return await fly(fleet, plan, steps, runner_config, listeners)
    finally:
        with contextlib.suppress(Exception):
            fleet.close()


def run(args: argparse.Namespace) -> int:
    if not args.headless:  # the operator's UI; imported only here, so headless never loads it
        from groundstation.tui.cli import run_ui

        return run_ui(args)
    logging.basicConfig(level=logging.WARNING, format="%(name)s: %(message)s")
    logging.getLogger("mavsdk").setLevel(logging.ERROR)
    try:
        return asyncio.run(_run(args))
    except (FleetConfigError, PlanError, ScriptError, ValueError, OSError) as exc:
        print(f"groundstation fly: {exc}; nothing armed", file=sys.stderr)
        return 2
    except FleetError as exc:
        print(f"groundstation fly: {exc}; nothing armed", file=sys.stderr)
        return 1
