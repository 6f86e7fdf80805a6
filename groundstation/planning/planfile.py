"""Plan files: the solved trajectory and everything needed to fly and audit it.

JSON, schema `groundstation.plan` version 2 (documented in missions/README.md). Loading
validates shapes, values, the model hash and the content hash over the whole file, re-checks
the trajectories from the model (:mod:`groundstation.planning.verify`), and refuses a plan
made for another payload.
"""

from __future__ import annotations

import hashlib
import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from groundstation.atomicfile import write_atomic
from groundstation.model import STATE_SIZE, PayloadParams
from groundstation.planning.mission import MAX_NAME_CHARS, MAX_NODES, MAX_SEGMENTS, MAX_WAYPOINTS
from groundstation.planning.state import PayloadState
from groundstation.planning.trajectory import Trajectory
from groundstation.planning.verify import PlanLimits, verify_trajectory
from groundstation.tomlfile import is_finite_number, read_bytes

SCHEMA = "groundstation.plan"
SCHEMA_VERSION = 2
CONTENT_HASH_KEY = "content_sha256"
MAX_PLAN_BYTES = 16_000_000  # a plan of 400 nodes is 0.9 MB
SHOWN_VIOLATIONS = 3


class PlanError(ValueError):
    """A plan file that cannot be used."""


@dataclass(frozen=True)
class SegmentInfo:
    """One mission segment in plan time (s)."""

    start: str
    to: str
    t_start_s: float
    t_end_s: float


@dataclass(frozen=True, eq=False)
class Plan:
    """A solved mission: optimal trajectory x*(t), u*(t), its initial guess and solver record."""

    mission_name: str
    params: PayloadParams
    tension_min_n: float
    attitude_limit_deg: float
    waypoints_ned_m: dict[str, tuple[float, float, float]]
    segments: tuple[SegmentInfo, ...]
    trajectory: Trajectory
    initial_guess: Trajectory
    solver: dict
    summary: dict = field(default_factory=dict)
    start_state: PayloadState | None = None  # set when the plan starts at a measured state

    @property
    def model_hash(self) -> str:
        return self.params.model_hash()

    @property
    def duration_s(self) -> float:
        return self.trajectory.tf_s - self.trajectory.t0_s

    def check_model(self, expected: PayloadParams, source: str = "plan") -> None:
        """Refuse the plan if it was made for another payload, cables or limits."""
        if expected.n_cables != self.params.n_cables:
            raise PlanError(
                f"{source}: plan made for a payload on {self.params.n_cables} cables; the "
                f"fleet's payload model has {expected.n_cables} (one vehicle per cable); allowed "
                f"a plan of the fleet's own model (plan its mission with that payload.model)"
            )
        if expected.model_hash() != self.model_hash:
            ours, theirs = self.params.to_dict(), expected.to_dict()
            diff = [
                f"{k}: plan {ours[k]!r} vs configured {theirs[k]!r}"
                for k in ours
                if ours[k] != theirs[k]
            ]
            raise PlanError(
                f"{source}: plan model does not match the configured vehicles and "
                f"payload ({'; '.join(diff)})"
            )

    def to_dict(self) -> dict:
        return {
            "schema": SCHEMA,
            "version": SCHEMA_VERSION,
            "mission": self.mission_name,
            "model": {"params": self.params.to_dict(), "hash": self.model_hash},
            "limits": {
                "tension_min_n": self.tension_min_n,
                "attitude_limit_deg": self.attitude_limit_deg,
            },
            "waypoints_ned_m": {k: list(v) for k, v in self.waypoints_ned_m.items()},
            "segments": [vars(s) for s in self.segments],
            "trajectory": self.trajectory.to_dict(),
            "initial_guess": self.initial_guess.to_dict(),
            "solver": self.solver,
            "summary": self.summary,
            "start_state": None if self.start_state is None else self.start_state.to_dict(),
        }


def content_hash(doc: dict) -> str:
    """SHA-256 over the canonical JSON of a plan document without its own hash field."""
    body = {k: v for k, v in doc.items() if k != CONTENT_HASH_KEY}
    canon = json.dumps(body, sort_keys=True, separators=(",", ":"), ensure_ascii=False)
    return hashlib.sha256(canon.encode()).hexdigest()


def plan_document(plan: Plan) -> dict:
    """The JSON document of a plan, with its content hash."""
    doc = _jsonable(plan.to_dict())
    doc[CONTENT_HASH_KEY] = content_hash(doc)
    return doc


def save_plan(plan: Plan, path: str | Path) -> None:
    """Write atomically (a reader never sees a half-written plan), mode 0666 less the umask."""
    write_atomic(path, json.dumps(plan_document(plan), indent=1))


def _jsonable(obj):
    if isinstance(obj, dict):
        return {k: _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return _jsonable(obj.tolist())
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return obj


def read_plan_document(path: str | Path) -> dict:
    """The JSON document of a plan file, or PlanError naming the file."""
    data = read_bytes(path, "plan file (*.plan.json)", PlanError, MAX_PLAN_BYTES)
    try:
        return json.loads(data.decode("utf-8"))
    except (json.JSONDecodeError, UnicodeDecodeError, RecursionError) as exc:
        raise PlanError(f"{path}: not a valid plan file (JSON: {exc})") from exc


def load_plan(path: str | Path, expected: PayloadParams | None = None) -> Plan:
    """Read, validate and re-check a plan file; with `expected`, also refuse another model.

    Raises PlanError naming the file and, for a plan that fails its re-check, the node, the
    quantity and its limit."""
    src = str(path)
    doc = read_plan_document(path)
    plan = plan_from_dict(doc, src)
    verify_plan(plan, doc, src)
    if expected is not None:
        plan.check_model(expected, src)
    return plan


def verify_plan(plan: Plan, doc: dict, src: str) -> None:
    """Refuse a plan whose trajectories fail the re-check or whose content hash differs."""
    limits = PlanLimits(plan.params, plan.tension_min_n, plan.attitude_limit_deg)
    problems = []
    for key, traj, collocated in (
        ("trajectory", plan.trajectory, True),
        ("initial_guess", plan.initial_guess, False),
    ):
        found = verify_trajectory(
            traj,
            limits,
            plan.segments,
            plan.waypoints_ned_m,
            collocated=collocated,
            starts_at_state=plan.start_state is not None,
        )
        problems += [f"{key} {v.describe()}" for v in found]
    hash_ok = doc.get(CONTENT_HASH_KEY) == content_hash(doc)
    replan = f"re-plan mission {plan.mission_name!r} with `groundstation plan MISSION.toml`"
    if problems:
        more = len(problems) - SHOWN_VIOLATIONS
        raise PlanError(
            f"{src}: refused, the re-check from the model fails at "
            + "; ".join(problems[:SHOWN_VIOLATIONS])
            + (f" (and {more} more)" if more > 0 else "")
            + (
                ""
                if hash_ok
                else f"; field {CONTENT_HASH_KEY} does not match: changed after planning"
            )
            + f"; {replan}"
        )
    if not hash_ok:
        raise PlanError(
            f"{src}: refused, field {CONTENT_HASH_KEY} does not match the file's content "
            f"(changed after planning, or corrupt); {replan}"
        )


def plan_from_dict(doc: dict, src: str) -> Plan:
    def need(container: dict, key: str, where: str):
        if not isinstance(container, dict) or key not in container:
            raise PlanError(f"{src}: missing field {where}{key}")
        return container[key]

    if not isinstance(doc, dict) or doc.get("schema") != SCHEMA:
        raise PlanError(
            f"{src}: field schema: expected {SCHEMA!r}, found "
            f"{doc.get('schema') if isinstance(doc, dict) else type(doc).__name__!r}"
        )
    version = doc.get("version")
    if isinstance(version, int) and not isinstance(version, bool) and 1 <= version < SCHEMA_VERSION:
        raise PlanError(
            f"{src}: field version: {version} is an older plan format, made before plans "
            f"carried a content hash and were re-checked on loading; re-plan it from its "
            f"mission file: `groundstation plan MISSION.toml -o {src}` "
            f"(mission {str(doc.get('mission'))[:64]!r})"
        )
    if version != SCHEMA_VERSION:
        raise PlanError(
            f"{src}: field version: {str(version)[:20]!r}, this ground station "
            f"reads version {SCHEMA_VERSION}"
        )
    model = need(doc, "model", "")
    try:
        params = PayloadParams.from_dict(need(model, "params", "model."), f"{src}: model.params")
    except ValueError as exc:
        raise PlanError(str(exc)) from exc
    if need(model, "hash", "model.") != params.model_hash():
        raise PlanError(
            f"{src}: field model.hash does not match model.params (file altered or corrupt)"
        )
    trajectories = {}
    for key in ("trajectory", "initial_guess"):
        raw = need(doc, key, "")
        if not isinstance(raw, dict) or not isinstance(raw.get("t_s"), list):
            raise PlanError(f"{src}: field {key}: must hold t_s, x, xdot and u arrays")
        nodes = len(raw["t_s"])
        if nodes > MAX_NODES:
            raise PlanError(f"{src}: field {key}.t_s: {nodes} nodes; allowed 2 to {MAX_NODES}")
        try:
            traj = Trajectory.from_dict(raw)
        except (KeyError, TypeError, ValueError, OverflowError) as exc:
            raise PlanError(f"{src}: field {key}: {exc}") from exc
        if traj.x.shape[1] != STATE_SIZE or traj.u.shape[1] != params.input_size:
            raise PlanError(
                f"{src}: field {key}: states must have {STATE_SIZE} columns and "
                f"inputs {params.input_size} (2 per cable); found "
                f"{traj.x.shape[1]} and {traj.u.shape[1]}"
            )
        trajectories[key] = traj
    fields = _Fields(src)
    limits = need(doc, "limits", "")
    tension_min = fields.number(
        need(limits, "tension_min_n", "limits."), "limits.tension_min_n", 0.0, params.tension_max_n
    )
    attitude_limit = fields.number(
        need(limits, "attitude_limit_deg", "limits."),
        "limits.attitude_limit_deg",
        0.0,
        45.0,
        lo_open=True,
    )
    raw_segments = fields.array(need(doc, "segments", ""), "segments", MAX_SEGMENTS)
    segments = tuple(fields.segment(raw, f"segments[{j}]") for j, raw in enumerate(raw_segments))
    raw_waypoints = need(doc, "waypoints_ned_m", "")
    if not isinstance(raw_waypoints, dict) or not 1 <= len(raw_waypoints) <= MAX_WAYPOINTS:
        raise PlanError(
            f"{src}: field waypoints_ned_m: allowed a table of 1 to "
            f"{MAX_WAYPOINTS} NAME: [north_m, east_m, down_m]"
        )
    waypoints = {k: fields.vector(v, f"waypoints_ned_m.{k}", 3) for k, v in raw_waypoints.items()}
    solver = need(doc, "solver", "")
    summary = doc.get("summary", {})
    for key, table in (("solver", solver), ("summary", summary)):
        if not isinstance(table, dict):
            raise PlanError(f"{src}: field {key}: must be a table")
    n = len(trajectories["trajectory"].t_s)
    sizes = {"lam_x": n * (STATE_SIZE + params.input_size), "lam_g": (n - 1) * STATE_SIZE}
    for key, size in sizes.items():
        if key in solver:
            fields.vector(solver[key], f"solver.{key}", size)
    mission = need(doc, "mission", "")
    if not isinstance(mission, str) or not 0 < len(mission) <= MAX_NAME_CHARS:
        raise PlanError(f"{src}: field mission: allowed a name of 1 to {MAX_NAME_CHARS} characters")
    start_state = _start_state(doc.get("start_state"), trajectories["trajectory"], src)
    return Plan(
        mission_name=mission,
        params=params,
        tension_min_n=tension_min,
        attitude_limit_deg=attitude_limit,
        waypoints_ned_m=waypoints,
        segments=segments,
        trajectory=trajectories["trajectory"],
        initial_guess=trajectories["initial_guess"],
        solver=dict(solver),
        summary=dict(summary),
        start_state=start_state,
    )


def _start_state(raw: object, traj: Trajectory, src: str) -> PayloadState | None:
    """The measured state a plan starts at: absent or null for a plan from a waypoint; else
    the first node's state and inputs exactly."""
    if raw is None:
        return None
    x, u = traj.x[0], traj.u[0]
    try:
        found = np.concatenate(
            [
                np.asarray(raw[k], dtype=float).ravel()
                for k in ("pos_ned_m", "euler_rad", "vel_ned_mps", "rate_body_radps")
            ]
        )
        tensions = np.asarray(raw["tension_n"], dtype=float).ravel()
        betas = np.asarray(raw["beta_rad"], dtype=float).ravel()
    except (KeyError, TypeError, ValueError) as exc:
        raise PlanError(f"{src}: field start_state: malformed ({exc})") from exc
    if found.shape != x.shape or tensions.shape != betas.shape or 2 * tensions.size != u.size:
        raise PlanError(f"{src}: field start_state: not a state of this plan's payload")
    inputs = np.empty(u.size)
    inputs[0::2], inputs[1::2] = tensions, betas
    if not (np.array_equal(found, x) and np.array_equal(inputs, u)):
        raise PlanError(
            f"{src}: field start_state: differs from the trajectory's first node (the plan "
            "must start exactly at its measured state)"
        )
    return PayloadState.from_arrays(found, inputs)


@dataclass(frozen=True)
class _Fields:
    """Strict readers of a plan document's values: errors name the file and the field."""

    src: str

    def error(self, where: str, allowed: str) -> PlanError:
        return PlanError(f"{self.src}: field {where}: allowed {allowed}")

    def number(self, value, where: str, lo: float, hi: float, *, lo_open: bool = False) -> float:
        ok = is_finite_number(value) and (lo < value if lo_open else lo <= value) and value <= hi
        if not ok:
            raise self.error(
                where,
                f"a number in {'(' if lo_open else '['}{lo:g}, {hi:g}], found {str(value)[:40]!r}",
            )
        return float(value)

    def vector(self, value, where: str, size: int) -> tuple[float, ...]:
        if not isinstance(value, list) or len(value) != size:
            raise self.error(where, f"a list of {size} finite numbers")
        if not all(is_finite_number(v) for v in value):
            raise self.error(where, f"a list of {size} finite numbers, found a non-number")
        return tuple(float(v) for v in value)

    def array(self, value, where: str, most: int) -> list:
        if not isinstance(value, list) or not 1 <= len(value) <= most:
            raise self.error(where, f"a list of 1 to {most} entries")
        return value

    def segment(self, raw, where: str) -> SegmentInfo:
        if not isinstance(raw, dict) or not all(
            isinstance(raw.get(k), str) for k in ("start", "to")
        ):
            raise self.error(where, "a table of start, to (waypoint names), t_start_s, t_end_s")
        t0 = self.number(raw.get("t_start_s"), f"{where}.t_start_s", 0.0, 1e5)
        t1 = self.number(raw.get("t_end_s"), f"{where}.t_end_s", 0.0, 1e5)
        return SegmentInfo(raw["start"], raw["to"], t0, t1)
