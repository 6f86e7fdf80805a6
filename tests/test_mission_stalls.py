"""The stall meter: what a late tick's gap was spent on (CPU, garbage collection), and the
schedule saying it."""

from __future__ import annotations

import asyncio
import gc
import re
import time

from groundstation.clock import Clock
from groundstation.mission.schedule import Schedule
from groundstation.mission.stalls import Gap, StallMeter


def test_a_gap_counts_this_processs_cpu_and_its_garbage_collections():
    with StallMeter() as meter:
        meter.gap()
        until = time.thread_time() + 0.05
        while time.thread_time() < until:
            pass
        busy = meter.gap()
        gc.collect()
        collected = meter.gap()
        time.sleep(0.05)
        slept = meter.gap()
    assert busy.cpu_s >= 0.05 and busy.wall_s >= 0.05 and busy.gc_s >= 0.0
    assert collected.gc_s > 0.0
    assert slept.wall_s >= 0.05
    assert meter._on_gc not in gc.callbacks  # unhooked on exit


def test_a_gap_says_where_its_time_went():
    text = Gap(0.52, 0.481, 0.45).describe()
    assert text == (
        "in the 520 ms since the previous tick this process ran 481 ms of CPU and spent "
        "450 ms collecting garbage"
    )


def test_the_tick_after_a_busy_one_says_the_cpu_it_ran_and_failing_ticks_go_on():
    """The schedule on the wall clock: the first tick holds the CPU for 0.5 s of its own and
    every tick raises; the late tick after it says where its time went, the failures are
    counted and said, and the ticks go on, skipping the missed slots."""
    said, failures, ticked = [], [], []
    schedule = Schedule(Clock(), 1 / 50)

    def tick(index, scheduled_s, now_s, late_s):
        ticked.append(index)
        if len(ticked) == 1:
            until = time.thread_time() + 0.5
            while time.thread_time() < until:
                pass
        if len(ticked) == 5:
            schedule.stop()
        raise FloatingPointError("controller blew up")

    asyncio.run(schedule.run(tick, said.append, lambda exc, was_said: failures.append(was_said)))
    late = [text for text in said if " ms late: " in text]
    assert late, said
    cpu_ms = int(re.search(r"ran (\d+) ms of CPU", late[0])[1])
    assert cpu_ms >= 500, late
    assert len(failures) == schedule.failures == 5 and failures[0]  # the first one said
    assert ticked[:2] == [0, 1] and ticked[2] >= 25  # the late tick, then 0.5 s of slots skipped
    assert schedule.late_ticks >= 1
