"""Re-planning off the control loop: a worker process that plans from a measured state.

The control loop must never wait for a solve: IPOPT and the sweep hold the interpreter for
tens of milliseconds. :class:`Replanner` starts one worker process (a fresh interpreter, so
it shares nothing with the caller's threads and event loop; started as a plain subprocess,
so a daemonic process such as the TUI's flight side may have one) that keeps the mission's
NLP built and answers one request at a time: from a measured :class:`PayloadState` to a
waypoint at rest, it returns the plan, the feedback table of its gains (what
:class:`~groundstation.control.feedback.NeighbouringFeedback` flies) and a summary, or the
reason it failed. Each request has a deadline; an answer that has not arrived by then is
"late", and the caller gets that verdict at the deadline (the answer, if it comes, is
dropped). A re-plan along the previous re-plan (`warm_from_s`, its plan time of the state)
starts warm from that solution shifted to the new start.

    with Replanner(mission) as replanner:
        replanner.request(state, "C", deadline_s=0.5)
        ...                                  # every tick:
        answer = replanner.poll()            # None until the answer or the deadline
"""

from __future__ import annotations

import contextlib
import multiprocessing as mp
import subprocess
import sys
import time
import traceback
from dataclasses import dataclass
from multiprocessing.connection import Connection
from typing import Protocol

import numpy as np

from groundstation.control.feedback import FeedbackTable
from groundstation.control.response import SectorResponse
from groundstation.control.sweep import DEFAULT_MAX_STEP_S, DEFAULT_TERMINAL_WEIGHT, Weights, sweep
from groundstation.model import STATE_SIZE
from groundstation.planning.collocation import SolveResult
from groundstation.planning.mission import Mission, MissionError
from groundstation.planning.planfile import Plan
from groundstation.planning.planner import Planner, PlanningError, segment_mission
from groundstation.planning.state import PayloadState
from groundstation.planning.warmstart import shifted

DEFAULT_DEADLINE_S = 1.0
DEFAULT_SOLVE_LIMIT_S = 1.0  # IPOPT's wall-time limit in the worker: a hopeless solve ends
START_TIMEOUT_S = 120.0  # the worker's first answer: import, NLP build, compiled functions
WORKER_NICE = 10  # the worker's niceness added to the caller's


@dataclass(frozen=True)
class GainSettings:
    """How the worker derives the gains: named weights, law, κ, output grid step (s)."""

    weights: str = "paper"
    law: str = "bryson"
    terminal_weight: float = DEFAULT_TERMINAL_WEIGHT
    max_step_s: float = DEFAULT_MAX_STEP_S
    response: SectorResponse | None = None  # swept for the vehicles' sector response


@dataclass(frozen=True)
class ReplanSummary:
    """What an operator reads before accepting a re-plan."""

    to: str
    duration_s: float
    max_tilt_deg: float
    tension_min_n: float
    tension_max_n: float
    cost_n2: float
    iterations: int
    warm: bool
    solve_time_s: float  # IPOPT
    gains_time_s: float  # sweep and feedback table
    worker_time_s: float  # everything in the worker, request read to answer sent


@dataclass(frozen=True, eq=False)
class ReplanAnswer:
    """A re-plan's outcome. `ok`: `plan`, `table` and `summary` are set; otherwise `reason`
    says why not (`late` when the deadline passed first)."""

    request_id: int
    ok: bool
    reason: str
    late: bool
    latency_s: float  # request to answer (or to the deadline), caller's clock
    plan: Plan | None = None
    table: FeedbackTable | None = None
    summary: ReplanSummary | None = None


class Replanning(Protocol):
    """What the mission asks of a re-planner: :class:`Replanner` (a worker process) and
    :class:`~groundstation.control.inline_replanner.InlineReplanner` (a thread, on the
    flight's clock) both are one. Made as `maker(mission, gains, solve_limit_s=…)`."""

    @property
    def busy(self) -> bool: ...

    def check_ready(self) -> bool: ...

    def request(
        self,
        state: PayloadState,
        to: str | None = None,
        *,
        duration_s: float | None = None,
        warm_from_s: float | None = None,
        deadline_s: float = DEFAULT_DEADLINE_S,
    ) -> int: ...

    def poll(self, timeout_s: float = 0.0) -> ReplanAnswer | None: ...

    def forget(self) -> None: ...

    def close(self) -> None: ...


@dataclass(frozen=True)
class ReplanRequest:
    """One request to the solver: from `state` to waypoint `to` (None: the mission's goal)."""

    request_id: int
    state: PayloadState
    to: str | None
    duration_s: float | None
    warm_from_s: float | None


class Replanner:
    """One worker process planning for `mission`; see the module docstring."""

    def __init__(
        self,
        mission: Mission,
        gains: GainSettings | None = None,
        solve_limit_s: float = DEFAULT_SOLVE_LIMIT_S,
    ) -> None:
        self._conn, child = mp.Pipe()
        self._process = _WorkerProcess(child)
        child.close()
        self._conn.send((mission, gains or GainSettings(), solve_limit_s))
        self._next_id = 1
        self._pending: tuple[int, float, float] | None = None  # id, sent, deadline (monotonic)
        self._ready = False
        self._unsent = False

    def __enter__(self) -> Replanner:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    @property
    def busy(self) -> bool:
        return self._pending is not None

    def forget(self) -> None:
        """Drop the pending request: its answer, when it comes, is ignored."""
        self._pending = None

    def wait_ready(self, timeout_s: float = START_TIMEOUT_S) -> None:
        """Block until the worker has built its NLP (the first request is then not slowed)."""
        deadline = time.monotonic() + timeout_s
        while not self.check_ready():
            if not self._conn.poll(max(0.0, deadline - time.monotonic())):
                raise TimeoutError(f"re-planner worker not ready within {timeout_s:g} s")

    def check_ready(self) -> bool:
        """Without waiting: has the worker said it is ready? RuntimeError if it failed to
        start or exited."""
        if self._ready:
            return True
        try:
            if self._conn.poll(0):
                message = self._conn.recv()
                if message != "ready":
                    raise RuntimeError(f"re-planner worker failed to start: {message}")
                self._ready = True
                return True
        except (EOFError, OSError) as exc:
            raise RuntimeError(self._exit_reason()) from exc
        if not self._process.is_alive():
            raise RuntimeError(self._exit_reason())
        return False

    def request(
        self,
        state: PayloadState,
        to: str | None = None,
        *,
        duration_s: float | None = None,
        warm_from_s: float | None = None,
        deadline_s: float = DEFAULT_DEADLINE_S,
    ) -> int:
        """Ask for a plan from `state` to waypoint `to`; returns the request's id. One request
        at a time: asking while one is pending raises RuntimeError."""
        if self._pending is not None:
            raise RuntimeError(f"re-plan {self._pending[0]} is still pending")
        if not deadline_s > 0:
            raise ValueError(f"deadline_s {deadline_s}: allowed > 0")
        request_id, self._next_id = self._next_id, self._next_id + 1
        now = time.monotonic()
        self._pending = (request_id, now, now + deadline_s)
        try:
            self._conn.send(ReplanRequest(request_id, state, to, duration_s, warm_from_s))
        except (BrokenPipeError, OSError):
            self._unsent = True  # poll() answers with the worker's exit
        return request_id

    def poll(self, timeout_s: float = 0.0) -> ReplanAnswer | None:
        """The pending request's answer, its "late" verdict at the deadline, or None yet
        (after waiting up to `timeout_s`)."""
        if self._pending is None:
            return None
        request_id, sent, deadline = self._pending
        if self._unsent:
            self._unsent = False
            return self._failed(request_id, sent, self._exit_reason())
        until = min(time.monotonic() + timeout_s, deadline)
        while True:
            try:
                has_message = self._conn.poll(max(0.0, until - time.monotonic()))
                message = self._conn.recv() if has_message else None
            except (EOFError, OSError):
                return self._failed(request_id, sent, self._exit_reason())
            if message == "ready":
                self._ready = True
                continue
            if isinstance(message, ReplanAnswer):
                if message.request_id != request_id:
                    continue  # the answer to a request already declared late
                now = time.monotonic()
                self._pending = None
                if now > deadline:
                    return late_answer(request_id, now - sent, deadline - sent)
                return with_latency(message, now - sent)
            if not self._process.is_alive():
                return self._failed(request_id, sent, self._exit_reason())
            now = time.monotonic()
            if now >= deadline:
                self._pending = None
                return late_answer(request_id, now - sent, deadline - sent)
            if now >= until:
                return None

    def wait(self) -> ReplanAnswer:
        """Block for the pending request's answer or its deadline."""
        if self._pending is None:
            raise RuntimeError("no re-plan is pending")
        answer = None
        while answer is None:
            answer = self.poll(max(0.0, self._pending[2] - time.monotonic()) + 0.01)
        return answer

    def close(self) -> None:
        """Stop the worker: a ready one is asked and waited for up to 5 s, one still
        building its NLP (it reads no requests yet) is terminated at once."""
        if self._process.is_alive():
            if self._ready:
                with contextlib.suppress(BrokenPipeError, OSError):
                    self._conn.send(None)
                self._process.join(5.0)
            if self._process.is_alive():
                self._process.terminate()
                self._process.join(5.0)
        self._conn.close()

    def _failed(self, request_id: int, sent: float, reason: str) -> ReplanAnswer:
        self._pending = None
        return ReplanAnswer(request_id, False, reason, False, time.monotonic() - sent)

    def _exit_reason(self) -> str:
        self._process.join(0.1)
        return f"re-planner worker exited (code {self._process.exitcode})"


def late_answer(request_id: int, latency_s: float, deadline_s: float) -> ReplanAnswer:
    """The answer to a request not answered by its deadline."""
    return ReplanAnswer(
        request_id,
        False,
        f"late: no plan within the deadline of {deadline_s:.3g} s",
        True,
        latency_s,
    )


def with_latency(answer: ReplanAnswer, latency_s: float) -> ReplanAnswer:
    """`answer`, its latency measured on the caller's clock."""
    return ReplanAnswer(
        answer.request_id,
        answer.ok,
        answer.reason,
        False,
        latency_s,
        answer.plan,
        answer.table,
        answer.summary,
    )


class _WorkerProcess:
    """The worker's interpreter: `python -c _CHILD FD`, holding the other end of the pipe."""

    def __init__(self, child: Connection) -> None:
        fd = child.fileno()
        self._popen = subprocess.Popen(
            [sys.executable, "-c", _CHILD, str(fd), str(WORKER_NICE)],
            pass_fds=(fd,),
            stdin=subprocess.DEVNULL,
        )

    def is_alive(self) -> bool:
        return self._popen.poll() is None

    def join(self, timeout_s: float) -> None:
        with contextlib.suppress(subprocess.TimeoutExpired):
            self._popen.wait(timeout_s)

    def terminate(self) -> None:
        self._popen.terminate()

    def kill(self) -> None:
        self._popen.kill()

    @property
    def exitcode(self) -> int | None:
        return self._popen.poll()


# Niced before anything is imported: beside a control loop on the same cores, the worker's
# start (imports, NLP build: ~3 s of CPU) and every solve wait, never a tick.
_CHILD = (
    "import os, sys; os.nice(int(sys.argv[2])); "
    "from groundstation.control.replanner import child_main; child_main(sys.argv)"
)


def child_main(argv: list[str]) -> None:
    """The worker's entry point: the pipe's descriptor in argv[1], the mission the first
    message on it."""
    conn = Connection(int(argv[1]))
    try:
        mission, settings, solve_limit_s = conn.recv()
    except (EOFError, OSError):
        return
    _serve(conn, mission, settings, solve_limit_s)


def _serve(
    conn: Connection, mission: Mission, settings: GainSettings, solve_limit_s: float
) -> None:
    """The worker: build once, then answer requests until None or the pipe closes."""
    try:
        worker = ReplanWorker(mission, settings, solve_limit_s)
    except Exception as exc:  # reported to the caller, which refuses to use the worker
        conn.send(f"{type(exc).__name__}: {exc}")
        return
    conn.send("ready")
    while True:
        try:
            request = conn.recv()
        except (EOFError, OSError):
            return
        if request is None:
            return
        conn.send(worker.answer(request))


class ReplanWorker:
    """The worker's state: the planner (NLP built), the gain settings, the last solution."""

    def __init__(self, mission: Mission, settings: GainSettings, solve_limit_s: float) -> None:
        self.mission = mission
        self.settings = settings
        self.weights = Weights.named(settings.weights, mission.params.n_cables)
        self.last: tuple[str, SolveResult] | None = None  # target, solution
        # Build the NLP and warm solver, load the compiled Jacobians and run the sweep once
        # before the first request, by planning from hover at the start to the last waypoint.
        params = mission.params
        x = np.zeros(STATE_SIZE)
        x[0:3] = mission.waypoint(mission.start)
        probe = PayloadState.from_arrays(x, params.hover_input())
        first = segment_mission(mission, probe)
        self.planner = Planner(first, max_wall_time_s=solve_limit_s)
        self.planner.collocation.warm_solver()
        try:
            self.answer(ReplanRequest(0, probe, None, None, None))
        finally:
            self.last = None

    def answer(self, request: ReplanRequest) -> ReplanAnswer:
        started = time.perf_counter()
        try:
            segment = segment_mission(self.mission, request.state, request.to, request.duration_s)
            warm = None
            if (
                request.warm_from_s is not None
                and self.last is not None
                and self.last[0] == segment.segments[0].to
            ):
                warm = shifted(self.last[1], request.warm_from_s, segment)
            outcome = self.planner.solve_from(segment, request.state, warm)
            solved = time.perf_counter()
            s = self.settings
            traj = outcome.plan.trajectory
            gains = sweep(
                self.planner.model,
                traj,
                self.weights,
                s.law,
                s.terminal_weight,
                s.max_step_s,
                response=s.response,
            )
            table = FeedbackTable.build(traj, gains)
        except (PlanningError, MissionError, ValueError) as exc:
            return ReplanAnswer(request.request_id, False, str(exc), False, 0.0)
        except Exception:  # a defect: report it rather than die silently
            return ReplanAnswer(
                request.request_id,
                False,
                f"re-planner error: {traceback.format_exc()}",
                False,
                0.0,
            )
        self.last = (segment.segments[0].to, outcome.result)
        done = time.perf_counter()
        summary = outcome.plan.summary
        return ReplanAnswer(
            request.request_id,
            True,
            "",
            False,
            0.0,
            outcome.plan,
            table,
            ReplanSummary(
                to=segment.segments[0].to,
                duration_s=outcome.plan.duration_s,
                max_tilt_deg=summary["max_tilt_deg"],
                tension_min_n=summary["tension_min_n"],
                tension_max_n=summary["tension_max_n"],
                cost_n2=outcome.result.cost_n2,
                iterations=outcome.result.iterations,
                warm=warm is not None,
                solve_time_s=outcome.result.solve_time_s,
                gains_time_s=done - solved,
                worker_time_s=done - started,
            ),
        )
