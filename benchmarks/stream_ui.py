"""The setpoint stream of benchmarks/stream.py with the operator's UI running beside it.

Three rows per rate, measured side by side in one run at the same receiver (the stand-in
vehicles of stream.py): the runner headless on the main loop (stream.py's own figure); the
runner on a background thread's loop with no UI (how `groundstation fly` runs it, to separate
the thread from the UI); and the same with the Textual app drawing every record on the main
thread (Textual's headless driver, 150×50: all rendering, no terminal writes). The aim: the
UI costs the stream's p99 inter-arrival no more than 1 ms.

    .venv/bin/python benchmarks/stream_ui.py [--seconds 20]
"""

from __future__ import annotations

import argparse
import asyncio
import sys
import threading
from collections import deque
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from stream import ROOT, _stream

from groundstation.fleet.config import load_fleet
from groundstation.mission.machine import State
from groundstation.operator.gamepad import GamepadStatus
from groundstation.tui.app import GroundStationApp
from groundstation.tui.plans import list_plans
from groundstation.tui.view import LogLine


class BenchLink:
    """A view-only link: the runner's records in, no commands out."""

    def __init__(self) -> None:
        self.feed: deque = deque()
        self.plans = list_plans(ROOT / "missions" / "plans")
        self.selected = 0
        self.loaded = self.plans[0]
        self.fleet_config = load_fleet(ROOT / "missions" / "fleet.toml")
        self.loaded_plan = None
        self.state = State.GROUND

    def gamepad_status(self) -> GamepadStatus:
        return GamepadStatus(False)

    def command(self, command, source: str) -> None:
        raise AssertionError("the benchmark sends no commands")

    def note(self, kind: str, text: str, ok: bool = True) -> None:
        self.feed.append(LogLine(0, kind, text, ok))


def _threaded(rate_hz: float, seconds: float, ui: bool):
    """stream.py's measurement with the runner on its own thread, the UI (or nothing) here."""
    link = BenchLink()
    out: list = []
    thread = threading.Thread(
        target=lambda: out.append(asyncio.run(_stream(rate_hz, seconds, [link.feed.append])))
    )
    app = GroundStationApp(link)

    async def drive() -> float:
        async with app.run_test(size=(150, 50)) as pilot:
            thread.start()
            while thread.is_alive():
                await pilot.pause(0.5)
        return app.measured_refresh_hz

    if ui:
        refresh_hz = asyncio.run(drive())
    else:
        thread.start()
        thread.join()
        refresh_hz = float("nan")
    return (*out[0], refresh_hz)


def _row(label: str, rate: float, arrivals, cpu_share: float, wall: float, extra: str = ""):
    gaps = np.concatenate([np.diff(a) for a in arrivals]) * 1000
    achieved = np.mean([len(a) / wall for a in arrivals])
    p99 = np.percentile(gaps, 99)
    print(
        f"{label:<14} {rate:6.0f} {achieved:9.2f} {100 * (achieved / rate - 1):+6.2f}% "
        f"{np.percentile(gaps, 50):7.2f} {p99:7.2f} {gaps.max():7.2f} {100 * cpu_share:6.1f}"
        f"{extra}",
        flush=True,
    )
    return p99


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=20.0)
    args = ap.parse_args()
    print(
        f"{'mode':<14} {'rate':>6} {'achieved':>9} {'vs req':>7} {'p50 ms':>7} {'p99 ms':>7} "
        f"{'max ms':>7} {'CPU %':>6}"
    )
    for rate in (50.0, 100.0):
        base = _row("headless", rate, *asyncio.run(_stream(rate, args.seconds)))
        arrivals, cpu, wall, _ = _threaded(rate, args.seconds, ui=False)
        thread = _row("thread, no UI", rate, arrivals, cpu, wall)
        arrivals, cpu, wall, refresh = _threaded(rate, args.seconds, ui=True)
        ui = _row("thread + UI", rate, arrivals, cpu, wall, f"   UI {refresh:.1f} Hz")
        print(
            f"  p99 with the UI − headless: {ui - base:+.2f} ms; − thread alone: "
            f"{ui - thread:+.2f} ms (aim ≤ +1 ms)",
            flush=True,
        )


if __name__ == "__main__":
    main()
