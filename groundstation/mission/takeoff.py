"""TAKE_OFF: stream a ground hold, arm and enter OFFBOARD, climb to the take-off formation
(cables taut, the payload still down), lift the payload, and wait for it to settle."""

from __future__ import annotations

import asyncio

import numpy as np

from groundstation import px4
from groundstation.fleet.snapshot import FleetSnapshot
from groundstation.mission.actions import arm_all
from groundstation.mission.machine import Event
from groundstation.mission.phases import GroundPose, Phase, PhaseContext, PhaseTick
from groundstation.mission.profiles import TakeoffProfile, formation_ned, hold
from groundstation.mission.records import EventKind
from groundstation.mission.shaping import Demand

SETTLED_SPEED_MPS = 0.3  # a lifted payload slower than this (and near its hold point) has settled
SETTLED_DWELL_S = 1.0  # … for this long


class TakeOff(Phase):
    """The take-off, from the vehicles' and the payload's positions in `snap`; LIFTED once
    the payload has settled (or not, after the timeouts: said), ARM_FAILED if arming is
    refused."""

    def __init__(self, ctx: PhaseContext, snap: FleetSnapshot) -> None:
        super().__init__(ctx)
        self.ground = GroundPose(
            snap.positions_ned_m(), snap.payload.pos_ned_m.copy(), snap.payload.yaw_rad
        )
        ctx.memory.ground = self.ground
        self._profile: TakeoffProfile | None = None  # None: holding the ground

    def tick(self, now_s: float, snap: FleetSnapshot) -> PhaseTick:
        p = self._profile
        if p is None:  # the stream PX4 needs before OFFBOARD
            return PhaseTick(Demand(hold(self.ground.vehicles_ned_m)))
        sp = p.at(now_s)
        if now_s >= p.lift_start_s:
            return PhaseTick(self.ctx.shaper.hover_pulled(sp, self.ground.yaw_rad))
        return PhaseTick(Demand(sp))

    def work(self):
        return self._take_off()

    async def _take_off(self) -> None:
        ctx, clock = self.ctx, self.ctx.clock
        await clock.sleep(ctx.config.prearm_stream_s)
        # Arming runs on as an action of its own: a SAFETY now cancels this phase, not the
        # arm commands already on their way, and the landing waits for them.
        ctx.memory.arming = ctx.tasks.spawn(arm_all(ctx.fleet.vehicles, ctx.bus), action=True)
        failures = await asyncio.shield(ctx.memory.arming)
        if failures:
            ctx.apply(Event.ARM_FAILED, "runner", EventKind.ACTION, "; ".join(failures))
            return
        await self._climb()
        self._profile = self._profile.lifting_from(clock.now_s())
        await clock.sleep(max(0.0, self._profile.end_s - clock.now_s()))
        await self._settle()
        ctx.apply(Event.LIFTED, "runner", EventKind.INFO)

    async def _climb(self) -> None:
        """Climb to the take-off formation and wait for every vehicle to reach its height."""
        ctx, g = self.ctx, self.ground
        formation = formation_ned(ctx.params, g.payload_ned_m, g.yaw_rad)
        lift_m = ctx.limits.lift_height_m
        self._profile = TakeoffProfile.plan(
            ctx.clock.now_s(), g.vehicles_ned_m, formation, lift_m, ctx.limits.climb_speed_mps
        )
        ctx.memory.hold_point_ned_m = g.payload_ned_m + np.array([0.0, 0.0, -lift_m])
        ctx.bus.info(
            f"climbing to the take-off formation ({self._profile.climb_s:.1f} s), then "
            f"lifting {lift_m:g} m ({self._profile.lift_s:.1f} s)"
        )
        await ctx.clock.sleep(max(0.0, self._profile.climb_end_s - ctx.clock.now_s()))
        timeout_s = ctx.config.climb_timeout_s
        reached_s, worst = await self._formation_reached(formation[:, 2], timeout_s)
        if reached_s is None:
            ctx.bus.info(
                f"take-off formation not reached {timeout_s:g} s after the climb: {worst}; "
                "lifting anyway",
                False,
            )
        elif reached_s > 0.5:
            ctx.bus.info(f"take-off formation reached {reached_s:.1f} s after the climb's profile")

    async def _formation_reached(
        self, formation_down_m: np.ndarray, timeout_s: float
    ) -> tuple[float | None, str]:
        """Seconds until every vehicle is within PX4's take-off lag
        (:data:`~groundstation.px4.TAKEOFF_HEIGHT_REACHED_M`) of its take-off formation
        height (None if not within `timeout_s`), and the farthest vehicle's distance."""
        clock = self.ctx.clock
        t0 = clock.now_s()
        while True:
            snap = self.ctx.fleet.snapshot()
            off_m = np.abs(snap.positions_ned_m()[:, 2] - formation_down_m)
            k = int(np.argmax(off_m))
            worst = f"vehicle{snap.vehicles[k].cable} {off_m[k]:.2f} m off its formation height"
            now = clock.now_s()
            if off_m[k] <= px4.TAKEOFF_HEIGHT_REACHED_M:
                return now - t0, worst
            if now - t0 >= timeout_s:
                return None, worst
            await clock.sleep(self.ctx.period_s)

    async def _settle(self) -> None:
        """Wait for the lifted payload to settle, and say how high it was lifted."""
        ctx = self.ctx
        timeout_s = ctx.config.settle_timeout_s
        settled_s, down_m = await self._payload_settled(timeout_s)
        lifted = self.ground.payload_ned_m[2] - down_m
        settling = (
            f"settled after {settled_s:.1f} s"
            if settled_s is not None
            else f"still swinging after {timeout_s:g} s"
        )
        ok = lifted > 0.5 * ctx.limits.lift_height_m and settled_s is not None
        ctx.bus.info(f"payload lifted {lifted:.2f} m, {settling}", ok)

    async def _payload_settled(self, timeout_s: float) -> tuple[float | None, float]:
        """Seconds until the lifted payload has hung near its hold point (within half the
        tracking bound) and slower than SETTLED_SPEED_MPS for SETTLED_DWELL_S (None if not
        within `timeout_s`), and its mean height (down, m) over that dwell (or the last
        sample). A payload snatched off the ground swings for a while (0.6 m seen on PX4
        SITL), and HOVER starts judging the tracking the moment it begins; on soft cables it
        also bounces (±0.1 m at ~3 s seen), so one sample's height is not the lift."""
        ctx, clock = self.ctx, self.ctx.clock
        hold_point = ctx.memory.hold_point_ned_m
        near_m = 0.5 * ctx.limits.tracking_error_max_m
        t0 = clock.now_s()
        rest_since: float | None = None
        heights: list[float] = []  # down (m), since the payload last came to rest
        while True:
            now = clock.now_s()
            p = ctx.fleet.snapshot().payload
            off_m = float(np.linalg.norm(p.pos_ned_m - hold_point))
            speed_mps = float(np.linalg.norm(p.state[6:9]))
            if off_m <= near_m and speed_mps <= SETTLED_SPEED_MPS:
                if rest_since is None:
                    rest_since, heights = now, []
                heights.append(float(p.pos_ned_m[2]))
                if now - rest_since >= SETTLED_DWELL_S:
                    return now - t0, float(np.mean(heights))
            else:
                rest_since = None
            if now - t0 >= timeout_s:
                return None, float(p.pos_ned_m[2])
            await clock.sleep(ctx.period_s)
