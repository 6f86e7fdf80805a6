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

:class:`CompiledBatteries` is the same arithmetic for every vehicle of a world in one
compiled call, what the world steps at each physics step.
"""

from __future__ import annotations

import math
from bisect import bisect_right
from dataclasses import dataclass
from typing import NamedTuple

import casadi as ca
import numpy as np

from groundstation.compiled import compiled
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


class CompiledBatteries:
    """:func:`electrical_power_w` and :func:`battery_step` for n vehicles in one compiled
    call (the same arithmetic, written symbolically; `tests/test_mock_physics_step.py` holds
    the two together). Call with each vehicle's thrust vector (n, 3), armed flags and
    :class:`BatteryState`; returns the new states."""

    def __init__(self, n: int, pack: LipoParams, rotor: RotorPowerParams, dt_s: float) -> None:
        thrust, armed, state = (
            ca.SX.sym("thrust", 3 * n),
            ca.SX.sym("armed", n),
            ca.SX.sym("s", 3 * n),
        )
        k_induced = 1.0 / math.sqrt(2 * AIR_DENSITY_KGPM3 * rotor.disk_area_m2)
        eff = rotor.figure_of_merit * rotor.motor_esc_efficiency
        r = pack.internal_resistance_ohm
        out = []
        for i in range(n):
            t = ca.norm_2(thrust[3 * i : 3 * i + 3])
            flying = ca.fmax(t, 0.0) ** 1.5 * k_induced / eff + rotor.avionics_power_w
            power = ca.if_else(armed[i], flying, rotor.avionics_power_w)
            soc, consumed, energy = state[3 * i], state[3 * i + 1], state[3 * i + 2]
            cell = _CELL_OCV_V[-1]
            for j in range(len(_SOC_POINTS) - 2, -1, -1):  # the segment soc lies in
                x0, x1, y0, y1 = (
                    _SOC_POINTS[j],
                    _SOC_POINTS[j + 1],
                    _CELL_OCV_V[j],
                    _CELL_OCV_V[j + 1],
                )
                cell = ca.if_else(soc < x1, (y1 - y0) / (x1 - x0) * (soc - x0) + y0, cell)
            cell = ca.if_else(soc <= _SOC_POINTS[0], _CELL_OCV_V[0], cell)
            cell = ca.if_else(soc >= _SOC_POINTS[-1], _CELL_OCV_V[-1], cell)
            ocv = pack.n_cells * cell
            disc = ca.fmax(ocv * ocv - 4.0 * r * power, 0.0)
            current = (ocv - ca.sqrt(disc)) / (2.0 * r)
            voltage = ocv - current * r
            used_ah = current * dt_s / 3600.0
            out += [
                ca.fmax(soc - used_ah / pack.capacity_ah, 0.0),
                voltage,
                current,
                voltage * current,
                consumed + used_ah * 1000.0,
                energy + voltage * current * dt_s,
            ]
        fn = ca.Function(f"mock_batteries_{n}", [thrust, armed, state], [ca.vertcat(*out)])
        self._fn = compiled(fn)
        self.n = n
        self._thrust, self._armed = np.zeros(3 * n), np.zeros(n)
        self._state, self._out = np.zeros(3 * n), np.zeros(6 * n)
        self._buf, self._eval = self._fn.buffer()
        for k, a in enumerate((self._thrust, self._armed, self._state)):
            self._buf.set_arg(k, memoryview(a))
        self._buf.set_res(0, memoryview(self._out))

    def __call__(self, thrust_ned_n, armed, states) -> list[BatteryState]:
        self._thrust[:] = thrust_ned_n.ravel()
        self._armed[:] = armed
        self._state[:] = [v for b in states for v in (b.soc, b.consumed_mah, b.energy_j)]
        self._eval()
        out = iter(self._out.tolist())
        return list(map(BatteryState._make, zip(*[out] * 6, strict=True)))  # 6 fields each
