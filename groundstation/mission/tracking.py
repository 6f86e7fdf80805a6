"""HOVER and FOLLOW_TRAJ: the payload controller flies, the formation trimmed.

HOVER holds the payload at a point with the steady hover controller, the payload trim
integrating what its soft feedback leaves standing. FOLLOW_TRAJ flies the plan (placed so
that it starts at the hold point) or the ready re-plan (placed where it was planned), the
trim held. A new controller shapes on from the angles last commanded, so nothing jumps at a
handover.
"""

from __future__ import annotations

import numpy as np

from groundstation.control import Controller
from groundstation.fleet.snapshot import FleetSnapshot
from groundstation.mission.machine import Event, Outcome, State
from groundstation.mission.phases import Phase, PhaseContext, PhaseTick
from groundstation.mission.records import EventKind, FlownPlan
from groundstation.mission.replans import Replans


def _seeded(ctrl: Controller, ctx: PhaseContext) -> Controller:
    if ctx.memory.command is not None:
        ctrl.seed_sectors(ctx.memory.command)
    return ctrl


class Hover(Phase):
    """Hold the payload at the point `hover_point` chooses."""

    def __init__(self, ctx: PhaseContext, out: Outcome, snap: FleetSnapshot) -> None:
        super().__init__(ctx)
        point = hover_point(ctx, out, snap)
        ctx.memory.hold_point_ned_m = point
        self.controller = _seeded(ctx.controllers.hover_at(tuple(point)), ctx)
        ctx.bus.info(f"holding the payload at {np.round(point, 3).tolist()} NED m")

    def tick(self, now_s: float, snap: FleetSnapshot) -> PhaseTick:
        # any time holds the steady reference; a shaped controller's filter runs on it
        cmd = self.controller.command(now_s, snap.payload.state.copy())
        self.ctx.shaper.trim.update(now_s, cmd.dx[0:3])
        return PhaseTick(self.ctx.shaper.controlled(cmd), cmd)


def hover_point(ctx: PhaseContext, out: Outcome, snap: FleetSnapshot) -> np.ndarray:
    """Where HOVER holds (NED m): the plan's last reference after it finished, the lift's
    hold point after the take-off, else where the payload is now."""
    memory = ctx.memory
    point = None
    if out.before is State.FOLLOW_TRAJ and out.event is Event.TRAJECTORY_DONE:
        point = memory.reference_ned_m
    elif out.before is State.TAKE_OFF and out.event is Event.LIFTED:
        point = memory.hold_point_ned_m
    if point is None or not np.all(np.isfinite(point)):
        point = snap.payload.pos_ned_m.copy()
    return np.asarray(point, dtype=float)


class Follow(Phase):
    """Fly `controller` from `t0_s` (the plan's time 0), the trim held: on a moving
    reference the error is mostly lag, and integrating lag overshoots the plan's end."""

    def __init__(self, ctx: PhaseContext, controller: Controller, t0_s: float) -> None:
        super().__init__(ctx)
        self.controller = controller
        self.t0_s = t0_s

    def tick(self, now_s: float, snap: FleetSnapshot) -> PhaseTick:
        t_plan = now_s - self.t0_s
        cmd = self.controller.command(t_plan, snap.payload.state.copy())
        self.ctx.memory.reference_ned_m = cmd.x_ref[0:3].copy()
        done = t_plan >= self.controller.t_end_s
        return PhaseTick(self.ctx.shaper.controlled(cmd), cmd, t_plan, done)


def start_follow(ctx: PhaseContext, replans: Replans, now_s: float, snap: FleetSnapshot) -> Follow:
    """FOLLOW_TRAJ: the ready re-plan, placed where it was planned; else the plan, placed
    so that it starts at the hold point it takes over from. Says what it flies (PLAN)."""
    replan = replans.take()
    if replan is not None:
        plan, origin = replan.answer.plan, tuple(float(c) for c in replan.origin_ned_m)
        ctrl = ctx.controllers.for_replan(replan, origin)
        label, where = f"re-plan to {replan.to}", "from the measured state"
    else:
        plan = replans.plan
        ctx.memory.mission_origin_ned_m = replans.mission_origin(snap)
        origin = tuple(float(c) for c in ctx.memory.mission_origin_ned_m)
        ctrl = ctx.controllers.plan_at(origin)
        start = np.round(ctx.memory.mission_origin_ned_m + plan.trajectory.x[0, 0:3], 3)
        label, where = f"plan {plan.mission_name}", f"from the hold point {start.tolist()} NED m"
    ctrl.reset()
    _seeded(ctrl, ctx)
    first = plan.trajectory.x[0].copy()
    first[0:3] += origin
    gap_m = float(np.linalg.norm(first[0:3] - snap.payload.pos_ned_m))
    summary = tuple(
        (k, float(v))
        for k, v in plan.summary.items()
        if isinstance(v, int | float) and not isinstance(v, bool)
    )
    started = tuple(float(v) for v in replan.start_ned_m) if replan is not None else None
    flown = FlownPlan(
        label,
        replan is not None,
        plan.segments[-1].to,
        origin,
        plan.duration_s,
        summary,
        tuple(float(v) for v in first),
        gap_m,
        started,
    )
    ctx.bus.event(
        EventKind.PLAN,
        f"following {label} {where} ({ctrl.t_end_s:.2f} s; first reference {gap_m:.3f} m "
        "from the payload)",
        plan=flown,
    )
    return Follow(ctx, ctrl, now_s)
