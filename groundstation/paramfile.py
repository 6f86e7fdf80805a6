"""PX4 parameter files in QGroundControl's `.params` format.

One parameter a line, tab-separated: `vehicle_id component_id NAME value type`, where type is
MAVLink's MAV_PARAM_TYPE (6 = INT32, 9 = REAL32). Lines starting with `#` are comments; a
comment directly above a parameter documents it.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from pathlib import Path

from groundstation.tomlfile import read_text

PARAM_TYPE_INT32 = 6
PARAM_TYPE_REAL32 = 9
_ALLOWED_TYPES = {PARAM_TYPE_INT32: "INT32", PARAM_TYPE_REAL32: "REAL32"}
INT32_MIN, INT32_MAX = -(2**31), 2**31 - 1
REAL32_MAX = 3.4028234663852886e38
_NAME = re.compile(r"^[A-Za-z0-9_]{1,16}$")


@dataclass(frozen=True)
class ParamEntry:
    """One parameter as the file states it."""

    vehicle_id: int
    component_id: int
    name: str
    value: float | int
    param_type: int
    comment: str = ""

    @property
    def is_int(self) -> bool:
        return self.param_type == PARAM_TYPE_INT32

    def matches(self, value: float | int, rel_tol: float = 1e-6) -> bool:
        """Whether a value read from a vehicle equals this entry (REAL32 to float precision)."""
        if self.is_int:
            return int(value) == int(self.value)
        return math.isclose(float(value), float(self.value), rel_tol=rel_tol, abs_tol=1e-6)


def read_params_file(path: str | Path) -> list[ParamEntry]:
    """Parse a `.params` file; errors name the file, the line and what is allowed."""
    path = Path(path)
    entries: list[ParamEntry] = []
    seen: set[str] = set()
    comment: list[str] = []
    text = read_text(path, "parameter file (.params)", ValueError)
    for lineno, raw in enumerate(text.splitlines(), start=1):
        line = raw.strip()
        if not line:
            comment = []
            continue
        if line.startswith("#"):
            comment.append(line.lstrip("#").strip())
            continue
        cols = line.split()
        where = f"{path}:{lineno}"
        if len(cols) != 5:
            raise ValueError(
                f"{where}: expected 5 columns (vehicle_id component_id NAME value "
                f"type), found {len(cols)}"
            )
        try:
            vehicle_id, component_id, ptype = int(cols[0]), int(cols[1]), int(cols[4])
        except ValueError as exc:
            raise ValueError(
                f"{where}: vehicle_id, component_id and type must be integers"
            ) from exc
        if ptype not in _ALLOWED_TYPES:
            raise ValueError(
                f"{where}: type {ptype} of {cols[2]}: allowed "
                f"{sorted(_ALLOWED_TYPES)} (6 = INT32, 9 = REAL32)"
            )
        if not 1 <= vehicle_id <= 255:
            raise ValueError(f"{where}: vehicle_id {vehicle_id}: allowed 1..255")
        if not 0 <= component_id <= 255:
            raise ValueError(f"{where}: component_id {component_id}: allowed 0..255")
        name = cols[2]
        if not _NAME.match(name):
            raise ValueError(
                f"{where}: parameter name {name[:40]!r}: allowed 1 to 16 of A-Z, a-z, 0-9, _"
            )
        if name in seen:
            raise ValueError(f"{where}: parameter {name} appears twice")
        try:
            value: float | int = int(cols[3]) if ptype == PARAM_TYPE_INT32 else float(cols[3])
        except ValueError:
            value = math.nan
        in_range = (
            INT32_MIN <= value <= INT32_MAX
            if ptype == PARAM_TYPE_INT32
            else math.isfinite(value) and abs(value) <= REAL32_MAX
        )
        if not in_range:
            allowed = (
                f"an integer in [{INT32_MIN}, {INT32_MAX}]"
                if ptype == PARAM_TYPE_INT32
                else "a finite number within float32 range"
            )
            raise ValueError(
                f"{where}: value {cols[3][:40]!r} of {name} ({_ALLOWED_TYPES[ptype]}): "
                f"allowed {allowed}"
            )
        seen.add(name)
        entries.append(ParamEntry(vehicle_id, component_id, name, value, ptype, " ".join(comment)))
        comment = []
    return entries


def write_params_file(path: str | Path, entries: list[ParamEntry]) -> None:
    """Write entries in QGroundControl's format, each with its comment above it."""
    lines = [
        "# Onboard parameters for Vehicle " + str(entries[0].vehicle_id if entries else 1),
        "#",
        "# Vehicle-Id Component-Id Name Value Type",
    ]
    for e in entries:
        if e.comment:
            lines.append(f"# {e.comment}")
        value = str(int(e.value)) if e.is_int else repr(float(e.value))
        lines.append(f"{e.vehicle_id}\t{e.component_id}\t{e.name}\t{value}\t{e.param_type}")
    Path(path).write_text("\n".join(lines) + "\n")
