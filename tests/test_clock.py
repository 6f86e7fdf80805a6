"""The flight's clock shared from a simulator: read as written, never torn, never backwards,
sleeps that wait for the simulation, and a stopped simulator noticed."""

from __future__ import annotations

import asyncio
import itertools
import subprocess
import sys
import threading
import time

import pytest

from groundstation import clock as clock_module
from groundstation.clock import WALL, ClockWriter, SharedClock, clock_at


def test_a_reader_sees_what_the_writer_publishes(tmp_path):
    writer = ClockWriter(tmp_path / "clock")
    reader = SharedClock(tmp_path / "clock")
    assert reader.now_s() == 0.0
    writer.publish(12.5)
    assert reader.now_s() == 12.5
    writer.publish(12.0)  # a clock never goes back
    assert reader.now_s() == 12.5
    # the log's UTC: simulated seconds on from the UTC at which the reader was opened
    assert reader.utc_ns(14.5) - reader.utc_ns(12.5) == 2_000_000_000
    assert abs(reader.utc_ns(0.0) - time.time_ns()) < 1e9
    assert abs(WALL.utc_ns() - time.time_ns()) < 1e8
    assert abs(WALL.utc_ns(WALL.now_s() + 1.0) - time.time_ns() - 1e9) < 1e8
    assert clock_at(None) is WALL and isinstance(clock_at(tmp_path / "clock"), SharedClock)


WRITER = """
import sys
from pathlib import Path
from groundstation.clock import ClockWriter
writer = ClockWriter(Path(sys.argv[1]))
writer.publish(1.0)
print("ready", flush=True)
k = 0
while True:
    k += 1
    writer.publish(1.0 + k * 0.004)
"""


def test_reads_beside_a_busy_writer_are_never_torn_or_backwards(tmp_path):
    """A writer process publishing as fast as it can (as the simulators do, every step):
    every read of the file is a value it wrote, and they only grow. struct.pack_into's zero
    fill was once read as 0 s (748 times in 200000 reads). The writer goes on from the 1.0 s
    it published first (it had started again at 0.008 s: a reader that got in before the
    writer's next step read that, in a loaded CI run)."""
    path = tmp_path / "clock"
    writer = subprocess.Popen(
        [sys.executable, "-c", WRITER, str(path)], stdout=subprocess.PIPE, text=True
    )
    try:
        assert writer.stdout.readline().strip() == "ready"
        reader = SharedClock(path)
        reads = [reader._read() for _ in range(200000)]  # the file as read, unguarded
    finally:
        writer.kill()
        writer.wait()
    assert min(reads) >= 1.0
    assert all(b >= a for a, b in itertools.pairwise(reads))
    steps = [(r - 1.0) / 0.004 for r in reads]
    assert all(abs(k - round(k)) < 1e-6 for k in steps)  # each one a value it wrote
    assert reads[-1] > reads[0]  # it was writing all along


def test_a_sleep_lasts_until_the_simulation_gets_there(tmp_path):
    writer = ClockWriter(tmp_path / "clock")
    reader = SharedClock(tmp_path / "clock")

    async def main() -> float:
        def advance() -> None:  # the simulation at a tenth of real time
            for k in range(1, 11):
                time.sleep(0.05)
                writer.publish(k * 0.005)

        thread = threading.Thread(target=advance)
        thread.start()
        t0 = time.monotonic()
        await reader.sleep(0.03)
        waited = time.monotonic() - t0
        thread.join()
        return waited

    waited = asyncio.run(main())
    assert reader.now_s() >= 0.03
    assert waited >= 0.25  # six of the simulation's steps, 0.05 s of wall time each


def test_a_clock_that_stops_goes_on_in_wall_time(tmp_path, monkeypatch, caplog):
    monkeypatch.setattr(clock_module, "STOPPED_AFTER_S", 0.1)
    writer = ClockWriter(tmp_path / "clock")
    writer.publish(5.0)
    reader = SharedClock(tmp_path / "clock")
    assert reader.now_s() == 5.0
    time.sleep(0.15)
    with caplog.at_level("WARNING"):
        assert reader.now_s() == pytest.approx(5.0)
    assert reader.stopped and "stood at 5.000 s" in caplog.text
    time.sleep(0.1)
    assert reader.now_s() == pytest.approx(5.25, abs=0.05)  # wall time on from where it stood
