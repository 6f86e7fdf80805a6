"""Firmware parameters: compare the fleet's `.params` files with the vehicles, and apply them.

Values are read and written over the MAVLink parameter protocol through MAVSDK, typed by the
file (INT32 through the int calls, so bytewise encoding is MAVSDK's business, REAL32 compared
to float precision). One vehicle's parameters go one after another; vehicles in parallel.
"""

from __future__ import annotations

import asyncio
from dataclasses import dataclass

from groundstation.fleet.config import FleetConfig, VehicleSlot
from groundstation.fleet.fleet import Fleet
from groundstation.fleet.vehicle import CommandError, VehicleLink
from groundstation.paramfile import ParamEntry, read_params_file


@dataclass(frozen=True)
class ParamComparison:
    """One parameter of one vehicle: the file's value and the vehicle's (None: unreadable)."""

    vehicle: str
    system_id: int
    entry: ParamEntry
    vehicle_value: float | int | None
    error: str = ""

    @property
    def ok(self) -> bool:
        return self.vehicle_value is not None and self.entry.matches(self.vehicle_value)

    def describe(self) -> str:
        e = self.entry
        have = self.error or f"{self.vehicle_value!r}"
        verdict = "ok" if self.ok else "MISMATCH"
        return (
            f"{self.vehicle} (system {self.system_id}) {e.name}: file {e.value!r}, "
            f"vehicle {have} [{verdict}]"
        )


def entries_for(link: VehicleLink) -> list[ParamEntry]:
    """The link's parameter file entries (see :func:`slot_entries`)."""
    return slot_entries(link.slot)


def check_param_files(config: FleetConfig) -> None:
    """Read every slot's parameter file before anything connects; raises ValueError."""
    for slot in config.vehicles:
        slot_entries(slot)


def slot_entries(slot: VehicleSlot) -> list[ParamEntry]:
    """The slot's parameter file; refuses a file written for another system ID."""
    if slot.params_path is None:
        return []
    entries = read_params_file(slot.params_path)
    if wrong := sorted({e.vehicle_id for e in entries} - {slot.system_id}):
        raise ValueError(
            f"{slot.params_path}: vehicle_id {wrong} but {slot.name} is system "
            f"{slot.system_id}; this file is for another vehicle"
        )
    return entries


async def compare_vehicle(link: VehicleLink) -> list[ParamComparison]:
    out = []
    for entry in entries_for(link):
        try:
            value = await link.get_param(entry)
            out.append(ParamComparison(link.slot.name, link.slot.system_id, entry, value))
        except CommandError as exc:
            out.append(ParamComparison(link.slot.name, link.slot.system_id, entry, None, str(exc)))
    return out


async def compare_fleet(fleet: Fleet) -> list[ParamComparison]:
    """Every parameter of every vehicle, in cable order."""
    per_vehicle = await asyncio.gather(*(compare_vehicle(v) for v in fleet.vehicles))
    return [c for group in per_vehicle for c in group]


async def apply_fleet(fleet: Fleet) -> list[ParamComparison]:
    """Write every differing parameter, then read everything back."""

    async def apply(link: VehicleLink) -> None:
        for c in await compare_vehicle(link):
            if not c.ok:
                await link.set_param(c.entry)

    await asyncio.gather(*(apply(v) for v in fleet.vehicles))
    return await compare_fleet(fleet)
