"""The independent re-check of a plan: what the flight relies on, recomputed from the model.

A plan file says what the planner found; nothing in it is taken on trust. On every load the
trajectory is checked against the payload model and the plan's own limits:

- the segments covering the node times end to end (the times themselves are checked
  increasing when the trajectory is read, :class:`Trajectory`);
- tensions within [tension_min_n, tension_max_n] and sector angles within their sectors;
- roll and pitch within the attitude limit;
- the stored state rates ẋ equal f(x, u) at every node;
- for the optimal trajectory, the Hermite–Simpson defect at every interval's midpoint;
- every segment boundary at rest on its waypoint.

A failure names the node (or interval), the time, the quantity, its value and its limit.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from groundstation.model import STATE_NAMES, STATE_SIZE, PayloadParams, model_for
from groundstation.planning.trajectory import Trajectory

BOUND_TOL = 1e-6  # N or rad a node may lie outside a bound (IPOPT's bound tolerance is 1e-8)
RATE_TOL = 1e-6  # stored ẋ against f(x, u) at a node (the planner writes f(x, u) itself)
# The planner accepts no plan whose midpoint defect exceeds planner.DEFECT_TOL (1e-6); ten
# times that leaves room for the arithmetic of the re-check and none for a meaningful edit.
MIDPOINT_DEFECT_TOL = 1e-5
WAYPOINT_TOL_M = 1e-6  # position of a segment boundary against its waypoint
REST_TOL = 1e-6  # attitude (rad), velocity (m/s) and body rate (rad/s) at a boundary
TIME_TOL_S = 1e-9


class SegmentLike(Protocol):
    start: str
    to: str
    t_start_s: float
    t_end_s: float


@dataclass(frozen=True)
class Violation:
    """One failed check: where (`node` index or interval), what, its value and the limit."""

    where: str
    quantity: str
    value: str
    limit: str

    def describe(self) -> str:
        return f"{self.where}: {self.quantity} = {self.value}, {self.limit}"


@dataclass(frozen=True)
class PlanLimits:
    """What the plan promises to respect (the mission's limits and its model)."""

    params: PayloadParams
    tension_min_n: float
    attitude_limit_deg: float


def _node(traj: Trajectory, k: int) -> str:
    return f"node {k} (t = {traj.t_s[k]:.3f} s; nodes 0..{len(traj.t_s) - 1})"


def _interval(traj: Trajectory, k: int) -> str:
    mid = 0.5 * (traj.t_s[k] + traj.t_s[k + 1])
    return f"midpoint of nodes {k}-{k + 1} (t = {mid:.3f} s)"


def _first_outside(values: np.ndarray, lo: np.ndarray, hi: np.ndarray, tol: float):
    """(node, column) of the first entry outside [lo − tol, hi + tol], node-major, or None."""
    bad = (values < lo - tol) | (values > hi + tol) | ~np.isfinite(values)
    if not bad.any():
        return None
    k, i = np.argwhere(bad)[0]
    return int(k), int(i)


def check_times(traj: Trajectory, segments: Sequence[SegmentLike]) -> list[Violation]:
    """Segments contiguous from the first node to the last, each ending on a node."""
    out = []
    if not segments:
        return [Violation("segments", "count", "0", "allowed at least 1")]
    t_prev = traj.t0_s
    for j, seg in enumerate(segments):
        where = f"segments[{j}] ({seg.start} -> {seg.to})"
        if abs(seg.t_start_s - t_prev) > TIME_TOL_S:
            out.append(
                Violation(
                    where,
                    "t_start_s",
                    f"{seg.t_start_s:.6g} s",
                    f"must equal the previous end, {t_prev:.6g} s",
                )
            )
        if not seg.t_end_s > seg.t_start_s:
            out.append(
                Violation(
                    where,
                    "t_end_s",
                    f"{seg.t_end_s:.6g} s",
                    f"must be after t_start_s = {seg.t_start_s:.6g} s",
                )
            )
        t_prev = seg.t_end_s
    if abs(t_prev - traj.tf_s) > TIME_TOL_S:
        out.append(
            Violation(
                "segments[-1]",
                "t_end_s",
                f"{t_prev:.6g} s",
                f"must equal the last node's time, {traj.tf_s:.6g} s",
            )
        )
    return out


def check_bounds(traj: Trajectory, limits: PlanLimits) -> list[Violation]:
    """Tensions, sector angles and tilt at every node."""
    p = limits.params
    out = []
    tensions, betas = traj.u[:, 0::2], traj.u[:, 1::2]
    hit = _first_outside(tensions, limits.tension_min_n, p.tension_max_n, BOUND_TOL)
    if hit:
        k, i = hit
        out.append(
            Violation(
                _node(traj, k),
                f"tension of cable {i + 1}",
                f"{tensions[k, i]:.6g} N",
                f"allowed [{limits.tension_min_n:g}, {p.tension_max_n:g}] N",
            )
        )
    lo, hi = p.sector_bounds_rad()
    hit = _first_outside(betas, lo[None, :], hi[None, :], BOUND_TOL)
    if hit:
        k, i = hit
        out.append(
            Violation(
                _node(traj, k),
                f"sector angle of cable {i + 1}",
                f"{math.degrees(betas[k, i]):.4g}°",
                f"allowed [{math.degrees(lo[i]):.4g}, {math.degrees(hi[i]):.4g}]°",
            )
        )
    att = math.radians(limits.attitude_limit_deg)
    hit = _first_outside(traj.x[:, 3:5], -att, att, BOUND_TOL)
    if hit:
        k, i = hit
        out.append(
            Violation(
                _node(traj, k),
                ("roll", "pitch")[i],
                f"{math.degrees(traj.x[k, 3 + i]):.4g}°",
                f"allowed ±{limits.attitude_limit_deg:g}° (limits.attitude_limit_deg)",
            )
        )
    return out


def check_dynamics(traj: Trajectory, params: PayloadParams, midpoints: bool) -> list[Violation]:
    """Stored ẋ against f(x, u) at the nodes; with `midpoints`, the collocation defects."""
    f = model_for(params).f
    n = len(traj.t_s)
    f_nodes = np.asarray(f.map(n)(traj.x.T, traj.u.T)).T
    out = []
    rate_err = np.abs(traj.xdot - f_nodes)
    if not np.all(rate_err <= RATE_TOL):
        k, i = np.argwhere(~(rate_err <= RATE_TOL))[0]
        out.append(
            Violation(
                _node(traj, int(k)),
                f"stored rate of {STATE_NAMES[i]}",
                f"{traj.xdot[k, i]:.6g}",
                f"the model gives {f_nodes[k, i]:.6g} (allowed difference {RATE_TOL:g})",
            )
        )
    if midpoints:
        # the cubic the flight evaluates between nodes (Trajectory), against the model there
        t_mid = 0.5 * (traj.t_s[:-1] + traj.t_s[1:])
        x_mid, u_mid = traj.state(t_mid), traj.input(t_mid)
        f_mid = np.asarray(f.map(n - 1)(x_mid.T, u_mid.T)).T
        defect = np.abs(traj.state_rate(t_mid) - f_mid)
        if not np.all(defect <= MIDPOINT_DEFECT_TOL):
            k, i = np.argwhere(~(defect <= MIDPOINT_DEFECT_TOL))[0]
            out.append(
                Violation(
                    _interval(traj, int(k)),
                    f"dynamics defect of {STATE_NAMES[i]}",
                    f"{defect[k, i]:.3g}",
                    f"allowed ≤ {MIDPOINT_DEFECT_TOL:g} (Hermite–Simpson, the model's f(x, u))",
                )
            )
    return out


def check_boundaries(
    traj: Trajectory,
    segments: Sequence[SegmentLike],
    waypoints_ned_m: Mapping[str, tuple[float, float, float]],
    starts_at_state: bool = False,
) -> list[Violation]:
    """The first node (unless the plan starts at a measured state, which its reader holds to
    the first node exactly) and every segment's last node: at rest on the segment's waypoint."""
    out = []
    if not segments:
        return out
    first = [] if starts_at_state else [(traj.t0_s, segments[0].start)]
    ends = first + [(s.t_end_s, s.to) for s in segments]
    for t_s, name in ends:
        k = int(np.argmin(np.abs(traj.t_s - t_s)))
        if abs(traj.t_s[k] - t_s) > TIME_TOL_S:
            out.append(
                Violation(
                    f"waypoint {name} at t = {t_s:.6g} s",
                    "node time",
                    "none",
                    "a segment must end on a node",
                )
            )
            continue
        if name not in waypoints_ned_m:
            out.append(
                Violation(
                    _node(traj, k), "waypoint", repr(name), f"allowed {sorted(waypoints_ned_m)}"
                )
            )
            continue
        rest = np.zeros(STATE_SIZE)
        rest[0:3] = waypoints_ned_m[name]
        tol = np.full(STATE_SIZE, REST_TOL)
        tol[0:3] = WAYPOINT_TOL_M
        err = np.abs(traj.x[k] - rest)
        if not np.all(err <= tol):
            i = int(np.argwhere(~(err <= tol))[0][0])
            unit = " m" if i < 3 else ""
            out.append(
                Violation(
                    _node(traj, k),
                    STATE_NAMES[i],
                    f"{traj.x[k, i]:.6g}{unit}",
                    f"waypoint {name} at rest has {rest[i]:g}{unit}",
                )
            )
    return out


def verify_trajectory(
    traj: Trajectory,
    limits: PlanLimits,
    segments: Sequence[SegmentLike],
    waypoints_ned_m: Mapping[str, tuple[float, float, float]],
    *,
    collocated: bool,
    starts_at_state: bool = False,
) -> list[Violation]:
    """Every failed check of one trajectory (empty: it may be flown).

    `collocated` is True for the optimal trajectory, whose midpoints satisfy the dynamics;
    the initial guess only carries f(x, u) at its nodes. Shapes are the reader's to check.
    """
    out = check_times(traj, segments)
    if out:
        return out
    out += check_bounds(traj, limits)
    out += check_boundaries(traj, segments, waypoints_ned_m, starts_at_state)
    out += check_dynamics(traj, limits.params, midpoints=collocated)
    return out
