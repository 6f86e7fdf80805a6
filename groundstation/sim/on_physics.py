"""The flight software's setpoint path on the mock's multilift physics, in simulated time.

What `fly` does each tick in HOVER and FOLLOW_TRAJ (the controller's command placed by
:class:`~groundstation.mission.shaping.SetpointShaper`, the hover trimmed), against the
vehicles, elastic cables and payload of :class:`~groundstation.mock.physics.
MultiliftPhysics` stepped directly: no MAVLink, no wall clock, about 1.5 s of CPU per
flown second. It starts with the payload hanging at rest in the hover formation, hovers,
follows the plan, and hovers at its end; the payload state fed back is the physics' own.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from groundstation.control.factory import controller_for_plan, hover_controller
from groundstation.control.response import design_response, design_weights
from groundstation.mission.shaping import SetpointShaper
from groundstation.mock.physics import (
    CableParams,
    MultiliftPhysics,
    VehicleCommand,
    VehicleParams,
    hover_formation_ned,
)
from groundstation.model import GRAVITY_MPS2
from groundstation.planning.planfile import Plan
from groundstation.sim.disturbance import Gust

HOVER, FOLLOW, HOVER_AFTER = 0, 1, 2


@dataclass(frozen=True)
class PhysicsFlight:
    """Per control tick: time (s), phase (HOVER, FOLLOW, HOVER_AFTER), commanded u and the
    reference's u* (2n), payload position error from the reference (m), true tensions (N)."""

    t_s: np.ndarray
    phase: np.ndarray
    u: np.ndarray
    u_ref: np.ndarray
    error_m: np.ndarray
    tension_n: np.ndarray
    rate_hz: float


def fly_on_physics(
    plan: Plan,
    controller: str = "ldp",
    design: str = "paper",
    cable: CableParams | None = None,
    vehicle: VehicleParams | None = None,
    rate_hz: float = 50.0,
    hover_s: float = 4.0,
    after_s: float = 6.0,
    gust: Gust | None = None,
    rng: np.random.Generator | None = None,
) -> PhysicsFlight:
    """Hover `hover_s`, follow `plan` with `controller` swept on `design` (as
    :class:`~groundstation.mission.runner.RunnerConfig`), hover `after_s` at its end;
    cables and vehicles by default the mock's; `gust` (drawn from `rng`) blows on the
    payload and the vehicles from the start of FOLLOW_TRAJ, redrawn every physics step."""
    params, cable, vehicle = plan.params, cable or CableParams(), vehicle or VehicleParams()
    start = np.array([0.0, 0.0, -1.5])
    physics = MultiliftPhysics(params.n_cables, params, vehicle, cable, payload_start_ned_m=start)
    _hang(physics, start)
    shaper = SetpointShaper(params, vehicle.mass_kg, cable_pull=True)
    response, weights = design_response(design), design_weights(design)
    hover = hover_controller(params, start, plan.tension_min_n, weights=weights, response=response)
    follow = controller_for_plan(
        plan, controller, origin_ned_m=tuple(start), weights=weights, response=response
    )
    end = follow.command(follow.t_end_s, physics.state.payload_x).x_ref[0:3]
    follow.reset()
    hold = hover_controller(params, end, plan.tension_min_n, weights=weights, response=response)
    dt = 1.0 / rate_hz
    steps = max(1, round(dt / physics.dt_s))
    rows = []
    n_ticks = round((hover_s + follow.t_end_s + after_s) * rate_hz)
    wind = None
    if gust is not None and gust.sigma_mps > 0:
        wind = gust.sequence(n_ticks * steps, physics.dt_s, rng or np.random.default_rng(0))
    for k in range(n_ticks):
        t = k * dt
        x = physics.state.payload_x.copy()
        if t < hover_s:
            phase, cmd = HOVER, hover.command(t, x)
        elif t < hover_s + follow.t_end_s:
            phase, cmd = FOLLOW, follow.command(t - hover_s, x)
        else:
            phase, cmd = HOVER_AFTER, hold.command(t, x)
        if phase != FOLLOW:
            shaper.trim.update(t, cmd.dx[0:3])
        sp = shaper.shape(shaper.controlled(cmd))
        commands = [
            VehicleCommand(
                True, tuple(sp.pos_ned_m[i]), tuple(sp.vel_ned_mps[i]), tuple(sp.acc_ned_mps2[i])
            )
            for i in range(params.n_cables)
        ]
        for j in range(steps):
            if wind is not None and phase != HOVER:
                physics.wind_ned_mps = wind[k * steps + j]
            physics.step(commands)
        rows.append(
            (
                t,
                phase,
                cmd.u,
                cmd.u_ref,
                float(np.linalg.norm(cmd.dx[0:3])),
                physics.state.tension_n.copy(),
            )
        )
    t_s, phase, u, u_ref, err, tension = (np.array(c) for c in zip(*rows, strict=True))
    return PhysicsFlight(t_s, phase, u, u_ref, err, tension, rate_hz)


def _hang(physics: MultiliftPhysics, pos_ned_m: np.ndarray) -> None:
    """The payload at rest at `pos_ned_m`, level, in the hover formation, cables stretched
    by the hover tensions, every vehicle's thrust holding its weight and its cable."""
    params, s = physics.payload, physics.state
    s.payload_x[:] = 0.0
    s.payload_x[0:3] = pos_ned_m
    formation = hover_formation_ned(params, pos_ned_m)
    tension = params.hover_input()[0::2]
    span = formation - (pos_ned_m + params.attachments_array_m)
    units = span / np.linalg.norm(span, axis=1)[:, None]
    s.veh_pos_ned_m[:] = formation + units * (tension / physics.cable.stiffness_npm)[:, None]
    weight = np.array([0.0, 0.0, -physics.vehicle.mass_kg * GRAVITY_MPS2])
    s.veh_thrust_ned_n[:] = weight + units * tension[:, None]
    physics.settle_estimate()
