"""The re-planner solving in this process, on a thread, timed by the flight's clock.

:class:`InlineReplanner` is a :class:`~groundstation.control.replanner.Replanning`, as the
worker process's :class:`~groundstation.control.replanner.Replanner` is, with its solver:
the worker's own `ReplanWorker` (the same NLP, warm start from the previous re-plan, sweep
and feedback table), run on one thread through the running loop's `run_in_executor`. For
simulated time (:mod:`groundstation.simtime`): the virtual loop holds its time still while
the thread works, so the NLP's build and every solve take no simulated time. In real time a
solve on a thread would hold the interpreter beside the control loop: flights there keep the
worker process.

Deterministic on a virtual clock: an answer (and the build) is taken only at a later time of
the flight's clock than it was asked at, when the thread has surely finished (the virtual
time cannot pass while it works), so it comes at the first poll after the request whatever
the thread's wall time. Latencies and deadlines are the flight clock's. The summary's solve,
gains and worker times are converted to the flight's clock at the rate it ran while the
thread worked (zero in simulated time; the wall times themselves are kept in
`wall_summaries`, never in an answer). IPOPT's wall-time guard is `wall_limit_s`, not the
runner's deadline: on the flight's clock a solve takes no time, so only a hopeless solve on
a machine loaded beyond that guard could make an answer depend on the wall clock.
"""

from __future__ import annotations

import asyncio
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import replace

from groundstation.clock import WALL, Clock
from groundstation.control.replanner import (
    DEFAULT_DEADLINE_S,
    DEFAULT_SOLVE_LIMIT_S,
    GainSettings,
    ReplanAnswer,
    ReplanRequest,
    ReplanSummary,
    ReplanWorker,
    late_answer,
    with_latency,
)
from groundstation.planning.mission import Mission
from groundstation.planning.state import PayloadState

WALL_LIMIT_S = 60.0  # IPOPT's wall-time guard on a solve (the planner's own default)


class InlineReplanner:
    """A `Replanning` solving on a thread; see the module docstring. Made on the
    running loop (the runner's `run`), which its threads are handed to."""

    def __init__(
        self,
        mission: Mission,
        gains: GainSettings | None = None,
        solve_limit_s: float = DEFAULT_SOLVE_LIMIT_S,
        *,
        clock: Clock = WALL,
        wall_limit_s: float = WALL_LIMIT_S,
    ) -> None:
        self.clock = clock
        # `Replanner`'s IPOPT limit, kept for its interface: on `clock` a solve takes no time
        self.solve_limit_s = solve_limit_s
        self.wall_summaries: list[ReplanSummary] = []  # each answer's summary, wall times
        self._loop = asyncio.get_running_loop()
        self._executor = ThreadPoolExecutor(1, thread_name_prefix="inline-replanner")
        self._worker: ReplanWorker | None = None  # the thread's, set by the build on it
        self._ready = False
        self._started_s = clock.now_s()
        settings = gains or GainSettings()
        self._build = self._loop.run_in_executor(
            self._executor, self._built, mission, settings, wall_limit_s
        )
        self._next_id = 1
        # id, sent and deadline (clock s), the thread's future
        self._pending: tuple[int, float, float, asyncio.Future] | None = None
        self._closed = False

    def __enter__(self) -> InlineReplanner:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    @property
    def busy(self) -> bool:
        return self._pending is not None

    def forget(self) -> None:
        """Drop the pending request: its answer, when the thread has it, is ignored."""
        self._pending = None

    def check_ready(self) -> bool:
        """Without waiting: has the NLP been built (seen at a later clock time than the build
        was started)? RuntimeError if building it failed."""
        if self._ready:
            return True
        if self._closed:
            raise RuntimeError("re-planner closed")
        if not self._build.done() or self.clock.now_s() <= self._started_s:
            return False
        if (exc := self._build.exception()) is not None:
            raise RuntimeError(f"re-planner failed to start: {type(exc).__name__}: {exc}")
        self._ready = True
        return True

    def request(
        self,
        state: PayloadState,
        to: str | None = None,
        *,
        duration_s: float | None = None,
        warm_from_s: float | None = None,
        deadline_s: float = DEFAULT_DEADLINE_S,
    ) -> int:
        """Ask for a plan from `state` to waypoint `to`; returns the request's id. One at a
        time: RuntimeError while one is pending. One asked before the NLP is built waits for
        it on the thread."""
        if self._pending is not None:
            raise RuntimeError(f"re-plan {self._pending[0]} is still pending")
        if not deadline_s > 0:
            raise ValueError(f"deadline_s {deadline_s}: allowed > 0")
        request_id, self._next_id = self._next_id, self._next_id + 1
        job = ReplanRequest(request_id, state, to, duration_s, warm_from_s)
        future = self._loop.run_in_executor(self._executor, self._answer, job)
        now = self.clock.now_s()
        self._pending = (request_id, now, now + deadline_s, future)
        return request_id

    def poll(self, timeout_s: float = 0.0) -> ReplanAnswer | None:
        """The pending request's answer (at a later clock time than it was asked at), its
        "late" verdict at the deadline, or None yet. Never waits: `timeout_s` is accepted
        for the `Replanning` interface (a thread waiting here would hold the loop)."""
        if self._pending is None:
            return None
        request_id, sent, deadline, future = self._pending
        now = self.clock.now_s()
        if future.done() and now > sent:
            self._pending = None
            if now > deadline:
                return late_answer(request_id, now - sent, deadline - sent)
            return with_latency(future.result(), now - sent)
        if now >= deadline:
            self._pending = None
            return late_answer(request_id, now - sent, deadline - sent)
        return None

    def close(self) -> None:
        """Stop the thread (after any solve it is in); safe from another thread."""
        self._closed = True
        self._executor.shutdown(wait=True, cancel_futures=True)

    def _built(self, mission: Mission, settings: GainSettings, wall_limit_s: float) -> None:
        """On the thread: build the worker (its NLP, compiled functions, a first solve)."""
        self._worker = ReplanWorker(mission, settings, wall_limit_s)

    def _answer(self, job: ReplanRequest) -> ReplanAnswer:
        """On the thread: the worker's answer, its times on the flight's clock."""
        if self._worker is None:  # the build failed (check_ready says why)
            return ReplanAnswer(job.request_id, False, "re-planner failed to start", False, 0.0)
        clock0, wall0 = self.clock.now_s(), time.perf_counter()
        answer = self._worker.answer(job)
        clock_s, wall_s = self.clock.now_s() - clock0, time.perf_counter() - wall0
        s = answer.summary
        if s is None:
            return answer
        self.wall_summaries.append(s)
        rate = clock_s / wall_s if wall_s > 0 else 0.0  # flight clock s per wall s
        on_clock = replace(
            s,
            solve_time_s=s.solve_time_s * rate,
            gains_time_s=s.gains_time_s * rate,
            worker_time_s=s.worker_time_s * rate,
        )
        return replace(answer, summary=on_clock)
