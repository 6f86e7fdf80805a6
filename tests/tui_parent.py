"""A stand-in UI process for tests/test_tui_link.py: it starts the flight side against a
running mock, takes off, says when the four are airborne, then waits to be killed.

    python -m tests.tui_parent URL,URL,… CONTROL_PORT LOG_DIR CLOCK_PATH
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

from groundstation.fleet.config import load_fleet
from groundstation.fly.assembly import FlightSpec
from groundstation.fly.plans import list_plans
from groundstation.fly.target import MockTarget
from groundstation.mission.machine import State
from groundstation.mission.records import TickRecord
from groundstation.operator.commands import Command
from groundstation.tui.link import FlightLink

ROOT = Path(__file__).resolve().parents[1]
CLIMBED_M = 0.3


def main(argv: list[str]) -> int:
    urls, control_port, log_dir = tuple(argv[1].split(",")), int(argv[2]), argv[3]
    clock_path = argv[4]  # the mock's simulated time
    plans = list_plans(ROOT / "missions" / "plans")
    hardware = next(i for i, c in enumerate(plans) if c.mission == "hardware")
    target = MockTarget(urls, control_port, clock_path=clock_path)
    spec = FlightSpec(load_fleet(ROOT / "missions" / "fleet.toml"), target, log_dir=str(log_dir))
    link = FlightLink(spec, plans, hardware)
    link.start()
    print(f"flight side {link.process.pid}", flush=True)
    if not link.ready.wait(90) or not link.runner_started:
        print(f"not ready: {link.error}", flush=True)
        return 1
    link.command(Command.TAKE_OFF, "keyboard")
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:
        while link.feed:
            r = link.feed.popleft()
            if (
                isinstance(r, TickRecord)
                and r.state is State.TAKE_OFF
                and all(v.armed and -v.pos_ned_m[2] > CLIMBED_M for v in r.snapshot.vehicles)
            ):
                print("airborne", flush=True)
                time.sleep(600)  # until killed
                return 0
        time.sleep(0.02)
    print("never airborne", flush=True)
    return 1


if __name__ == "__main__":
    sys.exit(main(sys.argv))
