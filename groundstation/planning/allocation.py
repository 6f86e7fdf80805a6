"""Cable-force allocation: the least-norm solution of the net wrench with a null-space term.

Given a desired net force and moment on the payload (body frame), find u = [T_i, β_i] with
the fixed cone angle α such that the cables produce exactly that wrench. The wrench is
nonlinear in β, so the allocation takes Gauss–Newton steps of the weighted least-norm
problem

    min ½‖D (u − u_ref)‖²  subject to  w(u) = w_desired,

whose step is the weighted pseudo-inverse of the wrench Jacobian (the least-norm part) plus a
projection of −(u − u_ref) onto its null space (the null-space term). u_ref has zero tension
(least norm of the tensions) and every β at its sector centre, which keeps the cables in their
sectors. Variables that leave their bounds are fixed at the bound and the rest re-solved.

The initial guess of the planner uses it at every node; the baseline controller (paper case 2)
calls it once per control tick, warm-started from the previous tick.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from groundstation.model import PayloadModel


@dataclass(frozen=True)
class AllocationLimits:
    """Bounds on u: tensions (N) and sector angles (rad), one entry per cable."""

    tension_min_n: float
    tension_max_n: float
    beta_lower_rad: np.ndarray
    beta_upper_rad: np.ndarray

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        n = len(self.beta_lower_rad)
        lo, hi = np.empty(2 * n), np.empty(2 * n)
        lo[0::2], hi[0::2] = self.tension_min_n, self.tension_max_n
        lo[1::2], hi[1::2] = self.beta_lower_rad, self.beta_upper_rad
        return lo, hi


@dataclass(frozen=True)
class Allocation:
    """Result: the input u, the wrench residual ‖w(u) − w_desired‖, the saturated entries."""

    u: np.ndarray
    residual: float
    saturated: np.ndarray  # bool per entry of u


class CableAllocator:
    """Allocates a body-frame wrench [F (3); M (3)] to cable tensions and sector angles."""

    def __init__(
        self,
        model: PayloadModel,
        limits: AllocationLimits,
        iterations: int = 12,
        tol: float = 1e-10,
    ) -> None:
        p = model.params
        self._wrench = model.wrench_and_jacobian
        self._lo, self._hi = limits.bounds()
        self._u_ref = np.zeros(p.input_size)
        self._u_ref[1::2] = p.sector_centers_rad()
        # Scale so one radian of sector angle weighs like one hover tension.
        self._weight_sq = np.ones(p.input_size)
        self._weight_sq[1::2] = p.hover_tension_n() ** 2
        self._u_hover = p.hover_input()
        self._iterations = iterations
        self._tol = tol

    def allocate(self, wrench_body: np.ndarray, u_start: np.ndarray | None = None) -> Allocation:
        """Cable inputs producing `wrench_body` (N, N·m), starting from `u_start` or hover."""
        target = np.asarray(wrench_body, dtype=float).ravel()
        u = np.clip(
            self._u_hover if u_start is None else np.array(u_start, float), self._lo, self._hi
        )
        fixed = np.zeros(u.size, dtype=bool)
        residual = np.inf
        for _ in range(self._iterations):
            w, jac = self._wrench(u)
            r = target - w
            residual = float(np.linalg.norm(r))
            if residual < self._tol:
                break
            free = ~fixed
            j = jac[:, free]
            winv = 1.0 / self._weight_sq[free]
            e = u[free] - self._u_ref[free]
            # weighted least-norm step for J·du = r + J·e, minus e (null-space pull to u_ref)
            jw = j * winv
            try:
                lam = np.linalg.solve(jw @ j.T, r + j @ e)
            except np.linalg.LinAlgError:
                lam = np.linalg.lstsq(jw @ j.T, r + j @ e, rcond=None)[0]
            u[free] += winv * (j.T @ lam) - e
            out = (u < self._lo) | (u > self._hi)
            if np.any(out):
                u = np.clip(u, self._lo, self._hi)
                fixed |= out
                if fixed.sum() > u.size - 6:  # too few free inputs left: keep the clipped u
                    fixed = out
        else:
            residual = float(np.linalg.norm(target - self._wrench(u)[0]))
        saturated = (u <= self._lo + 1e-12) | (u >= self._hi - 1e-12)
        return Allocation(u=u, residual=residual, saturated=saturated)
