"""GOTO in the air: a re-plan from the measured payload state to a waypoint, flown on FOLLOW.

The runner owns one :class:`GotoPlanner`. It starts the re-planner worker (a process of its
own, niced, so a solve never delays a tick) when the flight starts, asks it for a plan from
the payload's measured state in the mission's frame, and keeps the answer until FOLLOW flies
it or HOVER ends. Nothing here blocks the control loop: :meth:`GotoPlanner.poll` and
:meth:`GotoPlanner.startup_news` only look.

Frames: plans are in the mission's frame (waypoints as in the mission file); the runner
flies them at `origin_ned_m`, where the mission's frame lies in the vehicles' NED frame.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np

from groundstation.control.replanner import GainSettings, ReplanAnswer, Replanner, Replanning
from groundstation.control.response import SectorResponse
from groundstation.planning.mission import Mission
from groundstation.planning.planner import FROM_STATE
from groundstation.planning.state import PayloadState

# FOLLOW flies a ready re-plan only while the payload is this close to where it was planned
# from: farther, its first reference would be a step.
STALE_POSITION_M = 0.15
STALE_SPEED_MPS = 0.3
# An answer that comes stale (the payload moved on while it was solved: the hold swings a
# pushed payload back at ~0.15 m/s, and a loaded machine solves slowly) is asked for again
# from where the payload is then, up to this many solves for one GOTO.
MAX_SOLVES = 3


def goto_targets(mission: Mission) -> tuple[str, ...]:
    """The waypoints GOTO can go to: the mission's own (not a measured start)."""
    return tuple(w for w in mission.waypoints_ned_m if w != FROM_STATE)


@dataclass(frozen=True, eq=False)
class Replan:
    """A re-plan asked for (`answer` None) or answered: from `start_ned_m` (the measured
    payload state, NED) to waypoint `to`, the mission's frame at `origin_ned_m`."""

    to: str
    origin_ned_m: np.ndarray
    start_ned_m: np.ndarray
    answer: ReplanAnswer | None = None
    solve: int = 1  # which solve of its GOTO (see MAX_SOLVES)

    def staleness(self, state_ned: np.ndarray) -> str:
        """Why the payload, now at `state_ned`, is too far from this plan's start or moving
        too fast for it to be flown without a step ("" if it is not)."""
        off = float(np.linalg.norm(state_ned[0:3] - self.start_ned_m[0:3]))
        speed = float(np.linalg.norm(state_ned[6:9]))
        if off <= STALE_POSITION_M and speed <= STALE_SPEED_MPS:
            return ""
        return (
            f"the payload is {off:.2f} m from its start and moving at {speed:.2f} m/s "
            f"(allowed {STALE_POSITION_M:g} m, {STALE_SPEED_MPS:g} m/s)"
        )

    def summary_text(self) -> str:
        s = self.answer.summary
        return (
            f"re-plan to {self.to}: {s.duration_s:.2f} s, tilt ≤ {s.max_tilt_deg:.1f}°, "
            f"tensions {s.tension_min_n:.2f}–{s.tension_max_n:.2f} N, cost {s.cost_n2:.3g} N²s, "
            f"solved in {1e3 * s.solve_time_s:.0f} ms ({s.iterations} iterations"
            f"{', warm' if s.warm else ''}), answered in {1e3 * self.answer.latency_s:.0f} ms"
        )


class GotoPlanner:
    """The re-planner worker for `mission`, and the one re-plan asked for or ready."""

    def __init__(
        self,
        mission: Mission,
        weights: str,
        deadline_s: float,
        response: SectorResponse | None = None,
        worker: Callable[..., Replanning] = Replanner,
    ) -> None:
        self.mission = mission
        self._worker = worker  # the re-planner's class (a stand-in solving inline in tests)
        self.deadline_s = deadline_s
        self.targets = goto_targets(mission)
        self._gains = GainSettings(weights=weights, response=response)
        self._replanner: Replanning | None = None
        self._failure = ""  # why the worker cannot be used
        self._announced = False  # startup_news() has said ready or failed
        self.current: Replan | None = None
        self.last_outcome = "no re-plan asked for"  # what became of the last one

    @property
    def status(self) -> str:
        """`pending`, `ready`, or what became of the last re-plan."""
        if self.current is None:
            return self.last_outcome
        return "pending" if self.current.answer is None else "ready"

    def start(self) -> None:
        """Start the worker process (~10 ms; it then builds its NLP on its own, see `ready`).
        A worker that cannot start makes GOTO refused, never the flight fail."""
        try:
            # IPOPT may take as long as the runner waits: on a loaded machine a solve that
            # needed more than the worker's default 1 s failed a re-plan the runner would
            # still have taken ("Maximum_WallTime_Exceeded" with 30 s to go)
            self._replanner = self._worker(self.mission, self._gains, solve_limit_s=self.deadline_s)
        except Exception as exc:  # e.g. no process can be started: an optional part fails
            self._failure = f"re-planner unavailable: {exc!r}"

    @property
    def ready(self) -> bool:
        """The worker is up and has built its NLP (looked up without waiting)."""
        r = self._replanner
        if r is None or self._failure:
            return False
        try:
            return r.check_ready()
        except RuntimeError as exc:
            self._failure = f"re-planner unavailable: {exc}"
            return False

    @property
    def worker_status(self) -> str:
        """`starting`, `ready`, or why the worker cannot be used: as last announced by
        :meth:`startup_news` (the tick's), so reading it never touches the worker's pipe."""
        if not self._announced:
            return "starting"
        return self._failure or "ready"

    def startup_news(self) -> tuple[str, bool] | None:
        """Once: ("re-planner ready …", True) or (why it is unavailable, False)."""
        if self._announced or not (self.ready or self._failure):
            return None
        self._announced = True
        if self._failure:
            return f"{self._failure}; GOTO is refused", False
        return f"re-planner ready: GOTO to {', '.join(self.targets)}", True

    def goto_refusal(self, to: str | None) -> str:
        """Why GOTO `to` cannot be asked for now ("" if it can)."""
        if to not in self.targets:
            return f"GOTO needs a waypoint of the mission; allowed {list(self.targets)}"
        if self._failure:
            return self._failure
        if not self.ready:
            return "re-planner still starting"
        if self.current is not None and self.current.answer is None:
            return f"re-plan to {self.current.to} under way"
        return ""

    def check_follow(self, state_ned: np.ndarray) -> str:
        """Why FOLLOW cannot start now ("" if it can: with the ready re-plan, or the plan);
        a ready re-plan the payload has left is dropped on the way."""
        c = self.current
        if c is None:
            return ""
        if c.answer is None:
            return f"re-plan to {c.to} under way: wait for it, or HOLD to drop it"
        if stale := c.staleness(state_ned):
            self.current = None
            self.last_outcome = f"re-plan to {c.to} dropped: {stale}; GOTO again"
            return self.last_outcome
        return ""

    def request(
        self, to: str, state_ned: np.ndarray, u: np.ndarray, origin_ned_m, solve: int = 1
    ) -> str:
        """Ask for a plan from the measured `state_ned` (cable inputs `u`) to `to` (`solve`:
        which solve of its GOTO); "" or why it cannot be asked for (a state with no value
        to plan from)."""
        origin = np.asarray(origin_ned_m, dtype=float)
        x = np.array(state_ned, dtype=float)
        x[0:3] -= origin
        if not (np.all(np.isfinite(x)) and np.all(np.isfinite(u))):
            self.last_outcome = f"re-plan to {to} not asked for: the payload estimate has no value"
            return self.last_outcome
        self._replanner.request(PayloadState.from_arrays(x, u), to, deadline_s=self.deadline_s)
        self.current = Replan(to, origin, np.array(state_ned, dtype=float), solve=solve)
        return ""

    def poll(self) -> Replan | None:
        """The re-plan just answered (ok, failed or late), or None; a failed one is dropped."""
        c = self.current
        if c is None or c.answer is not None or self._replanner is None:
            return None
        answer = self._replanner.poll()
        if answer is None:
            return None
        done = replace(c, answer=answer)
        self.current = done if answer.ok else None
        if not answer.ok:
            self.last_outcome = f"re-plan to {c.to} failed: {answer.reason}"
        return done

    def take(self) -> Replan | None:
        """The ready re-plan, handed to FOLLOW (and no longer kept)."""
        c, self.current = self.current, None
        if c is not None:
            self.last_outcome = f"re-plan to {c.to} flown"
        return c if c is not None and c.answer is not None else None

    def drop(self) -> Replan | None:
        """Forget the re-plan asked for or ready (its answer, if it comes, is ignored)."""
        c, self.current = self.current, None
        if c is not None:
            self.last_outcome = f"re-plan to {c.to} dropped"
            if c.answer is None and self._replanner is not None:
                self._replanner.forget()
        return c

    def close(self) -> None:
        """Stop the worker (waits up to 5 s for it)."""
        if self._replanner is not None:
            self._replanner.close()
