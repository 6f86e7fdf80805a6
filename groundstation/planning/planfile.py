"""Plan files: the solved trajectory and everything needed to fly and audit it.

JSON, schema `groundstation.plan` version 1 (documented in missions/README.md). Loading
validates shapes, values and the model hash, and refuses a plan made for another payload.
"""

from __future__ import annotations

import json
import math
import os
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from groundstation.model import STATE_SIZE, PayloadParams
from groundstation.planning.state import PayloadState
from groundstation.planning.trajectory import Trajectory

SCHEMA = "groundstation.plan"
SCHEMA_VERSION = 1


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


def save_plan(plan: Plan, path: str | Path) -> None:
    """Write atomically: a reader never sees a half-written plan."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=path.name, suffix=".tmp")
    try:
        with os.fdopen(fd, "w") as fh:
            json.dump(_jsonable(plan.to_dict()), fh, indent=1)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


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


def load_plan(path: str | Path, expected: PayloadParams | None = None) -> Plan:
    """Read and validate a plan file; with `expected`, also refuse a mismatched model."""
    path = Path(path)
    src = str(path)
    try:
        doc = json.loads(path.read_text())
    except FileNotFoundError as exc:
        raise PlanError(f"{src}: no such plan file") from exc
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise PlanError(f"{src}: not a valid plan file (JSON: {exc})") from exc
    plan = plan_from_dict(doc, src)
    if expected is not None:
        plan.check_model(expected, src)
    return plan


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
    if doc.get("version") != SCHEMA_VERSION:
        raise PlanError(
            f"{src}: field version: {doc.get('version')!r}, this ground station "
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
        try:
            traj = Trajectory.from_dict(raw)
        except (KeyError, TypeError, ValueError) as exc:
            raise PlanError(f"{src}: field {key}: {exc}") from exc
        if traj.x.shape[1] != STATE_SIZE or traj.u.shape[1] != params.input_size:
            raise PlanError(
                f"{src}: field {key}: states must have {STATE_SIZE} columns and "
                f"inputs {params.input_size} (2 per cable); found "
                f"{traj.x.shape[1]} and {traj.u.shape[1]}"
            )
        trajectories[key] = traj
    limits = need(doc, "limits", "")
    try:
        segments = tuple(
            SegmentInfo(str(s["start"]), str(s["to"]), float(s["t_start_s"]), float(s["t_end_s"]))
            for s in need(doc, "segments", "")
        )
        waypoints = {
            str(k): tuple(float(c) for c in v) for k, v in need(doc, "waypoints_ned_m", "").items()
        }
        tension_min = float(need(limits, "tension_min_n", "limits."))
        attitude_limit = float(need(limits, "attitude_limit_deg", "limits."))
    except (KeyError, TypeError, ValueError, AttributeError) as exc:
        raise PlanError(f"{src}: malformed segments, waypoints or limits: {exc}") from exc
    start_state = _start_state(doc.get("start_state"), trajectories["trajectory"], src)
    return Plan(
        mission_name=str(need(doc, "mission", "")),
        params=params,
        tension_min_n=tension_min,
        attitude_limit_deg=attitude_limit,
        waypoints_ned_m=waypoints,
        segments=segments,
        trajectory=trajectories["trajectory"],
        initial_guess=trajectories["initial_guess"],
        solver=dict(need(doc, "solver", "")),
        summary=dict(doc.get("summary", {})),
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
