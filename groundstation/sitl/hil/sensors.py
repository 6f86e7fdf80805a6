"""What PX4 reads of a simulated vehicle: the MAVLink messages of its simulator interface.

- HIL_SENSOR (every lockstep step, 250 Hz): accelerometer (specific force, body FRD, m/s²),
  gyroscope (rad/s), magnetometer (gauss, Earth's field at the origin turned into the body),
  barometer (hPa from the ISA atmosphere, its pressure altitude, temperature), each with white
  noise of :class:`SensorNoise`, each vehicle's barometer with a slow drift of its own too;
- HIL_GPS (10 Hz): what a standalone (non-RTK) GNSS receiver reports (:class:`GpsNoise`): its
  position wanders slowly, with an error shared by every receiver under the same sky and one
  of each receiver's own, plus white noise; velocity with white noise; the accuracy it reports
  (eph/epv) is its error's own standard deviation; fix 3D, 16 satellites;
- VISION_POSITION_ESTIMATE (50 Hz): motion capture, the true pose in the world frame with
  millimetre noise (PX4's simulator interface takes it on the same link);
- HIL_STATE_QUATERNION (50 Hz): the truth, which PX4 keeps as its ground truth topics.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from groundstation.geo import GeoOrigin
from groundstation.mock.telemetry import euler_from_quaternion
from groundstation.model import GRAVITY_MPS2

# Earth's field at PX4 SITL's default home (Zürich, WMM): 48.3 µT, inclination 63.3°,
# declination 3.1°; PX4 checks the strength and inclination against its own WMM tables, at
# the position its GPS gives, and takes the declination from them. Only near this point
# does the field agree with PX4's (:data:`MAG_FIELD_RADIUS_M`).
MAG_FIELD_AT_DEG = (47.397742, 8.545594)
MAG_FIELD_RADIUS_M = 50_000.0  # the field changes by well under 1° and 1 µT within it
_FIELD_GAUSS, _INCLINATION_RAD, _DECLINATION_RAD = 0.483, math.radians(63.3), math.radians(3.1)
MAG_NED_GAUSS = np.array(
    [
        _FIELD_GAUSS * math.cos(_INCLINATION_RAD) * math.cos(_DECLINATION_RAD),
        _FIELD_GAUSS * math.cos(_INCLINATION_RAD) * math.sin(_DECLINATION_RAD),
        _FIELD_GAUSS * math.sin(_INCLINATION_RAD),
    ]
)
# fields_updated bits of HIL_SENSOR: accel, gyro, mag (3 each), abs pressure, pressure alt,
# temperature.
IMU_BITS = 0b111111
MAG_BITS = 0b111000000
BARO_BITS = (1 << 9) | (1 << 11) | (1 << 12)
_NAN_COVARIANCE = [math.nan] + [0.0] * 20


@dataclass(frozen=True)
class SensorNoise:
    """Standard deviations of white sensor noise, per sample."""

    accel_mps2: float = 0.05
    gyro_radps: float = 0.005
    mag_gauss: float = 0.003
    baro_alt_m: float = 0.05
    baro_drift_m: float = 0.3  # a slow drift of each barometer's own (temperature, weather)
    baro_drift_correlation_s: float = 300.0
    vision_pos_m: float = 0.003
    vision_att_rad: float = 0.002


@dataclass(frozen=True)
class GpsNoise:
    """The position error of a standalone GNSS receiver (no RTK), per axis (north, east, down),
    and its velocity noise.

    The position error is the sum of three parts: a slow first-order Gauss–Markov error shared
    by every receiver under the same sky (satellite orbits and clocks, ionosphere and
    troposphere: a fleet's vehicles a few metres apart all see it), a faster one of each
    receiver's own (multipath at its antenna, its tracking loops), and white noise. Standard
    deviations are the stationary ones; the defaults make a modern multi-constellation receiver
    with SBAS: 1.27 m per horizontal axis (CEP 1.5 m) and 2.1 m vertical, reported as such in
    eph/epv (PX4's own GPS simulator reports 0.9 m and 1.78 m). Parked, its position drifts by
    about 0.02 m/s per axis through EKF2's 10 s drift filter, inside EKF2_REQ_HDRIFT (0.1 m/s)."""

    sky_hor_m: float = 1.2
    sky_ver_m: float = 2.0
    sky_correlation_s: float = 1800.0
    own_hor_m: float = 0.4
    own_ver_m: float = 0.6
    own_correlation_s: float = 120.0
    white_hor_m: float = 0.05
    white_ver_m: float = 0.1
    vel_hor_mps: float = 0.05
    vel_ver_mps: float = 0.08
    satellites: int = 16

    @property
    def eph_m(self) -> float:
        """Standard deviation of the horizontal error, per axis (what EKF2 takes eph for)."""
        return math.sqrt(self.sky_hor_m**2 + self.own_hor_m**2 + self.white_hor_m**2)

    @property
    def epv_m(self) -> float:
        return math.sqrt(self.sky_ver_m**2 + self.own_ver_m**2 + self.white_ver_m**2)


class GaussMarkov:
    """A first-order Gauss–Markov process per axis: stationary standard deviations `sigma`,
    correlation time `tau_s`, stepped exactly over any interval (so the rate it is read at
    does not change it), started from its stationary distribution (a receiver that has been
    on for a while)."""

    def __init__(self, sigma, tau_s: float, rng: np.random.Generator) -> None:
        self.sigma = np.asarray(sigma, dtype=float)
        self.tau_s = tau_s
        self.rng = rng
        self.value = self.sigma * rng.standard_normal(self.sigma.shape)
        self.time_s: float | None = None

    def at(self, time_s: float) -> np.ndarray:
        """The value at `time_s` (not before the last time read)."""
        if self.time_s is not None and time_s > self.time_s:
            a = math.exp(-(time_s - self.time_s) / self.tau_s)
            noise = self.rng.standard_normal(self.sigma.shape)
            self.value = a * self.value + self.sigma * math.sqrt(1.0 - a * a) * noise
        if self.time_s is None or time_s > self.time_s:
            self.time_s = time_s
        return self.value


class GpsReceivers:
    """The GNSS receivers of one fleet under one sky: receiver k's position error at a time
    (:meth:`error_ned_m`), its velocity noise, and the accuracy it reports."""

    def __init__(self, noise: GpsNoise, rng: np.random.Generator) -> None:
        self.noise = noise
        self.rng = rng
        n = noise
        self._sky = GaussMarkov([n.sky_hor_m, n.sky_hor_m, n.sky_ver_m], n.sky_correlation_s, rng)
        self._own: dict[int, GaussMarkov] = {}

    def _receiver(self, k: int) -> GaussMarkov:
        if k not in self._own:
            n = self.noise
            self._own[k] = GaussMarkov(
                [n.own_hor_m, n.own_hor_m, n.own_ver_m], n.own_correlation_s, self.rng
            )
        return self._own[k]

    def error_ned_m(self, k: int, time_s: float, white: bool = True) -> np.ndarray:
        """Receiver k's position error at `time_s`: shared, its own, and (`white`) white."""
        n = self.noise
        slow = self._sky.at(time_s) + self._receiver(k).at(time_s)
        if not white:
            return slow
        return slow + self.rng.standard_normal(3) * [n.white_hor_m, n.white_hor_m, n.white_ver_m]

    def velocity_noise_ned_mps(self) -> np.ndarray:
        n = self.noise
        return self.rng.standard_normal(3) * [n.vel_hor_mps, n.vel_hor_mps, n.vel_ver_mps]


def isa_pressure_hpa(alt_amsl_m: float) -> float:
    """ISA static pressure (hPa) at an altitude AMSL (m), troposphere."""
    return 1013.25 * (1.0 - 2.25577e-5 * alt_amsl_m) ** 5.25588


class Sensors:
    """Messages for vehicles whose world frame (NED) is anchored at `origin`."""

    def __init__(
        self,
        origin: GeoOrigin,
        noise: SensorNoise | None = None,
        seed: int = 0,
        gps: GpsNoise | None = None,
    ) -> None:
        far = math.hypot(
            *GeoOrigin(*MAG_FIELD_AT_DEG, origin.alt_m).to_local(
                origin.lat_deg, origin.lon_deg, origin.alt_m
            )[:2]
        )
        if far > MAG_FIELD_RADIUS_M:
            raise ValueError(
                f"origin {origin.lat_deg:.4f}, {origin.lon_deg:.4f}: {far / 1000:.0f} km from "
                f"{MAG_FIELD_AT_DEG}, where the simulated magnetic field is PX4's (within "
                f"{MAG_FIELD_RADIUS_M / 1000:.0f} km); PX4 would fail its magnetometer checks"
            )
        self.origin = origin
        self.noise = noise or SensorNoise()
        self.rng = np.random.default_rng(seed)
        self.gps = GpsReceivers(gps or GpsNoise(), self.rng)
        self._baro: dict[int, GaussMarkov] = {}

    def hil_sensor(
        self,
        time_us: int,
        rot_body_to_ned: np.ndarray,
        acc_ned_mps2: np.ndarray,
        omega_body_radps: np.ndarray,
        pos_ned_m: np.ndarray,
        with_mag_baro: bool,
        vehicle: int = 0,
    ) -> mavlink.MAVLink_hil_sensor_message:
        """The IMU (and, when `with_mag_baro`, magnetometer and barometer) of vehicle
        `vehicle`: its barometer reads the pressure altitude with white noise and a slow
        drift of its own (:attr:`SensorNoise.baro_drift_m`)."""
        n, rng = self.noise, self.rng
        specific = rot_body_to_ned.T @ (acc_ned_mps2 - GRAVITY_MPS2 * np.array([0.0, 0, 1]))
        acc = specific + n.accel_mps2 * rng.standard_normal(3)
        gyro = omega_body_radps + n.gyro_radps * rng.standard_normal(3)
        mag = rot_body_to_ned.T @ MAG_NED_GAUSS + n.mag_gauss * rng.standard_normal(3)
        alt = self.origin.alt_m - float(pos_ned_m[2]) + n.baro_alt_m * rng.standard_normal()
        if with_mag_baro:
            alt += float(self._baro_drift(vehicle).at(time_us * 1e-6)[0])
        bits = IMU_BITS | ((MAG_BITS | BARO_BITS) if with_mag_baro else 0)
        return mavlink.MAVLink_hil_sensor_message(
            time_us,
            *map(float, acc),
            *map(float, gyro),
            *map(float, mag),
            isa_pressure_hpa(alt),
            0.0,
            alt,
            15.0 - 0.0065 * alt,
            bits,
            0,
        )

    def _baro_drift(self, vehicle: int) -> GaussMarkov:
        if vehicle not in self._baro:
            n = self.noise
            self._baro[vehicle] = GaussMarkov(
                [n.baro_drift_m], n.baro_drift_correlation_s, self.rng
            )
        return self._baro[vehicle]

    def hil_gps(
        self, time_us: int, pos_ned_m: np.ndarray, vel_ned_mps: np.ndarray, receiver: int = 0
    ) -> mavlink.MAVLink_hil_gps_message:
        """What receiver `receiver` (one per vehicle) reports of a vehicle at `pos_ned_m`
        moving at `vel_ned_mps`. PX4's simulator_mavlink reads: fix type, lat/lon (1e-7°),
        alt (mm AMSL), eph/epv (cm: EKF2 takes them as the position error's standard
        deviation), velocity north/east/down and ground speed (cm/s), course (cdeg), satellites
        (as used); it sets the speed accuracy itself (0.25 m/s)."""
        gps = self.gps
        noisy = pos_ned_m + gps.error_ned_m(receiver, time_us * 1e-6)
        vel = vel_ned_mps + gps.velocity_noise_ned_mps()
        lat, lon, alt = self.origin.to_global(noisy)
        ground = math.hypot(vel[0], vel[1])
        cog = math.degrees(math.atan2(vel[1], vel[0])) % 360.0
        eph, epv = (min(round(v * 100), 65534) for v in (gps.noise.eph_m, gps.noise.epv_m))
        return mavlink.MAVLink_hil_gps_message(
            time_us,
            3,
            round(lat * 1e7),
            round(lon * 1e7),
            round(alt * 1000),
            eph,
            epv,
            round(ground * 100),
            *(round(v * 100) for v in vel),
            round(cog * 100) % 36000,
            gps.noise.satellites,
            0,
            0,
        )

    def vision(
        self, time_us: int, pos_ned_m: np.ndarray, quat_wxyz: np.ndarray
    ) -> mavlink.MAVLink_vision_position_estimate_message:
        n, rng = self.noise, self.rng
        pos = pos_ned_m + n.vision_pos_m * rng.standard_normal(3)
        att = np.array(euler_from_quaternion(tuple(quat_wxyz)))
        att = att + n.vision_att_rad * rng.standard_normal(3)
        return mavlink.MAVLink_vision_position_estimate_message(
            time_us, *map(float, pos), *map(float, att), _NAN_COVARIANCE, 0
        )

    def state_quaternion(
        self,
        time_us: int,
        quat_wxyz: np.ndarray,
        omega_body_radps: np.ndarray,
        pos_ned_m: np.ndarray,
        vel_ned_mps: np.ndarray,
        acc_ned_mps2: np.ndarray,
    ) -> mavlink.MAVLink_hil_state_quaternion_message:
        lat, lon, alt = self.origin.to_global(pos_ned_m)
        acc_mg = acc_ned_mps2 / GRAVITY_MPS2 * 1000.0
        return mavlink.MAVLink_hil_state_quaternion_message(
            time_us,
            [float(v) for v in quat_wxyz],
            *map(float, omega_body_radps),
            int(lat * 1e7),
            int(lon * 1e7),
            int(alt * 1000),
            *(int(v * 100) for v in vel_ned_mps),
            0,
            0,
            *(int(np.clip(a, -32000, 32000)) for a in acc_mg),
        )
