"""Warm starts for re-planning: a previous solution shifted to a new start time and state.

A re-plan in flight solves nearly the problem solved a moment ago: the same target, the
payload a little further along and a little off the reference. The previous solution,
read from plan time `t_from_s` to its end and stretched onto the new segment's nodes, is the
new primal guess; its multipliers are moved the same way: the defect multipliers as a costate
density (λ_g / h, interpolated at the new interval midpoints, times the new h) and the bound
multipliers node by node. The first node is then pinned to the measured state by its bounds.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from groundstation.model import STATE_SIZE
from groundstation.planning.collocation import SolveResult
from groundstation.planning.guess import node_times
from groundstation.planning.mission import Mission
from groundstation.planning.trajectory import Trajectory


@dataclass(frozen=True, eq=False)
class WarmStart:
    """A primal guess on the new nodes and the multipliers to start IPOPT from."""

    trajectory: Trajectory
    lam_x: np.ndarray
    lam_g: np.ndarray


def shifted(previous: SolveResult, t_from_s: float, segment: Mission) -> WarmStart | None:
    """`previous` from `t_from_s` (its plan time) to its end, on `segment`'s nodes; None if
    `previous` has ended by then (nothing left to shift: start cold)."""
    old = previous.trajectory
    if t_from_s >= old.tf_s - 1e-9:
        return None
    t_new, _ = node_times(segment)
    t_from = max(t_from_s, old.t0_s)
    scale = (old.tf_s - t_from) / (t_new[-1] - t_new[0])
    t_old = t_from + (t_new - t_new[0]) * scale
    traj = Trajectory(t_new, old.state(t_old), old.state_rate(t_old) * scale, old.input(t_old))
    n_old, nu = len(old.t_s), old.u.shape[1]
    lam_x_old = previous.lam_x
    lam_states = lam_x_old[: n_old * STATE_SIZE].reshape(n_old, STATE_SIZE)
    lam_inputs = lam_x_old[n_old * STATE_SIZE :].reshape(n_old, nu)
    lam_x = np.concatenate(
        [_columns(old.t_s, lam_states, t_old).ravel(), _columns(old.t_s, lam_inputs, t_old).ravel()]
    )
    h_old, h_new = np.diff(old.t_s), np.diff(t_new)
    density = previous.lam_g.reshape(n_old - 1, STATE_SIZE) / h_old[:, None]
    mid_old = 0.5 * (old.t_s[:-1] + old.t_s[1:])
    mid_new = 0.5 * (t_old[:-1] + t_old[1:])
    lam_g = (_columns(mid_old, density, mid_new) * h_new[:, None]).ravel()
    return WarmStart(traj, lam_x, lam_g)


def _columns(t: np.ndarray, values: np.ndarray, t_out: np.ndarray) -> np.ndarray:
    """Each column of `values` (at `t`) interpolated linearly at `t_out`."""
    return np.stack([np.interp(t_out, t, col) for col in values.T], axis=1)
