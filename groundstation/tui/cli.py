"""`groundstation fly` without `--headless`: the same flight with the operator's UI.

The fly command (groundstation.mission.cli) parses the shared options (plan, fleet or mock,
controller, rate, mock faults) and calls :func:`run_ui`; this module is imported only then,
so the headless path never loads Textual or pygame. Exit status: 0 if every flight flown
in the session landed through LANDING (or none was flown), 1 otherwise, 2 bad input.
"""

from __future__ import annotations

import argparse
import contextlib
import sys
from pathlib import Path

from groundstation.fleet.config import FleetConfigError, load_fleet
from groundstation.mission.runner import RunnerConfig
from groundstation.operator.mapping import load_mapping
from groundstation.tui.app import GroundStationApp
from groundstation.tui.gamepad_link import start_gamepad
from groundstation.tui.logcapture import captured_logs
from groundstation.tui.plans import list_plans
from groundstation.tui.session import FlightSession


def run_ui(args: argparse.Namespace) -> int:
    if args.script:
        print("groundstation fly: --script needs --headless; nothing armed", file=sys.stderr)
        return 2
    try:
        fleet_config = load_fleet(args.mock_fleet if args.mock else args.fleet)
        mapping = None if args.no_gamepad else load_mapping(args.gamepad_mapping)
        plan_path = Path(args.plan).resolve()
        plans = list_plans(plan_path.parent)
        paths = [c.path.resolve() for c in plans]
        if plan_path not in paths:
            raise ValueError(f"{args.plan}: no such plan file (*.plan.json)")
        if args.mock_fault:
            from groundstation.mock.faults import parse_fault

            for spec in args.mock_fault:
                parse_fault(spec)
    except (FleetConfigError, ValueError, OSError) as exc:
        print(f"groundstation fly: {exc}; nothing armed", file=sys.stderr)
        return 2
    runner_config = RunnerConfig(rate_hz=args.rate, controller=args.controller)
    with contextlib.ExitStack() as stack:
        mock = None
        if args.mock:
            from groundstation.mock.process import MockProcess

            mock = stack.enter_context(MockProcess(faults=args.mock_fault))
        session = FlightSession(fleet_config, plans, paths.index(plan_path), runner_config, mock)
        stack.enter_context(captured_logs(session.feed))
        session.start()
        stack.callback(session.stop)
        if mapping is not None:
            stack.callback(start_gamepad(session, mapping).stop)
        GroundStationApp(session).run()
    if session.error is not None:
        print(f"groundstation fly: {session.error}", file=sys.stderr)
        return 1
    return 0 if all(r.ok for r in session.results) else 1
