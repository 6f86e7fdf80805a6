"""One physics step of :class:`~groundstation.mock.physics.MultiliftPhysics` as compiled C.

The step's arithmetic (each armed vehicle's PX4-like position control, then RK4 over the
vehicles, elastic cables, ground contact, gust drag and the payload's
:attr:`PayloadModel.f_forces`) is written here once more, symbolically, as
:meth:`MultiliftPhysics.step_reference` writes it in numpy, and compiled with
:func:`groundstation.compiled.compiled` (cached by code hash; without a C compiler CasADi
evaluates the same expression). The numpy formulation is the reference:
`tests/test_mock_physics_step.py` holds the two together on generated states.

Layout (flat vectors, vehicle i's rows in order):

- state `y`: pos (3n), vel (3n), thrust (3n), thrust rate (3n), payload x (12), velocity
  integral (3n), yaw (n);
- command `u`, per vehicle :data:`CMD_SIZE`: armed, has_pos, pos (3), has_vel, vel (3),
  has_acc, acc (3), yaw setpoint;
- parameters `p`: per vehicle the :class:`ControlLimits` (:data:`LIMITS_SIZE`), then wind (3),
  then the vehicles' estimated positions, velocities and accelerations (3n each; read only
  by vehicles with an attitude loop, the others control on their true state);
- result: the new `y`, then the cable tensions (n; zeros without a payload).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import casadi as ca
import numpy as np

from groundstation.compiled import compiled
from groundstation.model import GRAVITY_MPS2, PayloadModel, PayloadParams, rotation_body_to_ned

CMD_SIZE = 14
LIMITS_SIZE = 14
LIMIT_FIELDS = (
    "xy_p",
    "z_p",
    "xy_vel_p",
    "xy_vel_i",
    "z_vel_p",
    "z_vel_i",
    "xy_vel_max_mps",
    "z_vel_max_up_mps",
    "z_vel_max_dn_mps",
    "acc_hor_max_mps2",
    "acc_up_max_mps2",
    "acc_down_max_mps2",
    "tilt_max_rad",
    "xy_vel_d",
)
INTEGRAL_LIMIT_MPS2 = 6.0
YAW_TIME_CONSTANT_S = 0.3
AIR_DENSITY_KGPM3 = 1.225


def state_size(n: int) -> int:
    return 16 * n + 12


def params_size(n: int) -> int:
    return LIMITS_SIZE * n + 3 + 9 * n


def payload_geometry(payload: PayloadParams) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Attachment points (n, 3) and bottom corners (4, 3), body frame, and the
    pseudo-inverse (3n, 6) of the attachment points' wrench map [F; M] = G·vec(f_i)."""
    g_body = payload.attachments_array_m
    half = np.array(payload.size_m) / 2.0
    corners = np.array([[sx * half[0], sy * half[1], half[2]] for sx in (1, -1) for sy in (1, -1)])
    n = len(g_body)
    wrench_map = np.zeros((6, 3 * n))
    for i, g in enumerate(g_body):
        wrench_map[0:3, 3 * i : 3 * i + 3] = np.eye(3)
        wrench_map[3:6, 3 * i : 3 * i + 3] = [
            [0.0, -g[2], g[1]],
            [g[2], 0.0, -g[0]],
            [-g[1], g[0], 0.0],
        ]
    return g_body, corners, np.linalg.pinv(wrench_map)


def _limit_hor(v: ca.SX, limit) -> ca.SX:
    """v with its first two entries scaled down to a horizontal norm of at most `limit`."""
    hor = ca.sqrt(v[0] ** 2 + v[1] ** 2)
    k = ca.if_else(hor > limit, limit / ca.fmax(hor, 1e-300), 1.0)
    return ca.vertcat(v[0] * k, v[1] * k, v[2])


def _clamp(v, lo, hi):
    return ca.fmin(ca.fmax(v, lo), hi)


def _position_control(pos, vel, u, integral, lim, mass_kg: float, dt_s: float, acc=None):
    """Symbolic :func:`~groundstation.mock.physics.position_control`: (force NED, integral)."""
    has_pos, has_vel, has_acc = u[1], u[5], u[9]
    cmd_pos, cmd_vel, cmd_acc = u[2:5], u[6:9], u[10:13]
    gains_p = ca.vertcat(lim[0], lim[0], lim[1])
    gains_vp = ca.vertcat(lim[2], lim[2], lim[4])
    gains_vi = ca.vertcat(lim[3], lim[3], lim[5])
    vel_sp = ca.if_else(has_vel, cmd_vel, 0.0) + ca.if_else(has_pos, gains_p * (cmd_pos - pos), 0.0)
    acc_ff = ca.if_else(has_acc, cmd_acc, 0.0)
    vel_sp = _limit_hor(vel_sp, lim[6])
    vel_sp = ca.vertcat(vel_sp[0], vel_sp[1], _clamp(vel_sp[2], -lim[7], lim[8]))
    verr = vel_sp - vel
    lim_i = INTEGRAL_LIMIT_MPS2
    new_integral = _clamp(integral + dt_s * (gains_vi * verr), -lim_i, lim_i)
    tracking = ca.logic_or(has_pos, has_vel)
    integral = ca.if_else(tracking, new_integral, integral)
    fb = gains_vp * verr + new_integral
    if acc is not None:
        fb = fb - ca.vertcat(lim[13] * acc[0], lim[13] * acc[1], 0.0)
    acc_fb = ca.if_else(tracking, fb, integral)
    acc_fb = _limit_hor(acc_fb, lim[9])
    acc_fb = ca.vertcat(acc_fb[0], acc_fb[1], _clamp(acc_fb[2], -lim[10], lim[11]))
    force = mass_kg * (acc_ff + acc_fb - ca.vertcat(0.0, 0.0, GRAVITY_MPS2))
    up = ca.fmax(-force[2], 0.1 * mass_kg * GRAVITY_MPS2)
    force = _limit_hor(ca.vertcat(force[0], force[1], 0.0), up * ca.tan(lim[12]))
    return ca.vertcat(force[0], force[1], -up), integral


def _wants_climb(u, pos):
    """Symbolic :func:`~groundstation.mock.physics._wants_climb`."""
    return ca.logic_or(
        ca.logic_or(ca.logic_and(u[1], u[4] < pos[2] - 0.1), ca.logic_and(u[5], u[8] < -0.1)),
        ca.logic_and(u[9], u[12] < -0.5),
    )


def _points_ned(rot, x, points_body: np.ndarray) -> list:
    """(R·r, velocity of the point NED) for each body point r (rows) of the payload at `x`."""
    return [(rot @ ca.DM(r), x[6:9] + rot @ ca.cross(x[9:12], ca.DM(r))) for r in points_body]


@dataclass(frozen=True)
class _Config:
    """What the step's arithmetic depends on besides its inputs: size, step, constants."""

    n: int
    dt_s: float
    vehicle: object
    cable: object
    contact: object
    drag: object
    payload: PayloadParams | None


class _PayloadTerms:
    """The payload's side of a step, symbolically: the cables' pulls, the ground's contact
    and the payload's rate (the same arithmetic for the coupled step and the payload's own)."""

    def __init__(self, physics) -> None:
        self.cable, self.contact, self.drag = physics.cable, physics.contact, physics.drag
        self.n = physics.n
        self.f_forces = PayloadModel(physics.payload).f_forces
        self.g_body, self.corners_body, pinv = payload_geometry(physics.payload)
        self.wrench_pinv = ca.DM(pinv)

    def cables(self, pos, vel, x):
        """(tension, pull on the payload NED, per cable), R_L2e."""
        cab = self.cable
        rot = rotation_body_to_ned(x[3:6])
        tensions, pulls = [], []
        for i, (g_ned, att_vel) in enumerate(_points_ned(rot, x, self.g_body)):
            att = x[0:3] + g_ned
            d = pos[i] - att
            length = ca.norm_2(d)
            unit = d / ca.fmax(length, 1e-9)
            stretch = length - cab.length_m
            rate = ca.dot(unit, vel[i] - att_vel)
            t = ca.if_else(stretch > 0.0, cab.stiffness_npm * stretch + cab.damping_nspm * rate, 0)
            t = ca.fmax(t, 0.0)
            tensions.append(t)
            pulls.append(t * unit)
        return tensions, pulls, rot

    def contact_body(self, x, rot):
        """The ground's forces at the attachment points, body frame, (3, n)."""
        con = self.contact
        net, moment = ca.SX.zeros(3), ca.SX.zeros(3)
        for c_body, (c_ned, cv) in zip(
            self.corners_body, _points_ned(rot, x, self.corners_body), strict=True
        ):
            depth = x[2] + c_ned[2]
            touching = depth > 0.0
            normal = ca.fmax(
                ca.if_else(touching, con.stiffness_npm * depth + con.damping_nspm * cv[2], 0.0), 0.0
            )
            fric = ca.if_else(touching, -con.friction_nspm * cv[0:2], ca.DM.zeros(2))
            f_body = rot.T @ ca.vertcat(fric, -normal)
            net += f_body
            moment += ca.cross(ca.DM(c_body), f_body)
        return ca.reshape(self.wrench_pinv @ ca.vertcat(net, moment), 3, self.n)

    def rate(self, pos, vel, x, wind):
        """(ẋ of the payload, each cable's pull on it NED) on cables hung from vehicles at
        `pos`, `vel` (per vehicle), in `wind`."""
        _, pulls, rot = self.cables(pos, vel, x)
        forces_body = ca.horzcat(*[rot.T @ f for f in pulls]) + self.contact_body(x, rot)
        va = x[6:9] - wind
        drag = -0.5 * AIR_DENSITY_KGPM3 * self.drag.area_m2 * self.drag.drag_coefficient
        return self.f_forces(x, forces_body, drag * ca.norm_2(va) * va), pulls


def build_step(physics) -> ca.Function:
    """The step function `(y, u, p) → (y_new, tension)` of a `MultiliftPhysics` (or of
    anything with its `n`, `dt_s`, `vehicle`, `cable`, `contact`, `drag` and `payload`)."""
    n, dt = physics.n, physics.dt_s
    v = physics.vehicle
    y, u = ca.SX.sym("y", state_size(n)), ca.SX.sym("u", CMD_SIZE * n)
    p = ca.SX.sym("p", params_size(n))
    wind = p[LIMITS_SIZE * n : LIMITS_SIZE * n + 3]
    est = p[LIMITS_SIZE * n + 3 :]
    down = ca.DM([0.0, 0.0, 1.0])
    lag = v.attitude_loop

    def split(yy):
        pos = [yy[3 * i : 3 * i + 3] for i in range(n)]
        vel = [yy[3 * n + 3 * i : 3 * n + 3 * i + 3] for i in range(n)]
        thr = [yy[6 * n + 3 * i : 6 * n + 3 * i + 3] for i in range(n)]
        rate = [yy[9 * n + 3 * i : 9 * n + 3 * i + 3] for i in range(n)]
        return pos, vel, thr, rate, yy[12 * n : 12 * n + 12]

    pos0, vel0, _, _, _ = split(y)
    integ0 = [y[12 * n + 12 + 3 * i : 12 * n + 15 + 3 * i] for i in range(n)]
    yaw0 = [y[15 * n + 12 + i] for i in range(n)]
    force_cmd, integ1, yaw1 = [], [], []
    for i in range(n):
        ui, lim = u[CMD_SIZE * i : CMD_SIZE * (i + 1)], p[LIMITS_SIZE * i : LIMITS_SIZE * (i + 1)]
        if lag is None:
            seen = (pos0[i], vel0[i], None)
        else:
            seen = tuple(est[3 * (k * n + i) : 3 * (k * n + i) + 3] for k in range(3))
        force, integ = _position_control(
            seen[0], seen[1], ui, integ0[i], lim, v.mass_kg, dt, seen[2]
        )
        idle = ca.logic_and(pos0[i][2] >= -0.02, ca.logic_not(_wants_climb(ui, pos0[i])))
        integ = ca.if_else(idle, ca.DM.zeros(3), integ)
        idle_force = ca.DM([0.0, 0.0, -v.min_thrust_fraction * v.mass_kg * GRAVITY_MPS2])
        force = ca.if_else(idle, idle_force, force)
        scale = ca.fmin(1.0, v.max_thrust_n / ca.fmax(ca.norm_2(force), 1e-9))
        armed = ui[0]
        force_cmd.append(ca.if_else(armed, force * scale, ca.DM.zeros(3)))
        integ1.append(ca.if_else(armed, integ, ca.DM.zeros(3)))
        yaw_rate = min(1.0, dt / YAW_TIME_CONSTANT_S)
        yaw1.append(ca.if_else(armed, yaw0[i] + (ui[13] - yaw0[i]) * yaw_rate, yaw0[i]))

    payload = physics.payload
    terms = _PayloadTerms(physics) if payload is not None else None

    def deriv(yy):
        pos, vel, thr, rate, x = split(yy)
        acc = [
            (thr[i] - v.drag_ns_per_m * (vel[i] - wind)) / v.mass_kg + GRAVITY_MPS2 * down
            for i in range(n)
        ]
        if terms is not None:
            xdot, pulls = terms.rate(pos, vel, x, wind)
            acc = [acc[i] - pulls[i] / v.mass_kg for i in range(n)]
        else:
            xdot = ca.SX.zeros(12)
        vdot, vel_dot, thr_dot, rate_dot = [], [], [], []
        for i in range(n):
            grounded = ca.logic_and(pos[i][2] >= 0.0, acc[i][2] > 0.0)
            vel_dot.append(ca.if_else(grounded, ca.DM.zeros(3), acc[i]))
            vdot.append(ca.if_else(grounded, ca.DM.zeros(3), vel[i]))
            lagged = (force_cmd[i] - thr[i]) / v.thrust_time_constant_s
            if lag is None:
                thr_dot.append(lagged)
                rate_dot.append(ca.DM.zeros(3))
            else:  # the horizontal thrust through the attitude loop
                w, z = lag.natural_frequency_radps, lag.damping_ratio
                thr_dot.append(ca.vertcat(rate[i][0], rate[i][1], lagged[2]))
                hor = w * w * (force_cmd[i][0:2] - thr[i][0:2]) - 2.0 * z * w * rate[i][0:2]
                rate_dot.append(ca.vertcat(hor, 0.0))
        return ca.vertcat(*vdot, *vel_dot, *thr_dot, *rate_dot, xdot)

    y9 = y[: 12 * n + 12]
    k1 = deriv(y9)
    k2 = deriv(y9 + 0.5 * dt * k1)
    k3 = deriv(y9 + 0.5 * dt * k2)
    k4 = deriv(y9 + dt * k3)
    new = y9 + dt / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
    pos, vel, thr, rate, x = split(new)
    for i in range(n):
        below = pos[i][2] > 0.0
        pos[i] = ca.vertcat(pos[i][0], pos[i][1], ca.if_else(below, 0.0, pos[i][2]))
        vel[i] = ca.if_else(below, ca.DM.zeros(3), vel[i])
    tension = terms.cables(pos, vel, x)[0] if terms is not None else [ca.SX(0.0)] * n
    y_new = ca.vertcat(*pos, *vel, *thr, *rate, x, *integ1, *yaw1)
    name = f"mock_step_{n}"
    return ca.Function(
        name, [y, u, p], [y_new, ca.vertcat(*tension)], ["y", "u", "p"], ["y_new", "tension"]
    )


@lru_cache(maxsize=32)
def _compiled_step(n, dt_s, vehicle, cable, contact, drag, payload) -> ca.Function:
    """The compiled step function per physics configuration (frozen parameters)."""
    return compiled(build_step(_Config(n, dt_s, vehicle, cable, contact, drag, payload)))


def build_payload_step(physics) -> ca.Function:
    """The payload's own step `(x, pos, vel, wind) → (x_new, tension)`: RK4 over the step of
    the payload on cables hung from vehicles moving from `pos` (3n) at `vel` (3n), as
    :meth:`MultiliftPhysics.step_payload_reference` writes it; the tensions at the step's end."""
    n, dt = physics.n, physics.dt_s
    terms = _PayloadTerms(physics)
    x, wind = ca.SX.sym("x", 12), ca.SX.sym("wind", 3)
    pos, vel = ca.SX.sym("pos", 3 * n), ca.SX.sym("vel", 3 * n)
    vels = [vel[3 * i : 3 * i + 3] for i in range(n)]

    def at(tau):
        return [pos[3 * i : 3 * i + 3] + tau * vels[i] for i in range(n)]

    def xdot(xx, tau):
        return terms.rate(at(tau), vels, xx, wind)[0]

    k1 = xdot(x, 0.0)
    k2 = xdot(x + 0.5 * dt * k1, 0.5 * dt)
    k3 = xdot(x + 0.5 * dt * k2, 0.5 * dt)
    k4 = xdot(x + dt * k3, dt)
    x_new = x + dt / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
    tension = terms.cables(at(dt), vels, x_new)[0]
    return ca.Function(
        f"mock_payload_step_{n}",
        [x, pos, vel, wind],
        [x_new, ca.vertcat(*tension)],
        ["x", "pos", "vel", "wind"],
        ["x_new", "tension"],
    )


@lru_cache(maxsize=32)
def _compiled_payload_step(n, dt_s, cable, contact, drag, payload) -> ca.Function:
    """The compiled payload step per configuration (frozen parameters)."""
    return compiled(build_payload_step(_Config(n, dt_s, None, cable, contact, drag, payload)))


class CompiledPayloadStep:
    """The compiled payload step of one `MultiliftPhysics`, through CasADi's zero-copy
    buffers (converting to and from CasADi's matrices costs more than the step)."""

    def __init__(self, physics) -> None:
        n = physics.n
        self.fn = _compiled_payload_step(
            n, physics.dt_s, physics.cable, physics.contact, physics.drag, physics.payload
        )
        self.x, self.wind = np.zeros(12), np.zeros(3)
        self.pos, self.vel = np.zeros(3 * n), np.zeros(3 * n)
        self.x_new, self.tension = np.zeros(12), np.zeros(n)
        self._buf, self._eval = self.fn.buffer()
        for k, a in enumerate((self.x, self.pos, self.vel, self.wind)):
            self._buf.set_arg(k, memoryview(a))
        self._buf.set_res(0, memoryview(self.x_new))
        self._buf.set_res(1, memoryview(self.tension))

    def __call__(self, x, pos, vel, wind) -> tuple[np.ndarray, np.ndarray]:
        """(the payload's new state, the cables' tensions), new arrays."""
        self.x[:] = x
        self.pos[:] = pos.ravel()
        self.vel[:] = vel.ravel()
        self.wind[:] = wind
        self._eval()
        return self.x_new.copy(), self.tension.copy()


class CompiledStep:
    """The compiled step of one `MultiliftPhysics`, through CasADi's zero-copy buffers."""

    def __init__(self, physics) -> None:
        n = physics.n
        self.n = n
        self.fn = _compiled_step(
            n,
            physics.dt_s,
            physics.vehicle,
            physics.cable,
            physics.contact,
            physics.drag,
            physics.payload,
        )
        self.y = np.zeros(state_size(n))
        self.u = np.zeros(CMD_SIZE * n)
        self.p = np.zeros(params_size(n))
        self.y_new = np.zeros(state_size(n))
        self.tension = np.zeros(n)
        self._limits_key: tuple | None = None
        self._commands: list = [None] * n  # the commands last set, per vehicle
        self.views: tuple = ()  # the state arrays the last step left (views of views_base)
        self.views_base = self.y_new
        self._limits: list = []
        self._buf, self._eval = self.fn.buffer()
        for k, a in enumerate((self.y, self.u, self.p)):
            self._buf.set_arg(k, memoryview(a))
        self._buf.set_res(0, memoryview(self.y_new))
        self._buf.set_res(1, memoryview(self.tension))

    def set_limits(self, limits) -> None:
        """Each vehicle's :class:`ControlLimits` (frozen) into the parameter vector."""
        key = tuple(map(id, limits))
        if key == self._limits_key:
            return
        self._limits_key, self._limits = key, list(limits)  # held: their ids stay theirs
        for i, lim in enumerate(limits):
            row = [getattr(lim, f) for f in LIMIT_FIELDS]
            self.p[LIMITS_SIZE * i : LIMITS_SIZE * (i + 1)] = row

    def set_commands(self, commands) -> None:
        u, last = self.u, self._commands
        for i, cmd in enumerate(commands):
            if cmd is last[i]:
                continue  # frozen: the row stands
            last[i] = cmd
            k = CMD_SIZE * i
            if not cmd.armed:
                u[k] = 0.0
                continue
            row = [1.0]
            for vec in (cmd.pos_ned_m, cmd.vel_ned_mps, cmd.acc_ned_mps2):
                row.extend((0.0, 0.0, 0.0, 0.0) if vec is None else (1.0, *vec))
            row.append(cmd.yaw_rad)
            u[k : k + CMD_SIZE] = row

    def __call__(self) -> None:
        self._eval()
