"""The drift-free control schedule: tick k at t0 + k·period on the flight's clock.

A tick that comes late says where the time went (more than STALL_SAID_S: this process's
CPU and garbage-collection time against the wall time, :mod:`~groundstation.mission.stalls`);
one more than a period late skips the missed slots rather than bursting to catch up. A tick
that raises is counted and said at most once a second; the loop goes on.
"""

from __future__ import annotations

import asyncio
import math
from collections.abc import Callable

from groundstation.clock import Clock
from groundstation.mission.stalls import StallMeter

STALL_SAID_S = 0.2  # a tick this late says where the time went (10 periods at 50 Hz)
FAILURE_SAID_EVERY_S = 1.0


class Schedule:
    """Ticks on `clock` every `period_s` until :meth:`stop`; `late_ticks` counts the ticks
    more than a period late."""

    def __init__(self, clock: Clock, period_s: float) -> None:
        self.clock = clock
        self.period_s = period_s
        self.late_ticks = 0
        self.failures = 0
        self._failure_said_s = -math.inf
        self._stop = asyncio.Event()
        self._waiters: list[asyncio.Future] = []
        self.closed = False  # run() has ended: no tick will come

    def stop(self) -> None:
        self._stop.set()

    async def next_tick(self) -> None:
        """Return once the next tick has run (at once if none will)."""
        if self.closed:
            return
        waiter = asyncio.get_running_loop().create_future()
        self._waiters.append(waiter)
        await waiter

    def _release(self) -> None:
        waiters, self._waiters = self._waiters, []
        for waiter in waiters:
            if not waiter.done():
                waiter.set_result(None)

    async def run(
        self,
        tick: Callable[[int, float, float, float], None],
        say: Callable[[str], None],
        failed: Callable[[BaseException, bool], None],
    ) -> None:
        """Call `tick(index, scheduled_s, now_s, late_s)` on the schedule; `say(text)` a late
        tick's account; `failed(exc, said)` a tick that raised (`said`: at most once a
        second, with the count so far)."""
        t0 = self.clock.now_s()
        k = 0
        try:
            with StallMeter() as meter:
                while not self._stop.is_set():
                    scheduled = t0 + k * self.period_s
                    delay = scheduled - self.clock.now_s()
                    if delay > 0:
                        await self.clock.sleep(delay)
                    now = self.clock.now_s()
                    late = now - scheduled
                    gap = meter.gap()
                    if late > STALL_SAID_S:
                        say(f"control tick {1000 * late:.0f} ms late: {gap.describe()}")
                    try:
                        tick(k, scheduled, now, late)
                    except Exception as exc:  # a bug in a phase must not end the control loop
                        self._failed(exc, now, failed)
                    self._release()
                    k += 1
                    if late > self.period_s:  # never burst to catch up: skip the missed slots
                        self.late_ticks += 1
                        k = max(k, math.floor((self.clock.now_s() - t0) / self.period_s) + 1)
        finally:
            self.closed = True
            self._release()

    def _failed(self, exc: Exception, now_s: float, failed) -> None:
        self.failures += 1
        said = now_s - self._failure_said_s >= FAILURE_SAID_EVERY_S
        if said:
            self._failure_said_s = now_s
        failed(exc, said)
