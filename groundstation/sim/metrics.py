"""Figures of a simulated flight: the analogs of the paper's Tables 3 and 4."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from groundstation.sim.closed_loop import SimRun


@dataclass(frozen=True)
class RunMetrics:
    """Per flight: max |T_i − T_i*| (N, Table 3), ∫ var(T) dt of the applied tensions (N²·s,
    reported as N² like Table 4), largest and final position error (m), saturated steps."""

    max_tension_error_n: float
    tracked_cost_n2: float
    max_position_error_m: float
    final_position_error_m: float
    max_beta_error_deg: float
    saturated_steps: int


def tension_variance_cost_n2(t_s: np.ndarray, u: np.ndarray) -> float:
    """Trapezoidal ∫ (1/n)Σ(T_i − T̄)² dt, the planner's cost functional (N²·s)."""
    return float(np.trapezoid(np.var(u[:, 0::2], axis=1), t_s))


def run_metrics(run: SimRun) -> RunMetrics:
    du = run.u - run.u_ref
    pos_err = np.linalg.norm(run.x[:, 0:3] - run.x_ref[:, 0:3], axis=1)
    return RunMetrics(
        max_tension_error_n=float(np.max(np.abs(du[:, 0::2]))),
        tracked_cost_n2=tension_variance_cost_n2(run.t_s, run.u),
        max_position_error_m=float(pos_err.max()),
        final_position_error_m=float(pos_err[-1]),
        max_beta_error_deg=float(np.degrees(np.max(np.abs(du[:, 1::2])))),
        saturated_steps=int(np.any(run.saturated, axis=1).sum()),
    )


@dataclass(frozen=True)
class Spread:
    """Mean and (population) standard deviation over seeds."""

    mean: float
    std: float

    @classmethod
    def of(cls, values) -> Spread:
        arr = np.asarray(values, dtype=float)
        return cls(float(arr.mean()), float(arr.std()))
