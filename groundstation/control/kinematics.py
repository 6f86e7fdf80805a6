"""Cable forces → rotorcraft setpoints (direct kinematics, paper §II and Fig. 2).

Vehicle i sits at the far end of its taut cable:

    r_i = p + R·b_i,   b_i = g_i + L·d_i(β_i),   d_i = [sin α cos β_i, sin α sin β_i, −cos α]

(d_i the unit cable direction payload → vehicle in the body frame FRD, R = R_L2e(Ω)). With
Ṙ = R[ω]×,

    ṙ_i = v + R(ω × b_i + ḃ_i)
    r̈_i = a + R(ω̇ × b_i + ω × (ω × b_i) + 2 ω × ḃ_i + b̈_i),

ḃ_i = L·∂d/∂β·β̇_i, b̈_i = L·(∂²d/∂β²·β̇_i² + ∂d/∂β·β̈_i). Positions, velocities and accelerations
are NED (m, m/s, m/s²). Vectorised over the vehicles; no per-vehicle Python loop.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property

import numpy as np

from groundstation.control.command import Command
from groundstation.model import PayloadParams

_EX = np.array([1.0, 0.0, 0.0])
_EY = np.array([0.0, 1.0, 0.0])


@dataclass(frozen=True, eq=False)
class CableGeometry:
    """Attachment points g_i (n, 3) body m, cone angle α (rad), cable length L (m)."""

    attachments_body_m: np.ndarray
    cone_angle_rad: float
    cable_length_m: float

    @classmethod
    def from_params(cls, params: PayloadParams) -> CableGeometry:
        return cls(params.attachments_array_m, params.cone_angle_rad, params.cable_length_m)

    @cached_property
    def base_body_m(self) -> np.ndarray:
        """g_i + L·[0, 0, −cos α]: the part of b_i that does not turn with β (n, 3)."""
        return self.attachments_body_m + np.array(
            [0.0, 0.0, -self.cable_length_m * math.cos(self.cone_angle_rad)]
        )

    @cached_property
    def radius_m(self) -> float:
        """L·sin α: radius of the circle the vehicle end moves on as β turns."""
        return self.cable_length_m * math.sin(self.cone_angle_rad)


@dataclass(frozen=True, eq=False)
class VehicleSetpoints:
    """Per vehicle (rows, in cable order): position (m), velocity (m/s), acceleration (m/s²),
    all NED."""

    pos_ned_m: np.ndarray
    vel_ned_mps: np.ndarray
    acc_ned_mps2: np.ndarray


def _rotation(euler: np.ndarray) -> np.ndarray:
    cf, sf = math.cos(euler[0]), math.sin(euler[0])
    ct, st = math.cos(euler[1]), math.sin(euler[1])
    cp, sp = math.cos(euler[2]), math.sin(euler[2])
    return np.array(
        [
            [ct * cp, sf * st * cp - cf * sp, cf * st * cp + sf * sp],
            [ct * sp, sf * st * sp + cf * cp, cf * st * sp - sf * cp],
            [-st, sf * ct, cf * ct],
        ]
    )


def _skew_t(w: np.ndarray) -> np.ndarray:
    """[w]×ᵀ, so that rows b (n, 3) give (w × b) as b @ [w]×ᵀ."""
    return np.array([[0.0, w[2], -w[1]], [-w[2], 0.0, w[0]], [w[1], -w[0], 0.0]])


def vehicle_setpoints(
    geometry: CableGeometry,
    x: np.ndarray,
    x_rate: np.ndarray,
    u: np.ndarray,
    u_rate: np.ndarray,
    u_accel: np.ndarray,
) -> VehicleSetpoints:
    """Setpoints from the payload state x (12), its rate ẋ (only a = ẋ[6:9] NED and ω̇ = ẋ[9:12]
    body are used), the input u = [T_i, β_i] and its first and second derivatives."""
    beta = u[1::2, None]
    beta_d, beta_dd = u_rate[1::2, None], u_accel[1::2, None]
    cos_b, sin_b = np.cos(beta), np.sin(beta)
    radial = cos_b * _EX + sin_b * _EY  # horizontal unit direction of the cable, body frame
    tangent = cos_b * _EY - sin_b * _EX  # ∂(radial)/∂β
    rad = geometry.radius_m
    b = geometry.base_body_m + rad * radial
    b_d = (rad * beta_d) * tangent
    b_dd = rad * (beta_dd * tangent - beta_d * beta_d * radial)
    rot_t = _rotation(x[3:6]).T
    w_t, w_dot_t = _skew_t(x[9:12]), _skew_t(x_rate[9:12])
    w_cross_b = b @ w_t
    vel_body = w_cross_b + b_d
    acc_body = b @ w_dot_t + (w_cross_b + 2.0 * b_d) @ w_t + b_dd
    return VehicleSetpoints(
        pos_ned_m=x[0:3] + b @ rot_t,
        vel_ned_mps=x[6:9] + vel_body @ rot_t,
        acc_ned_mps2=x_rate[6:9] + acc_body @ rot_t,
    )


def setpoints_for(command: Command, geometry: CableGeometry) -> VehicleSetpoints:
    """Vehicle setpoints for a controller's command, placed on the measured payload.

    Uses the measured pose and velocities (so the cables point where the command says relative
    to where the payload is), the commanded u and its rates, and the predicted payload
    acceleration of the command for the feed-forward.
    """
    return vehicle_setpoints(
        geometry, command.x, command.x_rate, command.u, command.u_rate, command.u_accel
    )
