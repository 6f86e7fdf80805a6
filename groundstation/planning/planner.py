"""From a mission to a plan: initial guess, collocation, analysis, minimum-time search."""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from groundstation.model import PayloadModel, model_for
from groundstation.planning.allocation import AllocationLimits, CableAllocator
from groundstation.planning.collocation import Collocation, SolveResult, active_bounds
from groundstation.planning.guess import guess_from_state, initial_guess, trapezoid_cost_n2
from groundstation.planning.mission import DEFAULT_MOVE_POINTS, Mission, MissionError, Segment
from groundstation.planning.planfile import Plan, SegmentInfo
from groundstation.planning.state import PayloadState
from groundstation.planning.trajectory import Trajectory
from groundstation.planning.warmstart import WarmStart

DEFECT_TOL = 1e-6  # largest midpoint defect of an accepted plan (units of ẋ)
FROM_STATE = "measured"  # the start of a segment planned from a measured state
MIN_SEGMENT_S = 2.0  # shortest default duration of a segment from a measured state


class PlanningError(RuntimeError):
    """The solver found no feasible plan; carries what it reported."""

    def __init__(self, message: str, report: dict) -> None:
        super().__init__(message)
        self.report = report


def allocator_for(mission: Mission, model: PayloadModel) -> CableAllocator:
    lo, hi = model.params.sector_bounds_rad()
    return CableAllocator(
        model, AllocationLimits(mission.tension_min_n, model.params.tension_max_n, lo, hi)
    )


def min_sigma_ratio(model: PayloadModel, traj: Trajectory) -> float:
    """min over nodes of σ6/σ1 of E, the lower six rows of f_u (paper Fig. 8)."""
    _, f_u = model.jacobians_pointwise(traj.x, traj.u)
    s = np.linalg.svd(f_u[:, 6:, :], compute_uv=False)
    return float(np.min(s[:, 5] / s[:, 0]))


def segment_mission(
    mission: Mission,
    start: PayloadState,
    to: str | None = None,
    duration_s: float | None = None,
    points: int | None = None,
) -> Mission:
    """The one-segment mission from a measured state to waypoint `to` (default: the
    mission's last), at rest there, with the mission's payload and limits.

    Default duration: the distance at the mission's mean speed over its moving segments, at
    least MIN_SEGMENT_S; default nodes: those of the mission's first moving segment."""
    to = mission.segments[-1].to if to is None else to
    if to not in mission.waypoints_ned_m:
        raise MissionError(
            f"{mission.source}: waypoint {to!r} is not in the mission; allowed "
            f"{sorted(mission.waypoints_ned_m)}"
        )
    moving = [sg for sg in mission.segments if not sg.is_hold]
    if duration_s is None:
        distance = float(np.linalg.norm(mission.waypoint(to) - start.x_array[0:3]))
        length = sum(
            float(np.linalg.norm(mission.waypoint(sg.to) - mission.waypoint(sg.start)))
            for sg in moving
        )
        time_s = sum(sg.duration_s for sg in moving)
        speed = length / time_s if length > 0 else 0.0
        duration_s = max(MIN_SEGMENT_S, distance / speed if speed > 0 else 0.0)
    if points is None:
        points = moving[0].points if moving else DEFAULT_MOVE_POINTS
    return replace(
        mission,
        name=f"{mission.name}-to-{to}",
        start=FROM_STATE,
        segments=(Segment(FROM_STATE, to, float(duration_s), int(points)),),
    )


def mission_of_plan(plan: Plan, source: str) -> Mission:
    """The mission `plan` was solved for, as far as the plan tells it: its waypoints, limits,
    payload, and each segment's duration and nodes (what a re-plan from a measured state in
    flight needs). A plan that itself starts at a measured state gets that start as the
    waypoint FROM_STATE."""
    t = plan.trajectory.t_s
    waypoints = dict(plan.waypoints_ned_m)
    if plan.segments[0].start not in waypoints:
        waypoints[plan.segments[0].start] = tuple(float(c) for c in plan.trajectory.x[0, 0:3])
    segments = []
    for s in plan.segments:
        nodes = np.count_nonzero((t >= s.t_start_s - 1e-9) & (t <= s.t_end_s + 1e-9))
        segments.append(Segment(s.start, s.to, s.t_end_s - s.t_start_s, int(nodes)))
    return Mission(
        name=plan.mission_name,
        source=source,
        description=f"the mission of plan {plan.mission_name!r}",
        waypoints_ned_m=waypoints,
        start=plan.segments[0].start,
        segments=tuple(segments),
        params=plan.params,
        tension_min_n=plan.tension_min_n,
        attitude_limit_deg=plan.attitude_limit_deg,
    )


def analyse(mission: Mission, model: PayloadModel, traj: Trajectory) -> dict:
    """Figures an operator reads off a plan: tilt, tensions, active bounds, rank check."""
    dense_t = np.linspace(traj.t0_s, traj.tf_s, 20 * len(traj.t_s))
    x = traj.state(dense_t)
    tensions = traj.u[:, 0::2]
    bounds = active_bounds(mission, model, traj)
    return {
        "max_roll_deg": math.degrees(float(np.max(np.abs(x[:, 3])))),
        "max_pitch_deg": math.degrees(float(np.max(np.abs(x[:, 4])))),
        "max_tilt_deg": math.degrees(float(np.max(np.abs(x[:, 3:5])))),
        "tension_min_n": float(tensions.min()),
        "tension_max_n": float(tensions.max()),
        "active_bounds": bounds,
        "sector_bound_active": any(b.startswith("sector") for b in bounds),
        "min_sigma_ratio": min_sigma_ratio(model, traj),
    }


@dataclass(frozen=True)
class PlanOutcome:
    """A solved plan with the solver's raw result (for warm starts and benchmarks)."""

    plan: Plan
    result: SolveResult
    initial_cost_n2: float


class Planner:
    """Solves one mission; keeps the built NLP so repeated solves (warm, min-time) are cheap."""

    def __init__(self, mission: Mission, max_wall_time_s: float = 60.0) -> None:
        self.mission = mission
        self.model = model_for(mission.params)
        self.allocator = allocator_for(mission, self.model)
        self.max_wall_time_s = max_wall_time_s  # IPOPT gives up after this long
        self.collocation = Collocation(mission, self.model, max_wall_time_s=max_wall_time_s)
        self._collocations = [self.collocation]

    def solve(
        self,
        durations_s: list[float] | None = None,
        warm: Plan | None = None,
        warm_result: SolveResult | None = None,
    ) -> PlanOutcome:
        """Solve; raises PlanningError (with a report) if IPOPT finds no feasible plan."""
        mission = self.mission if durations_s is None else self.mission.with_durations(durations_s)
        guess = initial_guess(mission, self.model, self.allocator)
        start = guess
        lam = {}
        if warm_result is not None:
            start = warm_result.trajectory
            lam = {"lam_x": warm_result.lam_x, "lam_g": warm_result.lam_g}
        elif warm is not None:
            start = warm.trajectory
            lam_x, lam_g = warm.solver.get("lam_x"), warm.solver.get("lam_g")
            if (
                lam_x is not None
                and lam_g is not None
                and len(warm.trajectory.t_s) == len(guess.t_s)
            ):
                lam = {"lam_x": np.asarray(lam_x, float), "lam_g": np.asarray(lam_g, float)}
        result = self.collocation.solve(start, durations_s, **lam)
        return self._accepted(mission, guess, result)

    def solve_from(
        self,
        segment: Mission,
        state: PayloadState,
        warm: WarmStart | None = None,
    ) -> PlanOutcome:
        """Plan `segment` (from :func:`segment_mission`) starting at the measured `state`.

        Cold from :func:`guess_from_state`, or warm from a previous solution shifted onto
        this segment (:func:`~groundstation.planning.warmstart.shifted`). The NLP is this
        planner's whenever the node count is the same."""
        colloc = self.collocation
        if colloc.mission is not segment:
            colloc = self._collocation_for(segment)
        guess = guess_from_state(segment, self.model, self.allocator, state)
        if warm is None:
            result = colloc.solve(guess, start=state)
        else:
            result = colloc.solve(warm.trajectory, lam_x=warm.lam_x, lam_g=warm.lam_g, start=state)
        return self._accepted(segment, guess, result, state)

    def _collocation_for(self, mission: Mission) -> Collocation:
        n_nodes = 1 + sum(sg.points - 1 for sg in mission.segments)
        for colloc in self._collocations:
            if colloc.n_nodes == n_nodes:
                return colloc.for_mission(mission)
        colloc = Collocation(mission, self.model, max_wall_time_s=self.max_wall_time_s)
        self._collocations.append(colloc)
        return colloc

    def _accepted(
        self,
        mission: Mission,
        guess: Trajectory,
        result: SolveResult,
        start_state: PayloadState | None = None,
    ) -> PlanOutcome:
        initial_cost = trapezoid_cost_n2(guess.t_s, guess.u)
        if not result.success or result.max_defect > DEFECT_TOL:
            report = {
                "status": result.status,
                "iterations": result.iterations,
                "solve_time_s": result.solve_time_s,
                "max_defect": result.max_defect,
                "initial_cost_n2": initial_cost,
                "binding": active_bounds(mission, self.model, result.trajectory),
            }
            raise PlanningError(
                f"mission {mission.name} ({mission.source}): no feasible plan: "
                f"IPOPT {result.status}, largest dynamics defect "
                f"{result.max_defect:.3g}; bounds at their limit: "
                f"{', '.join(report['binding']) or 'none'}",
                report,
            )
        summary = analyse(mission, self.model, result.trajectory)
        plan = Plan(
            mission_name=mission.name,
            params=mission.params,
            tension_min_n=mission.tension_min_n,
            attitude_limit_deg=mission.attitude_limit_deg,
            waypoints_ned_m=dict(mission.waypoints_ned_m),
            segments=_segment_infos(mission),
            trajectory=result.trajectory,
            initial_guess=guess,
            solver={
                "status": result.status,
                "success": result.success,
                "cost_n2": result.cost_n2,
                "initial_cost_n2": initial_cost,
                "iterations": result.iterations,
                "solve_time_s": result.solve_time_s,
                "max_defect": result.max_defect,
                "nodes": len(result.trajectory.t_s),
                "lam_x": result.lam_x.tolist(),
                "lam_g": result.lam_g.tolist(),
            },
            summary=summary,
            start_state=start_state,
        )
        return PlanOutcome(plan, result, initial_cost)

    def min_time(self, rel_tol: float = 0.005) -> MinTime:
        """Shortest feasible mission time and the bound that binds first, by bisection.

        All segment durations scale together (holds too), so the mission keeps its shape. Two
        bisections on the common time scale: the largest scale at which some bound becomes
        active (the bound that binds first as the mission is flown harder), and the smallest
        scale still feasible. Both are within `rel_tol` of this transcription's true values.
        """
        base = [s.duration_s for s in self.mission.segments]
        nominal = sum(base)

        def attempt(scale: float) -> PlanOutcome | None:
            try:
                return self.solve([d * scale for d in base])
            except PlanningError:
                return None

        def bisect(lo: float, hi: float, good, tol: float = rel_tol):
            """Boundary in (lo, hi] between bad (below) and good outcomes; `hi` must be good.

            Returns the good scale and outcome, and the bad scale and outcome next to it.
            """
            best, below = attempt(hi), None
            while (hi - lo) / hi > tol:
                mid = 0.5 * (lo + hi)
                outcome = attempt(mid)
                if good(outcome):
                    hi, best = mid, outcome
                else:
                    lo, below = mid, outcome
            return hi, best, lo, below

        hi = 1.0
        while attempt(hi) is None:
            hi *= 2.0
            if hi > 64:
                raise PlanningError(
                    f"mission {self.mission.name}: infeasible even at 64x its durations",
                    {"status": "infeasible", "binding": []},
                )
        lo = hi / 2
        while lo > 1e-3 and attempt(lo) is not None:
            hi, lo = lo, lo / 2
        min_scale, at_min, _, _ = bisect(lo, hi, lambda o: o is not None)
        if at_min.plan.summary["active_bounds"] and max(1.0, hi) == min_scale:
            first_scale, binding = min_scale, at_min.plan.summary["active_bounds"]
        else:
            _, _, first_scale, first = bisect(
                min_scale,
                max(1.0, hi),
                lambda o: o is not None and not o.plan.summary["active_bounds"],
                rel_tol / 5,
            )
            binding = first.plan.summary["active_bounds"] if first else []
        return MinTime(
            min_time_s=nominal * min_scale,
            plan=at_min,
            first_binding_time_s=nominal * first_scale,
            binding=binding,
            binding_at_min_time=at_min.plan.summary["active_bounds"],
        )


@dataclass(frozen=True)
class MinTime:
    """Result of the minimum-time search (times are whole-mission durations, s)."""

    min_time_s: float
    plan: PlanOutcome
    first_binding_time_s: float
    binding: list[str]
    binding_at_min_time: list[str]


def _segment_infos(mission: Mission) -> tuple[SegmentInfo, ...]:
    out, t = [], 0.0
    for seg in mission.segments:
        out.append(SegmentInfo(seg.start, seg.to, t, t + seg.duration_s))
        t += seg.duration_s
    return tuple(out)
