"""Cable-force allocation: the least-norm solution of the net wrench with a null-space term.

Given a desired net force and moment on the payload (body frame), find u = [T_i, β_i] with
the fixed cone angle α such that the cables produce exactly that wrench. The wrench is
nonlinear in β, so the allocation takes Gauss–Newton steps of the weighted least-norm
problem

    min ½‖D (u − u_ref)‖²  subject to  w(u) = w_desired,

whose step is the weighted pseudo-inverse of the wrench Jacobian (the least-norm part) plus a
projection of −(u − u_ref) onto its null space (the null-space term). u_ref has zero tension
(least norm of the tensions) and every β at its sector centre, which keeps the cables in their
sectors. A step that would leave the bounds is replaced by the bounded least-squares step
(wrench error first, then distance to u_ref), so a wrench the cables cannot make is met as
closely as the bounds allow and the answer changes continuously with the demand.

The initial guess of the planner uses it at every node; the baseline controller (paper case 2)
calls it once per control tick, warm-started from the previous tick.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import lsq_linear

from groundstation.model import PayloadModel

_WRENCH_PRIORITY = 100.0  # weight of the wrench error against the distance to u_ref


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
    """Result: the input u, the wrench residual ‖w(u) − w_desired‖, the saturated entries.

    For a batch of wrenches (B, 6): u (B, 2n), residual (B,), saturated (B, 2n).
    """

    u: np.ndarray
    residual: float | np.ndarray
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
        """Cable inputs producing `wrench_body` (N, N·m), starting from `u_start` or hover.

        `wrench_body` (6,) gives one allocation; (B, 6) with `u_start` (B, 2n) or None gives B,
        each row iterated on its own exactly as it would be alone (it stops when it converges).
        """
        target = np.asarray(wrench_body, dtype=float)
        start = self._u_hover if u_start is None else np.asarray(u_start, dtype=float)
        u = np.clip(
            np.broadcast_to(start, (*target.shape[:-1], self._u_ref.size)), self._lo, self._hi
        )
        if target.ndim == 1:
            for _ in range(self._iterations):
                du, done = self._step(u, target)
                u = np.clip(u + du, self._lo, self._hi)
                if done:
                    break
            residual = float(np.linalg.norm(target - self._wrench(u)[0]))
        else:
            active = np.arange(len(target))
            for _ in range(self._iterations):
                du, done = self._step(u[active], target[active])
                u[active] = np.clip(u[active] + du, self._lo, self._hi)
                active = active[~done]
                if active.size == 0:
                    break
            residual = np.linalg.norm(target - self._wrench(u)[0], axis=-1)
        saturated = (u <= self._lo + 1e-9) | (u >= self._hi - 1e-9)
        return Allocation(u=u, residual=residual, saturated=saturated)

    def _step(self, u: np.ndarray, target: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """One Gauss–Newton step du for u (2n,) or rows (B, 2n), and whether each has
        converged (its wrench error or its step below `tol`)."""
        w, jac = self._wrench(u)
        r = target - w
        e = u - self._u_ref
        # weighted least-norm step for J·du = r: du = W⁻¹Jᵀλ − e (null-space pull to u_ref)
        jw = jac / self._weight_sq
        lam = _solve(jw @ np.swapaxes(jac, -1, -2), r + (jac @ e[..., None])[..., 0])
        du = (np.swapaxes(jw, -1, -2) @ lam[..., None])[..., 0] - e
        step = u + du
        leaves = np.any((step < self._lo) | (step > self._hi), axis=-1)
        if u.ndim == 1:
            if leaves:
                du = self._bounded_step(u, jac, r, e)
        else:
            for j in np.flatnonzero(leaves):
                du[j] = self._bounded_step(u[j], jac[j], r[j], e[j])
        done = (np.linalg.norm(r, axis=-1) < self._tol) | (np.max(np.abs(du), axis=-1) < self._tol)
        return du, done

    def _bounded_step(self, u, jac, r, e) -> np.ndarray:
        """The step within the bounds that best meets the wrench (weighted by
        `_WRENCH_PRIORITY`) and then stays nearest to u_ref: continuous in the demand, so an
        unreachable wrench degrades smoothly instead of jumping between bounds."""
        d = np.sqrt(self._weight_sq)
        a = np.vstack([_WRENCH_PRIORITY * jac, np.diag(d)])
        b = np.concatenate([_WRENCH_PRIORITY * r, -d * e])
        return lsq_linear(a, b, bounds=(self._lo - u, self._hi - u), method="bvls").x


def _solve(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """x with a·x = b, or per row for stacked (B, k, k) and (B, k); a singular matrix gets its
    least-squares solution."""
    try:
        return np.linalg.solve(a, b[..., None])[..., 0]
    except np.linalg.LinAlgError:
        if a.ndim == 2:
            return np.linalg.lstsq(a, b, rcond=None)[0]
        return np.stack([_solve(ak, bk) for ak, bk in zip(a, b, strict=True)])
