"""What entering a state does: the machine's entry action → the phase that flies it, or an
action on every vehicle and the flight's end."""

from __future__ import annotations

from dataclasses import dataclass

from groundstation.fleet.snapshot import FleetSnapshot
from groundstation.mission.actions import disarm_all, kill_all
from groundstation.mission.landing import Descent, safety_hold_until
from groundstation.mission.machine import Action, Outcome, State
from groundstation.mission.phases import Phase, PhaseContext
from groundstation.mission.replans import Replans
from groundstation.mission.takeoff import TakeOff
from groundstation.mission.tracking import Hover, start_follow


@dataclass(frozen=True)
class Entry:
    """The phase entered (None: the current one goes on), and how the flight ends here
    (`ended`: ok and why; None: it goes on)."""

    phase: Phase | None = None
    ended: tuple[bool, str] | None = None


def enter(
    ctx: PhaseContext, out: Outcome, replans: Replans, now_s: float, snap: FleetSnapshot
) -> Entry:
    """Perform `out`'s entry action at `now_s`; a HOVER left for anything but FOLLOW_TRAJ
    drops its re-plan."""
    a = out.action
    if out.before is State.HOVER and a is not Action.START_TRAJECTORY:
        replans.drop(f"{out.event.label} left HOVER")
    if a is Action.ARM_AND_CLIMB:
        return Entry(TakeOff(ctx, snap))
    if a is Action.HOLD_HERE:
        return Entry(Hover(ctx, out, snap))
    if a is Action.START_TRAJECTORY:
        return Entry(start_follow(ctx, replans, now_s, snap))
    if a is Action.DESCEND:
        return Entry(Descent(ctx, out.after, now_s, snap, now_s))
    if a is Action.SAFETY_HOLD_THEN_DESCEND:
        hold_until_s = safety_hold_until(ctx, now_s, snap)
        return Entry(Descent(ctx, out.after, now_s, snap, hold_until_s))
    if a is Action.DISARM:
        ctx.tasks.spawn(disarm_all(ctx.fleet.vehicles, ctx.bus), action=True)
        return Entry(Phase(ctx), (False, out.reason or "arming refused"))
    if a is Action.KILL_ALL:
        ctx.tasks.spawn(kill_all(ctx.fleet.vehicles, ctx.bus), action=True)
        return Entry(Phase(ctx), (False, "killed by the operator"))
    if a is Action.END:
        ok = out.before is not State.SAFETY
        return Entry(Phase(ctx), (ok, "landed" if ok else "landed in SAFETY"))
    return Entry()
