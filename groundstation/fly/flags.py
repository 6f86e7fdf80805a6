"""The flags of `groundstation fly` that say what to fly and how, and what they become: a
:class:`~groundstation.fly.assembly.FlightSpec` (target, runner config, log directory, live
view), checked before anything connects or is written."""

from __future__ import annotations

import argparse
from pathlib import Path

from groundstation.control.response import DESIGNS
from groundstation.flagtypes import number_in
from groundstation.fleet.config import FleetConfig
from groundstation.fleet.params import check_param_files
from groundstation.flightlog.live import DEFAULT_ADDRESS, LiveAddress
from groundstation.fly.assembly import FlightSpec
from groundstation.fly.target import MockRequest, SitlRequest, Target
from groundstation.mission.config import MAX_RATE_HZ, RunnerConfig
from groundstation.mission.machine import State
from groundstation.sitl.px4 import PHYSICS

DEFAULT_FLEET = Path(__file__).resolve().parents[2] / "missions" / "fleet.toml"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The flight's flags of `groundstation fly` (the UI adds its own)."""
    parser.add_argument("--plan", required=True, help="plan file (missions/plans/*.plan.json)")
    add_target_flags(
        parser,
        fleet="fleet file (missions/fleet.toml)",
        mock="start the SITL-mock on free ports and fly against it",
        sitl="start PX4 SITL vehicles (SIH) with the virtual payload and fly against them; "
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


def add_target_flags(
    parser: argparse.ArgumentParser, fleet: str, mock: str, sitl: str
) -> argparse._MutuallyExclusiveGroup:
    """What to fly against, one of them required: `--fleet FLEET`, `--mock`, `--sitl
    [PX4_DIR]`, helped in the command's own words; the group, for a command's own
    alternatives."""
    src = parser.add_mutually_exclusive_group(required=True)
    src.add_argument("--fleet", help=fleet)
    src.add_argument("--mock", action="store_true", help=mock)
    src.add_argument("--sitl", nargs="?", const="", metavar="PX4_DIR", help=sitl)
    return src


def _live_address(text: str) -> LiveAddress:
    try:
        return LiveAddress.parse(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def fleet_path(args: argparse.Namespace) -> str:
    """The fleet file to fly (`--fleet`), or the one a mock or SITL stands in for."""
    return args.fleet if args.fleet is not None else args.mock_fleet


def flight_spec(args: argparse.Namespace, fleet_config: FleetConfig) -> FlightSpec:
    """The flight the flags ask for, of the fleet file read from :func:`fleet_path`."""
    runner_config = RunnerConfig(
        rate_hz=args.rate,
        controller=args.controller,
        design=args.design,
        replan=not args.no_replan,
    )
    return FlightSpec(fleet_config, target(args), runner_config, args.log_dir, args.foxglove)


def target(args: argparse.Namespace) -> Target:
    """What the flags fly against: a mock, PX4 SITL, or (None) the fleet file's vehicles."""
    if args.mock:
        return MockRequest(tuple(args.mock_fault or ()))
    if args.sitl is not None:
        return SitlRequest(
            args.sitl, args.sitl_spawn, args.sitl_navigation, args.sitl_physics, args.sitl_run_dir
        )
    return None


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
