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

from groundstation.fleet.config import FleetConfigError, load_fleet
from groundstation.fleet.fleet import Fleet, FleetError
from groundstation.flightlog.live import DEFAULT_ADDRESS, LiveAddress, LiveServer
from groundstation.mission.flight import fly, fly_mock
from groundstation.mission.recording import open_flight_log
from groundstation.mission.records import MissionEvent
from groundstation.mission.runner import FlightResult, RunnerConfig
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
    parser.add_argument("--rate", type=float, default=50.0, help="control rate, Hz (50, ≤ 100)")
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
    parser.add_argument(
        "--foxglove",
        nargs="?",
        const=LiveAddress.parse(DEFAULT_ADDRESS),
        type=_live_address,
        metavar="HOST:PORT",
        help=f"serve the flight live to Foxglove over WebSocket (default {DEFAULT_ADDRESS})",
    )
    from groundstation.tui.options import add_ui_arguments  # argparse only, no Textual

    add_ui_arguments(parser)


def _live_address(text: str) -> LiveAddress:
    try:
        return LiveAddress.parse(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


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


async def _run(args: argparse.Namespace) -> int:
    config_path = args.mock_fleet if args.mock else args.fleet
    fleet_config = load_fleet(config_path)
    plan = load_plan(args.plan, fleet_config.model)
    steps = load_script(args.script)
    runner_config = RunnerConfig(rate_hz=args.rate, controller=args.controller)
    with contextlib.ExitStack() as stack:
        live = stack.enter_context(LiveServer(args.foxglove)) if args.foxglove else None
        recorder, log_listener = open_flight_log(
            args.log_dir, plan, args.plan, args.controller,
            tuple(slot.system_id for slot in fleet_config.vehicles), args.rate, live,
        )  # fmt: skip
        stack.callback(recorder.close)
        print(f"flight log: {recorder.path}", flush=True)
        if live is not None:
            print(f"Foxglove live view: {live.url}", flush=True)
        result = await _fly(args, fleet_config, plan, steps, runner_config,
                            [event_printer(time.monotonic()), log_listener])  # fmt: skip
    print(flight_summary(result), flush=True)
    return 0 if result.ok else 1


async def _fly(args, fleet_config, plan, steps, runner_config, listeners) -> FlightResult:
    if args.mock:
        from groundstation.mock.faults import parse_fault
        from groundstation.mock.process import MockProcess

        for spec in args.mock_fault:
            parse_fault(spec)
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
