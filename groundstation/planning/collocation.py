"""Hermite–Simpson direct collocation of the load-distribution problem (paper §III.A.2, Eq. 1).

Decision variables are the states and inputs at every node; states are cubic Hermite and
inputs linear between nodes, and the defect at each interval's midpoint must vanish. The cost
is the trapezoidal integral of the tension variance. Waypoint states (rest, level), tension
and sector bounds and the attitude limit are variable bounds. A multi-segment mission is one
problem whose segment end nodes are pinned to their waypoints.

The NLP is built once per node count and model (`Collocation`), with the interval lengths as
parameters and the pinned states as bounds, so warm starts, the minimum-time search and
re-plans from a measured state to any waypoint reuse the same IPOPT instance
(:meth:`Collocation.for_mission`). A plan from a measured state (:class:`PayloadState`) pins
its first node's state and inputs to it instead of to the start waypoint at rest.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import casadi as ca
import numpy as np

from groundstation.model import STATE_SIZE, PayloadModel
from groundstation.planning.guess import node_times
from groundstation.planning.mission import Mission
from groundstation.planning.state import PayloadState
from groundstation.planning.trajectory import Trajectory

ACTIVE_TOL = 1e-5  # a bound counts as active within this distance (N or rad)


@dataclass(frozen=True)
class SolveResult:
    """What IPOPT returned, with the solution as a trajectory."""

    trajectory: Trajectory
    status: str
    success: bool
    cost_n2: float
    iterations: int
    solve_time_s: float
    max_defect: float
    lam_x: np.ndarray
    lam_g: np.ndarray


class Collocation:
    """The transcribed NLP for one node layout of a mission and one payload model."""

    def __init__(
        self,
        mission: Mission,
        model: PayloadModel,
        *,
        max_iter: int = 500,
        tol: float = 1e-10,
        max_wall_time_s: float = 60.0,
    ) -> None:
        self.mission = mission
        self.model = model
        self._t_nominal, self._segment_ends = node_times(mission)
        self.n_nodes = len(self._t_nominal)
        self.n_inputs = model.params.input_size
        self.nlp = self._transcribe()  # {"x", "p", "f", "g"}: also usable by other NLP solvers
        self._options = {
            "ipopt.print_level": 0,
            "print_time": False,
            "ipopt.sb": "yes",
            "ipopt.max_iter": max_iter,
            "ipopt.tol": tol,
            "ipopt.acceptable_tol": 1e-8,
            "ipopt.max_cpu_time": 60.0,
            "ipopt.max_wall_time": max_wall_time_s,
        }
        self._solver = ca.nlpsol("ldp_collocation", "ipopt", self.nlp, self._options)
        # shared with the copies of for_mission, so the warm solver is built once
        self._warm_solver: dict[str, ca.Function] = {}

    @property
    def layout(self) -> tuple[int, ...]:
        return tuple(s.points for s in self.mission.segments)

    def for_mission(self, mission: Mission) -> Collocation:
        """The same NLP and IPOPT instances for another mission with as many nodes."""
        other = object.__new__(Collocation)
        other.__dict__.update(self.__dict__)
        other.mission = mission
        other._t_nominal, other._segment_ends = node_times(mission)
        if len(other._t_nominal) != self.n_nodes:
            raise ValueError(
                f"mission {mission.name} has {len(other._t_nominal)} nodes; this NLP has "
                f"{self.n_nodes}"
            )
        return other

    def _transcribe(self) -> dict:
        k1, nx, nu = self.n_nodes, STATE_SIZE, self.n_inputs
        xs = ca.SX.sym("X", nx, k1)
        us = ca.SX.sym("U", nu, k1)
        h = ca.SX.sym("h", 1, k1 - 1)
        f_nodes = self.model.f.map(k1)(xs, us)
        x0, x1 = xs[:, :-1], xs[:, 1:]
        f0, f1 = f_nodes[:, :-1], f_nodes[:, 1:]
        hh = ca.repmat(h, nx, 1)
        x_mid = 0.5 * (x0 + x1) + hh / 8 * (f0 - f1)
        xdot_mid = -1.5 / hh * (x0 - x1) - 0.25 * (f0 + f1)
        u_mid = 0.5 * (us[:, :-1] + us[:, 1:])
        defects = xdot_mid - self.model.f.map(k1 - 1)(x_mid, u_mid)
        tensions = us[0::2, :]
        mean = ca.sum1(tensions) / (nu // 2)
        variance = ca.sum1((tensions - ca.repmat(mean, nu // 2, 1)) ** 2) / (nu // 2)
        cost = ca.sum2(h * 0.5 * (variance[:, :-1] + variance[:, 1:]))
        return {"x": ca.veccat(xs, us), "p": h.T, "f": cost, "g": ca.vec(defects)}

    def warm_solver(self) -> ca.Function:
        """IPOPT started at the given primal and dual point (built on first warm solve)."""
        if "ipopt" not in self._warm_solver:
            warm = {
                "ipopt.warm_start_init_point": "yes",
                "ipopt.mu_init": 1e-8,
                "ipopt.warm_start_bound_push": 1e-9,
                "ipopt.warm_start_slack_bound_push": 1e-9,
                "ipopt.warm_start_mult_bound_push": 1e-9,
            }
            self._warm_solver["ipopt"] = ca.nlpsol(
                "ldp_collocation_warm", "ipopt", self.nlp, self._options | warm
            )
        return self._warm_solver["ipopt"]

    def node_times(self, durations_s: list[float] | None = None) -> np.ndarray:
        if durations_s is None:
            return self._t_nominal
        return node_times(self.mission.with_durations(durations_s))[0]

    def bounds(self, start: PayloadState | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Lower and upper bounds of the decision vector (states node by node, then inputs).

        With `start`, the first node's state and inputs are pinned to it (the first segment
        then starts there instead of at rest on the mission's start waypoint)."""
        m, p = self.mission, self.model.params
        k1, nx, nu = self.n_nodes, STATE_SIZE, self.n_inputs
        x_lo = np.full((k1, nx), -np.inf)
        x_hi = np.full((k1, nx), np.inf)
        att = math.radians(m.attitude_limit_deg)
        x_lo[:, 3:5], x_hi[:, 3:5] = -att, att
        pinned = [(end, seg.to) for end, seg in zip(self._segment_ends, m.segments, strict=True)]
        if start is None:
            pinned.append((0, m.start))
        for idx, wp in pinned:
            rest = np.zeros(nx)
            rest[0:3] = m.waypoint(wp)
            x_lo[idx], x_hi[idx] = rest, rest
        beta_lo, beta_hi = p.sector_bounds_rad()
        u_lo, u_hi = np.empty((k1, nu)), np.empty((k1, nu))
        u_lo[:, 0::2], u_hi[:, 0::2] = m.tension_min_n, p.tension_max_n
        u_lo[:, 1::2], u_hi[:, 1::2] = beta_lo, beta_hi
        if start is not None:
            x_lo[0], x_hi[0] = start.x_array, start.x_array
            u_lo[0], u_hi[0] = start.u_array, start.u_array
        # casadi's veccat of (nx, k1) matrices is column-major: node by node
        return (
            np.concatenate([x_lo.ravel(), u_lo.ravel()]),
            np.concatenate([x_hi.ravel(), u_hi.ravel()]),
        )

    def solve(
        self,
        guess: Trajectory,
        durations_s: list[float] | None = None,
        lam_x: np.ndarray | None = None,
        lam_g: np.ndarray | None = None,
        start: PayloadState | None = None,
    ) -> SolveResult:
        """Solve from `guess` (evaluated on this layout's nodes, time-scaled to its span);
        with `lam_x` and `lam_g`, IPOPT starts warm from that primal and dual point."""
        t = self.node_times(durations_s)
        t_guess = guess.t0_s + (t - t[0]) * (guess.tf_s - guess.t0_s) / (t[-1] - t[0])
        w0 = np.concatenate([guess.state(t_guess).ravel(), guess.input(t_guess).ravel()])
        lbx, ubx = self.bounds(start)
        args = {
            "x0": np.clip(w0, lbx, ubx),
            "p": np.diff(t),
            "lbx": lbx,
            "ubx": ubx,
            "lbg": 0.0,
            "ubg": 0.0,
        }
        solver = self._solver
        if lam_x is not None and lam_g is not None:
            args |= {"lam_x0": lam_x, "lam_g0": lam_g}
            solver = self.warm_solver()
        started = time.perf_counter()
        sol = solver(**args)
        elapsed = time.perf_counter() - started
        stats = solver.stats()
        w = np.asarray(sol["x"]).ravel()
        nx_all = self.n_nodes * STATE_SIZE
        x = w[:nx_all].reshape(self.n_nodes, STATE_SIZE)
        u = w[nx_all:].reshape(self.n_nodes, self.n_inputs)
        xdot = np.asarray(self.model.f.map(self.n_nodes)(x.T, u.T)).T
        return SolveResult(
            trajectory=Trajectory(t, x, xdot, u),
            status=str(stats["return_status"]),
            success=bool(stats["success"]),
            cost_n2=float(sol["f"]),
            iterations=int(stats["iter_count"]),
            solve_time_s=elapsed,
            max_defect=float(np.max(np.abs(np.asarray(sol["g"])))),
            lam_x=np.asarray(sol["lam_x"]).ravel(),
            lam_g=np.asarray(sol["lam_g"]).ravel(),
        )


def active_bounds(
    mission: Mission, model: PayloadModel, traj: Trajectory, tol: float = ACTIVE_TOL
) -> list[str]:
    """Names of the bounds that a trajectory touches at any node, e.g. `sector_upper[2]`."""
    p = model.params
    names = []
    tensions, betas = traj.u[:, 0::2], traj.u[:, 1::2]
    beta_lo, beta_hi = p.sector_bounds_rad()
    for i in range(p.n_cables):
        cable = i + 1
        if np.any(tensions[:, i] >= p.tension_max_n - tol):
            names.append(f"tension_max[{cable}]")
        if np.any(tensions[:, i] <= mission.tension_min_n + tol):
            names.append(f"tension_min[{cable}]")
        if np.any(betas[:, i] <= beta_lo[i] + tol):
            names.append(f"sector_lower[{cable}]")
        if np.any(betas[:, i] >= beta_hi[i] - tol):
            names.append(f"sector_upper[{cable}]")
    att = math.radians(mission.attitude_limit_deg)
    inner = traj.x[1:-1]
    if np.any(np.abs(inner[:, 3]) >= att - tol):
        names.append("attitude_roll")
    if np.any(np.abs(inner[:, 4]) >= att - tol):
        names.append("attitude_pitch")
    return names
