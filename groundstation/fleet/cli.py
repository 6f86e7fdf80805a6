"""`groundstation params check|diff|apply FLEET`: the fleet's firmware parameters."""

from __future__ import annotations

import argparse
import asyncio
import sys

from groundstation.flagtypes import number_in
from groundstation.fleet.config import FleetConfigError, load_fleet
from groundstation.fleet.fleet import Fleet, FleetError, PortHeldError
from groundstation.fleet.params import apply_fleet, check_param_files, compare_fleet


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "action",
        choices=("check", "diff", "apply"),
        help="check: list mismatches, exit 1 if any; diff: every parameter; "
        "apply: write the files' values, then check",
    )
    parser.add_argument("fleet", help="fleet file, e.g. missions/fleet.toml")
    parser.add_argument(
        "--timeout",
        type=number_in(0.0, 600.0, "s", lo_open=True),
        default=10.0,
        help="connect timeout, s (10)",
    )


async def _run(args: argparse.Namespace) -> int:
    config = load_fleet(args.fleet)
    check_param_files(config)  # a bad file is refused before anything connects
    fleet = await Fleet.connect(config, timeout_s=args.timeout, payload=False)
    try:
        if args.action == "apply":
            result = await apply_fleet(fleet)
        else:
            result = await compare_fleet(fleet)
    finally:
        fleet.close()
    bad = [c for c in result if not c.ok]
    for c in result if args.action == "diff" else bad:
        print(c.describe())
    print(f"{len(result) - len(bad)}/{len(result)} parameters as in the files")
    return 1 if bad else 0


def run(args: argparse.Namespace) -> int:
    try:
        return asyncio.run(_run(args))
    except PortHeldError as exc:  # the fleet is in use: refused, nothing opened
        print(f"groundstation params: {exc}", file=sys.stderr)
        return 1
    except (FleetConfigError, FleetError, ValueError) as exc:
        print(f"groundstation params: {exc}", file=sys.stderr)
        return 2
