"""The `groundstation` command: one entry point, one module per subcommand.

Each subcommand module defines `add_arguments(parser)` and `run(args) -> int`; it is imported
only when its subcommand runs, so `groundstation plan` never loads MAVSDK or Textual.
"""

from __future__ import annotations

import argparse
import importlib
import sys

SUBCOMMANDS: dict[str, tuple[str, str]] = {
    "plan": ("groundstation.planning.cli", "solve a mission file into a plan file"),
    "sim": ("groundstation.sim.cli", "closed-loop gust simulation of a plan: Tables 3 and 4"),
    "study": ("groundstation.study.cli", "gust study: plans × controllers × gusts × seeds on Dask"),
    "report": ("groundstation.report.cli", "energy report of flight logs: Table 5, plots, compare"),
    "mock": ("groundstation.mock.cli", "run the SITL-mock: PX4-like vehicles and the payload"),
    "sitl": ("groundstation.sitl.cli", "run PX4 SITL vehicles with the virtual payload"),
    "response": (
        "groundstation.response.cli",
        "measure one vehicle's response: steps, chirps, a fitted model",
    ),
    "params": ("groundstation.fleet.cli", "check, diff or apply the fleet's PX4 parameter files"),
    "keys": ("groundstation.fleet.keys", "make, provision or check the links' signing keys"),
    "fly": ("groundstation.tui.cli", "fly a plan with the fleet's vehicles (or the mock)"),
    "demo": ("groundstation.demo", "fly the hardware mission in the mock with both controllers"),
}


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    parser = argparse.ArgumentParser(prog="groundstation", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for name, (_, help_text) in SUBCOMMANDS.items():
        sub.add_parser(name, help=help_text, add_help=False)
    if not argv or argv[0] not in SUBCOMMANDS:
        parser.parse_args(argv)  # prints usage or the error and exits
        return 2
    name = argv[0]
    module = importlib.import_module(SUBCOMMANDS[name][0])
    cmd_parser = argparse.ArgumentParser(
        prog=f"groundstation {name}", description=SUBCOMMANDS[name][1]
    )
    module.add_arguments(cmd_parser)
    return int(module.run(cmd_parser.parse_args(argv[1:])) or 0)


if __name__ == "__main__":
    sys.exit(main())
