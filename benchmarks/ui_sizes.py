"""The operator's UI at a field laptop's and a desk's terminal sizes: its process's CPU share
and refresh rate while it draws a 50 Hz FOLLOW_TRAJ feed (the recorded records of the TUI
tests, Textual's headless driver), per size, and each size's CPU per frame as a ratio to
150×50's (the size benchmarks/stream_ui.py measures the stream beside), in the same run.

    .venv/bin/python benchmarks/ui_sizes.py [--seconds 10] [--repeats 3]

With PYTHONPATH set to another checkout it measures that checkout's UI (and records) the
same way, e.g. an older layout, for a comparison run beside this one.
"""

from __future__ import annotations

import argparse
import asyncio
import os
import sys
import time
from pathlib import Path

import numpy as np

from groundstation.mission.machine import State
from groundstation.mission.records import TickRecord
from groundstation.tui.app import GroundStationApp

sys.path.append(str(Path(__file__).resolve().parents[1]))  # after PYTHONPATH's checkout
from tests.tui_recorded import RATE_HZ, RecordedLink, command, snapshot

SIZES = ((150, 50), (160, 48), (100, 30), (80, 24))
T_FOLLOW_S = 1017.0  # when the recorded FOLLOW_TRAJ began (its plan time 0)


async def _measure(width: int, height: int, seconds: float) -> tuple[float, float]:
    """(UI CPU share, refresh Hz) over `seconds` of live ticks at RATE_HZ."""
    link = RecordedLink(State.FOLLOW_TRAJ)
    app = GroundStationApp(link)
    async with app.run_test(size=(width, height)) as pilot:
        await pilot.pause(0.5)
        t0, cpu0, k = time.monotonic(), sum(os.times()[:2]), 0
        while (now := time.monotonic()) - t0 < seconds:
            while k < (now - t0) * RATE_HZ:
                t = T_FOLLOW_S + 5.0 + k / RATE_HZ
                plan_t = t - T_FOLLOW_S
                tick = TickRecord(
                    k, t, 0.0, State.FOLLOW_TRAJ, snapshot(t, True), None, command(plan_t), plan_t
                )
                link.feed.append(tick)
                k += 1
            await asyncio.sleep(0.01)
        cpu = (sum(os.times()[:2]) - cpu0) / (time.monotonic() - t0)
    return cpu, app.measured_refresh_hz


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=10.0)
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()
    per_frame: dict[tuple[int, int], list[float]] = {}
    print("size      UI CPU %  refresh Hz  CPU ms per frame")
    for _ in range(args.repeats):
        for size in SIZES:
            cpu, hz = asyncio.run(_measure(*size, args.seconds))
            ms = 1000 * cpu / hz if hz > 0 else float("nan")
            per_frame.setdefault(size, []).append(ms)
            print(
                f"{size[0]:>3}×{size[1]:<4}  {100 * cpu:7.1f}  {hz:10.1f}  {ms:16.2f}", flush=True
            )
    base = np.median(per_frame[SIZES[0]])
    print("\nCPU per frame, median over the repeats, as a ratio to 150×50's:")
    for size, values in per_frame.items():
        print(f"  {size[0]}×{size[1]}: {np.median(values):.2f} ms ({np.median(values) / base:.2f})")


if __name__ == "__main__":
    main()
