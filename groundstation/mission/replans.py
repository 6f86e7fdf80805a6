"""The runner's side of GOTO: ask the re-planner from the measured state, say what comes
back (asking again from here for an answer already stale), drop it when HOVER ends, and
hand the ready one to FOLLOW."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from groundstation.control.replanner import Replanner, Replanning
from groundstation.fleet.snapshot import FleetSnapshot
from groundstation.mission.config import RunnerConfig
from groundstation.mission.goto import MAX_SOLVES, GotoPlanner, Replan
from groundstation.mission.phases import Memory
from groundstation.mission.publisher import Publisher
from groundstation.model import PayloadParams
from groundstation.planning.planfile import Plan
from groundstation.planning.planner import mission_of_plan

OFF = "re-planning is off"


class Replans:
    """GOTO for one flight; `planner` None while re-planning is off (GOTO refused), until
    :meth:`start` starts a `worker`."""

    def __init__(
        self,
        planner: GotoPlanner | None,
        plan: Plan,
        params: PayloadParams,
        memory: Memory,
        bus: Publisher,
        worker: Callable[..., Replanning] = Replanner,
    ) -> None:
        self.planner = planner
        self._worker = worker  # the re-planner's class (tests: one solving inline)
        self.plan = plan
        self._params = params
        self._memory = memory
        self._bus = bus

    def start(self, config: RunnerConfig) -> None:
        """Start the re-planner worker for the plan's mission (`config.replan`)."""
        mission = mission_of_plan(self.plan, f"plan {self.plan.mission_name!r}")
        c = config
        self.planner = GotoPlanner(
            mission, c.weight_set, c.replan_deadline_s, c.response, self._worker
        )
        self.planner.start()

    def close(self) -> None:
        """Stop the worker (waits up to 5 s for it)."""
        if self.planner is not None:
            self.planner.close()

    @property
    def status(self) -> str:
        return self.planner.status if self.planner is not None else OFF

    @property
    def worker_status(self) -> str:
        return self.planner.worker_status if self.planner is not None else OFF

    @property
    def targets(self) -> tuple[str, ...]:
        return self.planner.targets if self.planner is not None else ()

    def mission_origin(self, snap: FleetSnapshot) -> np.ndarray:
        """Where the mission's frame lies (NED m) if the plan starts at the hold point (or,
        before there is one, at the payload): waypoints are flown relative to the first."""
        hold = self._memory.hold_point_ned_m
        start = hold if hold is not None else snap.payload.pos_ned_m
        return np.asarray(start, dtype=float) - self.plan.trajectory.x[0, 0:3]

    def goto_refusal(self, waypoint: str | None) -> str:
        if self.planner is None:
            return f"{OFF} in this session"
        return self.planner.goto_refusal(waypoint)

    def follow_refusal(self, snap: FleetSnapshot) -> str:
        """Why FOLLOW cannot start now; a ready re-plan the payload has left is dropped."""
        return self.planner.check_follow(snap.payload.state) if self.planner is not None else ""

    def request(self, waypoint: str, snap: FleetSnapshot) -> None:
        """Ask for a plan to `waypoint` from the measured state (GOTO accepted in HOVER)."""
        memory = self._memory
        if memory.mission_origin_ned_m is None:  # nothing flown yet: the plan would start here
            memory.mission_origin_ned_m = self.mission_origin(snap)
        why = self.planner.request(
            waypoint, snap.payload.state.copy(), self._last_u(), memory.mission_origin_ned_m
        )
        if why:
            self._bus.info(f"{why}; still hovering", ok=False)

    def _last_u(self) -> np.ndarray:
        command = self._memory.command
        return command.u if command is not None else self._params.hover_input()

    def on_tick(self, snap: FleetSnapshot) -> None:
        """Say the worker's start-up news and what a re-plan answered."""
        if self.planner is None:
            return
        if (news := self.planner.startup_news()) is not None:
            self._bus.info(*news)
        self._answered(self.planner.poll(), snap)

    def _answered(self, done: Replan | None, snap: FleetSnapshot) -> None:
        """Say what came; one already stale is asked for again from here (MAX_SOLVES)."""
        if done is None:
            return
        if not done.answer.ok:
            self._bus.info(
                f"re-plan to {done.to} failed: {done.answer.reason}; still hovering", False
            )
            return
        stale = done.staleness(snap.payload.state)
        if not stale:
            self._bus.info(f"{done.summary_text()}; FOLLOW flies it")
            return
        if done.solve >= MAX_SOLVES:  # FOLLOW refuses it and says why
            self._bus.info(f"{done.summary_text()}; stale already: {stale}", ok=False)
            return
        solve = done.solve + 1
        why = self.planner.request(
            done.to, snap.payload.state.copy(), self._last_u(), done.origin_ned_m, solve
        )
        then = (
            f"{why}; still hovering"
            if why
            else f"re-planning from here (solve {solve} of {MAX_SOLVES})"
        )
        self._bus.info(f"{done.summary_text()}; stale already: {stale}: {then}", ok=False)

    def take(self) -> Replan | None:
        """The ready re-plan for FOLLOW (None: fly the plan)."""
        return self.planner.take() if self.planner is not None else None

    def drop(self, why: str) -> None:
        dropped = self.planner.drop() if self.planner is not None else None
        if dropped is not None:
            self._bus.info(f"re-plan to {dropped.to} dropped ({why})")
