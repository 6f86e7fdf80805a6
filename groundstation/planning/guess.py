"""The initial guess of the paper (§IV.A.2): polynomial payload path, level attitude, allocated
cable forces.

Per segment, the acceleration is a cubic in normalised time s ∈ [0, 1] that vanishes at both
ends, integrated so that position meets both waypoints with zero velocity: the quintic
p(s) = p_a + (p_b − p_a)(10s³ − 15s⁴ + 6s⁵). Attitude and body rates are zero, so the net
wrench is [m (a − g); 0] in the (level) body frame; the cable inputs come from the least-norm
+ null-space allocation.
"""

from __future__ import annotations

import numpy as np

from groundstation.model import GRAVITY_MPS2, STATE_SIZE, PayloadModel
from groundstation.planning.allocation import CableAllocator
from groundstation.planning.mission import Mission
from groundstation.planning.trajectory import Trajectory


def node_times(mission: Mission) -> tuple[np.ndarray, list[int]]:
    """All node times (s) and, per segment, the index of its last node."""
    times = [0.0]
    ends = []
    t0 = 0.0
    for seg in mission.segments:
        local = np.linspace(0.0, seg.duration_s, seg.points)[1:]
        times.extend(t0 + local)
        t0 += seg.duration_s
        ends.append(len(times) - 1)
    return np.array(times), ends


def polynomial_path(p_a: np.ndarray, p_b: np.ndarray, duration_s: float, t_s: np.ndarray):
    """Position, velocity, acceleration (NED) of the zero-boundary quintic at times `t_s`."""
    s = np.clip(np.asarray(t_s) / duration_s, 0.0, 1.0)[:, None]
    d = (p_b - p_a)[None, :]
    pos = p_a + d * (10 * s**3 - 15 * s**4 + 6 * s**5)
    vel = d * (30 * s**2 - 60 * s**3 + 30 * s**4) / duration_s
    acc = d * (60 * s - 180 * s**2 + 120 * s**3) / duration_s**2
    return pos, vel, acc


def initial_guess(mission: Mission, model: PayloadModel, allocator: CableAllocator) -> Trajectory:
    """The polynomial trajectory with allocated cable forces, on the mission's nodes."""
    t, ends = node_times(mission)
    x = np.zeros((len(t), STATE_SIZE))
    acc = np.zeros((len(t), 3))
    start_idx = 0
    t0 = 0.0
    for seg, end_idx in zip(mission.segments, ends, strict=True):
        idx = np.arange(start_idx, end_idx + 1)
        pos, vel, a = polynomial_path(
            mission.waypoint(seg.start), mission.waypoint(seg.to), seg.duration_s, t[idx] - t0
        )
        x[idx, 0:3], x[idx, 6:9], acc[idx] = pos, vel, a
        start_idx, t0 = end_idx, t0 + seg.duration_s
    m = model.params.mass_kg
    gravity = np.array([0.0, 0.0, GRAVITY_MPS2])
    u = np.zeros((len(t), model.params.input_size))
    u_prev = None
    for k in range(len(t)):
        wrench = np.concatenate([m * (acc[k] - gravity), np.zeros(3)])
        u_prev = allocator.allocate(wrench, u_prev).u
        u[k] = u_prev
    xdot = np.stack([model.rhs(x[k], u[k]) for k in range(len(t))])
    return Trajectory(t, x, xdot, u)


def tension_variance_n2(u: np.ndarray) -> np.ndarray:
    """L = (1/n) Σ (T_i − T̄)² at each row of u (N²)."""
    tensions = np.atleast_2d(u)[:, 0::2]
    return np.var(tensions, axis=1)


def trapezoid_cost_n2(t_s: np.ndarray, u: np.ndarray) -> float:
    """Trapezoidal integral of the tension variance over the nodes (N²·s, reported as N²)."""
    return float(np.trapezoid(tension_variance_n2(u), t_s))
