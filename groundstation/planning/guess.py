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

from groundstation.model import GRAVITY_MPS2, STATE_SIZE, PayloadModel, rotation_body_to_ned
from groundstation.planning.allocation import CableAllocator
from groundstation.planning.mission import Mission
from groundstation.planning.state import PayloadState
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
    return _allocated(model, allocator, t, x, acc)


def _allocated(
    model: PayloadModel,
    allocator: CableAllocator,
    t: np.ndarray,
    x: np.ndarray,
    acc_ned: np.ndarray,
    u_first: np.ndarray | None = None,
) -> Trajectory:
    """The trajectory with the cable inputs allocated for the net force m (a − g) in the body
    frame of each node's attitude and no moment (`u_first`, if given, at the first node)."""
    m = model.params.mass_kg
    gravity = np.array([0.0, 0.0, GRAVITY_MPS2])
    u = np.zeros((len(t), model.params.input_size))
    u_prev = u_first
    for k in range(len(t)):
        force_body = rotation_body_to_ned(x[k, 3:6]).T @ (m * (acc_ned[k] - gravity))
        u_prev = allocator.allocate(np.concatenate([force_body, np.zeros(3)]), u_prev).u
        u[k] = u_prev
    if u_first is not None:
        u[0] = u_first
    xdot = np.asarray(model.f.map(len(t))(x.T, u.T)).T
    return Trajectory(t, x, xdot, u)


def guess_from_state(
    mission: Mission, model: PayloadModel, allocator: CableAllocator, start: PayloadState
) -> Trajectory:
    """A guess for a one-segment mission that starts at a measured state, not at rest.

    Position is the quintic that leaves `start` with its velocity and its acceleration
    f(x, u) and reaches the segment's waypoint at rest; attitude and body rates decay from
    the measured ones to zero along the same smooth step; inputs are allocated as above, the
    first node's being the measured ones.
    """
    (seg,) = mission.segments
    t, _ = node_times(mission)
    x0, u0 = start.x_array, start.u_array
    acc0 = model.rhs(x0, u0)[6:9]
    duration = seg.duration_s
    s = (t / duration)[:, None]
    # quintic Hermite basis on [0, 1]: value, slope and curvature at 0; value at 1
    h0 = 1 - 10 * s**3 + 15 * s**4 - 6 * s**5
    h1 = s - 6 * s**3 + 8 * s**4 - 3 * s**5
    h2 = 0.5 * s**2 - 1.5 * s**3 + 1.5 * s**4 - 0.5 * s**5
    h5 = 10 * s**3 - 15 * s**4 + 6 * s**5
    d2h0 = -60 * s + 180 * s**2 - 120 * s**3
    d2h1 = -36 * s + 96 * s**2 - 60 * s**3
    d2h2 = 1 - 9 * s + 18 * s**2 - 10 * s**3
    dh0 = -30 * s**2 + 60 * s**3 - 30 * s**4
    dh1 = 1 - 18 * s**2 + 32 * s**3 - 15 * s**4
    dh2 = s - 4.5 * s**2 + 6 * s**3 - 2.5 * s**4
    p_a, v_a, p_b = x0[0:3], x0[6:9] * duration, mission.waypoint(seg.to)
    a_a = acc0 * duration**2
    x = np.zeros((len(t), STATE_SIZE))
    x[:, 0:3] = p_a * h0 + v_a * h1 + a_a * h2 + p_b * h5
    x[:, 6:9] = (p_a * dh0 + v_a * dh1 + a_a * dh2 - p_b * dh0) / duration
    x[:, 3:6] = x0[3:6] * h0
    x[:, 9:12] = x0[9:12] * h0
    acc = (p_a * d2h0 + v_a * d2h1 + a_a * d2h2 - p_b * d2h0) / duration**2
    x[0] = x0
    return _allocated(model, allocator, t, x, acc, u0)


def tension_variance_n2(u: np.ndarray) -> np.ndarray:
    """L = (1/n) Σ (T_i − T̄)² at each row of u (N²)."""
    tensions = np.atleast_2d(u)[:, 0::2]
    return np.var(tensions, axis=1)


def trapezoid_cost_n2(t_s: np.ndarray, u: np.ndarray) -> float:
    """Trapezoidal integral of the tension variance over the nodes (N²·s, reported as N²)."""
    return float(np.trapezoid(tension_variance_n2(u), t_s))
