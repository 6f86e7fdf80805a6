"""Second order plus delay, fitted to a setpoint → position record of one axis.

    ÿ + 2ζω_n ẏ + ω_n² y = ω_n² r(t − τ),   measured = y + c

r the setpoint, y the position (both relative to the hover point), on one uniform time
grid, c a constant offset (where the vehicle's estimate holds its hover). The fit is least
squares over (ω_n, ζ, τ, c) from the record's own initial state;
its quality is the normalised fit 100·(1 − ‖y − ŷ‖ / ‖y − ȳ‖) %.
"""

from __future__ import annotations

import cmath
import math
from dataclasses import dataclass

import numpy as np
from scipy.optimize import least_squares
from scipy.signal import lfilter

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
    dt = float(t_s[1] - t_s[0])
    u = np.interp(t_s - model.delay_s, t_s, r) - y0
    num, den = _first_order_hold(model, dt)
    return y0 + lfilter(num, den, u)


def _first_order_hold(model: SecondOrderDelay, dt_s: float) -> tuple[np.ndarray, np.ndarray]:
    """The model's discrete transfer function for an input linear between samples: the
    first-order hold of `scipy.signal.cont2discrete`, in closed form for two states (the
    fit evaluates it a thousand times; a general matrix exponential takes most of a loaded
    machine's time there). Φ = e^(A·dt) by Cayley–Hamilton, Γ₁ = A⁻¹(Φ − I)B,
    Γ₂ = A⁻²(Φ − I − A·dt)B / dt."""
    w, z, dt = model.natural_frequency_radps, model.damping_ratio, dt_s
    a = ((0.0, 1.0), (-w * w, -2.0 * z * w))
    sigma, mu2 = -z * w, w * w * (z * z - 1.0)
    mu = cmath.sqrt(mu2)
    if abs(mu * dt) < 1e-4:  # critically damped: the series of cosh and sinh(μt)/μ
        c, s = 1.0 + 0.5 * mu2 * dt * dt, dt * (1.0 + mu2 * dt * dt / 6.0)
    else:
        c, s = cmath.cosh(mu * dt).real, (cmath.sinh(mu * dt) / mu).real
    e = math.exp(sigma * dt)
    phi = [[e * ((c - sigma * s) * (i == j) + s * a[i][j]) for j in range(2)] for i in range(2)]
    b = (0.0, w * w)

    def a_inv(v):  # A⁻¹ = [[−2ζ/ω, −1/ω²], [1, 0]]
        return (-2.0 * z / w * v[0] - v[1] / (w * w), v[0])

    def times_b(m):
        return (m[0][0] * b[0] + m[0][1] * b[1], m[1][0] * b[0] + m[1][1] * b[1])

    p = [[phi[i][j] - (i == j) for j in range(2)] for i in range(2)]
    q = [[p[i][j] - a[i][j] * dt for j in range(2)] for i in range(2)]
    g1 = a_inv(times_b(p))
    g2 = tuple(v / dt for v in a_inv(a_inv(times_b(q))))
    bd = [g1[k] - g2[k] + phi[k][0] * g2[0] + phi[k][1] * g2[1] for k in range(2)]
    dd = g2[0]  # C·Γ₂, C = [1, 0]
    trace = phi[0][0] + phi[1][1]
    det = phi[0][0] * phi[1][1] - phi[0][1] * phi[1][0]
    num = [dd, bd[0] - dd * trace, phi[0][1] * bd[1] - phi[1][1] * bd[0] + dd * det]
    return np.array(num), np.array([1.0, -trace, det])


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
