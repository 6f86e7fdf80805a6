"""Multilift physics: PX4-like point-mass vehicles, elastic cables and the 6-DoF payload.

World frame: local NED, metres, seconds; the ground is the plane down = 0. The payload's
right-hand side is the project's one model, :attr:`PayloadModel.f_forces`
(groundstation/model.py), called through CasADi's buffer interface; nothing here writes the
payload dynamics again. Every cable force and the ground-contact wrench reach the payload
as forces at its attachment points (the contact wrench through the pseudo-inverse of the
attachment points' wrench map, which reproduces its net force and moment exactly).

- vehicles: point masses with a first-order rotor thrust response (:class:`VehicleParams`)
  following :class:`VehicleCommand` setpoints through :func:`position_control`, PX4's
  cascade (position P → velocity PI → acceleration → thrust, tilt limit), D terms omitted;
- cables: unilateral spring-dampers of rest length `CableParams.length_m` from each
  vehicle to its attachment point; a slack cable pulls nothing;
- payload: resting on the ground on its four bottom corners (spring-damper contact with
  viscous friction) before lift-off and after landing; optional gust drag
  D = ½ ρ |v_a| v_a S C_d on the air-relative velocity (the paper's Eq. 13);
- integration: classic RK4 with a fixed step, setpoints held over the step.
"""

from __future__ import annotations

import math
import operator
from dataclasses import dataclass, field

import numpy as np

from groundstation.mock.physics_step import (
    LIMITS_SIZE,
    CompiledPayloadStep,
    CompiledStep,
    payload_geometry,
)
from groundstation.model import GRAVITY_MPS2, PayloadModel, PayloadParams, rotation_body_to_ned

AIR_DENSITY_KGPM3 = 1.225
_DOWN = np.array([0.0, 0.0, 1.0])


@dataclass(frozen=True)
class AttitudeLoop:
    """How a PX4 vehicle's horizontal thrust and its estimate lag what its position
    controller asks: PX4's attitude and rate loops as one second-order loop on the
    horizontal thrust, ẍ = ω²(x_cmd − x) − 2ζω ẋ (small tilts), and the estimate the
    controller and the telemetry see `estimator_delay_s` late (EKF and link latency).

    With it the velocity loop also has PX4's D term (`MPC_XY_VEL_D_ACC`) on the estimated
    acceleration. :data:`PX4_ATTITUDE_LOOP` holds the values measured against PX4
    (docs/DECISIONS.md, 2026-12-21, the mock's PX4-like vehicles).
    """

    natural_frequency_radps: float = 10.0
    damping_ratio: float = 0.7
    estimator_delay_s: float = 0.06


PX4_ATTITUDE_LOOP = AttitudeLoop()


@dataclass(frozen=True)
class VehicleParams:
    """IRIS-like quadrotor with companion computer: mass, thrust lag, thrust limit, drag;
    `attitude_loop` None: the thrust vector follows the command through the rotors' lag
    alone, and the controller sees the true state."""

    mass_kg: float = 1.5
    thrust_time_constant_s: float = 0.05
    max_thrust_n: float = 36.0
    min_thrust_fraction: float = 0.1  # idle thrust while armed, of the vehicle's weight
    drag_ns_per_m: float = 0.3  # linear rotor drag on air-relative velocity
    attitude_loop: AttitudeLoop | None = None


PX4_LIKE_VEHICLE = VehicleParams(attitude_loop=PX4_ATTITUDE_LOOP)
VEHICLE_DYNAMICS = {"ideal": VehicleParams(), "px4": PX4_LIKE_VEHICLE}  # the mock's --dynamics


# Axial stiffness (N/m) of cords of the paper's kind over the mock's 2.1 m cable, secant to
# the break (minimum breaking load over elongation at break, over the length), as the
# makers state them: nylon 550 paracord (MIL-C-5040H type III) 2450 N at ≥ 30 %; a 1 mm
# Dyneema braid about 1000 N at 3–4 %.
CORD_STIFFNESS_NPM = {"nylon paracord": 2450.0 / 0.30 / 2.1, "Dyneema 1 mm": 1000.0 / 0.035 / 2.1}


@dataclass(frozen=True)
class CableParams:
    """Elastic cable: rest length (m), stiffness (N/m), damping along the cable (N·s/m).

    The stiffness is soft for a real cable (a 1 mm Dyneema line is ~10⁴ N/m) so that a
    400–500 Hz explicit integrator stays accurate; the stretch at hover is ~5 mm.
    """

    length_m: float = 2.1
    stiffness_npm: float = 500.0
    damping_nspm: float = 4.0


@dataclass(frozen=True)
class ContactParams:
    """Payload ground contact per bottom corner: normal spring-damper and viscous friction."""

    stiffness_npm: float = 3000.0
    damping_nspm: float = 40.0
    friction_nspm: float = 15.0


@dataclass(frozen=True)
class DragParams:
    """Payload drag (paper Eq. 13): reference area S (m²) and drag coefficient C_d."""

    area_m2: float = 0.3525 * 0.325
    drag_coefficient: float = 1.05


@dataclass(frozen=True)
class ControlLimits:
    """PX4 multicopter position-controller gains and limits (MPC_* parameters)."""

    xy_p: float = 0.95
    z_p: float = 1.0
    xy_vel_p: float = 1.8
    xy_vel_i: float = 0.4
    z_vel_p: float = 4.0
    z_vel_i: float = 2.0
    xy_vel_max_mps: float = 12.0
    z_vel_max_up_mps: float = 3.0
    z_vel_max_dn_mps: float = 1.5
    acc_hor_max_mps2: float = 3.0
    acc_up_max_mps2: float = 4.0
    acc_down_max_mps2: float = 3.0
    tilt_max_rad: float = math.radians(45.0)
    xy_vel_d: float = 0.2  # on the estimated acceleration, s (only with an attitude loop)

    @classmethod
    def from_params(cls, p) -> ControlLimits:
        """From a mapping of PX4 parameter names (e.g. a :class:`ParamStore`)."""
        return cls(
            p["MPC_XY_P"],
            p["MPC_Z_P"],
            p["MPC_XY_VEL_P_ACC"],
            p["MPC_XY_VEL_I_ACC"],
            p["MPC_Z_VEL_P_ACC"],
            p["MPC_Z_VEL_I_ACC"],
            p["MPC_XY_VEL_MAX"],
            p["MPC_Z_VEL_MAX_UP"],
            p["MPC_Z_VEL_MAX_DN"],
            p["MPC_ACC_HOR_MAX"],
            p["MPC_ACC_UP_MAX"],
            p["MPC_ACC_DOWN_MAX"],
            math.radians(p["MPC_TILTMAX_AIR"]),
            p["MPC_XY_VEL_D_ACC"],
        )


@dataclass(frozen=True)
class VehicleCommand:
    """What the autopilot asks of its vehicle; None entries are not controlled.

    Position, velocity and acceleration are NED; velocity and acceleration given together
    with a position act as feed-forward, as in PX4's offboard type_mask semantics.
    """

    armed: bool = False
    pos_ned_m: tuple[float, float, float] | None = None
    vel_ned_mps: tuple[float, float, float] | None = None
    acc_ned_mps2: tuple[float, float, float] | None = None
    yaw_rad: float = 0.0


def position_control(
    pos: np.ndarray,
    vel: np.ndarray,
    cmd: VehicleCommand,
    integral: np.ndarray,
    lim: ControlLimits,
    mass_kg: float,
    dt_s: float,
    acc: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """PX4-like cascade for one vehicle → (thrust force NED in N, new velocity integral).

    The integral (m/s²) is what holds a steady external pull, such as the cable's; `acc`,
    the estimated acceleration (m/s²), feeds the horizontal velocity loop's D term.
    """
    vel_sp = np.zeros(3) if cmd.vel_ned_mps is None else np.array(cmd.vel_ned_mps, float)
    if cmd.pos_ned_m is not None:
        err = np.array(cmd.pos_ned_m, float) - pos
        vel_sp = vel_sp + np.array([lim.xy_p * err[0], lim.xy_p * err[1], lim.z_p * err[2]])
    acc_ff = np.zeros(3) if cmd.acc_ned_mps2 is None else np.array(cmd.acc_ned_mps2, float)
    if cmd.pos_ned_m is None and cmd.vel_ned_mps is None:
        acc_fb = integral.copy()
    else:
        hor = math.hypot(vel_sp[0], vel_sp[1])
        if hor > lim.xy_vel_max_mps:
            vel_sp[:2] *= lim.xy_vel_max_mps / hor
        vel_sp[2] = min(max(vel_sp[2], -lim.z_vel_max_up_mps), lim.z_vel_max_dn_mps)
        verr = vel_sp - vel
        integral = integral + dt_s * np.array(
            [lim.xy_vel_i * verr[0], lim.xy_vel_i * verr[1], lim.z_vel_i * verr[2]]
        )
        integral = np.clip(integral, -6.0, 6.0)
        acc_fb = (
            np.array([lim.xy_vel_p * verr[0], lim.xy_vel_p * verr[1], lim.z_vel_p * verr[2]])
            + integral
        )
        if acc is not None:
            acc_fb[:2] -= lim.xy_vel_d * acc[:2]
    hor = math.hypot(acc_fb[0], acc_fb[1])
    if hor > lim.acc_hor_max_mps2:
        acc_fb[:2] *= lim.acc_hor_max_mps2 / hor
    acc_fb[2] = min(max(acc_fb[2], -lim.acc_up_max_mps2), lim.acc_down_max_mps2)
    force = mass_kg * (acc_ff + acc_fb - GRAVITY_MPS2 * _DOWN)
    up = max(-force[2], 0.1 * mass_kg * GRAVITY_MPS2)
    hor = math.hypot(force[0], force[1])
    hor_max = up * math.tan(lim.tilt_max_rad)
    if hor > hor_max:
        force[:2] *= hor_max / hor
    force[2] = -up
    return force, integral


def hover_formation_ned(
    params: PayloadParams,
    payload_pos_ned_m,
    rot_ned: np.ndarray | None = None,
    tilt: np.ndarray | None = None,
) -> np.ndarray:
    """Vehicle positions r_i = p + R·g_i + L·T·R·d_i, shape (n, 3), NED metres.

    d_i is the unit cable direction of the model's cable geometry at the hover input
    (sector centres, cone angle α); `rot_ned` is the payload attitude R_L2e (default level),
    `tilt` an extra rotation T of the cable directions (default none).
    """
    model = PayloadModel(params)
    u = params.hover_input()
    dirs_body = model.cable_forces_body(u) / u[0::2, None]
    rot = np.eye(3) if rot_ned is None else rot_ned
    tilt = np.eye(3) if tilt is None else tilt
    p = np.asarray(payload_pos_ned_m, dtype=float)
    return (
        p
        + params.attachments_array_m @ rot.T
        + params.cable_length_m * (dirs_body @ rot.T @ tilt.T)
    )


@dataclass
class PhysicsState:
    """Mutable integrator state (NED): vehicles (n, 3) arrays and the payload's 12-state;
    the thrust's rate (N/s) moves only with an attitude loop, and the estimate (what the
    vehicles' controllers and telemetry see) is the true state unless it lags."""

    veh_pos_ned_m: np.ndarray
    veh_vel_ned_mps: np.ndarray
    veh_thrust_ned_n: np.ndarray
    payload_x: np.ndarray
    vel_integral_mps2: np.ndarray
    yaw_rad: np.ndarray
    time_s: float = 0.0
    tension_n: np.ndarray = field(default_factory=lambda: np.zeros(0))
    veh_thrust_rate_ned_nps: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    est_pos_ned_m: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    est_vel_ned_mps: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    est_acc_ned_mps2: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))


class MultiliftPhysics:
    """n vehicles, n cables and one payload, stepped with :meth:`step`.

    `payload=None` flies the vehicles alone (no cables), e.g. for a vehicle count that does
    not match the payload's attachment points. Vehicles start on the ground below their
    hover-formation positions around `payload_start_ned_m` (cables slack).
    """

    def __init__(
        self,
        n_vehicles: int,
        payload: PayloadParams | None = None,
        vehicle: VehicleParams = VehicleParams(),
        cable: CableParams = CableParams(),
        contact: ContactParams = ContactParams(),
        drag: DragParams = DragParams(),
        limits: list[ControlLimits] | None = None,
        dt_s: float = 1.0 / 500.0,
        payload_start_ned_m=(0.0, 0.0, 0.0),
    ) -> None:
        if payload is not None and payload.n_cables != n_vehicles:
            raise ValueError(
                f"vehicles = {n_vehicles}: the payload has {payload.n_cables} "
                f"cables; allowed {payload.n_cables} (or no payload)"
            )
        self.n = n_vehicles
        self.payload = payload
        self.vehicle = vehicle
        self.cable = cable
        self.contact = contact
        self.drag = drag
        self.dt_s = dt_s
        self.limits = limits or [ControlLimits()] * n_vehicles
        self.wind_ned_mps = np.zeros(3)
        start = np.asarray(payload_start_ned_m, dtype=float)
        if payload is not None:
            veh = hover_formation_ned(payload, start)
            self._g_body, self._corners_body, self._wrench_pinv = payload_geometry(payload)
            half = np.array(payload.size_m) / 2.0
            self._init_model_buffer(PayloadModel(payload))
            x0 = np.zeros(12)
            x0[0:3] = start
            weight_per_corner = payload.mass_kg * GRAVITY_MPS2 / 4.0
            x0[2] = start[2] - half[2] + weight_per_corner / contact.stiffness_npm
        else:
            ring = np.array(
                [
                    [math.cos(a), math.sin(a), 0.0]
                    for a in np.linspace(0, 2 * math.pi, n_vehicles, endpoint=False)
                ]
            )
            veh = start + 1.5 * ring
            x0 = np.zeros(12)
        veh[:, 2] = 0.0
        self.state = PhysicsState(
            veh,
            np.zeros((self.n, 3)),
            np.zeros((self.n, 3)),
            x0,
            np.zeros((self.n, 3)),
            np.zeros(self.n),
            tension_n=np.zeros(self.n),
            veh_thrust_rate_ned_nps=np.zeros((self.n, 3)),
            est_acc_ned_mps2=np.zeros((self.n, 3)),
        )
        self._force_cmd = np.zeros((self.n, 3))
        self._compiled: CompiledStep | None = None
        self._compiled_payload: CompiledPayloadStep | None = None
        lag = vehicle.attitude_loop
        delay_steps = 1 if lag is None else max(1, round(lag.estimator_delay_s / dt_s) + 1)
        self._history = np.zeros((delay_steps, 2, self.n, 3))  # oldest at `_history_k`
        self._history_k = 0
        self.settle_estimate()

    def __getstate__(self) -> dict:
        # copies and pickles rebuild their CasADi buffers (which do not copy)
        skip = ("_compiled", "_compiled_payload", "_buf", "_trigger", "_buf_x", "_buf_f")
        skip += ("_buf_ext", "_buf_out")
        return {k: v for k, v in self.__dict__.items() if k not in skip}

    def __setstate__(self, state: dict) -> None:
        self.__dict__.update(state)
        self._compiled = self._compiled_payload = None
        if self.payload is not None:
            self._init_model_buffer(PayloadModel(self.payload))

    def _init_model_buffer(self, model: PayloadModel) -> None:
        self._buf_x = np.zeros(12)
        self._buf_f = np.zeros((self.n, 3))  # row-major (n, 3) == CasADi's column-major 3×n
        self._buf_ext = np.zeros(3)
        self._buf_out = np.zeros(12)
        self._buf, self._trigger = model.f_forces.buffer()
        self._buf.set_arg(0, memoryview(self._buf_x))
        self._buf.set_arg(1, memoryview(self._buf_f))
        self._buf.set_arg(2, memoryview(self._buf_ext))
        self._buf.set_res(0, memoryview(self._buf_out))

    def _payload_xdot(
        self, x: np.ndarray, forces_body: np.ndarray, force_ext_ned: np.ndarray
    ) -> np.ndarray:
        self._buf_x[:] = x
        self._buf_f[:] = forces_body
        self._buf_ext[:] = force_ext_ned
        self._trigger()
        return self._buf_out.copy()

    def cable_state(
        self, pos: np.ndarray, vel: np.ndarray, x: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(tension (n,) N, unit direction attachment → vehicle (n, 3) NED, R_L2e)."""
        rot = rotation_body_to_ned(x[3:6])
        att = x[0:3] + self._g_body @ rot.T
        att_vel = x[6:9] + _cross(x[9:12], self._g_body) @ rot.T
        d = pos - att
        length = np.linalg.norm(d, axis=1)
        unit = d / np.maximum(length, 1e-9)[:, None]
        stretch = length - self.cable.length_m
        rate = np.einsum("ij,ij->i", unit, vel - att_vel)
        tension = np.where(
            stretch > 0.0, self.cable.stiffness_npm * stretch + self.cable.damping_nspm * rate, 0.0
        )
        return np.maximum(tension, 0.0), unit, rot

    def _contact_forces_body(self, x: np.ndarray, rot: np.ndarray) -> np.ndarray | None:
        corners = x[0:3] + self._corners_body @ rot.T
        depth = corners[:, 2]
        if np.all(depth <= 0.0):
            return None
        corner_vel = x[6:9] + _cross(x[9:12], self._corners_body) @ rot.T
        c = self.contact
        normal = np.where(
            depth > 0.0, c.stiffness_npm * depth + c.damping_nspm * corner_vel[:, 2], 0.0
        )
        normal = np.maximum(normal, 0.0)
        f_world = np.zeros((4, 3))
        f_world[:, 2] = -normal
        touching = depth > 0.0
        f_world[touching, 0:2] = -c.friction_nspm * corner_vel[touching, 0:2]
        f_body = f_world @ rot  # row i: R^T f_i
        net = f_body.sum(axis=0)
        moment = _cross(self._corners_body, f_body).sum(axis=0)
        return (self._wrench_pinv @ np.concatenate([net, moment])).reshape(self.n, 3)

    def _payload_rate(self, pos, vel, x) -> tuple[np.ndarray, np.ndarray]:
        """The payload's ẋ on cables hung from vehicles at `pos`, `vel`, and each cable's
        pull on the payload (n, 3) NED (its vehicle feels the opposite)."""
        tension, unit, rot = self.cable_state(pos, vel, x)
        pull_ned = tension[:, None] * unit
        forces_body = pull_ned @ rot
        contact = self._contact_forces_body(x, rot)
        if contact is not None:
            forces_body = forces_body + contact
        va = x[6:9] - self.wind_ned_mps
        d = self.drag
        drag = -0.5 * AIR_DENSITY_KGPM3 * d.area_m2 * d.drag_coefficient * np.linalg.norm(va) * va
        return self._payload_xdot(x, forces_body, drag), pull_ned

    def _deriv(self, pos, vel, thrust, thrust_rate, x):
        v = self.vehicle
        wind = self.wind_ned_mps
        acc = (thrust - v.drag_ns_per_m * (vel - wind)) / v.mass_kg + GRAVITY_MPS2 * _DOWN
        if self.payload is not None:
            xdot, pull_ned = self._payload_rate(pos, vel, x)
            acc -= pull_ned / v.mass_kg
        else:
            xdot = np.zeros(12)
        grounded = (pos[:, 2] >= 0.0) & (acc[:, 2] > 0.0)
        acc[grounded] = 0.0
        vdot = np.where(grounded[:, None], 0.0, vel)
        thrust_dot = (self._force_cmd - thrust) / v.thrust_time_constant_s
        rate_dot = np.zeros_like(thrust_rate)
        lag = v.attitude_loop
        if lag is not None:  # the horizontal thrust through the attitude loop
            w, z = lag.natural_frequency_radps, lag.damping_ratio
            thrust_dot[:, :2] = thrust_rate[:, :2]
            rate_dot[:, :2] = w * w * (self._force_cmd[:, :2] - thrust[:, :2])
            rate_dot[:, :2] -= 2.0 * z * w * thrust_rate[:, :2]
        return vdot, acc, thrust_dot, rate_dot, xdot

    def prepare(self) -> None:
        """Build the compiled step now (a C compile of seconds on a fresh cache), not on
        the first :meth:`step`."""
        if self._compiled is None:
            self._compiled = CompiledStep(self)

    def prepare_payload(self) -> None:
        """Build the compiled payload step now (:meth:`step_payload`), as :meth:`prepare`."""
        if self._compiled_payload is None:
            self._compiled_payload = CompiledPayloadStep(self)

    def step(self, commands: list[VehicleCommand]) -> None:
        """Advance one fixed step `dt_s` with the vehicles' commands held (compiled:
        :mod:`groundstation.mock.physics_step`, the arithmetic of :meth:`step_reference`)."""
        if self._compiled is None:
            self._compiled = CompiledStep(self)
        c, s, n = self._compiled, self.state, self.n
        c.set_commands(commands)
        c.set_limits(self.limits)  # a no-op while they are the ones set
        w = LIMITS_SIZE * n
        c.p[w : w + 3] = self.wind_ned_mps
        if self.vehicle.attitude_loop is not None:
            c.p[w + 3 : w + 3 + 3 * n] = s.est_pos_ned_m.ravel()
            c.p[w + 3 + 3 * n : w + 3 + 6 * n] = s.est_vel_ned_mps.ravel()
            c.p[w + 3 + 6 * n :] = s.est_acc_ned_mps2.ravel()
        views = (
            s.veh_pos_ned_m,
            s.veh_vel_ned_mps,
            s.veh_thrust_ned_n,
            s.veh_thrust_rate_ned_nps,
            s.payload_x,
            s.vel_integral_mps2,
            s.yaw_rad,
        )
        if len(c.views) == len(views) and all(map(operator.is_, views, c.views)):
            c.y[:] = c.views_base  # the state is still the last step's (perhaps edited)
        else:
            c.y[: 3 * n] = s.veh_pos_ned_m.ravel()
            c.y[3 * n : 6 * n] = s.veh_vel_ned_mps.ravel()
            c.y[6 * n : 9 * n] = s.veh_thrust_ned_n.ravel()
            c.y[9 * n : 12 * n] = s.veh_thrust_rate_ned_nps.ravel()
            c.y[12 * n : 12 * n + 12] = s.payload_x
            c.y[12 * n + 12 : 15 * n + 12] = s.vel_integral_mps2.ravel()
            c.y[15 * n + 12 :] = s.yaw_rad
        c()
        out = c.y_new.copy()  # a new array each step: earlier states held elsewhere stay
        c.views_base = out
        c.views = (
            out[: 3 * n].reshape(n, 3),
            out[3 * n : 6 * n].reshape(n, 3),
            out[6 * n : 9 * n].reshape(n, 3),
            out[9 * n : 12 * n].reshape(n, 3),
            out[12 * n : 12 * n + 12],
            out[12 * n + 12 : 15 * n + 12].reshape(n, 3),
            out[15 * n + 12 :],
        )
        (
            s.veh_pos_ned_m,
            s.veh_vel_ned_mps,
            s.veh_thrust_ned_n,
            s.veh_thrust_rate_ned_nps,
            s.payload_x,
            s.vel_integral_mps2,
            s.yaw_rad,
        ) = c.views
        s.time_s += self.dt_s
        if self.payload is not None:
            s.tension_n = c.tension.copy()
        self._remember()

    def step_reference(self, commands: list[VehicleCommand]) -> None:
        """:meth:`step` in numpy, the formulation the compiled step is held to."""
        s, dt, v = self.state, self.dt_s, self.vehicle
        lagging = v.attitude_loop is not None
        seen_pos, seen_vel = self.estimate()
        for i, cmd in enumerate(commands):
            on_ground = s.veh_pos_ned_m[i, 2] >= -0.02
            if not cmd.armed:
                self._force_cmd[i] = 0.0
                s.vel_integral_mps2[i] = 0.0
                continue
            force, integ = position_control(
                seen_pos[i],
                seen_vel[i],
                cmd,
                s.vel_integral_mps2[i],
                self.limits[i],
                v.mass_kg,
                dt,
                s.est_acc_ned_mps2[i] if lagging else None,
            )
            if on_ground and not _wants_climb(cmd, s.veh_pos_ned_m[i]):
                integ = np.zeros(3)  # PX4 resets the integrators while landed
                force = np.array([0.0, 0.0, -v.min_thrust_fraction * v.mass_kg * GRAVITY_MPS2])
            s.vel_integral_mps2[i] = integ
            mag = np.linalg.norm(force)
            self._force_cmd[i] = force * min(1.0, v.max_thrust_n / max(mag, 1e-9))
            s.yaw_rad[i] += (cmd.yaw_rad - s.yaw_rad[i]) * min(1.0, dt / 0.3)
        y = (
            s.veh_pos_ned_m,
            s.veh_vel_ned_mps,
            s.veh_thrust_ned_n,
            s.veh_thrust_rate_ned_nps,
            s.payload_x,
        )
        k1 = self._deriv(*y)
        k2 = self._deriv(*(a + 0.5 * dt * b for a, b in zip(y, k1, strict=True)))
        k3 = self._deriv(*(a + 0.5 * dt * b for a, b in zip(y, k2, strict=True)))
        k4 = self._deriv(*(a + dt * b for a, b in zip(y, k3, strict=True)))
        new = [
            a + dt / 6.0 * (b1 + 2 * b2 + 2 * b3 + b4)
            for a, b1, b2, b3, b4 in zip(y, k1, k2, k3, k4, strict=True)
        ]
        pos, vel, thrust, thrust_rate, x = new
        below = pos[:, 2] > 0.0
        pos[below, 2] = 0.0
        vel[below] = 0.0
        s.veh_pos_ned_m, s.veh_vel_ned_mps, s.veh_thrust_ned_n, s.payload_x = pos, vel, thrust, x
        s.veh_thrust_rate_ned_nps = thrust_rate
        s.time_s += dt
        if self.payload is not None:
            s.tension_n = self.cable_state(pos, vel, x)[0]
        self._remember()

    def estimate(self) -> tuple[np.ndarray, np.ndarray]:
        """The vehicles' positions and velocities (n, 3) as their controllers and telemetry
        see them: `estimator_delay_s` old with an attitude loop, else the true state."""
        s = self.state
        if self.vehicle.attitude_loop is None:
            return s.veh_pos_ned_m, s.veh_vel_ned_mps
        return s.est_pos_ned_m, s.est_vel_ned_mps

    def settle_estimate(self) -> None:
        """The estimate is the state as it is now, with no past (after the state is set)."""
        s = self.state
        if self.vehicle.attitude_loop is None:
            return
        self._history[:, 0], self._history[:, 1] = s.veh_pos_ned_m, s.veh_vel_ned_mps
        s.est_pos_ned_m, s.est_vel_ned_mps = s.veh_pos_ned_m.copy(), s.veh_vel_ned_mps.copy()
        s.est_acc_ned_mps2 = np.zeros((self.n, 3))

    def _remember(self) -> None:
        """Push this step's state; the estimate becomes the one `estimator_delay_s` old,
        its acceleration the change of its velocity over the step."""
        s, h = self.state, self._history
        if self.vehicle.attitude_loop is None:
            return
        k = self._history_k
        h[k, 0], h[k, 1] = s.veh_pos_ned_m, s.veh_vel_ned_mps
        k = (k + 1) % len(h)
        self._history_k = k
        s.est_acc_ned_mps2 = (h[k, 1] - s.est_vel_ned_mps) / self.dt_s
        s.est_pos_ned_m, s.est_vel_ned_mps = h[k, 0].copy(), h[k, 1].copy()

    def step_payload(self, veh_pos_ned_m: np.ndarray, veh_vel_ned_mps: np.ndarray) -> None:
        """Advance the payload alone on cables hung from vehicles moving at the given
        positions and velocities over the step (one-way coupling: virtual-payload mode;
        compiled: :func:`~groundstation.mock.physics_step.build_payload_step`, the arithmetic
        of :meth:`step_payload_reference`)."""
        s, dt = self.state, self.dt_s
        self.prepare_payload()
        veh_pos = np.asarray(veh_pos_ned_m, dtype=float)
        veh_vel = np.array(veh_vel_ned_mps, dtype=float)
        s.payload_x, s.tension_n = self._compiled_payload(
            s.payload_x, veh_pos, veh_vel, self.wind_ned_mps
        )
        s.veh_pos_ned_m = veh_pos + dt * veh_vel
        s.veh_vel_ned_mps = veh_vel
        s.time_s += dt

    def step_payload_reference(
        self, veh_pos_ned_m: np.ndarray, veh_vel_ned_mps: np.ndarray
    ) -> None:
        """:meth:`step_payload` in numpy, the formulation the compiled one is held to."""
        s, dt = self.state, self.dt_s

        def xdot(x, tau):
            return self._payload_rate(veh_pos_ned_m + tau * veh_vel_ned_mps, veh_vel_ned_mps, x)[0]

        x = s.payload_x
        k1 = xdot(x, 0.0)
        k2 = xdot(x + 0.5 * dt * k1, 0.5 * dt)
        k3 = xdot(x + 0.5 * dt * k2, 0.5 * dt)
        k4 = xdot(x + dt * k3, dt)
        s.payload_x = x + dt / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
        s.veh_pos_ned_m = veh_pos_ned_m + dt * veh_vel_ned_mps
        s.veh_vel_ned_mps = np.array(veh_vel_ned_mps, dtype=float)
        s.time_s += dt
        s.tension_n = self.cable_state(s.veh_pos_ned_m, s.veh_vel_ned_mps, s.payload_x)[0]

    def thrust_magnitude_n(self) -> np.ndarray:
        """Rotor thrust of each vehicle, N (what the battery pays for)."""
        return np.linalg.norm(self.state.veh_thrust_ned_n, axis=1)

    def vehicle_quaternion(self, i: int) -> tuple[float, float, float, float]:
        """Attitude (w, x, y, z), body FRD → NED, from the thrust direction and yaw."""
        return attitude_quaternion(self.state.veh_thrust_ned_n[i], float(self.state.yaw_rad[i]))

    def on_ground(self, i: int) -> bool:
        return bool(self.state.veh_pos_ned_m[i, 2] >= -0.02)


def _wants_climb(cmd: VehicleCommand, pos: np.ndarray) -> bool:
    """Whether a landed vehicle's setpoint asks it to leave the ground (else: idle)."""
    if cmd.pos_ned_m is not None and cmd.pos_ned_m[2] < pos[2] - 0.1:
        return True
    if cmd.vel_ned_mps is not None and cmd.vel_ned_mps[2] < -0.1:
        return True
    return cmd.acc_ned_mps2 is not None and cmd.acc_ned_mps2[2] < -0.5


def attitude_quaternion(thrust_ned_n, yaw_rad: float) -> tuple[float, ...]:
    """Quaternion (w, x, y, z) of a multicopter whose body −z points along its thrust
    (scalar arithmetic: numpy's per-call cost on 3-vectors is most of the time here)."""
    tx, ty, tz = thrust_ned_n.tolist() if hasattr(thrust_ned_n, "tolist") else thrust_ned_n
    mag = math.sqrt(tx * tx + ty * ty + tz * tz)
    zx, zy, zz = (-tx / mag, -ty / mag, -tz / mag) if mag > 1e-6 else (0.0, 0.0, 1.0)
    cx, cy = math.cos(yaw_rad), math.sin(yaw_rad)
    yx, yy, yz = zy * 0.0 - zz * cy, zz * cx - zx * 0.0, zx * cy - zy * cx  # z_b × x_c
    norm = max(math.sqrt(yx * yx + yy * yy + yz * yz), 1e-9)
    yx, yy, yz = yx / norm, yy / norm, yz / norm
    xx, xy, xz = yy * zz - yz * zy, yz * zx - yx * zz, yx * zy - yy * zx  # y_b × z_b
    return rotation_to_quaternion(((xx, yx, zx), (xy, yy, zy), (xz, yz, zz)))


def rotation_to_quaternion(rot) -> tuple[float, float, float, float]:
    """(w, x, y, z) of a rotation matrix (Shepperd's method); any 3×3 indexable as rot[i][j]."""
    r = rot.tolist() if hasattr(rot, "tolist") else rot
    t = r[0][0] + r[1][1] + r[2][2]
    if t > 0:
        s = math.sqrt(t + 1.0) * 2
        return (0.25 * s, (r[2][1] - r[1][2]) / s, (r[0][2] - r[2][0]) / s, (r[1][0] - r[0][1]) / s)
    diag = (r[0][0], r[1][1], r[2][2])
    i = diag.index(max(diag))
    j, k = (i + 1) % 3, (i + 2) % 3
    s = math.sqrt(1.0 + r[i][i] - r[j][j] - r[k][k]) * 2
    q = [0.0, 0.0, 0.0, 0.0]
    q[0] = (r[k][j] - r[j][k]) / s
    q[1 + i] = 0.25 * s
    q[1 + j] = (r[j][i] + r[i][j]) / s
    q[1 + k] = (r[k][i] + r[i][k]) / s
    return tuple(q)


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a × b along the last axis, broadcasting (3,) against (n, 3): np.cross's result, a
    few times faster on the small arrays of every physics step."""
    a0, a1, a2 = a[..., 0], a[..., 1], a[..., 2]
    b0, b1, b2 = b[..., 0], b[..., 1], b[..., 2]
    return np.stack([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0], axis=-1)
