"""Fly one vehicle through its response test: arm, climb to a hover, the axis tests, land.

The vehicle is any of the fleet protocol's (:class:`~groundstation.fleet.protocol.
VehicleProtocol`: MAVSDK's links, or the simulated-time harness's), timed by the fleet's
:class:`~groundstation.clock.Clock`. Setpoints go out once per tick through
`send_setpoint` (position with velocity and acceleration feed-forward, as the mission runner
sends them); every tick records the setpoint and the vehicle's reported position. Whatever
ends the test (its end, a lost link, Ctrl-C or SIGTERM, any error) the vehicle is landed by
PX4's own Land and disarmed: :func:`fly_response` returns or raises only once it reports
disarmed, or says that it could not be reached.
"""

from __future__ import annotations

import asyncio
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from groundstation import px4
from groundstation.clock import Clock
from groundstation.fleet.protocol import VehicleProtocol
from groundstation.fleet.snapshot import Setpoint
from groundstation.fleet.vehicle import CommandError
from groundstation.response.signals import AxisTest

CLIMB_SPEED_MPS = 0.5
HOVER_REACHED_M = 0.15
HOVER_WAIT_MAX_S = 15.0
HOVER_HOLD_S = 3.0
LAND_TIMEOUT_S = 60.0
POSITION_STALE_S = 0.5
TELEMETRY_WAIT_S = 5.0  # for a first live position after connecting
POLL_S = 0.02
# on the ground and still armed this long past PX4's own landed disarm: disarm it
GROUND_DISARM_S = px4.landing_detected_after_s() + px4.COM_DISARM_LAND_S + 2.0


class ResponseAborted(RuntimeError):
    """The test stopped early (the message says why); the vehicle was landed."""


@dataclass(frozen=True)
class AxisRecord:
    """One axis test as flown: time from its start (s), setpoint and measured offsets from
    the hover point along the axis (m), on the tick grid."""

    test: AxisTest
    t_s: np.ndarray
    setpoint_m: np.ndarray
    measured_m: np.ndarray


class _Stream:
    """Sends `profile(now)` every tick and records it with the reported position."""

    def __init__(
        self,
        vehicle: VehicleProtocol,
        clock: Clock,
        rate_hz: float,
        link_timeout_s: float,
        stop: asyncio.Event,
    ) -> None:
        self.vehicle = vehicle
        self.clock = clock
        self.period_s = 1.0 / rate_hz
        self.link_timeout_s = link_timeout_s
        self.stop = stop
        self.profile: Callable[[float], Setpoint] | None = None
        self.samples: list[tuple[float, tuple, tuple]] = []
        self.failure = ""
        self.task: asyncio.Task | None = None  # run(), once started: never ends by itself

    def telemetry(self):
        return self.vehicle.telemetry(self.clock.now_s(), self.link_timeout_s)

    async def run(self) -> None:
        next_s = self.clock.now_s()
        while True:
            now = self.clock.now_s()
            tel = self.vehicle.telemetry(now, self.link_timeout_s)
            if not tel.link_alive or tel.position_age_s > POSITION_STALE_S:
                self.failure = (
                    f"{self.vehicle.slot.name}: link lost (heard {tel.heard_age_s:.1f} s "
                    f"ago, position {tel.position_age_s:.1f} s old)"
                )
            if self.profile is not None:
                sp = self.profile(now)
                self.vehicle.send_setpoint(sp)
                self.samples.append((now, sp.pos_ned_m, tel.pos_ned_m))
            next_s = max(next_s + self.period_s, now)  # missed slots skipped, not burst
            await self.clock.sleep(next_s - self.clock.now_s())

    def check(self) -> None:
        if self.stop.is_set():
            raise ResponseAborted("stopped by signal")
        if self.failure:
            raise ResponseAborted(self.failure)
        if self.task is not None and self.task.done():
            why = "cancelled" if self.task.cancelled() else repr(self.task.exception())
            raise ResponseAborted(f"the setpoint stream stopped: {why}")

    async def follow(
        self,
        profile: Callable[[float], Setpoint],
        duration_s: float,
        until: Callable[[], bool] | None = None,
    ) -> None:
        """Fly `profile` for `duration_s` (or until `until()` holds)."""
        self.profile = profile
        end = self.clock.now_s() + duration_s
        while self.clock.now_s() < end:
            self.check()
            if until is not None and until():
                return
            await self.clock.sleep(POLL_S)
        self.check()

    async def during(self, awaitable):
        """Await a command while the stream goes on, aborting on a signal or a lost link."""
        task = asyncio.ensure_future(awaitable)
        while not task.done():
            if self.stop.is_set() or self.failure:
                task.cancel()
                self.check()
            await self.clock.sleep(POLL_S)
        return task.result()


def _hold(pos: np.ndarray) -> Callable[[float], Setpoint]:
    sp = Setpoint(tuple(float(v) for v in pos))
    return lambda _now: sp


async def _live_telemetry(vehicle: VehicleProtocol, clock: Clock, link_timeout_s: float):
    """The vehicle's telemetry once it has a live position (or after TELEMETRY_WAIT_S)."""
    end = clock.now_s() + TELEMETRY_WAIT_S
    while True:
        tel = vehicle.telemetry(clock.now_s(), link_timeout_s)
        live = tel.link_alive and tel.position_age_s <= POSITION_STALE_S
        if live or clock.now_s() >= end:
            return tel, live
        await clock.sleep(POLL_S)


async def fly_response(
    vehicle: VehicleProtocol,
    clock: Clock,
    tests: list[AxisTest],
    hover_height_m: float,
    rate_hz: float,
    link_timeout_s: float,
    stop: asyncio.Event,
    say: Callable[[str], None] = print,
) -> list[AxisRecord]:
    """Fly `tests` one after the other from a hover `hover_height_m` above where the
    vehicle stands; the records, one per test. Raises ResponseAborted (landed) or
    CommandError (refused before arming, or landing failed: the message says so)."""
    name = vehicle.slot.name
    tel, live = await _live_telemetry(vehicle, clock, link_timeout_s)
    if not live:
        raise CommandError(f"{name}: no live position; nothing armed")
    if tel.armed or tel.in_air:
        raise CommandError(f"{name}: already armed or in the air; nothing armed")
    ground = np.array(tel.pos_ned_m, dtype=float)
    hover = ground - np.array([0.0, 0.0, hover_height_m])
    stream = _Stream(vehicle, clock, rate_hz, link_timeout_s, stop)
    task = stream.task = asyncio.create_task(stream.run())
    armed = False
    try:
        await stream.follow(_hold(ground), px4.OFFBOARD_PRESTREAM_S)
        say(f"{name}: arming")
        armed = True
        await stream.during(vehicle.arm())
        await stream.during(vehicle.start_offboard())
        t0 = clock.now_s()

        def climb(now: float) -> Setpoint:
            up = min(hover_height_m, CLIMB_SPEED_MPS * (now - t0))
            pos = ground - np.array([0.0, 0.0, up])
            vz = -CLIMB_SPEED_MPS if up < hover_height_m else 0.0
            return Setpoint(tuple(map(float, pos)), (0.0, 0.0, vz))

        def at_hover() -> bool:
            p = stream.telemetry().pos_ned_m
            return float(np.linalg.norm(np.array(p) - hover)) < HOVER_REACHED_M

        say(f"{name}: climbing to {hover_height_m:g} m")
        await stream.follow(climb, hover_height_m / CLIMB_SPEED_MPS)
        await stream.follow(_hold(hover), HOVER_WAIT_MAX_S, until=at_hover)
        if not at_hover():
            raise ResponseAborted(f"{name}: did not reach its hover within {HOVER_WAIT_MAX_S:g} s")
        await stream.follow(_hold(hover), HOVER_HOLD_S)
        records = []
        for test in tests:
            say(
                f"{name}: {test.axis}: step {test.step_m:+g} m, chirp "
                f"{test.chirp_start_hz:g}–{test.chirp_end_hz:g} Hz ({test.duration_s:g} s)"
            )
            records.append(await _fly_axis(stream, test, hover))
        return records
    finally:
        stream.profile = stream.profile or _hold(ground)
        try:
            if armed:
                await _land(vehicle, stream, say)
        finally:
            task.cancel()


async def _fly_axis(stream: _Stream, test: AxisTest, hover: np.ndarray) -> AxisRecord:
    k = test.index
    t0 = stream.clock.now_s()
    first = len(stream.samples)

    def profile(now: float) -> Setpoint:
        off, vel, acc = test.setpoint(now - t0)
        pos, v, a = hover.copy(), np.zeros(3), np.zeros(3)
        pos[k] += off
        v[k], a[k] = vel, acc
        return Setpoint(tuple(map(float, pos)), tuple(map(float, v)), tuple(map(float, a)))

    await stream.follow(profile, test.duration_s)
    stream.profile = _hold(hover)
    rows = stream.samples[first:]
    t = np.array([r[0] - t0 for r in rows])
    sp = np.array([r[1][k] for r in rows]) - hover[k]
    meas = np.array([r[2][k] for r in rows]) - hover[k]
    return AxisRecord(test, t, sp, meas)


async def _land(vehicle: VehicleProtocol, stream: _Stream, say: Callable[[str], None]) -> None:
    """PX4's Land, then wait for the disarm (disarm on the ground if PX4 does not)."""
    name = vehicle.slot.name
    clock = stream.clock
    say(f"{name}: landing")
    try:
        await vehicle.land()
    except CommandError as exc:
        say(
            f"{name}: Land refused or unanswered ({exc}); the stream stops, PX4's "
            "offboard-loss failsafe lands it"
        )
    stream.profile = None  # PX4's Land flies now; no more setpoints
    deadline = clock.now_s() + LAND_TIMEOUT_S
    grounded_s: float | None = None  # since when it reports being on the ground
    while clock.now_s() < deadline:
        now = clock.now_s()
        tel = stream.telemetry()
        if tel.link_alive and not tel.armed:
            say(f"{name}: landed and disarmed")
            return
        on_ground = tel.link_alive and not tel.in_air
        if not on_ground:
            grounded_s = None
        elif grounded_s is None:
            grounded_s = now
        if grounded_s is not None and px4.auto_disarm_due(now - grounded_s, GROUND_DISARM_S):
            try:
                await vehicle.disarm()
            except CommandError as exc:
                say(f"{name}: disarm on the ground: {exc}")
        await clock.sleep(0.2)
    raise CommandError(
        f"{name}: still armed or unheard {LAND_TIMEOUT_S:g} s after Land; check the vehicle"
    )


def resample(record: AxisRecord, rate_hz: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The record on a uniform grid of `rate_hz` (ticks jitter by a few ms)."""
    t = np.arange(0.0, record.t_s[-1], 1.0 / rate_hz)
    ok = np.isfinite(record.measured_m)
    return (
        t,
        np.interp(t, record.t_s, record.setpoint_m),
        np.interp(t, record.t_s[ok], record.measured_m[ok]),
    )
