"""What goes to every vehicle at once: a tick's setpoints, and commands (arm, OFFBOARD,
disarm, kill) with their outcome said; and PX4's Land for one."""

from __future__ import annotations

import asyncio
from collections.abc import Callable, Coroutine, Sequence

from groundstation.control import VehicleSetpoints
from groundstation.fleet.config import all_of
from groundstation.fleet.snapshot import Setpoint
from groundstation.fleet.vehicle import CommandError
from groundstation.mission.publisher import Publisher
from groundstation.mission.records import EventKind


async def on_every_vehicle(
    vehicles: Sequence, fn: Callable[[object], Coroutine], what: str, bus: Publisher
) -> list[str]:
    """Run `fn(vehicle)` on every vehicle at once and say how it went; the refusals'
    messages (anything but a refusal is raised)."""
    results = await asyncio.gather(*(fn(v) for v in vehicles), return_exceptions=True)
    for r in results:
        if isinstance(r, BaseException) and not isinstance(r, CommandError):
            raise r
    failures = [str(r) for r in results if isinstance(r, BaseException)]
    text = "; ".join(failures) or f"{all_of(len(results))} ok"
    bus.event(EventKind.ACTION, f"{what}: {text}", not failures)
    return failures


async def arm_all(vehicles: Sequence, bus: Publisher) -> list[str]:
    """Arm every vehicle, then OFFBOARD (the setpoint stream already running); the refusals."""
    failures = await on_every_vehicle(vehicles, lambda v: v.arm(), "arm", bus)
    if not failures:
        failures = await on_every_vehicle(vehicles, lambda v: v.start_offboard(), "offboard", bus)
    return failures


async def disarm_all(vehicles: Sequence, bus: Publisher) -> None:
    await on_every_vehicle(vehicles, lambda v: v.disarm(), "disarm", bus)


async def kill_all(vehicles: Sequence, bus: Publisher) -> None:
    await on_every_vehicle(vehicles, lambda v: v.kill(), "kill", bus)


async def px4_land(link, bus: Publisher) -> None:
    """PX4's own Land for one vehicle (it lands where it is)."""
    try:
        await link.land()
    except CommandError as exc:
        bus.info(f"{link.slot.name}: PX4 Land refused: {exc}", ok=False)
    else:
        bus.info(f"{link.slot.name}: in PX4's Land")


def send_setpoints(vehicles: Sequence, sp: VehicleSetpoints, handed_over: set[int]) -> None:
    """Vehicle i its row of `sp`, except those handed to PX4's own Land (by cable); the
    rows as Python floats (the same values: cheaper to use than numpy's scalars)."""
    pos, vel, acc = sp.pos_ned_m.tolist(), sp.vel_ned_mps.tolist(), sp.acc_ned_mps2.tolist()
    for i, link in enumerate(vehicles):
        if link.slot.cable not in handed_over:
            link.send_setpoint(Setpoint(tuple(pos[i]), tuple(vel[i]), tuple(acc[i])))
