"""Step-response figures of one recorded step: rise time and overshoot."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class StepFigures:
    """10–90 % rise time (s) and overshoot (% of the step) of one step."""

    rise_time_s: float
    overshoot_percent: float


def step_figures(t_s, measured_m, step_m: float) -> StepFigures:
    """The figures of a step of `step_m` commanded at t_s[0], measured from where the vehicle
    was then (the first sample) to where it settled (the mean of the last quarter).

    A vehicle's estimate wanders while it holds a setpoint (PX4 SIH: by 0.1 m), so the step
    is taken between the measured levels, not the commanded ones. Raises ValueError if the
    vehicle moved less than half the step, or the other way.
    """
    t = np.asarray(t_s, dtype=float)
    y = np.asarray(measured_m, dtype=float)
    start = float(y[0])
    final = float(np.mean(y[int(0.75 * len(y)) :]))
    size = final - start
    if not size / step_m > 0.5:
        raise ValueError(f"step of {step_m:g} m: the vehicle moved {size:.3f} m")
    x = (y - start) / size
    t10, t90 = _first_crossing(t, x, 0.1), _first_crossing(t, x, 0.9)
    return StepFigures(t90 - t10, 100.0 * max(0.0, float(np.max(x)) - 1.0))


def _first_crossing(t: np.ndarray, x: np.ndarray, level: float) -> float:
    """The first time x reaches `level` (it does: x ends near 1), linearly interpolated."""
    k = int(np.nonzero(x >= level)[0][0])
    if k == 0:
        return float(t[0])
    f = (level - x[k - 1]) / (x[k] - x[k - 1])
    return float(t[k - 1] + f * (t[k] - t[k - 1]))
