"""`groundstation demo [--log-dir DIR] [--plan PLAN]`: the main job on a fresh machine.

Flies the hardware mission headless against the SITL-mock twice, first with the proposed
controller (load-distribution plan + neighbouring feedback, the paper's case 1), then with
the baseline (polynomial reference + real-time allocation, case 2), each on a fresh mock so
both start from the same state, writes both MCAP logs and prints the energy comparison of
the paper's Table 5.
"""

from __future__ import annotations

import argparse
import asyncio
import sys
from pathlib import Path

from groundstation.fleet.config import load_fleet
from groundstation.fly.assembly import FlightSpec
from groundstation.fly.flags import DEFAULT_FLEET
from groundstation.fly.headless import fly_headless
from groundstation.fly.target import MockRequest
from groundstation.mission.config import RunnerConfig
from groundstation.mission.result import FlightResult
from groundstation.mission.script import load_script
from groundstation.planning.planfile import load_plan
from groundstation.report.cli import report_for
from groundstation.report.render import text_table, write_report

DEFAULT_PLAN = DEFAULT_FLEET.parent / "plans" / "hardware.plan.json"
PAPER_TABLE5 = (
    "paper, Table 5 (case 1 / case 2): tension variance 0.0076 / 0.2092 N², individual "
    "power 189.14 / 191.44 W, total power 756.7 / 765.8 W, power std 6.011 / 7.642 W"
)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--log-dir", default="logs", help="where the two logs go (default: logs)")
    parser.add_argument("--plan", default=str(DEFAULT_PLAN), help="plan file (default: hardware)")


async def _fly(controller: str, plan_path: str, log_dir: str) -> tuple[FlightResult, Path]:
    """One flight of the default script on a fresh mock (`fly --headless --mock`'s)."""
    fleet_config = load_fleet(DEFAULT_FLEET)
    plan = load_plan(plan_path, fleet_config.model)
    spec = FlightSpec(fleet_config, MockRequest(), RunnerConfig(controller=controller), log_dir)
    print(f"\n=== {controller}: flying {plan.mission_name!r}", flush=True)
    return await fly_headless(spec, plan, plan_path, load_script(None), "groundstation demo")


def run(args: argparse.Namespace) -> int:
    flights = [asyncio.run(_fly(c, args.plan, args.log_dir)) for c in ("ldp", "baseline")]
    failed = [str(path) for result, path in flights if not result.ok]
    if failed:
        print(
            f"groundstation demo: flight did not land normally: {', '.join(failed)}",
            file=sys.stderr,
        )
        return 1
    reports = [report_for(str(path), False, 0.02) for _, path in flights]
    out_dir = Path(args.log_dir) / f"{flights[0][1].stem}_vs_baseline_report"
    written = write_report(reports, out_dir)
    print("\n=== energy report over FOLLOW_TRAJ (1: proposed, 2: baseline)\n")
    print(text_table(reports), end="")
    print(f"\n{PAPER_TABLE5}")
    print(f"written: {', '.join(str(p) for p in written)}")
    return 0
