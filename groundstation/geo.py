"""Local NED frames tied to the globe: one geodetic origin each (flat earth over a flight field).

Every PX4 vehicle's EKF puts its local NED origin at its own first fix, and a payload source
states its own; :class:`GeoOrigin` turns positions between such a frame and latitude,
longitude and AMSL altitude, and :meth:`GeoOrigin.offset_ned_m` gives where one frame's origin
lies in another, so positions can be carried from one vehicle's frame into the fleet's.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

EARTH_RADIUS_M = 6_378_137.0

# PX4 SITL's default home (Zürich): SIH's SIH_LOC_LAT0/LON0/H0.
DEFAULT_ORIGIN_LAT_DEG = 47.397742
DEFAULT_ORIGIN_LON_DEG = 8.545594
DEFAULT_ORIGIN_ALT_M = 488.0


@dataclass(frozen=True)
class GeoOrigin:
    """Latitude/longitude (deg) and AMSL altitude (m) of local NED (0, 0, 0)."""

    lat_deg: float = DEFAULT_ORIGIN_LAT_DEG
    lon_deg: float = DEFAULT_ORIGIN_LON_DEG
    alt_m: float = DEFAULT_ORIGIN_ALT_M

    def to_global(self, pos_ned_m) -> tuple[float, float, float]:
        """(lat deg, lon deg, alt AMSL m) of a local NED position (flat earth)."""
        n, e, d = pos_ned_m
        lat = self.lat_deg + math.degrees(n / EARTH_RADIUS_M)
        lon = self.lon_deg + math.degrees(
            e / (EARTH_RADIUS_M * math.cos(math.radians(self.lat_deg)))
        )
        return lat, lon, self.alt_m - d

    def to_local(self, lat_deg: float, lon_deg: float, alt_m: float) -> tuple[float, ...]:
        """Inverse of :meth:`to_global`."""
        n = math.radians(lat_deg - self.lat_deg) * EARTH_RADIUS_M
        e = (
            math.radians(lon_deg - self.lon_deg)
            * EARTH_RADIUS_M
            * math.cos(math.radians(self.lat_deg))
        )
        return n, e, self.alt_m - alt_m

    def offset_ned_m(self, other: GeoOrigin) -> tuple[float, ...]:
        """Where `other`'s origin lies in this frame: a position p in `other`'s frame is
        p + offset here (the axes of frames a few hundred metres apart agree)."""
        return self.to_local(other.lat_deg, other.lon_deg, other.alt_m)
