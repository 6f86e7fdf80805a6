"""An asyncio event loop on a virtual clock, and the flight :class:`Clock` that reads it.

:class:`VirtualTimeLoop` is a selector event loop whose `time()` is virtual (seconds from 0).
Whenever the loop would wait (nothing ready, no socket event pending), its selector jumps
the virtual time to the next timer instead of waiting for it, so every `asyncio.sleep`,
`wait_for` and call_later runs at once in simulated time and in the same order each run.

Work handed to threads (`run_in_executor`, hence `asyncio.to_thread`) holds the virtual time
still until it completes: while any is in flight the selector waits for real on its
completion (the loop's self-pipe wakes it) instead of jumping ahead. Callbacks already due
still run meanwhile, at the frozen time. A thread whose future is cancelled stops holding
the time though it still runs.

Limits: a thread that waits on the loop while the loop needs time to pass (a coroutine
sleeping on its behalf) deadlocks, as nothing moves the clock; sockets are polled without
waiting, so real I/O with a peer outside the process sees the virtual time race ahead.
"""

from __future__ import annotations

import asyncio
import selectors

from groundstation.clock import Clock

#: The UTC the virtual time 0 stands for (2026-01-01T00:00:00Z): fixed, so logs are the same
#: each run.
UTC_AT_ZERO_NS = 1_767_225_600 * 10**9


class _JumpingSelector(selectors.BaseSelector):
    """The real selector, polled without waiting; an idle wait jumps the loop's time."""

    def __init__(self, loop: VirtualTimeLoop) -> None:
        self._real = selectors.DefaultSelector()
        self._loop = loop

    def register(self, fileobj, events, data=None):
        return self._real.register(fileobj, events, data)

    def unregister(self, fileobj):
        return self._real.unregister(fileobj)

    def modify(self, fileobj, events, data=None):
        return self._real.modify(fileobj, events, data)

    def get_map(self):
        return self._real.get_map()

    def close(self) -> None:
        self._real.close()

    def select(self, timeout=None):
        events = self._real.select(0)
        if events or timeout == 0:
            return events
        if self._loop.threads_in_flight or timeout is None:  # time stands still: wait
            return self._real.select(None)
        self._loop.advance(timeout)
        return []


class VirtualTimeLoop(asyncio.SelectorEventLoop):
    """A selector event loop whose time is virtual; see the module docstring."""

    def __init__(self) -> None:
        self._virtual_s = 0.0
        self.threads_in_flight = 0
        super().__init__(_JumpingSelector(self))

    def time(self) -> float:
        return self._virtual_s

    def advance(self, duration_s: float) -> None:
        """Move the virtual time on by `duration_s` (the loop's own idle wait)."""
        self._virtual_s += max(0.0, duration_s)

    def skip_to(self, delay_s: float) -> bool:
        """Move the time on by `delay_s` at once, if nothing else would run before then:
        no callback ready, no timer due by then, no thread holding the time. What the
        loop's own idle wait would do after `await asyncio.sleep(delay_s)`, with the same
        float arithmetic, without the round trip through the loop; False (nothing moved)
        when something else has to run first."""
        now = self._virtual_s
        when = now + delay_s  # as call_at(time() + delay)
        if self._ready or self.threads_in_flight or delay_s <= 0.0:
            return False
        if self._scheduled and self._scheduled[0].when() <= when:
            return False
        self._virtual_s += max(0.0, when - now)  # as advance(when - time())
        return True

    def run_in_executor(self, executor, func, *args):
        future = super().run_in_executor(executor, func, *args)
        self.threads_in_flight += 1
        future.add_done_callback(self._thread_done)
        return future

    def _thread_done(self, _future) -> None:
        self.threads_in_flight -= 1


class VirtualClock(Clock):
    """The flight's clock on a :class:`VirtualTimeLoop`: its time, UTC from
    :data:`UTC_AT_ZERO_NS`, sleeps on the loop."""

    def __init__(self, loop: VirtualTimeLoop) -> None:
        self._loop = loop

    def now_s(self) -> float:
        return self._loop.time()

    def utc_ns(self, now_s: float | None = None) -> int:
        return UTC_AT_ZERO_NS + round((self.now_s() if now_s is None else now_s) * 1e9)

    async def sleep(self, duration_s: float) -> None:
        await asyncio.sleep(max(0.0, duration_s))
