"""`groundstation sitl`: PX4 SITL vehicles with the virtual payload, until Ctrl-C.

Starts one PX4 SITL instance (SIH quadrotor) per vehicle of the fleet file, the virtual
payload on their display links and the firmware parameter files, and writes a fleet file
for them; another terminal then flies it like any fleet (`groundstation fly --fleet
RUN/fleet.toml …`, `groundstation params check RUN/fleet.toml`). Stops exactly what it
started on Ctrl-C or SIGTERM, and says so when a PX4 instance dies on its own.
"""

from __future__ import annotations

import argparse
import signal
import sys
import threading
from pathlib import Path

from groundstation.fleet.config import FleetConfigError, load_fleet
from groundstation.fleet.fleet import FleetError, check_ports_free
from groundstation.px4 import NAVIGATION_PARAMS
from groundstation.sitl.fleet import SPAWNS, SitlFleet
from groundstation.sitl.px4 import ENV_PX4, PHYSICS, Px4Build, Px4Error

DEFAULT_FLEET = Path(__file__).resolve().parents[2] / "missions" / "fleet.toml"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--px4", metavar="DIR", help=f"PX4 SITL build (default: ${ENV_PX4})")
    parser.add_argument(
        "--fleet",
        default=str(DEFAULT_FLEET),
        help="fleet file whose vehicles the SITL vehicles stand in for (missions/fleet.toml)",
    )
    parser.add_argument(
        "--spawn",
        choices=SPAWNS,
        default="formation",
        help="vehicles on their take-off formation spots, or all at one point",
    )
    parser.add_argument(
        "--navigation",
        choices=tuple(NAVIGATION_PARAMS),
        default="mocap",
        help="by the virtual payload's motion capture, one frame for all (default), or by PX4's "
        "own GPS, each EKF in a frame of its own",
    )
    parser.add_argument(
        "--physics",
        choices=PHYSICS,
        default="sih",
        help="PX4's own SIH quadrotors with the virtual payload hung from them (default), or "
        "the project's lockstep multilift simulator: PX4 flies rigid-body quadrotors on its "
        "motor outputs, feels the cables and reports batteries fed by its rotors' power",
    )
    parser.add_argument(
        "--run-dir",
        metavar="DIR",
        help="PX4 working folders, parameter copies and fleet.toml (kept; default: a "
        "temporary folder, removed at the end)",
    )
    parser.add_argument(
        "--no-params",
        action="store_true",
        help="leave PX4's parameter defaults (apply the files later with `params apply`)",
    )


def run(args: argparse.Namespace) -> int:
    try:
        template = load_fleet(args.fleet)
    except FleetConfigError as exc:
        print(f"groundstation sitl: {exc}", file=sys.stderr)
        return 2
    try:  # stand-ins for a fleet in the air would send to the ports its flight holds
        check_ports_free(template)
    except FleetError as exc:
        print(f"groundstation sitl: {exc}; no PX4 started", file=sys.stderr)
        return 1
    try:
        build = Px4Build.find(args.px4)
    except Px4Error as exc:
        print(f"groundstation sitl: {exc}", file=sys.stderr)
        return 2
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP):
        signal.signal(sig, lambda *_: stop.set())
    sitl = SitlFleet(
        build,
        template,
        args.spawn,
        args.run_dir,
        apply_params=not args.no_params,
        navigation=args.navigation,
        physics=args.physics,
    )
    try:
        print(
            f"starting {len(template.vehicles)} PX4 SITL vehicles ({args.physics}, "
            f"{args.spawn}, {args.navigation}) in {sitl.run_dir}",
            flush=True,
        )
        sitl.start()
        for px4 in sitl.instances:
            print(
                f"  PX4 instance {px4.instance}: system {px4.system_id}, API link "
                f"udpin://127.0.0.1:{px4.ports.api_send}, output {px4.output_path}"
            )
        kind = "virtual payload" if sitl.physics == "sih" else "payload (multilift physics)"
        print(f"  {kind}: {sitl.config.payload.url}, system {sitl.config.payload.system_id}")
        print(
            f"fleet file: {sitl.fleet_path}\nfly it: groundstation fly --fleet "
            f"{sitl.fleet_path} --plan missions/plans/hardware.plan.json\n"
            "Ctrl-C stops the vehicles",
            flush=True,
        )
        dead: set[int] = set()
        while not stop.wait(1.0):
            for px4 in sitl.instances:
                if not px4.alive() and px4.instance not in dead:
                    dead.add(px4.instance)
                    print(
                        f"PX4 instance {px4.instance} (system {px4.system_id}) exited; "
                        f"its output: {px4.output_path}",
                        flush=True,
                    )
    except Px4Error as exc:
        print(f"groundstation sitl: {exc}", file=sys.stderr)
        return 1
    finally:
        sitl.stop()
        print("stopped: every PX4 instance and the simulator this command started", flush=True)
    return 0
