"""Piecewise trajectories exactly as the collocation interpolates them.

States are cubic Hermite between nodes (values and slopes ẋ = f(x, u) at both ends), inputs
are linear. Evaluation is vectorised: one `searchsorted` and a polynomial per call.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np


@dataclass(frozen=True, eq=False)
class Trajectory:
    """Node times (s), states x (N+1, 12), their derivatives ẋ (N+1, 12), inputs u (N+1, m)."""

    t_s: np.ndarray
    x: np.ndarray
    xdot: np.ndarray
    u: np.ndarray

    def __post_init__(self) -> None:
        n = len(self.t_s)
        if self.t_s.ndim != 1 or n < 2:
            raise ValueError(f"trajectory t_s has shape {self.t_s.shape}: allowed 2 or more times")
        if not np.all(np.isfinite(self.t_s)):
            raise ValueError(
                f"trajectory t_s: node {int(np.argmin(np.isfinite(self.t_s)))} is not a finite time"
            )
        not_after = np.diff(self.t_s) <= 0
        if not_after.any():
            k = int(np.argmax(not_after)) + 1
            raise ValueError(
                f"trajectory t_s: node {k} (t = {self.t_s[k]:.6g} s) is not after node {k - 1} "
                f"(t = {self.t_s[k - 1]:.6g} s); node times must increase strictly"
            )
        for name in ("x", "xdot", "u"):
            arr = getattr(self, name)
            if arr.ndim != 2 or arr.shape[0] != n:
                raise ValueError(f"trajectory {name} has shape {arr.shape}, expected ({n}, ·)")
            if not np.all(np.isfinite(arr)):
                k, i = np.argwhere(~np.isfinite(arr))[0]
                raise ValueError(f"trajectory {name}: node {k} column {i} is not a finite number")
        if self.x.shape != self.xdot.shape:
            raise ValueError("trajectory x and xdot shapes differ")

    @property
    def t0_s(self) -> float:
        return float(self.t_s[0])

    @property
    def tf_s(self) -> float:
        return float(self.t_s[-1])

    @cached_property
    def _cubic_coeffs(self) -> np.ndarray:
        """Per interval, coefficients (a, b, c, d) of x(τ) = a + bτ + cτ² + dτ³, τ ∈ [0, 1]."""
        h = np.diff(self.t_s)[:, None]
        x0, x1 = self.x[:-1], self.x[1:]
        m0, m1 = self.xdot[:-1] * h, self.xdot[1:] * h
        a = x0
        b = m0
        c = 3 * (x1 - x0) - 2 * m0 - m1
        d = 2 * (x0 - x1) + m0 + m1
        return np.stack([a, b, c, d])

    def _locate(self, t_s):
        t = np.clip(np.asarray(t_s, dtype=float), self.t_s[0], self.t_s[-1])
        k = np.clip(np.searchsorted(self.t_s, t, side="right") - 1, 0, len(self.t_s) - 2)
        h = self.t_s[k + 1] - self.t_s[k]
        return k, (t - self.t_s[k]) / h, h

    def state(self, t_s) -> np.ndarray:
        """x(t), clamped to the ends; t scalar → (12,), t array → (len, 12)."""
        k, tau, _ = self._locate(t_s)
        a, b, c, d = self._cubic_coeffs[:, k]
        tau = np.asarray(tau)[..., None]
        return a + tau * (b + tau * (c + tau * d))

    def state_rate(self, t_s) -> np.ndarray:
        """ẋ(t) of the interpolating cubic (zero outside the time span is not assumed)."""
        k, tau, h = self._locate(t_s)
        _, b, c, d = self._cubic_coeffs[:, k]
        tau = np.asarray(tau)[..., None]
        return (b + tau * (2 * c + tau * 3 * d)) / np.asarray(h)[..., None]

    def input(self, t_s) -> np.ndarray:
        """u(t), linear between nodes, clamped to the ends."""
        k, tau, _ = self._locate(t_s)
        tau = np.asarray(tau)[..., None]
        return self.u[k] + tau * (self.u[k + 1] - self.u[k])

    def input_rate(self, t_s) -> np.ndarray:
        """u̇(t): constant within each interval."""
        k, _, h = self._locate(t_s)
        return (self.u[k + 1] - self.u[k]) / np.asarray(h)[..., None]

    def to_dict(self) -> dict:
        return {
            "t_s": self.t_s.tolist(),
            "x": self.x.tolist(),
            "xdot": self.xdot.tolist(),
            "u": self.u.tolist(),
        }

    @classmethod
    def from_dict(cls, data: dict) -> Trajectory:
        return cls(*(np.asarray(data[k], dtype=float) for k in ("t_s", "x", "xdot", "u")))
