"""What one vehicle's link last heard, as both links keep it: the MAVSDK one
(:class:`~groundstation.fleet.vehicle.VehicleLink`) and the simulated one
(:class:`~groundstation.simtime.vehicle.SimVehicleLink`).

Times are the flight clock's (s); positions in the vehicle's own local NED frame (m) until
:meth:`LatestValues.telemetry` shifts them into the fleet's frame by the link's offset.
"""

from __future__ import annotations

import math

from groundstation.fleet.config import VehicleSlot
from groundstation.fleet.snapshot import NAN3, VehicleTelemetry


class LatestValues:
    """The latest values heard from one vehicle; a link subclasses it and updates them as
    messages arrive."""

    slot: VehicleSlot

    def __init__(self) -> None:
        self._heard_s = -math.inf  # the last message of any kind
        self._pos_s = -math.inf
        self._pos: tuple = NAN3
        self._vel: tuple = NAN3
        self._armed = False
        self._mode = "UNKNOWN"
        self._in_air = False
        self._armable = False
        self._health_missing: tuple[str, ...] = ()  # what PX4's health says is not ok
        self._battery = (math.nan, math.nan, math.nan)  # V, A, remaining fraction
        self._battery_s = -math.inf
        self._text = ""
        self._offset_ned_m = (0.0, 0.0, 0.0)  # where this vehicle's local origin lies

    def set_frame_offset(self, offset_ned_m) -> None:
        """Where this vehicle's local NED origin lies in the fleet's frame (m): positions
        in are shifted by it, setpoints out back (see :mod:`groundstation.fleet.frames`)."""
        self._offset_ned_m = tuple(float(v) for v in offset_ned_m)

    @property
    def frame_offset_ned_m(self) -> tuple[float, float, float]:
        return self._offset_ned_m

    @property
    def heard_s(self) -> float:
        """The flight clock's time (s) of the last message heard from this vehicle."""
        return self._heard_s

    def telemetry(self, now_s: float, link_timeout_s: float) -> VehicleTelemetry:
        """The latest values as one immutable record, positions in the fleet's frame."""
        heard_age = now_s - self._heard_s
        volt, amp, frac = self._battery
        o, pos = self._offset_ned_m, self._pos
        return VehicleTelemetry(
            cable=self.slot.cable,
            system_id=self.slot.system_id,
            link_alive=heard_age <= link_timeout_s,
            heard_age_s=heard_age,
            armed=self._armed,
            flight_mode=self._mode,
            in_air=self._in_air,
            armable=self._armable,
            health_missing=self._health_missing,
            pos_ned_m=(pos[0] + o[0], pos[1] + o[1], pos[2] + o[2]),
            vel_ned_mps=self._vel,
            position_age_s=now_s - self._pos_s,
            battery_voltage_v=volt,
            battery_current_a=amp,
            battery_remaining_frac=frac,
            status_text=self._text,
            battery_age_s=now_s - self._battery_s,
        )
