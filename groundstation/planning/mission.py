"""Mission files (TOML): waypoints, segments, collocation points, limits, model overrides.

The format is documented in missions/README.md. Every error names the file, the field and
the allowed range.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from groundstation.model import PayloadParams
from groundstation.tomlfile import is_finite_number, read_toml

DEFAULT_MOVE_POINTS = 31
DEFAULT_HOLD_POINTS = 6
# Sizes are bounded when the file is read, so no mission can exhaust memory or plan for
# minutes (missions/README.md: 400 nodes took 35 s and 0.7 GB, 1000 nodes 2 min 47 s, 1.7 GB).
MAX_WAYPOINTS = 100
MAX_SEGMENTS = 100
MAX_NODES = 401  # all segments together, shared end nodes counted once
MAX_SEGMENT_POINTS = MAX_NODES
MAX_NAME_CHARS = 64
_LIMIT_TO_MODEL = ("tension_max_n", "sector_center_deg", "sector_width_deg", "cone_angle_deg")


class MissionError(ValueError):
    """A mission file that cannot be flown as written."""


@dataclass(frozen=True)
class Segment:
    """From one waypoint to the next (or the same: a hold) in `duration_s`, on `points` nodes."""

    start: str
    to: str
    duration_s: float
    points: int

    @property
    def is_hold(self) -> bool:
        return self.start == self.to


@dataclass(frozen=True)
class Mission:
    """A validated mission: where the payload goes, how fast, within which limits."""

    name: str
    source: str
    description: str
    waypoints_ned_m: dict[str, tuple[float, float, float]]
    start: str
    segments: tuple[Segment, ...]
    params: PayloadParams
    tension_min_n: float
    attitude_limit_deg: float

    @property
    def duration_s(self) -> float:
        return sum(s.duration_s for s in self.segments)

    def waypoint(self, name: str) -> np.ndarray:
        return np.array(self.waypoints_ned_m[name], dtype=float)

    def with_durations(self, durations_s: list[float]) -> Mission:
        """The same mission with other segment durations (used by the minimum-time search)."""
        segs = tuple(
            Segment(s.start, s.to, float(d), s.points)
            for s, d in zip(self.segments, durations_s, strict=True)
        )
        return Mission(
            self.name,
            self.source,
            self.description,
            self.waypoints_ned_m,
            self.start,
            segs,
            self.params,
            self.tension_min_n,
            self.attitude_limit_deg,
        )


class _Fields:
    """Reads typed, range-checked fields from one table of a TOML document."""

    def __init__(self, source: str, table: dict, prefix: str = "") -> None:
        if not isinstance(table, dict):
            raise MissionError(f"{source}: field {prefix.rstrip('.')}: must be a table")
        self.source, self.table, self.prefix = source, table, prefix

    def error(self, key: str, message: str) -> MissionError:
        return MissionError(f"{self.source}: field {self.prefix}{key}: {message}")

    def check_known(self, allowed: set[str]) -> None:
        for key in self.table:
            if key not in allowed:
                raise self.error(key, f"unknown field; allowed fields here: {sorted(allowed)}")

    def number(
        self, key: str, lo: float, hi: float, default: float | None = None, *, lo_open: bool = False
    ) -> float:
        if key not in self.table:
            if default is None:
                raise self.error(
                    key, f"missing; required, a number in {self._range(lo, hi, lo_open)}"
                )
            return default
        value = self.table[key]
        if not is_finite_number(value):
            raise self.error(
                key, f"{value!r} is not a number; allowed {self._range(lo, hi, lo_open)}"
            )
        if value < lo or value > hi or (lo_open and value == lo):
            raise self.error(
                key, f"{value} is out of range; allowed {self._range(lo, hi, lo_open)}"
            )
        return float(value)

    def integer(self, key: str, lo: int, hi: int, default: int) -> int:
        value = self.table.get(key, default)
        if isinstance(value, bool) or not isinstance(value, int) or not lo <= value <= hi:
            raise self.error(key, f"{value!r}: allowed an integer in [{lo}, {hi}]")
        return value

    def string(self, key: str, default: str | None = None, max_chars: int | None = None) -> str:
        value = self.table.get(key, default)
        if not isinstance(value, str) or (default is None and not value.strip()):
            raise self.error(
                key,
                "missing or not a non-empty string"
                if value is None
                else f"{value!r} is not a string",
            )
        if max_chars is not None and (len(value) > max_chars or not value.isprintable()):
            raise self.error(key, f"allowed a printable string of at most {max_chars} characters")
        return value

    @staticmethod
    def _range(lo: float, hi: float, lo_open: bool) -> str:
        return f"{'(' if lo_open else '['}{lo:g}, {hi:g}]"


def load_mission(path: str | Path) -> Mission:
    """Read and validate a mission file."""
    return parse_mission(read_toml(path, "mission file", MissionError), str(path))


def parse_mission(doc: dict, source: str) -> Mission:
    top = _Fields(source, doc)
    top.check_known(
        {"name", "description", "start", "waypoints", "segments", "collocation", "limits", "model"}
    )
    name = top.string("name", max_chars=MAX_NAME_CHARS)
    description = top.string("description", "")

    raw_wps = doc.get("waypoints")
    if not isinstance(raw_wps, dict) or not raw_wps:
        raise top.error("waypoints", "missing; a table of NAME = [north_m, east_m, down_m]")
    if len(raw_wps) > MAX_WAYPOINTS:
        raise top.error("waypoints", f"{len(raw_wps)} waypoints: allowed 1 to {MAX_WAYPOINTS}")
    waypoints: dict[str, tuple[float, float, float]] = {}
    for wp_name, pos in raw_wps.items():
        if (
            not isinstance(pos, list)
            or len(pos) != 3
            or not all(is_finite_number(c) and abs(c) <= 1000 for c in pos)
        ):
            raise top.error(
                f"waypoints.{wp_name}",
                f"{pos!r}: allowed [north_m, east_m, down_m], three numbers in [-1000, 1000]",
            )
        waypoints[wp_name] = tuple(float(c) for c in pos)
    start = top.string("start")
    if start not in waypoints:
        raise top.error("start", f"{start!r} is not a waypoint; allowed {sorted(waypoints)}")

    colloc = _Fields(source, doc.get("collocation", {}), "collocation.")
    colloc.check_known({"points", "hold_points"})
    move_points = colloc.integer("points", 3, MAX_SEGMENT_POINTS, DEFAULT_MOVE_POINTS)
    hold_points = colloc.integer("hold_points", 2, MAX_SEGMENT_POINTS, DEFAULT_HOLD_POINTS)

    raw_segs = doc.get("segments")
    if not isinstance(raw_segs, list) or not raw_segs:
        raise top.error("segments", "missing; an array of tables [[segments]] with to, duration_s")
    if len(raw_segs) > MAX_SEGMENTS:
        raise top.error("segments", f"{len(raw_segs)} segments: allowed 1 to {MAX_SEGMENTS}")
    segments = []
    here = start
    nodes = 1
    for i, raw in enumerate(raw_segs):
        seg = _Fields(source, raw, f"segments[{i}].")
        seg.check_known({"to", "duration_s", "points"})
        to = seg.string("to")
        if to not in waypoints:
            raise seg.error("to", f"{to!r} is not a waypoint; allowed {sorted(waypoints)}")
        duration = seg.number("duration_s", 0.0, 600.0, lo_open=True)
        points = seg.integer(
            "points", 2, MAX_SEGMENT_POINTS, hold_points if to == here else move_points
        )
        nodes += points - 1
        if nodes > MAX_NODES:
            raise seg.error(
                "points",
                f"the segments up to this one have {nodes} nodes; allowed at most {MAX_NODES} "
                f"in the whole mission",
            )
        segments.append(Segment(here, to, duration, points))
        here = to

    limits = _Fields(source, doc.get("limits", {}), "limits.")
    limits.check_known({"tension_min_n", "attitude_limit_deg", *_LIMIT_TO_MODEL})
    overrides = {}
    raw_model = doc.get("model", {})
    if not isinstance(raw_model, dict):
        raise top.error("model", "must be a table of payload parameter overrides")
    overrides.update(raw_model)
    for key in _LIMIT_TO_MODEL:
        if key in limits.table:
            overrides[key] = limits.table[key]
    try:
        params = PayloadParams().with_overrides(overrides, f"{source}: [model] or [limits]")
    except ValueError as exc:
        raise MissionError(str(exc)) from exc
    tension_min = limits.number("tension_min_n", 0.0, params.tension_max_n, 0.0)
    attitude_limit = limits.number("attitude_limit_deg", 0.0, 45.0, 10.0, lo_open=True)
    return Mission(
        name,
        source,
        description,
        waypoints,
        start,
        tuple(segments),
        params,
        tension_min,
        attitude_limit,
    )
