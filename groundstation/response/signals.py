"""The test signals of one axis: steps and a chirp, as setpoints with their feed-forward.

Offsets from the hover point (m) along one NED axis, with the velocity (m/s) and
acceleration (m/s²) the ground station feeds forward: zero on a step (a jump has none to
send), the chirp's own derivatives on the chirp. Every signal is checked against its
:class:`SignalLimits` before anything flies.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

AXES = ("north", "east", "down")


class SignalError(ValueError):
    """A test signal out of its range; `quantity` names what (e.g. "step", "chirp end")."""

    def __init__(self, quantity: str, message: str) -> None:
        super().__init__(message)
        self.quantity = quantity


@dataclass(frozen=True)
class SignalLimits:
    """What a test may ask of a vehicle."""

    step_max_m: float = 1.5
    chirp_amplitude_max_m: float = 0.5
    chirp_frequency_max_hz: float = 3.0
    speed_max_mps: float = 2.0
    acceleration_max_mps2: float = 3.0


@dataclass(frozen=True)
class AxisTest:
    """One axis's test: `step_pairs` times a step of `step_m` held `step_hold_s` and back to 0
    for as long, then a chirp of `chirp_amplitude_m` from `chirp_start_hz` to `chirp_end_hz`
    over `chirp_s` (ramped in and out over a tenth of it each; the amplitude falls as 1/f²
    where it would need more than `chirp_acceleration_mps2`), then `settle_s` at 0."""

    axis: str
    step_m: float = 0.5
    step_hold_s: float = 4.0
    step_pairs: int = 2
    chirp_amplitude_m: float = 0.3
    chirp_acceleration_mps2: float = 2.5
    chirp_start_hz: float = 0.2
    chirp_end_hz: float = 2.0
    chirp_s: float = 15.0
    settle_s: float = 2.0

    @property
    def index(self) -> int:
        return AXES.index(self.axis)

    @property
    def duration_s(self) -> float:
        return self.step_end_s + self.chirp_s + self.settle_s

    @property
    def step_end_s(self) -> float:
        return 2.0 * self.step_hold_s * self.step_pairs

    def check(self, limits: SignalLimits) -> None:
        """SignalError naming the quantity and its allowed range."""
        if self.axis not in AXES:
            raise SignalError("axis", f"axis {self.axis!r}: allowed {', '.join(AXES)}")
        checks = [
            ("step", abs(self.step_m), 0.05, limits.step_max_m, "m"),
            ("step hold", self.step_hold_s, 1.0, 30.0, "s"),
            ("step pairs", self.step_pairs, 1, 10, ""),
            ("chirp amplitude", self.chirp_amplitude_m, 0.02, limits.chirp_amplitude_max_m, "m"),
            ("chirp start", self.chirp_start_hz, 0.02, self.chirp_end_hz, "Hz"),
            (
                "chirp end",
                self.chirp_end_hz,
                self.chirp_start_hz,
                limits.chirp_frequency_max_hz,
                "Hz",
            ),
            (
                "chirp acceleration",
                self.chirp_acceleration_mps2,
                0.1,
                limits.acceleration_max_mps2,
                "m/s²",
            ),
            ("chirp duration", self.chirp_s, 1.0 / max(self.chirp_start_hz, 0.02), 120.0, "s"),
            ("settle", self.settle_s, 0.0, 30.0, "s"),
        ]
        for name, value, lo, hi, unit in checks:
            if not (math.isfinite(value) and lo <= value <= hi):
                unit = f" {unit}" if unit else ""
                raise SignalError(
                    name, f"{self.axis} {name} = {value:g}{unit}: allowed [{lo:g}, {hi:g}]"
                )
        t = np.arange(0.0, self.chirp_s, 1e-3)
        _, vel, acc = self.chirp(t)
        if (speed := float(np.max(np.abs(vel)))) > limits.speed_max_mps:
            raise SignalError(
                "chirp speed",
                f"{self.axis} chirp: peak speed {speed:.2f} m/s: allowed ≤ "
                f"{limits.speed_max_mps:g} (lower the amplitude or end frequency)",
            )
        if (a := float(np.max(np.abs(acc)))) > limits.acceleration_max_mps2:
            raise SignalError(
                "chirp peak acceleration",
                f"{self.axis} chirp: peak acceleration {a:.2f} m/s²: allowed ≤ "
                f"{limits.acceleration_max_mps2:g} (lower the amplitude or end "
                "frequency)",
            )

    def chirp(self, t_s: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Offset, velocity, acceleration of the chirp at `t_s` from its start (the
        derivatives by central differences of the smooth offset)."""
        h = 1e-4
        t = np.asarray(t_s, dtype=float)
        p0, pm, pp = self._chirp_offset(t), self._chirp_offset(t - h), self._chirp_offset(t + h)
        return p0, (pp - pm) / (2.0 * h), (pp - 2.0 * p0 + pm) / (h * h)

    def _chirp_offset(self, t_s: np.ndarray) -> np.ndarray:
        """A·e(t)·sin φ(t), f(t) linear from start to end; above the frequency where the
        amplitude would need `chirp_acceleration_mps2`, the amplitude falls as 1/f²."""
        t = np.clip(t_s, 0.0, self.chirp_s)
        f0, k = self.chirp_start_hz, (self.chirp_end_hz - self.chirp_start_hz) / self.chirp_s
        phase = 2.0 * math.pi * (f0 * t + 0.5 * k * t * t)
        w2 = (2.0 * math.pi * (f0 + k * t)) ** 2
        a, acc = self.chirp_amplitude_m, self.chirp_acceleration_mps2
        ramp = self.chirp_s / 10.0
        env = np.minimum(1.0, np.minimum(t, self.chirp_s - t) / ramp)
        env = 0.5 * (1.0 - np.cos(math.pi * env))
        return env * a * acc / (acc + a * w2) * np.sin(phase)

    def setpoint(self, t_s: float) -> tuple[float, float, float]:
        """(offset m, velocity m/s, acceleration m/s²) along the axis at `t_s` into the test."""
        if t_s < self.step_end_s:
            return (self.step_m if int(t_s // self.step_hold_s) % 2 == 0 else 0.0), 0.0, 0.0
        tc = t_s - self.step_end_s
        if tc < 0.0 or tc >= self.chirp_s:
            return 0.0, 0.0, 0.0
        pos, vel, acc = self.chirp(np.array([tc]))
        return float(pos[0]), float(vel[0]), float(acc[0])
