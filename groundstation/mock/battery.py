"""Electrical power from rotor thrust (momentum theory) and a LiPo pack with sag.

Power: ideal induced power of a hovering rotor disk, P_i = T^{3/2} / √(2 ρ A), divided by
the figure of merit and the motor/ESC efficiency, plus a constant avionics draw. T is the
vehicle's total rotor thrust, which includes holding its cable's pull, so a more loaded
cable costs more power. With the IRIS-like defaults (four 10-inch rotors, 1.5 kg) a hover
carrying a quarter of the paper's 0.815 kg payload draws ≈ 190 W, as in the paper's
Table 5.

Battery: open-circuit voltage from state of charge (LiPo curve per cell), internal
resistance, capacity by coulomb counting; the terminal voltage and current follow from
P = V·I with V = OCV − I·R.
"""

from __future__ import annotations

import math
from bisect import bisect_right
from dataclasses import dataclass
from typing import NamedTuple

from groundstation.mock.physics import AIR_DENSITY_KGPM3

_SOC_POINTS = (0.0, 0.05, 0.10, 0.20, 0.40, 0.60, 0.80, 0.90, 1.0)
_CELL_OCV_V = (3.30, 3.55, 3.65, 3.72, 3.80, 3.88, 4.00, 4.08, 4.20)


@dataclass(frozen=True)
class RotorPowerParams:
    """Momentum-theory power model of one vehicle's rotors."""

    disk_area_m2: float = 4 * math.pi * 0.127**2  # four 10-inch rotors
    figure_of_merit: float = 0.65
    motor_esc_efficiency: float = 0.82
    avionics_power_w: float = 8.0  # autopilot, companion computer, radios


@dataclass(frozen=True)
class LipoParams:
    """IRIS-like 3S 5.1 Ah pack."""

    n_cells: int = 3
    capacity_ah: float = 5.1
    internal_resistance_ohm: float = 0.025


class BatteryState(NamedTuple):
    """Battery at one instant: state of charge (0..1), terminal V, current A, power W.
    (Immutable; a named tuple, as one is made per vehicle per physics step.)"""

    soc: float = 1.0
    voltage_v: float = 0.0
    current_a: float = 0.0
    power_w: float = 0.0
    consumed_mah: float = 0.0
    energy_j: float = 0.0


def electrical_power_w(thrust_n: float, armed: bool, rotor: RotorPowerParams) -> float:
    """Battery power of a vehicle producing `thrust_n` total rotor thrust."""
    if not armed:
        return rotor.avionics_power_w
    induced = max(thrust_n, 0.0) ** 1.5 / math.sqrt(2 * AIR_DENSITY_KGPM3 * rotor.disk_area_m2)
    return induced / (rotor.figure_of_merit * rotor.motor_esc_efficiency) + rotor.avionics_power_w


def cell_ocv_v(soc: float) -> float:
    """The LiPo curve, linear between its points and flat beyond them (`np.interp`'s rule,
    in scalar arithmetic: numpy costs more than the rest of a battery step)."""
    xs, ys = _SOC_POINTS, _CELL_OCV_V
    if soc <= xs[0]:
        return ys[0]
    if soc >= xs[-1]:
        return ys[-1]
    j = bisect_right(xs, soc) - 1
    slope = (ys[j + 1] - ys[j]) / (xs[j + 1] - xs[j])
    return slope * (soc - xs[j]) + ys[j]


def open_circuit_voltage_v(soc: float, pack: LipoParams) -> float:
    return pack.n_cells * cell_ocv_v(soc)


def battery_step(
    state: BatteryState, power_w: float, dt_s: float, pack: LipoParams
) -> BatteryState:
    """Draw `power_w` for `dt_s` seconds; the current solves P = (OCV − I·R)·I."""
    ocv = open_circuit_voltage_v(state.soc, pack)
    r = pack.internal_resistance_ohm
    disc = max(ocv * ocv - 4.0 * r * power_w, 0.0)
    current = (ocv - math.sqrt(disc)) / (2.0 * r)
    voltage = ocv - current * r
    used_ah = current * dt_s / 3600.0
    return BatteryState(  # soc, voltage_v, current_a, power_w, consumed_mah, energy_j
        max(state.soc - used_ah / pack.capacity_ah, 0.0),
        voltage,
        current,
        voltage * current,
        state.consumed_mah + used_ah * 1000.0,
        state.energy_j + voltage * current * dt_s,
    )


def with_soc(state: BatteryState, soc: float) -> BatteryState:
    """The same battery with its charge set to `soc` (the battery-low fault)."""
    return state._replace(soc=min(max(soc, 0.0), 1.0))
