"""LANDING and SAFETY: hold (SAFETY: until PX4's offboard-loss failsafe would have taken
the lost vehicles), descend all together, disarm each vehicle once it is down; LANDED when
every vehicle still reachable is disarmed."""

from __future__ import annotations

import asyncio
import math

import numpy as np

from groundstation import px4
from groundstation.fleet.snapshot import FleetSnapshot
from groundstation.fleet.vehicle import CommandError
from groundstation.mission.actions import px4_land
from groundstation.mission.machine import Event, State
from groundstation.mission.phases import Phase, PhaseContext, PhaseTick
from groundstation.mission.profiles import DescentProfile
from groundstation.mission.records import EventKind
from groundstation.mission.shaping import Demand

AIRBORNE_MARGIN_M = 0.05  # payload this far above its ground height counts as hanging
PERIOD_S = 0.1  # the disarming's own loop


def safety_hold_until(ctx: PhaseContext, now_s: float, snap: FleetSnapshot) -> float:
    """Hold until the lost vehicles' own offboard-loss Land starts (their last message
    + COM_OF_LOSS_T), or for COM_OF_LOSS_T when every link is alive."""
    t_loss = ctx.limits.offboard_loss_timeout_s
    lost = [
        link for link, v in zip(ctx.fleet.vehicles, snap.vehicles, strict=True) if not v.link_alive
    ]
    if lost:
        return max(now_s, px4.offboard_loss_starts_s(max(link.heard_s for link in lost), t_loss))
    return px4.offboard_loss_starts_s(now_s, t_loss)


class Descent(Phase):
    """Hold where the vehicles are until `hold_until_s`, then all down together, the
    cables pulled while the payload still hangs (once it is down, pulling would drag the
    descending vehicles outward); disarm once down (:meth:`work`)."""

    def __init__(
        self,
        ctx: PhaseContext,
        state: State,
        now_s: float,
        snap: FleetSnapshot,
        hold_until_s: float,
    ) -> None:
        super().__init__(ctx)
        memory = ctx.memory
        measured = snap.positions_ned_m()
        last = memory.setpoints
        start = np.where(np.isfinite(measured), measured, last.pos_ned_m if last else measured)
        if state is State.LANDING and last is not None:
            start = last.pos_ned_m.copy()  # continue smoothly from the hover
        if memory.ground is not None:
            g = memory.ground
            ground_down, payload_down, yaw = g.vehicles_ned_m[:, 2], g.payload_ned_m[2], g.yaw_rad
        else:
            ground_down, payload_down, yaw = np.zeros(len(start)), snap.payload.pos_ned_m[2], 0.0
        speed = ctx.limits.descent_speed_mps
        self.profile = DescentProfile(start, ground_down, hold_until_s, speed)
        self.payload_ground_down_m = float(payload_down)
        self.yaw_rad = yaw
        holding = hold_until_s > now_s
        ctx.bus.info(
            f"{'SAFETY: holding here' if holding else 'descending'}"
            f"{f' for {hold_until_s - now_s:.2f} s' if holding else ''}, "
            f"then down at {speed:g} m/s"
        )

    def tick(self, now_s: float, snap: FleetSnapshot) -> PhaseTick:
        sp = self.profile.at(now_s, snap.positions_ned_m())
        airborne = snap.payload.pos_ned_m[2] < self.payload_ground_down_m - AIRBORNE_MARGIN_M
        return PhaseTick(self.ctx.shaper.hover_pulled(sp, self.yaw_rad) if airborne else Demand(sp))

    def work(self):
        return Disarming(self.ctx, self.profile.end_s).run()


class Disarming:
    """Disarm each reachable vehicle once it reports being on the ground; LANDED when all
    reachable ones are disarmed and none is silent but not yet given up.

    A vehicle silent for longer than COM_OF_LOSS_T is given up (unreachable): it has left
    offboard for PX4's own offboard-loss Land, and no setpoint of ours steers it any more.
    One silent for less (a link's glitch) is waited for: all links silent at once for half a
    second must not end the landing while the vehicles are in the air. Silence counts only
    while this process runs: after a stall of its own (``Memory.stalled_at_s``), every link
    looks silent for as long as the stall, so a vehicle is given up only once it has also
    been silent COM_OF_LOSS_T since. A given-up vehicle heard again is reachable again, and
    disarmed once it is on the ground.

    A vehicle still armed `land_escalation_s` after the descent's setpoints reached the
    ground is handed to PX4's own Land (NAV_LAND; no more setpoints go to it), and the
    runner says so; it is disarmed as soon as PX4 reports it landed.

    Once this runner has armed (or is arming), telemetry saying "disarmed" may predate the
    arm ACKs, so LANDED also needs an ACKed disarm from every reachable vehicle; an arming
    still under way is waited for first."""

    def __init__(self, ctx: PhaseContext, descent_end_s: float) -> None:
        self.ctx = ctx
        self.descent_end_s = descent_end_s
        self.escalate_at_s = descent_end_s + ctx.config.land_escalation_s
        self.report_at_s = self.escalate_at_s + ctx.config.landed_timeout_s
        self.tried_s: dict[int, float] = {}  # the last disarm sent, per system ID
        self.confirmed: set[int] = set()  # disarm ACKed by these system IDs
        self.refused: dict[int, str] = {}  # the last refusal said, per system ID

    async def run(self) -> None:
        ctx = self.ctx
        arming = ctx.memory.arming
        if arming is not None and not arming.done():
            ctx.bus.info("waiting for the arming under way, then disarming")
            await asyncio.wait([arming])
        while True:
            snap = ctx.fleet.snapshot()
            reachable = self._reachable(snap)
            if self._all_down(snap, reachable):
                ctx.apply(Event.LANDED, "runner", EventKind.INFO)
                return
            now = ctx.clock.now_s()
            if now > self.escalate_at_s:
                self._escalate(reachable, now)
            for link, v in reachable:
                await self._disarm_if_down(link, v, now)
            if now > self.report_at_s:
                armed = ", ".join(link.slot.name for link, v in reachable if v.armed)
                late = now - self.descent_end_s
                ctx.bus.info(f"still armed {late:.0f} s after the descent: {armed}", ok=False)
                self.report_at_s = now + ctx.config.landed_timeout_s
            slept_from = ctx.clock.now_s()  # the disarms' own waits are not a stall
            await ctx.clock.sleep(PERIOD_S)
            if ctx.clock.now_s() - slept_from > PERIOD_S + ctx.limits.stall_timeout_s:
                ctx.memory.stalled_at_s = ctx.clock.now_s()  # woke this late: stalled

    def _given_up(self, v, now_s: float) -> bool:
        """Silent past COM_OF_LOSS_T, counted since this process last stalled."""
        silent_s = min(v.heard_age_s, now_s - self.ctx.memory.stalled_at_s)
        return px4.offboard_signal_lost(silent_s, self.ctx.limits.offboard_loss_timeout_s)

    def _reachable(self, snap: FleetSnapshot) -> list:
        """The (link, telemetry) pairs still heard; those given up (:meth:`_given_up`) are
        the flight's unreachable vehicles until they are heard again."""
        now = self.ctx.clock.now_s()
        memory = self.ctx.memory
        memory.unreachable = {f"vehicle{v.cable}" for v in snap.vehicles if self._given_up(v, now)}
        pairs = zip(self.ctx.fleet.vehicles, snap.vehicles, strict=True)
        return [(link, v) for link, v in pairs if v.link_alive]

    def _all_down(self, snap: FleetSnapshot, reachable: list) -> bool:
        now = self.ctx.clock.now_s()
        silent = [v for v in snap.vehicles if not v.link_alive]
        if any(not self._given_up(v, now) for v in silent):
            return False  # silent, but not yet given up: waited for
        armed_by_us = self.ctx.memory.arming is not None
        return all(not v.armed for _, v in reachable) and (
            not armed_by_us or all(v.system_id in self.confirmed for _, v in reachable)
        )

    def _escalate(self, reachable: list, now_s: float) -> None:
        """PX4's Land for each vehicle still in the air this long after the descent."""
        memory = self.ctx.memory
        for link, v in reachable:
            if v.armed and v.in_air and link.slot.cable not in memory.handed_over:
                memory.handed_over.add(link.slot.cable)
                self.ctx.bus.info(
                    f"{link.slot.name}: still in the air {now_s - self.descent_end_s:.1f} s "
                    "after the descent reached the ground; handing it to PX4's Land",
                    ok=False,
                )
                self.ctx.tasks.spawn(px4_land(link, self.ctx.bus), action=True)

    async def _disarm_if_down(self, link, v, now_s: float) -> None:
        """Disarm `link`'s vehicle if it is down, armed (or not yet ACKed) and due."""
        retry_s = self.ctx.config.disarm_retry_s
        due = now_s - self.tried_s.get(v.system_id, -math.inf) > retry_s
        unconfirmed = self.ctx.memory.arming is not None and v.system_id not in self.confirmed
        if not ((v.armed or unconfirmed) and not v.in_air and due):
            return
        self.tried_s[v.system_id] = now_s
        try:
            await link.disarm()
        except CommandError as exc:
            if self.refused.get(v.system_id) != str(exc):  # each new reason once
                self.refused[v.system_id] = str(exc)
                self.ctx.bus.info(
                    f"{link.slot.name}: disarm refused, retrying every {retry_s:g} s: {exc}",
                    ok=False,
                )
            return
        self.confirmed.add(v.system_id)
        if v.armed:
            self.ctx.bus.info(f"{link.slot.name}: disarmed on the ground")
