"""Wind gusts and aerodynamic drag on the payload (paper §IV.A.4, Eq. 13).

D = −½ρ|v_a|v_a·S·C_d (NED, N) with airspeed v_a = v − w. The payload is the 0.3525 × 0.298 ×
0.325 m box of Table 1; S = 0.298 × 0.325 m² (its width × height face, the one it shows
flying forward) and C_d = 1.05 (a cube face-on) are stated here because the paper gives
neither. The gust w ~ N(0, σ²) per NED axis is redrawn every integration step (the paper's
setting as far as its figures tell) or held for `hold_s` seconds (a correlated gust).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

AIR_DENSITY_KGPM3 = 1.225
PAYLOAD_AREA_M2 = 0.298 * 0.325
PAYLOAD_DRAG_COEFFICIENT = 1.05


@dataclass(frozen=True)
class Drag:
    """Quadratic drag: reference area S (m²), drag coefficient C_d, air density ρ (kg/m³)."""

    area_m2: float = PAYLOAD_AREA_M2
    drag_coefficient: float = PAYLOAD_DRAG_COEFFICIENT
    air_density_kgpm3: float = AIR_DENSITY_KGPM3

    def force_ned(self, v_ned_mps: np.ndarray, wind_ned_mps: np.ndarray) -> np.ndarray:
        """Drag force (N, NED) on a payload moving at `v_ned_mps` in wind `wind_ned_mps`;
        arrays of shape (…, 3), one force per row."""
        v_air = v_ned_mps - wind_ned_mps
        k = 0.5 * self.air_density_kgpm3 * self.area_m2 * self.drag_coefficient
        if v_air.ndim == 1:  # one flight: the scalar square root is the cheaper
            return -k * math.sqrt(float(v_air @ v_air)) * v_air
        return -k * np.sqrt(np.sum(v_air * v_air, axis=-1, keepdims=True)) * v_air


@dataclass(frozen=True)
class Gust:
    """Gust w ~ N(0, sigma_mps²) per NED axis; redrawn each step, or every `hold_s` (s)."""

    sigma_mps: float = 2.5
    hold_s: float | None = None

    def __post_init__(self) -> None:
        if self.sigma_mps < 0:
            raise ValueError(f"gust sigma {self.sigma_mps} m/s: allowed ≥ 0")
        if self.hold_s is not None and self.hold_s <= 0:
            raise ValueError(f"gust hold {self.hold_s} s: allowed > 0")

    def sequence(self, n_steps: int, dt_s: float, rng: np.random.Generator) -> np.ndarray:
        """Wind (NED, m/s) during each of `n_steps` integration steps, shape (n_steps, 3)."""
        every = 1 if self.hold_s is None else max(1, round(self.hold_s / dt_s))
        draws = rng.normal(0.0, self.sigma_mps, size=(-(-n_steps // every), 3))
        return np.repeat(draws, every, axis=0)[:n_steps]
