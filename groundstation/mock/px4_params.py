"""PX4 parameters the mock autopilot knows: names, MAVLink types and PX4's defaults.

Values follow PX4 v1.14 (`commander_params.yaml`, `mc_pos_control_params.c`,
`battery_params.yaml`, `navigator`); `BAT1_N_CELLS` is the IRIS airframe's 3 cells. The
defaults PX4's rules turn on are :mod:`groundstation.px4`'s, so the mock and the ground
station read one number.
INT32 parameters travel in PARAM_VALUE/PARAM_SET bytewise-encoded in the float field, as
PX4 and MAVSDK do (see :func:`encode_param_value`).
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass

from groundstation import px4
from groundstation.paramfile import PARAM_TYPE_INT32, PARAM_TYPE_REAL32


@dataclass(frozen=True)
class ParamSpec:
    """One PX4 parameter: name (≤ 16 chars), MAV_PARAM_TYPE and PX4 default."""

    name: str
    param_type: int
    default: float | int
    meaning: str


def _i(name: str, default: int, meaning: str) -> ParamSpec:
    return ParamSpec(name, PARAM_TYPE_INT32, int(default), meaning)


def _f(name: str, default: float, meaning: str) -> ParamSpec:
    return ParamSpec(name, PARAM_TYPE_REAL32, float(default), meaning)


PX4_PARAMS: tuple[ParamSpec, ...] = (
    _i("MAV_SYS_ID", 1, "MAVLink system ID"),
    _i("MAV_TYPE", 2, "MAV_TYPE (2 = quadrotor)"),
    _i("SYS_AUTOSTART", 10016, "airframe (10016 = IRIS SITL)"),
    _f("COM_OF_LOSS_T", px4.COM_OF_LOSS_T_S, "offboard loss timeout, s"),
    _i("COM_OBL_RC_ACT", 0, "offboard loss action (0 position, 3 RTL, 4 land, 5 hold, 7 disarm)"),
    _i("COM_RC_IN_MODE", 3, "manual control input source"),
    _i("NAV_DLL_ACT", 0, "GCS link loss action (0 disabled, 1 hold, 2 RTL, 3 land)"),
    _i("NAV_RCL_ACT", 2, "RC loss action"),
    _i("COM_RCL_EXCEPT", 0, "RC loss exceptions bitmask"),
    _f(
        "COM_DISARM_PRFLT",
        px4.COM_DISARM_PRFLT_S,
        "auto-disarm if armed but not taken off, s (≤ 0 disables)",
    ),
    _f("COM_DISARM_LAND", px4.COM_DISARM_LAND_S, "auto-disarm after landing, s (≤ 0 disables)"),
    _i("COM_DL_LOSS_T", 10, "GCS link loss timeout, s"),
    _f("MIS_TAKEOFF_ALT", px4.MIS_TAKEOFF_ALT_M, "take-off altitude above home, m"),
    _f("MPC_XY_VEL_MAX", 12.0, "horizontal speed limit, m/s"),
    _f("MPC_Z_VEL_MAX_UP", 3.0, "climb speed limit, m/s"),
    _f("MPC_Z_VEL_MAX_DN", 1.5, "descent speed limit, m/s"),
    _f("MPC_ACC_HOR_MAX", px4.MPC_ACC_HOR_MAX_MPS2, "horizontal acceleration limit, m/s²"),
    _f("MPC_ACC_UP_MAX", 4.0, "upward acceleration limit, m/s²"),
    _f("MPC_ACC_DOWN_MAX", 3.0, "downward acceleration limit, m/s²"),
    _f("MPC_TILTMAX_AIR", 45.0, "tilt limit in the air, deg"),
    _f("MPC_XY_P", 0.95, "horizontal position gain, 1/s"),
    _f("MPC_Z_P", 1.0, "vertical position gain, 1/s"),
    _f("MPC_XY_VEL_P_ACC", 1.8, "horizontal velocity P gain, 1/s"),
    _f("MPC_XY_VEL_I_ACC", 0.4, "horizontal velocity I gain, 1/s²"),
    _f("MPC_XY_VEL_D_ACC", 0.2, "horizontal velocity D gain"),
    _f("MPC_Z_VEL_P_ACC", 4.0, "vertical velocity P gain, 1/s"),
    _f("MPC_Z_VEL_I_ACC", 2.0, "vertical velocity I gain, 1/s²"),
    _f("MPC_TKO_SPEED", 1.5, "take-off climb speed, m/s"),
    _f("MPC_LAND_SPEED", 0.7, "landing descent speed, m/s"),
    _f("LNDMC_Z_VEL_MAX", px4.LNDMC_Z_VEL_MAX_MPS, "land detector: vertical speed threshold, m/s"),
    _f("LNDMC_TRIG_TIME", px4.LNDMC_TRIG_TIME_S, "land detector: time through its three stages, s"),
    _f("MPC_XY_CRUISE", 5.0, "cruise speed in auto modes, m/s"),
    _f("BAT_LOW_THR", 0.15, "low battery threshold, fraction"),
    _f("BAT_CRIT_THR", 0.07, "critical battery threshold, fraction"),
    _f("BAT_EMERGEN_THR", 0.05, "emergency battery threshold, fraction"),
    _i("COM_LOW_BAT_ACT", 0, "low battery action (0 warn, 1 RTL, 2 land, 3 RTL then land)"),
    _i("BAT1_N_CELLS", 3, "battery cells in series"),
    _f("BAT1_V_CHARGED", 4.05, "full cell voltage, V"),
    _f("BAT1_V_EMPTY", 3.6, "empty cell voltage, V"),
    _f("BAT1_CAPACITY", 5100.0, "battery capacity, mAh"),
)

PARAMS_BY_NAME: dict[str, ParamSpec] = {p.name: p for p in PX4_PARAMS}


def encode_param_value(value: float | int, param_type: int) -> float:
    """The PARAM_VALUE float field: INT32 reinterpreted bytewise, REAL32 as is."""
    if param_type == PARAM_TYPE_INT32:
        return struct.unpack("<f", struct.pack("<i", int(value)))[0]
    return float(value)


def decode_param_value(field: float, param_type: int) -> float | int:
    """Inverse of :func:`encode_param_value` for a received PARAM_SET float field."""
    if param_type == PARAM_TYPE_INT32:
        return struct.unpack("<i", struct.pack("<f", field))[0]
    return float(field)


class ParamStore:
    """One vehicle's parameter values, in PX4's fixed order (the PARAM_VALUE index)."""

    def __init__(self, overrides: dict[str, float | int] | None = None) -> None:
        self._values: dict[str, float | int] = {p.name: p.default for p in PX4_PARAMS}
        for name, value in (overrides or {}).items():
            self.set(name, value)

    def __len__(self) -> int:
        return len(PX4_PARAMS)

    def __getitem__(self, name: str) -> float | int:
        return self._values[name]

    def get(self, name: str) -> float | int | None:
        return self._values.get(name)

    def index_of(self, name: str) -> int:
        return next(i for i, p in enumerate(PX4_PARAMS) if p.name == name)

    def spec_at(self, index: int) -> ParamSpec | None:
        return PX4_PARAMS[index] if 0 <= index < len(PX4_PARAMS) else None

    def set(self, name: str, value: float | int) -> float | int:
        """Store a value converted to the parameter's type; unknown names raise KeyError."""
        spec = PARAMS_BY_NAME[name]
        if spec.param_type == PARAM_TYPE_INT32:
            stored: float | int = int(value)
        else:
            stored = float(value)
            if not math.isfinite(stored):
                raise ValueError(f"parameter {name}: {value!r} is not finite")
        self._values[name] = stored
        return stored
