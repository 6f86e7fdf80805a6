"""A fleet on the mock's world in simulated time: what the runner flies, in one process.

:class:`SimFleet` satisfies :class:`~groundstation.fleet.protocol.FleetProtocol`. Behind it a
:class:`~groundstation.mock.world.MockWorld` (the mock's autopilots, physics, batteries and
faults) talks over one :class:`~groundstation.simtime.transport.InProcessLink` per vehicle
and one for the payload (the mock's own :class:`~groundstation.mock.payload_link.PayloadLink`
logic, ODOMETRY at `odometry_rate_hz`). A task on the :class:`~groundstation.simtime.loop.
VirtualTimeLoop` steps the world in lockstep with the loop's clock: every physics step
`dt`, one round as the networked mock's (faults, what arrived, telemetry, one physics step),
then what reached the ground station goes to its links. The world's time is the loop's.
"""

from __future__ import annotations

import asyncio

from pymavlink.dialects.v20 import common as mavlink

from groundstation.fleet.config import FleetConfig, LinkSigning
from groundstation.fleet.errors import FleetError
from groundstation.fleet.fleet import BATTERY_RATE_HZ, Fleet
from groundstation.fleet.frames import FrameError, frame_offsets_ned_m
from groundstation.fleet.snapshot import FleetSnapshot
from groundstation.mock.autopilot import Autopilot
from groundstation.mock.payload_link import PayloadLink
from groundstation.mock.world import MockWorld
from groundstation.simtime.loop import VirtualClock
from groundstation.simtime.transport import InProcessLink
from groundstation.simtime.vehicle import SimPayloadLink, SimVehicleLink

ODOMETRY_RATE_HZ = 100.0  # the networked mock's default
MAX_SKIP_S = 0.1  # the longest run of rounds without a pass through the loop (virtual s)


class SimFleet:
    """The fleet of `config` standing on `world`; :meth:`connect` builds and starts one."""

    def __init__(
        self,
        config: FleetConfig,
        world: MockWorld,
        clock: VirtualClock,
        seed: int = 0,
        odometry_rate_hz: float = ODOMETRY_RATE_HZ,
        payload: bool = True,
    ) -> None:
        if [v.system_id for v in config.vehicles] != world.sysids or (
            payload and not world.has_payload
        ):
            raise FleetError(
                f"{config.source}: the world's systems {world.sysids} (payload "
                f"{world.has_payload}) are not the fleet's"
            )
        self.config = config
        self.clock = clock
        self.world = world
        n = len(config.vehicles)
        self._links = [InProcessLink(seed * 1000 + i) for i in range(n)]
        self.vehicles = tuple(
            SimVehicleLink(slot, link, clock)
            for slot, link in zip(config.vehicles, self._links, strict=True)
        )
        self.payload: SimPayloadLink | None = None
        self._payload_transport: InProcessLink | None = None
        self._payload_system: PayloadLink | None = None
        if payload:
            self._payload_transport = InProcessLink(seed * 1000 + n)
            self.payload = SimPayloadLink(config.payload, self._payload_transport, clock)
            self._payload_system = PayloadLink(
                0, 0, config.payload.system_id, odometry_rate_hz, link=self._payload_transport
            )
            self._payload_system.geo_origin = world.autopilots[0].origin
        world.attach_links(self._links, self._payload_transport)
        self._all_links = (*self._links, *filter(None, (self._payload_transport,)))
        self._driver: asyncio.Task | None = None

    @classmethod
    async def connect(
        cls,
        config: FleetConfig,
        world: MockWorld,
        clock: VirtualClock,
        seed: int = 0,
        payload: bool = True,
    ) -> SimFleet:
        """Start the world's stepping, reconcile the frames as :meth:`Fleet.connect` does
        and ask every vehicle for BATTERY_STATUS at the fleet's rate. `payload=False`
        connects the vehicles only, each in its own frame, as :meth:`Fleet.connect` does;
        such a fleet has no snapshots."""
        fleet = cls(config, world, clock, seed, payload=payload)
        fleet.start()
        try:
            if fleet.payload is None:
                return await fleet._battery_rates()
            origins = await asyncio.gather(
                *(v.gps_origin() for v in fleet.vehicles), fleet.payload.gps_origin()
            )
            offsets = frame_offsets_ned_m(config, list(origins[:-1]), origins[-1])
        except FrameError as exc:
            fleet.close()
            raise FleetError(f"{exc}; refusing to fly") from exc
        for vehicle, offset in zip(fleet.vehicles, offsets, strict=True):
            vehicle.set_frame_offset(offset)
        return await fleet._battery_rates()

    async def _battery_rates(self) -> SimFleet:
        await asyncio.gather(
            *(
                v.request_message_rate(mavlink.MAVLINK_MSG_ID_BATTERY_STATUS, BATTERY_RATE_HZ)
                for v in self.vehicles
            )
        )
        return self

    # ------------------------------------------------------------------ the world's steps

    def start(self) -> None:
        """Step the world on the running loop from now on."""
        self._driver = asyncio.get_running_loop().create_task(self._drive(), name="sim-world")

    async def _drive(self) -> None:
        """Rounds every `dt`; between two, the loop's time skips ahead directly when nothing
        else is due (:meth:`VirtualTimeLoop.skip_to`), else the task sleeps. At least every
        :data:`MAX_SKIP_S` it sleeps anyway, so the loop polls its real sockets."""
        loop = asyncio.get_running_loop()
        skip_to = getattr(loop, "skip_to", None)
        world = self.world
        dt = world.physics.dt_s
        now_s = self.clock.now_s
        t0, k = now_s() - world.sim_s, world.steps
        slept_s = now_s()
        while True:
            self._round()
            k += 1
            quiet_until, deliver_at = self._quiet_until_s()
            while True:
                now = now_s()
                delay = t0 + k * dt - now
                if skip_to is None or now - slept_s >= MAX_SKIP_S or not skip_to(delay):
                    await asyncio.sleep(delay)
                    slept_s = now_s()
                    break
                if world.sim_s >= quiet_until or now_s() >= deliver_at:
                    break  # something is due in this round: the whole round
                world.step()  # a round with nothing due but the step
                k += 1

    def _quiet_until_s(self) -> tuple[float, float]:
        """(world time from which a round has more to do than its physics step, loop time
        from which something reaches the ground station), as of now; nothing outside the
        world changes either until the loop runs something else (which ends the skip)."""
        links, world = self._all_links, self.world
        quiet = min(
            world.next_faults_s(),
            *map(InProcessLink.next_up_s, links),
            *map(Autopilot.next_update_s, world.autopilots),
        )
        if self._payload_system is not None:
            quiet = min(quiet, self._payload_system.next_update_s())
        return quiet, min(map(InProcessLink.next_down_s, links))

    def _round(self) -> None:
        """One round of the world at its time, then one physics step; deliveries to the
        ground station at the loop's time."""
        world = self.world
        now = world.sim_s
        if world.faults_due():  # else applying them again changes nothing
            world.apply_faults()
        for i, link in enumerate(self._links):
            if link.next_up_s() <= now:
                for msg in link.receive(now):
                    for out in world.handle(i, msg):
                        link.send(out, now)
            for out in world.telemetry(i):
                link.send(out, now)
        if self._payload_system is not None:
            self._payload_system.poll(now)
            self._payload_system.update(now, world.physics.state.payload_x)
        world.step()
        ground_now = self.clock.now_s()
        for vehicle, link in zip(self.vehicles, self._links, strict=True):
            if link.next_down_s() <= ground_now:
                for msg in link.deliver(ground_now):
                    vehicle.on_message(msg, ground_now)
        if self.payload is not None:
            for msg in self._payload_transport.deliver(ground_now):
                self.payload.on_message(msg, ground_now)

    # ------------------------------------------------------------------ the fleet

    def signatures(self) -> dict[str, tuple[LinkSigning, tuple[int, int, int]]]:
        """In-process links are not signed: none to check."""
        return {}

    def snapshot(self, now_s: float | None = None) -> FleetSnapshot:
        now = self.clock.now_s() if now_s is None else now_s
        timeout = self.config.limits.link_timeout_s
        return FleetSnapshot(
            t_mono_s=now,
            t_utc_ns=self.clock.utc_ns(now),
            vehicles=tuple(v.telemetry(now, timeout) for v in self.vehicles),
            payload=self.payload.estimate(now),
        )

    # the real fleet's own, as they read only the fleet protocol
    wait_for_telemetry = Fleet.wait_for_telemetry
    frame_offsets_ned_m = Fleet.frame_offsets_ned_m

    def close(self) -> None:
        """Stop stepping the world and close the links."""
        if self._driver is not None:
            self._driver.cancel()
        for v in self.vehicles:
            v.close()
        if self.payload is not None:
            self.payload.close()
