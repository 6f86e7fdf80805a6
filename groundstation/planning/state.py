"""A measured payload state to plan from: pose, velocities and the cable inputs now.

JSON, schema `groundstation.payload_state` version 1 (documented in missions/README.md),
in the mission's frame (local NED relative to the mission's waypoints, as the plan is):

    {"schema": "groundstation.payload_state", "version": 1,
     "pos_ned_m": [n, e, d], "euler_rad": [roll, pitch, yaw],
     "vel_ned_mps": [vn, ve, vd], "rate_body_radps": [p, q, r],
     "tension_n": [T_1, …, T_n], "beta_rad": [β_1, …, β_n]}

A plan from this state pins its first node to it, inputs included, so the reference starts
exactly where the payload and its cables are. Every value is checked against the mission's
limits: a state the plan could not start from is refused naming the file, field and range.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from groundstation.planning.mission import Mission
from groundstation.tomlfile import read_bytes

SCHEMA = "groundstation.payload_state"
SCHEMA_VERSION = 1
MAX_POSITION_M = 1000.0  # as a mission's waypoints
MAX_SPEED_MPS = 10.0  # per axis
MAX_RATE_RADPS = 2 * math.pi  # per axis
MAX_STATE_BYTES = 100_000


class StateError(ValueError):
    """A payload state that cannot be planned from."""


@dataclass(frozen=True)
class PayloadState:
    """Payload state x (12: NED m, rad, NED m/s, body rad/s) and cable inputs u (2n: N, rad)."""

    x: tuple[float, ...]
    u: tuple[float, ...]

    @property
    def x_array(self) -> np.ndarray:
        return np.array(self.x, dtype=float)

    @property
    def u_array(self) -> np.ndarray:
        return np.array(self.u, dtype=float)

    @classmethod
    def from_arrays(cls, x: np.ndarray, u: np.ndarray) -> PayloadState:
        return cls(tuple(float(v) for v in x), tuple(float(v) for v in u))

    def to_dict(self) -> dict:
        x, u = self.x, self.u
        return {
            "schema": SCHEMA,
            "version": SCHEMA_VERSION,
            "pos_ned_m": list(x[0:3]),
            "euler_rad": list(x[3:6]),
            "vel_ned_mps": list(x[6:9]),
            "rate_body_radps": list(x[9:12]),
            "tension_n": list(u[0::2]),
            "beta_rad": list(u[1::2]),
        }


def load_state(path: str | Path, mission: Mission) -> PayloadState:
    """Read a STATE.json and check it against `mission`'s payload and limits."""
    path = Path(path)
    data = read_bytes(path, "state file", StateError, MAX_STATE_BYTES)
    try:
        doc = json.loads(data.decode("utf-8"))
    except (json.JSONDecodeError, UnicodeDecodeError, RecursionError) as exc:
        raise StateError(f"{path}: not a valid state file (JSON: {exc})") from exc
    return parse_state(doc, str(path), mission)


def parse_state(doc: object, source: str, mission: Mission) -> PayloadState:
    """Validate a state document; every error names `source`, the field and the range."""
    if not isinstance(doc, dict):
        raise StateError(f"{source}: expected a JSON object with the fields of {SCHEMA}")
    if doc.get("schema") != SCHEMA:
        raise StateError(f"{source}: field schema: {doc.get('schema')!r}, expected {SCHEMA!r}")
    if doc.get("version") != SCHEMA_VERSION:
        raise StateError(
            f"{source}: field version: {doc.get('version')!r}, this ground station reads "
            f"version {SCHEMA_VERSION}"
        )
    n = mission.params.n_cables
    att = math.radians(mission.attitude_limit_deg)
    beta_lo, beta_hi = mission.params.sector_bounds_rad()
    t_lo, t_hi = mission.tension_min_n, mission.params.tension_max_n
    fields = {
        "pos_ned_m": [(-MAX_POSITION_M, MAX_POSITION_M, "")] * 3,
        "euler_rad": [
            (-att, att, " (the mission's attitude_limit_deg)"),
            (-att, att, " (the mission's attitude_limit_deg)"),
            (-math.pi, math.pi, ""),
        ],
        "vel_ned_mps": [(-MAX_SPEED_MPS, MAX_SPEED_MPS, "")] * 3,
        "rate_body_radps": [(-MAX_RATE_RADPS, MAX_RATE_RADPS, "")] * 3,
        "tension_n": [(t_lo, t_hi, " (the mission's tension limits)")] * n,
        "beta_rad": [
            (float(lo), float(hi), f" (sector of cable {i + 1})")
            for i, (lo, hi) in enumerate(zip(beta_lo, beta_hi, strict=True))
        ],
    }
    unknown = sorted(set(doc) - set(fields) - {"schema", "version"})
    if unknown:
        raise StateError(
            f"{source}: unknown field(s) {unknown}; allowed {['schema', 'version', *fields]}"
        )
    values = {}
    for key, ranges in fields.items():
        raw = doc.get(key)
        if not isinstance(raw, list) or len(raw) != len(ranges):
            raise StateError(
                f"{source}: field {key}: {_short(raw)}: expected a list of {len(ranges)} numbers"
            )
        for i, (value, (lo, hi, why)) in enumerate(zip(raw, ranges, strict=True)):
            if (
                isinstance(value, bool)
                or not isinstance(value, int | float)
                or not math.isfinite(value)
                or not lo <= value <= hi
            ):
                raise StateError(
                    f"{source}: field {key}[{i}]: {_short(value)}: allowed a number in "
                    f"[{lo:.6g}, {hi:.6g}]{why}"
                )
        values[key] = [float(v) for v in raw]
    x = values["pos_ned_m"] + values["euler_rad"] + values["vel_ned_mps"]
    x += values["rate_body_radps"]
    u = [v for pair in zip(values["tension_n"], values["beta_rad"], strict=True) for v in pair]
    return PayloadState(tuple(x), tuple(u))


def _short(value: object) -> str:
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."
