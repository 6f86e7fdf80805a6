"""`groundstation response`: measure one vehicle's response to the ground station's setpoints.

Arms one vehicle of the fleet (or of a mock or PX4 SITL started for it, by `fly`'s targets),
climbs to a hover, flies per axis steps away and back and a chirp (position with its
velocity and acceleration fed forward, as the mission runner sends them), lands and
disarms; prints per axis the steps' rise time and overshoot and the second order plus delay
fitted to the chirp, and with `--write` puts them into a fleet file's `[airframe.response]`.

Exit status: 0 measured and landed; 1 refused, aborted (landed), a landing that could not be
confirmed, or a flight whose record could not be analysed; 2 bad input (nothing connects).
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import signal
import sys
from dataclasses import replace
from pathlib import Path

from groundstation.clock import clock_at
from groundstation.flagtypes import integer_in, number_in
from groundstation.fleet.config import (
    FleetConfig,
    FleetConfigError,
    VehicleResponse,
    load_fleet,
    write_response,
)
from groundstation.fleet.errors import FleetError
from groundstation.fleet.fleet import Fleet
from groundstation.fleet.params import apply_fleet, check_param_files
from groundstation.fleet.vehicle import CommandError
from groundstation.fly.flags import DEFAULT_FLEET, add_target_flags
from groundstation.fly.headless import Terminal
from groundstation.fly.target import MockRequest, SitlRequest, Target, start_vehicles
from groundstation.response.analysis import analyse, result_table
from groundstation.response.flight import ResponseAborted, fly_response
from groundstation.response.record import WIDEST_LIMITS, load_records, save_records
from groundstation.response.signals import AXES, AxisTest, SignalError, SignalLimits
from groundstation.sitl.px4 import PHYSICS, Px4Error

MIN_HEIGHT_M = 0.5  # the lowest a test may take the vehicle above where it took off
# the flag of each quantity AxisTest.check names (the step's depends on the axis)
FLAG_OF = {
    "step hold": "--step-hold",
    "step pairs": "--step-pairs",
    "chirp amplitude": "--chirp-amplitude",
    "chirp start": "--chirp-start",
    "chirp end": "--chirp-end",
    "chirp acceleration": "--chirp-acceleration",
    "chirp duration": "--chirp-duration",
    "chirp speed": "--max-speed",
    "chirp peak acceleration": "--max-acceleration",
}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    src = add_target_flags(
        parser,
        fleet="fleet file of the vehicle to measure",
        mock="measure a mock vehicle alone (no payload, no cables)",
        sitl="start the --mock-fleet's PX4 SITL vehicles and measure one (PX4_DIR default: "
        "$GROUNDSTATION_PX4)",
    )
    src.add_argument("--analyse", metavar="JSON", help="no flight: the figures of a --record")
    parser.add_argument(
        "--sitl-physics",
        choices=PHYSICS,
        default="sih",
        help="with --sitl: PX4's SIH (default) or the multilift physics",
    )
    parser.add_argument(
        "--mock-fleet",
        default=str(DEFAULT_FLEET),
        help="fleet file the mock or SITL vehicles stand in for",
    )
    parser.add_argument(
        "--vehicle",
        type=integer_in(1, 16),
        default=1,
        metavar="CABLE",
        help="the vehicle to fly, by its cable (default 1)",
    )
    parser.add_argument(
        "--axes",
        default=",".join(AXES),
        help="comma-separated axes to test (default north,east,down)",
    )
    parser.add_argument(
        "--hover-height",
        type=number_in(MIN_HEIGHT_M + 0.2, 20.0, "m"),
        default=2.5,
        help="hover height above the take-off point, m (2.5)",
    )
    step_max = WIDEST_LIMITS.step_max_m
    parser.add_argument(
        "--step",
        type=number_in(-step_max, step_max, "m"),
        default=0.5,
        help="horizontal step, m (0.5; negative: south or west)",
    )
    parser.add_argument(
        "--step-down",
        type=number_in(-step_max, step_max, "m"),
        default=-0.3,
        help="vertical step, m down (-0.3: up)",
    )
    parser.add_argument(
        "--step-hold", type=number_in(1.0, 30.0, "s"), default=4.0, help="each step held, s (4)"
    )
    parser.add_argument(
        "--step-pairs", type=integer_in(1, 10), default=2, help="steps away and back (2)"
    )
    parser.add_argument(
        "--chirp-amplitude",
        type=number_in(0.02, SignalLimits.chirp_amplitude_max_m, "m"),
        default=0.3,
        help="m (0.3)",
    )
    parser.add_argument(
        "--chirp-acceleration",
        type=number_in(0.1, WIDEST_LIMITS.acceleration_max_mps2, "m/s²"),
        default=1.5,
        help="the chirp's amplitude falls as 1/f² beyond this peak, m/s² (1.5)",
    )
    parser.add_argument(
        "--chirp-start",
        type=number_in(0.02, SignalLimits.chirp_frequency_max_hz, "Hz"),
        default=0.2,
        help="Hz (0.2)",
    )
    parser.add_argument(
        "--chirp-end",
        type=number_in(0.02, SignalLimits.chirp_frequency_max_hz, "Hz"),
        default=2.0,
        help="Hz (2.0)",
    )
    parser.add_argument(
        "--chirp-duration", type=number_in(1.0, 120.0, "s"), default=15.0, help="s (15)"
    )
    parser.add_argument(
        "--max-step",
        type=number_in(0.05, step_max, "m"),
        default=SignalLimits.step_max_m,
        help=f"refuse larger steps, m ({SignalLimits.step_max_m:g})",
    )
    parser.add_argument(
        "--max-speed",
        type=number_in(0.1, WIDEST_LIMITS.speed_max_mps, "m/s"),
        default=SignalLimits.speed_max_mps,
        help=f"refuse chirps faster, m/s ({SignalLimits.speed_max_mps:g})",
    )
    parser.add_argument(
        "--max-acceleration",
        type=number_in(0.1, WIDEST_LIMITS.acceleration_max_mps2, "m/s²"),
        default=SignalLimits.acceleration_max_mps2,
        help=f"refuse chirps accelerating more, m/s² ({SignalLimits.acceleration_max_mps2:g})",
    )
    parser.add_argument(
        "--rate", type=number_in(10.0, 100.0, "Hz"), default=50.0, help="setpoint rate, Hz (50)"
    )
    parser.add_argument(
        "--write",
        nargs="?",
        const="",
        metavar="FLEET",
        help="write the response into this fleet file's [airframe.response] "
        "(default: the --fleet file)",
    )
    parser.add_argument("--record", metavar="JSON", help="write the flown record and figures here")


def axis_tests(args: argparse.Namespace) -> list[AxisTest]:
    """The tests the flags ask for, checked (ValueError naming the flag and its range)."""
    axes = [a.strip() for a in args.axes.split(",") if a.strip()]
    if not axes or any(a not in AXES for a in axes) or len(set(axes)) != len(axes):
        raise ValueError(f"--axes {args.axes!r}: allowed distinct ones of {', '.join(AXES)}")
    limits = replace(
        SignalLimits(),
        step_max_m=args.max_step,
        speed_max_mps=args.max_speed,
        acceleration_max_mps2=args.max_acceleration,
    )
    tests = []
    for axis in axes:
        test = AxisTest(
            axis,
            args.step_down if axis == "down" else args.step,
            args.step_hold,
            args.step_pairs,
            args.chirp_amplitude,
            args.chirp_acceleration,
            args.chirp_start,
            args.chirp_end,
            args.chirp_duration,
        )
        try:
            test.check(limits)
        except SignalError as exc:
            step_flag = "--step-down" if axis == "down" else "--step"
            flag = FLAG_OF.get(exc.quantity, f"{step_flag} (≤ --max-step)")
            raise ValueError(f"{flag}: {exc}") from exc
        lowest = max(test.step_m, test.chirp_amplitude_m) if axis == "down" else 0.0
        if args.hover_height - lowest < MIN_HEIGHT_M:
            raise ValueError(
                f"--hover-height: the down test would take the vehicle to "
                f"{args.hover_height - lowest:.2f} m: allowed ≥ {MIN_HEIGHT_M:g} m "
                "(raise --hover-height or lower --step-down or --chirp-amplitude)"
            )
        tests.append(test)
    return tests


def one_vehicle(config: FleetConfig, cable: int) -> FleetConfig:
    """`config` with only the vehicle of `cable` (the others may be switched off)."""
    cables = [v.cable for v in config.vehicles]
    if cable not in cables:
        raise ValueError(f"--vehicle {cable}: allowed {min(cables)}..{max(cables)}")
    return replace(config, vehicles=tuple(v for v in config.vehicles if v.cable == cable))


def target(args: argparse.Namespace) -> Target:
    """What the flags fly against: the mock, PX4 SITL, or (None) the fleet file's vehicles."""
    if args.mock:
        return MockRequest(payload=False)  # the vehicle alone
    if args.sitl is not None:
        # one vehicle flown, the others on the ground: no cable to the grounded payload
        return SitlRequest(args.sitl, physics=args.sitl_physics, cables=False)
    return None


def stand_in(args: argparse.Namespace, template: FleetConfig) -> FleetConfig:
    """The fleet the target stands in for: the mock flies the one vehicle (alone, no payload:
    :func:`target`), PX4 SITL the whole fleet as `fly --sitl` does (on the multilift
    physics without the payload's cables)."""
    return one_vehicle(template, args.vehicle) if args.mock else template


def measured_on(args: argparse.Namespace) -> str:
    if args.mock:
        return "the mock"
    if args.sitl is not None:
        return f"PX4 SITL ({args.sitl_physics})"
    return f"{Path(args.fleet).name} vehicle {args.vehicle}"


def _write_target(args: argparse.Namespace) -> Path | None:
    """The fleet file `--write` names (checked readable now), or None."""
    if args.write is None:
        return None
    path = Path(args.write or (args.fleet or ""))
    if not path.name or not path.is_file():
        raise ValueError(f"--write {args.write!r}: needs a fleet file (or --fleet)")
    load_fleet(path)
    return path


async def _fly(args: argparse.Namespace, template: FleetConfig, tests: list[AxisTest]):
    """Start the target, connect to the one vehicle, fly the tests; the records."""
    stop = asyncio.Event()
    loop = asyncio.get_running_loop()

    def on_signal() -> None:
        if stop.is_set():
            print("signal again: landing goes on", file=sys.stderr, flush=True)
        stop.set()

    for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP):
        loop.add_signal_handler(sig, on_signal)
    owned = contextlib.ExitStack()
    try:
        config = stand_in(args, template)
        vehicles = await asyncio.to_thread(start_vehicles, target(args), config, owned, Terminal())
        alone = one_vehicle(vehicles.config, args.vehicle)
        fleet = await Fleet.connect(alone, payload=False, clock=clock_at(vehicles.clock_path))
        try:
            if vehicles.mock is not None:  # a fresh mock has PX4's defaults: the fleet's files
                await apply_fleet(fleet)
            return await fly_response(
                fleet.vehicles[0],
                fleet.clock,
                tests,
                args.hover_height,
                args.rate,
                alone.limits.link_timeout_s,
                stop,
                lambda text: print(text, flush=True),
            )
        finally:
            fleet.close()
    finally:
        await asyncio.to_thread(owned.close)


def report(args, records, where: str, write_to: Path | None) -> int:
    """Print the figures of `records`, add them to the record file and the fleet file."""
    results = [analyse(r) for r in records]
    print(result_table(results), flush=True)
    if args.record:
        save_records(args.record, where, records, results)
        print(f"record: {args.record}")
    if write_to is not None:
        by_axis = {r.axis: r.response() for r in results}
        if missing := [a for a in AXES if a not in by_axis]:
            print(
                f"not written: [airframe.response] needs every axis ({', '.join(missing)} "
                "not measured)",
                file=sys.stderr,
            )
            return 1
        write_response(write_to, VehicleResponse(**by_axis, measured_on=where))
        print(f"written: {write_to} [airframe.response]")
    return 0


def run(args: argparse.Namespace) -> int:
    try:
        write_to = _write_target(args)
        if args.analyse is not None:
            where, records = load_records(args.analyse)
            return report(args, records, where, write_to)
        template = load_fleet(args.fleet if args.fleet is not None else args.mock_fleet)
        tests = axis_tests(args)
        check_param_files(one_vehicle(template, args.vehicle))
    except (FleetConfigError, ValueError, OSError) as exc:
        print(f"groundstation response: {exc}", file=sys.stderr)
        return 2
    try:
        records = asyncio.run(_fly(args, template, tests))
    except (FleetError, Px4Error, CommandError, ResponseAborted, OSError, RuntimeError) as exc:
        print(f"groundstation response: {exc}", file=sys.stderr)
        return 1
    if args.record:  # first: the flight is kept whatever the analysis makes of it
        save_records(args.record, measured_on(args), records)
    try:
        return report(args, records, measured_on(args), write_to)
    except (ValueError, FleetConfigError) as exc:
        kept = f"; the record is in {args.record}" if args.record else ""
        print(f"groundstation response: the analysis failed: {exc}{kept}", file=sys.stderr)
        return 1
