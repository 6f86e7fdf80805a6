"""Building the controllers the runner flies from a plan (one call each)."""

from __future__ import annotations

from typing import Literal

import numpy as np

from groundstation.control.baseline import (
    VEHICLES_BASELINE_GAINS,
    BaselineController,
    BaselineGains,
)
from groundstation.control.command import Controller, InputLimits
from groundstation.control.feedback import NeighbouringFeedback
from groundstation.control.response import SectorResponse
from groundstation.control.sweep import (
    DEFAULT_TERMINAL_WEIGHT,
    GainLaw,
    Weights,
    sweep,
)
from groundstation.model import STATE_SIZE, PayloadParams, model_for
from groundstation.planning.allocation import AllocationLimits, CableAllocator
from groundstation.planning.planfile import Plan
from groundstation.planning.trajectory import Trajectory

ControllerKind = Literal["ldp", "baseline"]
ReferenceKind = Literal["optimal", "initial"]
CONTROLLER_KINDS: tuple[str, ...] = ("ldp", "baseline")
REFERENCE_KINDS: tuple[str, ...] = ("optimal", "initial")


def reference_of(plan: Plan, reference: ReferenceKind) -> Trajectory:
    """The plan's optimal trajectory or its initial guess (the paper's polynomial reference)."""
    if reference not in REFERENCE_KINDS:
        raise ValueError(f"reference {reference!r}: allowed {list(REFERENCE_KINDS)}")
    return plan.trajectory if reference == "optimal" else plan.initial_guess


def controller_for_plan(
    plan: Plan,
    kind: ControllerKind = "ldp",
    reference: ReferenceKind | None = None,
    weights: str = "paper",
    law: GainLaw = "bryson",
    terminal_weight: float = DEFAULT_TERMINAL_WEIGHT,
    origin_ned_m: tuple[float, float, float] = (0.0, 0.0, 0.0),
    baseline_gains: BaselineGains | None = None,
    response: SectorResponse | None = None,
) -> Controller:
    """The proposed controller ("ldp", default reference optimal) or the baseline ("baseline",
    default reference initial) for `plan`, with its reference placed at `origin_ned_m` (NED m).
    Weights are a named set of :class:`~groundstation.control.sweep.Weights`."""
    if kind not in CONTROLLER_KINDS:
        raise ValueError(f"controller {kind!r}: allowed {list(CONTROLLER_KINDS)}")
    reference = reference or ("optimal" if kind == "ldp" else "initial")
    traj = reference_of(plan, reference)
    params = plan.params
    limits = InputLimits.for_params(params, plan.tension_min_n)
    model = model_for(params)
    if kind == "ldp":
        gains = sweep(
            model,
            traj,
            Weights.named(weights, params.n_cables),
            law,
            terminal_weight,
            response=response,
        )
        return NeighbouringFeedback.from_plan(traj, gains, limits, origin_ned_m)
    if response is not None and baseline_gains is None:
        baseline_gains = VEHICLES_BASELINE_GAINS
    lo, hi = params.sector_bounds_rad()
    allocator = CableAllocator(
        model, AllocationLimits(plan.tension_min_n, params.tension_max_n, lo, hi)
    )
    return BaselineController(
        params, traj, allocator, limits, baseline_gains, origin_ned_m, response
    )


def hover_trajectory(
    params: PayloadParams, pos_ned_m, yaw_rad: float = 0.0, duration_s: float = 1.0
) -> Trajectory:
    """The payload at rest, level, at `pos_ned_m` with `yaw_rad`, cables at hover."""
    x = np.zeros(STATE_SIZE)
    x[0:3], x[5] = pos_ned_m, yaw_rad
    u = params.hover_input()
    return Trajectory(
        np.array([0.0, duration_s]), np.stack([x, x]), np.zeros((2, STATE_SIZE)), np.stack([u, u])
    )


def hover_controller(
    params: PayloadParams,
    pos_ned_m,
    tension_min_n: float,
    yaw_rad: float = 0.0,
    weights: str = "paper",
    response: SectorResponse | None = None,
) -> NeighbouringFeedback:
    """Steady LQR (S = S_∞) holding the payload at `pos_ned_m`: for HOVER before and after a
    plan. Any t gives the same reference; with a `response` its shaping filter runs on t."""
    traj = hover_trajectory(params, pos_ned_m, yaw_rad)
    gains = sweep(
        model_for(params), traj, Weights.named(weights, params.n_cables), "lqr", response=response
    )
    return NeighbouringFeedback.from_plan(
        traj, gains, InputLimits.for_params(params, tension_min_n)
    )
