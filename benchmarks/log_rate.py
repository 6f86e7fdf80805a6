"""Flight-log bytes per control tick and per second, measured on real flight logs.

For each log: its size on disk, its control ticks (one `/payload/state` message a tick), the
span of its messages, and bytes per tick and per second; then the largest bytes per tick.
`groundstation.mission.preflight.LOG_BYTES_PER_TICK` is that figure from mock flights of the
default script (`groundstation fly --mock --headless --plan missions/plans/hardware.plan.json
--log-dir DIR`, at `--rate 50` and `--rate 100`).

Run: .venv/bin/python benchmarks/log_rate.py LOG.mcap [LOG.mcap ...]
"""

from __future__ import annotations

import argparse
from pathlib import Path

from groundstation.flightlog import read_flight
from groundstation.flightlog import schemas as s


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("logs", nargs="+", type=Path)
    args = parser.parse_args()
    worst = 0.0
    print(f"{'log':<48} {'bytes':>10} {'ticks':>6} {'span s':>7} {'B/tick':>7} {'B/s':>8}")
    for path in args.logs:
        log = read_flight(path, {s.PAYLOAD_STATE})
        size, ticks = path.stat().st_size, len(log.payload.utc_ns)
        span_s = (log.end_utc_ns - log.start_utc_ns) / 1e9
        per_tick = size / ticks
        worst = max(worst, per_tick)
        print(
            f"{path.name:<48} {size:>10} {ticks:>6} {span_s:>7.1f} {per_tick:>7.0f} "
            f"{size / span_s:>8.0f}"
        )
    print(f"largest: {worst:.0f} bytes per control tick")


if __name__ == "__main__":
    main()
