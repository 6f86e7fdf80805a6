"""`groundstation fly`: with `--headless` a script flies (:mod:`groundstation.fly.headless`);
without it, the same flight with the operator's UI.

The flight's flags are :mod:`groundstation.fly.flags`' and the UI's own
:mod:`groundstation.tui.options`'; Textual and pygame are imported only once the UI starts,
so the headless path never loads them. The UI runs here, the fleet and the runner in a child
process (:mod:`groundstation.tui.link`). With `--mock` (or `--sitl`) that child also starts
and owns the mock (or the PX4 SITL vehicles), so a UI that dies still leaves those vehicles
landed by SAFETY. Every flight writes its MCAP log to `--log-dir` (the child's own output
goes to `flight_side.out` there). Exit status: 0 if every flight flown in the session landed
through LANDING (or none was flown), 1 otherwise (or the flight side failed), 2 bad input.
"""

from __future__ import annotations

import argparse
import contextlib
import sys
from pathlib import Path

from groundstation.fleet.config import FleetConfigError, load_fleet
from groundstation.fleet.fleet import FleetError, check_ports_free
from groundstation.fly import flags, headless
from groundstation.fly.logcapture import captured_logs
from groundstation.fly.plans import list_plans
from groundstation.operator.mapping import load_mapping
from groundstation.planning.planfile import load_plan
from groundstation.tui.options import add_ui_arguments


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--headless",
        action="store_true",
        help="no TUI: run the script and print events (without it: the operator's UI)",
    )
    flags.add_arguments(parser)
    add_ui_arguments(parser)


def run(args: argparse.Namespace) -> int:
    return headless.run(args) if args.headless else run_ui(args)


def run_ui(args: argparse.Namespace) -> int:
    if args.script:
        print("groundstation fly: --script needs --headless; nothing armed", file=sys.stderr)
        return 2
    try:
        fleet_config = load_fleet(flags.fleet_path(args))
        mapping = None if args.no_gamepad else load_mapping(args.gamepad_mapping)
        load_plan(args.plan, fleet_config.model)  # the plan asked for must pass its re-check
        flags.check_inputs(args, fleet_config)
        plan_path = Path(args.plan).resolve()
        plans = list_plans(plan_path.parent)
        paths = [c.path.resolve() for c in plans]
        if plan_path not in paths:
            raise ValueError(f"{args.plan}: no such plan file (*.plan.json)")
    except (FleetConfigError, ValueError, OSError) as exc:
        print(f"groundstation fly: {exc}; nothing armed", file=sys.stderr)
        return 2
    if args.fleet is not None:  # a fleet another command holds: refused before the UI opens
        try:
            check_ports_free(fleet_config)
        except FleetError as exc:
            print(f"groundstation fly: {exc}; nothing armed", file=sys.stderr)
            return 1
    from groundstation.tui.app import GroundStationApp  # Textual
    from groundstation.tui.gamepad_link import start_gamepad  # pygame
    from groundstation.tui.link import FlightLink

    with contextlib.ExitStack() as stack:
        link = FlightLink(
            flags.flight_spec(args, fleet_config),
            plans,
            paths.index(plan_path),
            Path(args.log_dir) / "flight_side.out",
        )
        stack.enter_context(captured_logs(link.feed, link.flight_utc_ns))
        link.start()
        stack.callback(link.stop)
        if mapping is not None:
            stack.callback(start_gamepad(link, mapping).stop)
        GroundStationApp(link).run()
    for path in link.log_paths:
        print(f"flight log: {path}")
    if link.error is not None:
        print(f"groundstation fly: {link.error}", file=sys.stderr)
        return 1
    if link.exitcode not in (0, None):
        print(f"groundstation fly: the flight side died (code {link.exitcode})", file=sys.stderr)
        return 1
    return 0 if all(r.ok for r in link.results) else 1
