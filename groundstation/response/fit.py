"""Second order plus delay, fitted to a setpoint → position record of one axis.

    ÿ + 2ζω_n ẏ + ω_n² y = ω_n² r(t − τ),   measured = y + c

r the setpoint, y the position (both relative to the hover point), on one uniform time
grid, c a constant offset (where the vehicle's estimate holds its hover). The fit is least
squares over (ω_n, ζ, τ, c) from the record's own initial state;
its quality is the normalised fit 100·(1 − ‖y − ŷ‖ / ‖y − ȳ‖) %.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.optimize import least_squares
from scipy.signal import cont2discrete, lfilter

OMEGA_RANGE_RADPS = (0.3, 60.0)
DAMPING_RANGE = (0.05, 3.0)
DELAY_RANGE_S = (0.0, 0.5)


@dataclass(frozen=True)
class SecondOrderDelay:
    """ω_n (rad/s), ζ, τ (s)."""

    natural_frequency_radps: float
    damping_ratio: float
    delay_s: float


@dataclass(frozen=True)
class Fit:
    model: SecondOrderDelay
    fit_percent: float  # 100 · (1 − ‖y − ŷ‖ / ‖y − ȳ‖)
    rms_residual_m: float
    offset_m: float


def simulate(
    model: SecondOrderDelay, t_s: np.ndarray, r: np.ndarray, y0: float = 0.0
) -> np.ndarray:
    """ŷ on the uniform grid `t_s`, at rest at `y0` at t_s[0] (r linear between samples,
    r[0] before t_s[0])."""
    w, z = model.natural_frequency_radps, model.damping_ratio
    dt = float(t_s[1] - t_s[0])
    u = np.interp(t_s - model.delay_s, t_s, r) - y0
    num, den, _ = cont2discrete(([w * w], [1.0, 2.0 * z * w, w * w]), dt, method="foh")
    return y0 + lfilter(np.ravel(num), den, u)


def fit_second_order_delay(t_s, setpoint_m, measured_m) -> Fit:
    """The least-squares second order plus delay from `setpoint_m` to `measured_m`.

    Both on the uniform grid `t_s` (s), relative to the same hover point (m). Raises
    ValueError for a record too short, not uniform, or without any motion to fit.
    """
    t = np.asarray(t_s, dtype=float)
    r = np.asarray(setpoint_m, dtype=float)
    y = np.asarray(measured_m, dtype=float)
    if not (t.shape == r.shape == y.shape) or t.ndim != 1 or len(t) < 20:
        raise ValueError("fit: needs t, setpoint and measured of one length ≥ 20")
    dt = np.diff(t)
    if not np.all(np.isfinite(np.concatenate([t, r, y]))) or np.ptp(dt) > 1e-6 * dt.mean():
        raise ValueError("fit: needs a uniform time grid and finite values")
    spread = float(np.linalg.norm(y - y.mean()))
    if spread < 1e-6 or np.ptp(r) < 1e-6:
        raise ValueError("fit: the record holds no motion to fit")

    def residual(p: np.ndarray) -> np.ndarray:
        return simulate(SecondOrderDelay(*p[:3]), t, r, float(y[0]) - p[3]) + p[3] - y

    swing = float(np.ptp(y))
    lo = [OMEGA_RANGE_RADPS[0], DAMPING_RANGE[0], DELAY_RANGE_S[0], -swing]
    hi = [
        OMEGA_RANGE_RADPS[1],
        DAMPING_RANGE[1],
        min(DELAY_RANGE_S[1], 0.25 * (t[-1] - t[0])),
        swing,
    ]
    best = None
    for w0 in (1.5, 4.0, 10.0):  # a few starts: the cost is not convex in ω_n and τ
        for z0 in (0.5, 1.0):
            sol = least_squares(
                residual,
                [w0, z0, min(0.05, hi[2]), 0.0],
                bounds=(lo, hi),
                x_scale=[1.0, 0.3, 0.05, 0.01],
            )
            if best is None or sol.cost < best.cost:
                best = sol
    res = best.fun
    return Fit(
        SecondOrderDelay(*(float(v) for v in best.x[:3])),
        100.0 * (1.0 - float(np.linalg.norm(res)) / spread),
        float(math.sqrt(np.mean(res**2))),
        float(best.x[3]),
    )
