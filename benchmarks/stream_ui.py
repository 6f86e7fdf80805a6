"""The setpoint stream of benchmarks/stream.py with the operator's UI running beside it.

Two rows per rate and repeat, measured in one run at the same receiver (the stand-in vehicles
of stream.py): the runner headless in this process (stream.py's own figure), and the runner
in a child process as `groundstation fly` runs it, sending its records in batches over a pipe
(groundstation.fly.wire) to the Textual app drawing them here (Textual's headless driver,
150×50: all rendering, no terminal writes). The aim: the UI costs the stream's p99
inter-arrival no more than 1 ms.

    .venv/bin/python benchmarks/stream_ui.py [--seconds 20] [--repeats 3]

Per row: achieved rate, inter-arrival p50/p99/max over all four vehicles, the runner
process's CPU share; the share of the window a CPU of the machine was paused (its
real-time probe stalled, benchmarks/machine_pauses.py) and p99/max of the net gaps
(each gap less the paused time inside it); with the UI also its refresh rate and its
process's CPU share. Then, per rate, the spread of p99 over the repeats and the
UI − headless difference of each pair: over the gaps as measured, and net of the pauses,
which leaves out what the hypervisor does to every process alike.
"""

from __future__ import annotations

import argparse
import asyncio
import multiprocessing as mp
import os
import sys
import threading
import time
from collections import deque
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from machine_pauses import PauseProbe
from stream import HEADER, ROOT, StreamFigures, _stream, row, warn_unless_realtime

from groundstation.fleet.config import load_fleet
from groundstation.fly.plans import list_plans
from groundstation.fly.wire import BatchSender, LogLine, SideStatus, receive_batches
from groundstation.mission.machine import State
from groundstation.mission.records import TickRecord
from groundstation.operator.gamepad import GamepadStatus
from groundstation.tui.app import GroundStationApp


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


def _side(rate_hz: float, seconds: float, records, out) -> None:
    """The child: stream.py's measurement, its records batched to the UI as the flight side
    sends them."""
    sender = BatchSender(records, SideStatus, lambda: None)
    sender.start()
    try:
        out.put(asyncio.run(_stream(rate_hz, seconds, [sender.append])))
    finally:
        sender.close()
        records.close()


def _beside_ui(rate_hz: float, seconds: float):
    """The runner in a child process, the app drawing its records in this one."""
    ctx = mp.get_context("spawn")
    records_in, records_out = ctx.Pipe(duplex=False)
    out = ctx.Queue()
    child = ctx.Process(target=_side, args=(rate_hz, seconds, records_out, out))
    link = BenchLink()
    received = [0]

    def on_batch(_status, batch) -> None:
        received[0] += sum(isinstance(r, TickRecord) for r in batch)
        link.feed.extend(batch)

    receiver = threading.Thread(target=receive_batches, args=(records_in, on_batch))
    app = GroundStationApp(link)

    async def drive() -> tuple[float, float]:
        async with app.run_test(size=(150, 50)) as pilot:
            child.start()
            records_out.close()
            receiver.start()
            cpu0, wall0 = sum(os.times()[:2]), time.monotonic()
            while receiver.is_alive():
                await pilot.pause(0.5)
            ui_cpu = (sum(os.times()[:2]) - cpu0) / (time.monotonic() - wall0)
        return app.measured_refresh_hz, ui_cpu

    refresh_hz, ui_cpu = asyncio.run(drive())
    result = out.get(timeout=30)
    child.join(30)
    streamed = len(result[0][0])  # setpoints vehicle 1 got in the window: one per tick
    assert received[0] >= streamed, f"the UI saw {received[0]} ticks of {streamed}+"
    return (*result, refresh_hz, ui_cpu)


def _summary(title: str, figures: dict, field: str) -> None:
    print(f"\n{title} (ms): min / median / max over the repeats")
    for rate in (50.0, 100.0):
        base = np.array([getattr(f, field) for f in figures[rate, "headless"]])
        ui = np.array([getattr(f, field) for f in figures[rate, "ui"]])
        diff = ui - base
        print(
            f"  {rate:3.0f} Hz  headless {base.min():6.2f} / {np.median(base):6.2f} / "
            f"{base.max():6.2f}   UI beside {ui.min():6.2f} / {np.median(ui):6.2f} / "
            f"{ui.max():6.2f}   UI − headless per pair: "
            + ", ".join(f"{d:+.2f}" for d in diff)
            + f" (median {np.median(diff):+.2f}; aim ≤ +1 ms)",
            flush=True,
        )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=20.0)
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()
    print(HEADER)
    figures: dict[tuple[float, str], list[StreamFigures]] = {}
    realtime = True
    for rep in range(args.repeats):
        print(f"-- repeat {rep + 1} of {args.repeats}", flush=True)
        for rate in (50.0, 100.0):
            with PauseProbe() as probe:
                headless = asyncio.run(_stream(rate, args.seconds))
            base = row("headless", rate, probe, *headless)
            realtime &= probe.realtime
            with PauseProbe() as probe:
                arrivals, cpu, wall, refresh, ui_cpu = _beside_ui(rate, args.seconds)
            extra = f"   UI {refresh:.1f} Hz, UI process CPU {100 * ui_cpu:.1f} %"
            ui = row("UI beside", rate, probe, arrivals, cpu, wall, extra)
            realtime &= probe.realtime
            figures.setdefault((rate, "headless"), []).append(base)
            figures.setdefault((rate, "ui"), []).append(ui)
    _summary("p99 inter-arrival, all gaps", figures, "p99_ms")
    if realtime:
        _summary("p99 inter-arrival net of the machine's pauses", figures, "p99_net_ms")
        _summary("p99 inter-arrival over the gaps no pause touched", figures, "p99_out_ms")
    warn_unless_realtime(realtime)


if __name__ == "__main__":
    main()
