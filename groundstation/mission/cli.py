"""`groundstation fly --headless`: fly a scripted sequence of operator commands.

Exit status: 0 the flight landed through LANDING; 1 it ended in SAFETY, was refused
(preflight, arming) or killed, or its log failed; 2 bad input (fleet file, plan, script,
fault spec).
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import functools
import logging
import sys
from pathlib import Path

from groundstation.control.response import DESIGNS
from groundstation.flagtypes import number_in
from groundstation.fleet.config import FleetConfig, FleetConfigError, load_fleet
from groundstation.fleet.fleet import FleetError, claim_ports
from groundstation.fleet.params import check_param_files
from groundstation.flightlog.live import DEFAULT_ADDRESS, LiveAddress, LiveServer
from groundstation.flightlog.recorder import FlightRecorder, RecorderError, flight_channels
from groundstation.mission.config import MAX_RATE_HZ, RunnerConfig
from groundstation.mission.flight import connected, fleet_on_mock, fly, mock_trigger_listener
from groundstation.mission.goto import goto_targets
from groundstation.mission.machine import State
from groundstation.mission.recording import open_flight_log
from groundstation.mission.records import MissionEvent
from groundstation.mission.result import FlightResult
from groundstation.mission.script import ScriptError, check_waypoints, load_script
from groundstation.planning.planfile import PlanError, load_plan
from groundstation.planning.planner import mission_of_plan
from groundstation.sitl.px4 import PHYSICS, Px4Error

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
    src.add_argument(
        "--sitl",
        nargs="?",
        const="",
        metavar="PX4_DIR",
        help="start PX4 SITL vehicles (SIH) with the virtual payload and fly against them; "
        "PX4_DIR is a PX4 SITL build (default: $GROUNDSTATION_PX4)",
    )
    parser.add_argument(
        "--sitl-run-dir",
        metavar="DIR",
        help="keep the SITL vehicles' working folders (PX4 output and logs, fleet file) here",
    )
    parser.add_argument(
        "--sitl-navigation",
        choices=("mocap", "gps"),
        default="mocap",
        help="how the SITL vehicles navigate: by the virtual payload's motion capture, in one "
        "frame (default), or by PX4's own GPS, each EKF in a frame of its own",
    )
    parser.add_argument(
        "--sitl-physics",
        choices=PHYSICS,
        default="sih",
        help="what the SITL vehicles fly on: PX4's SIH with the virtual payload hung from them "
        "(default), or the project's lockstep multilift simulator (PX4 feels the cables and "
        "reports batteries fed by its rotors' power)",
    )
    parser.add_argument(
        "--sitl-spawn",
        choices=("formation", "same"),
        default="formation",
        help="where the SITL vehicles stand: on their take-off formation spots (default), "
        "or all at one point",
    )
    parser.add_argument(
        "--script", help="operator script (default: take off, hover, follow the plan, land)"
    )
    parser.add_argument("--controller", choices=("ldp", "baseline"), default="ldp")
    parser.add_argument(
        "--design",
        choices=DESIGNS,
        default="paper",
        help="what the controllers are designed for: the paper's model (u realised at once) "
        "or the vehicles as they fly (placed by the sector angles, which are shaped and fed "
        "forward; ldp swept on that model, the baseline's attitude loop at 1 rad/s)",
    )
    parser.add_argument(
        "--no-replan",
        action="store_true",
        help="no re-planner worker: GOTO (re-plan in the air) is refused",
    )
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
        help="fleet file whose vehicles the mock or the SITL vehicles stand in for",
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
    config_path = args.fleet if args.fleet is not None else args.mock_fleet
    fleet_config = load_fleet(config_path)
    plan = load_plan(args.plan, fleet_config.model)
    steps = load_script(args.script)
    targets = () if args.no_replan else goto_targets(mission_of_plan(plan, args.plan))
    check_waypoints(steps, targets, args.script or "default script")
    check_inputs(args, fleet_config)
    runner_config = RunnerConfig(
        rate_hz=args.rate, controller=args.controller, design=args.design,
        replan=not args.no_replan,
    )  # fmt: skip
    with contextlib.ExitStack() as stack:
        # A fleet file's ports first, then the live view's, before anything flies or is
        # written: a fleet another command holds is refused, naming the holder.
        guard = claim_ports(fleet_config) if args.fleet is not None else None
        if guard is not None:
            stack.callback(guard.close)
        live = None
        if args.foxglove:
            channels = flight_channels(len(fleet_config.vehicles))
            live = stack.enter_context(LiveServer(args.foxglove, channels))
        async with (
            _vehicles(args, fleet_config, guard) as (config, connect, extra_listeners, ulogs),
            connect() as fleet,  # a fleet that cannot be flown is refused before any log
        ):
            recorder, log_listener = open_flight_log(
                args.log_dir, plan, args.plan, args.controller, config, args.rate, live
            )
            stack.callback(close_log, recorder)  # before the live view; a failure is told below
            print(f"flight log: {recorder.path}", flush=True)
            if live is not None:
                print(f"Foxglove live view: {live.url}", flush=True)
            listeners = [event_printer(), log_listener, *extra_listeners]
            result = await fly(fleet, plan, steps, runner_config, listeners, recorder)
            if ulogs is not None:  # PX4's own logs beside the flight's, as from SD cards
                ulog_dir = recorder.path.with_name(recorder.path.stem + "_ulog")
                copied = await asyncio.to_thread(ulogs, ulog_dir)
                print(f"PX4 ULogs: {ulog_dir} ({len(copied)} files; groundstation report "
                      f"{recorder.path} --ulog-dir {ulog_dir})", flush=True)  # fmt: skip
    print(flight_summary(result), flush=True)
    if log_failure := close_log(recorder):
        print(f"groundstation fly: {log_failure}", file=sys.stderr)
        return 1
    return 0 if result.ok else 1


def close_log(recorder: FlightRecorder) -> str:
    """Close the flight's log; "" if it was written whole, else one line naming the log and
    its error (what was written before the failure stays readable)."""
    try:
        recorder.close()
    except RecorderError as exc:
        return f"{exc}; the log holds the flight up to the failure"
    return ""


@contextlib.asynccontextmanager
async def _vehicles(args: argparse.Namespace, fleet_config: FleetConfig, guard):
    """The fleet to fly, as (its config, connect() → the connected fleet, the flight's own
    listeners): the fleet file's vehicles on the ports `guard` holds, or a mock or PX4 SITL
    vehicles started for this flight (and stopped after it) standing in for them."""
    if args.mock:
        from groundstation.mock.process import MockProcess

        with MockProcess.for_fleet(fleet_config, args.mock_fault) as mock:
            urls, origins = mock.ports.urls(), mock.ready.get("local_origins", "own")
            yield (fleet_on_mock(fleet_config, urls, origins),
                   functools.partial(connected, fleet_config, mock=mock),
                   [mock_trigger_listener(mock)], None)  # fmt: skip
        return
    if args.sitl is not None:
        from groundstation.sitl.fleet import SitlFleet
        from groundstation.sitl.px4 import Px4Build

        build = Px4Build.find(args.sitl or None)
        sitl = SitlFleet(build, fleet_config, args.sitl_spawn, args.sitl_run_dir,
                         navigation=args.sitl_navigation, physics=args.sitl_physics)  # fmt: skip
        print(f"starting {len(fleet_config.vehicles)} PX4 SITL vehicles in {sitl.run_dir}",
              flush=True)  # fmt: skip
        await asyncio.to_thread(sitl.start)
        try:
            connect = functools.partial(connected, sitl.config, clock_path=sitl.clock_path)
            yield sitl.config, connect, [], sitl.collect_ulogs
        finally:
            await asyncio.to_thread(sitl.stop)
        return
    yield fleet_config, functools.partial(connected, fleet_config, guard), [], None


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
    except (FleetError, Px4Error) as exc:
        print(f"groundstation fly: {exc}; nothing armed", file=sys.stderr)
        return 1
