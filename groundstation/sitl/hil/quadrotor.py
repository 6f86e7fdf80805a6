"""Rigid-body quad-X vehicles driven by PX4's normalised motor outputs, n at once.

World frame local NED (m, s), body frame FRD, attitude as a unit quaternion (w, x, y, z)
body → NED. Rotor k sits at (x, y) in the body frame (PX4's `CA_ROTOR{k}_PX/PY` of the
airframe PX4 flies, so PX4's control allocation and this model agree on the geometry), pushes
along −z with thrust T_k and turns the body about +z with km_k·T_k (PX4's
`CA_ROTOR{k}_KM` sign convention: positive for a counter-clockwise rotor). A motor command
u ∈ [0, 1] asks for u·T_max (thrust linear in the command, as PX4 assumes with
`THR_MDL_FAC` 0), reached through a first-order motor lag. Mass, rotor thrust limit and
linear drag are the mock's :class:`~groundstation.mock.physics.VehicleParams` (the fleet
file's airframe); the inertia is the IRIS's. Integration: semi-implicit Euler at the
lockstep step (4 ms, as Gazebo's IRIS world).

Ground: the plane down = 0. A vehicle on it whose forces press it down rests there, level
at its yaw, with no speed (no bounce, full friction), as SIH's ground does.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from groundstation.mock.physics import VehicleParams
from groundstation.model import GRAVITY_MPS2

_DOWN = np.array([0.0, 0.0, 1.0])


@dataclass(frozen=True)
class QuadrotorParams:
    """Quad-X airframe: PX4 airframe 10016 (`none_iris`) geometry, the fleet's mass."""

    vehicle: VehicleParams = field(default_factory=VehicleParams)
    # CA_ROTOR{0..3}_PX, _PY (m) and _KM (m) of PX4's airframe 10016, in motor order.
    rotor_xy_m: tuple[tuple[float, float], ...] = (
        (0.1515, 0.245),
        (-0.1515, -0.1875),
        (0.1515, -0.245),
        (-0.1515, 0.1875),
    )
    rotor_km_m: tuple[float, ...] = (0.05, 0.05, -0.05, -0.05)
    inertia_kgm2: tuple[float, float, float] = (0.029125, 0.029125, 0.055225)  # IRIS
    motor_time_constant_s: float = 0.02
    angular_drag_nms_per_rad: float = 0.002

    @property
    def rotor_max_thrust_n(self) -> float:
        return self.vehicle.max_thrust_n / len(self.rotor_km_m)


@dataclass
class QuadrotorState:
    """n vehicles: position, velocity (NED), attitude (w, x, y, z), body rates, rotor
    thrusts (n, 4) N, and the last step's acceleration (NED) that the IMU reads."""

    pos_ned_m: np.ndarray
    vel_ned_mps: np.ndarray
    quat_wxyz: np.ndarray
    omega_body_radps: np.ndarray
    rotor_thrust_n: np.ndarray
    acc_ned_mps2: np.ndarray


def quaternion_to_rotation(q: np.ndarray) -> np.ndarray:
    """Rotation matrices (n, 3, 3) body → NED of quaternions (n, 4) (w, x, y, z)."""
    w, x, y, z = q[:, 0], q[:, 1], q[:, 2], q[:, 3]
    return np.stack(
        [
            np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
            np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
            np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1),
        ],
        axis=1,
    )


def yaw_of(q: np.ndarray) -> np.ndarray:
    """Yaw (rad) of quaternions (n, 4)."""
    w, x, y, z = q[:, 0], q[:, 1], q[:, 2], q[:, 3]
    return np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))


class Quadrotors:
    """n quadrotors at `start_ned_m` (n, 3), resting on the ground, motors off."""

    def __init__(self, start_ned_m: np.ndarray, params: QuadrotorParams | None = None) -> None:
        self.params = params or QuadrotorParams()
        start = np.array(start_ned_m, dtype=float)
        n = len(start)
        self.n = n
        quat = np.zeros((n, 4))
        quat[:, 0] = 1.0
        self.state = QuadrotorState(
            start, np.zeros((n, 3)), quat, np.zeros((n, 3)), np.zeros((n, 4)), np.zeros((n, 3))
        )
        p = self.params
        xy = np.array(p.rotor_xy_m)
        # body moment per unit rotor thrust: r × (0, 0, −T) + (0, 0, km·T)
        self._moment_per_n = np.stack([-xy[:, 1], xy[:, 0], np.array(p.rotor_km_m)], axis=0)
        self._inertia = np.array(p.inertia_kgm2)

    def total_thrust_n(self) -> np.ndarray:
        """Each vehicle's total rotor thrust (n,), N: what its battery pays for."""
        return self.state.rotor_thrust_n.sum(axis=1)

    def on_ground(self) -> np.ndarray:
        return self.state.pos_ned_m[:, 2] >= 0.0

    def step(self, dt_s: float, motor_cmd: np.ndarray, force_ext_ned_n: np.ndarray) -> None:
        """Advance `dt_s` with motor commands (n, 4) in [0, 1] and external forces (n, 3)
        (the cables' pull) held over the step."""
        s, p, v = self.state, self.params, self.params.vehicle
        target = np.clip(motor_cmd, 0.0, 1.0) * p.rotor_max_thrust_n
        s.rotor_thrust_n += (target - s.rotor_thrust_n) * (
            1.0 - math.exp(-dt_s / p.motor_time_constant_s)
        )
        rot = quaternion_to_rotation(s.quat_wxyz)
        thrust = s.rotor_thrust_n.sum(axis=1)
        force = -thrust[:, None] * rot[:, :, 2] - v.drag_ns_per_m * s.vel_ned_mps + force_ext_ned_n
        acc = force / v.mass_kg + GRAVITY_MPS2 * _DOWN
        moment = s.rotor_thrust_n @ self._moment_per_n.T - p.angular_drag_nms_per_rad * (
            s.omega_body_radps
        )
        w = s.omega_body_radps
        omega_dot = (moment - np.cross(w, w * self._inertia)) / self._inertia
        s.vel_ned_mps = s.vel_ned_mps + acc * dt_s
        s.pos_ned_m = s.pos_ned_m + s.vel_ned_mps * dt_s
        s.omega_body_radps = w + omega_dot * dt_s
        s.quat_wxyz = _integrate(s.quat_wxyz, s.omega_body_radps, dt_s)
        resting = (s.pos_ned_m[:, 2] >= 0.0) & (acc[:, 2] >= 0.0)
        landing = s.pos_ned_m[:, 2] > 0.0
        s.pos_ned_m[landing, 2] = 0.0
        s.vel_ned_mps[landing] = 0.0
        if resting.any():
            s.vel_ned_mps[resting] = 0.0
            s.omega_body_radps[resting] = 0.0
            half = 0.5 * yaw_of(s.quat_wxyz[resting])
            s.quat_wxyz[resting] = np.stack(
                [np.cos(half), 0 * half, 0 * half, np.sin(half)], axis=-1
            )
            acc[resting] = 0.0
        s.acc_ned_mps2 = acc


def _integrate(q: np.ndarray, omega_body: np.ndarray, dt_s: float) -> np.ndarray:
    """q ⊗ exp(ω dt / 2): the attitude after turning at body rates ω for dt."""
    angle = np.linalg.norm(omega_body, axis=1) * dt_s
    axis = omega_body / np.maximum(np.linalg.norm(omega_body, axis=1), 1e-12)[:, None]
    dq = np.concatenate([np.cos(angle / 2)[:, None], axis * np.sin(angle / 2)[:, None]], axis=1)
    w1, x1, y1, z1 = q.T
    w2, x2, y2, z2 = dq.T
    out = np.stack(
        [
            w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2,
            w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
            w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2,
            w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2,
        ],
        axis=1,
    )
    return out / np.linalg.norm(out, axis=1)[:, None]
